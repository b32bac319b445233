"""Benchmark of ``workbench batch``: 4 small sessions on serial, a local process pool and a
Dask LocalCluster of 2 worker processes, in one run.

One session is synthesised (``--players``, ``--cameras``, ``--frames``, ``--size``, mattes
only) and copied: each executor gets its own 4 fresh copies, so all run every stage
(reconstruct, match, evaluate) on the same data. One untimed serial run on a fifth copy
first fills the motion-library cache, so no executor pays for building the library. The
hull is carved with ``--voxel`` (default 4 cm, coarser than the paper's 2 cm: the box is
small and shared).

Each executor runs ``--repeats`` times (default 3), the order of the three legs turning from
one repeat to the next (serial-local-dask, local-dask-serial, dask-serial-local), each on fresh
copies, and a Dask leg on a cluster of its own (none idles beside another leg): the box is
shared, so the figures are medians, and speed-ups come from the legs of one repeat.

* **wall_s**: the median of the batch's wall times per executor (``wall_s_runs``: each run's;
  the Dask cluster's start-up is left out, and given as ``dask_startup_s``).
* **speedup_vs**: ``{"serial": median over repeats of serial wall / this executor's wall}``
  (dask and local).
* **efficiency**: speed-up / workers (target >= 0.8 on 2 workers); ``efficiency_runs``: each
  repeat's.
* **dask_workers_busy**: the share of the Dask batch's wall time the workers spent computing
  tasks (median over repeats): what is left is idle, waiting for the client's serial steps.
* **identical**: every session's Table 1 equals the serial run's.
* **task_s_median**: the median compute time of a task on a Dask worker (from the
  cluster's task stream): the work ``w`` of one frame or track.
* **overhead_per_task_s**: ``c``, the wall time per task of ``--noop-tasks`` tasks that do
  nothing, mapped on the same 2-worker cluster through the executor (submit, schedule, run,
  gather): the cost the scheduler and client add to each task, which a central scheduler
  pays one task after another.

**Projection** to P = 8, 32 and 128 workers for a season-sized batch (hundreds of sessions,
so tasks are never short: no tail effects): each task costs a worker ``w`` and the central
scheduler ``c`` that does not overlap, so ``T(P) = N w / P + N c`` and
``E(P) = (N w / P) / T(P) = w / (w + P c)``, with ``w`` and ``c`` as measured here
(``projected_efficiency``). A full-size frame (1920x1080, 12 cameras) costs far more than
these small ones, so this ``w`` makes the projection a pessimistic one: the ``w`` that
keeps E >= 0.8 at P workers is ``4 P c`` (``w_for_0.8_s``).

``--address ADDR`` runs the Dask leg on an existing scheduler instead (workers started by
hand with ``dask worker ADDR``, which get distributed's Nanny environment, see
:func:`workbench.dask_worker.restore_malloc_thresholds`).

The box is 2 shared vCPUs (other work runs beside it): compare figures within one run; the
load average is printed.

    python bench/batch.py [--json] [--players 2] [--cameras 4] [--frames 12] [--size 320x180]
                          [--voxel 0.04] [--noop-tasks 400] [--repeats 3] [--address ADDR] [--keep DIR]

``--json`` prints exactly one JSON object as the last line of stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _noop(x):
    return x


def _synth(folder: Path, args) -> Path:
    from workbench.pipeline import record_synth
    from workbench.synth.generate import SynthParams, synthesize_session
    from workbench.synth.noise import NoiseParams
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    params = SynthParams(scene=SceneParams(n_players=args.players, n_frames=args.frames, seed=args.seed),
                         rig=RigParams(n_cameras=args.cameras, image_size=tuple(args.size), seed=args.seed),
                         noise=NoiseParams(seed=args.seed, unusable_rate=0.0), rgb=False, workers=1)
    out = folder / "template"
    session, _ = synthesize_session(out, params, progress=False)
    record_synth(session, params)
    return out


def _copies(template: Path, folder: Path, n: int) -> list[str]:
    out = []
    for i in range(n):
        p = folder / f"match{i + 1}"
        shutil.copytree(template, p, symlinks=True)
        out.append(str(p.resolve()))
    return out


LEGS = ("serial", "local", "dask")


def _leg(name, template, root, args, pp, record):
    """One timed run of ``args.sessions`` fresh copies on executor ``name``: (wall time s, the
    batch report). A Dask leg starts its own cluster (its start-up is left out of the wall
    time) and adds to ``record`` its start-up, task compute times, the workers' busy share and
    (once) the overhead per task."""
    from workbench.batch import run_batch
    from workbench.executor import DaskExecutor, ProcessExecutor, SerialExecutor

    paths = _copies(template, root, args.sessions)
    try:
        if name != "dask":
            ex = SerialExecutor() if name == "serial" else ProcessExecutor(args.workers)
            t0 = time.perf_counter()
            rep = run_batch(paths, pp, executor=ex, progress=False, log=None)
            return time.perf_counter() - t0, rep
        from distributed import get_task_stream

        t0 = time.perf_counter()
        with DaskExecutor(args.address, workers=args.workers) as ex:
            record.setdefault("startup", []).append(time.perf_counter() - t0)
            with get_task_stream(ex.client) as ts:
                t0 = time.perf_counter()
                rep = run_batch(paths, pp, executor=ex, progress=False, log=None)
                wall = time.perf_counter() - t0
            busy: dict = {}
            for d in ts.data:
                for ss in d.get("startstops", ()):
                    if ss.get("action") == "compute":
                        record.setdefault("durations", []).append(ss["stop"] - ss["start"])
                        busy[d["worker"]] = busy.get(d["worker"], 0.0) + ss["stop"] - ss["start"]
            record.setdefault("busy", []).append(sum(busy.values()) / (wall * max(1, ex.workers)))
            if "overhead" not in record:
                list(ex.map(_noop, range(10), progress=False))            # warm
                t0 = time.perf_counter()
                list(ex.map(_noop, range(args.noop_tasks), progress=False))
                record["overhead"] = (time.perf_counter() - t0) / args.noop_tasks
                record["workers"] = ex.workers
        return wall, rep
    finally:
        if not args.keep:                                  # --keep: every leg's copies stay
            shutil.rmtree(root, ignore_errors=True)


def run(args) -> dict:
    import dataclasses

    from workbench.batch import run_batch
    from workbench.executor import SerialExecutor
    from workbench.pipeline import PipelineParams

    pp = PipelineParams()
    pp = dataclasses.replace(pp, reconstruct=dataclasses.replace(
        pp.reconstruct, cvh=dataclasses.replace(pp.reconstruct.cvh, voxel=args.voxel)))

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-batch-"))
    root.mkdir(parents=True, exist_ok=True)
    walls: dict = {k: [] for k in LEGS}
    reps: dict = {k: [] for k in LEGS}
    record: dict = {}
    load = [os.getloadavg()[0]]
    try:
        template = _synth(root, args)
        run_batch(_copies(template, root / "warm", 1), pp, executor=SerialExecutor(), progress=False, log=None)
        for r in range(args.repeats):
            for name in LEGS[r % 3:] + LEGS[:r % 3]:          # the legs' order turns: none always first
                wall, rep = _leg(name, template, root / f"{name}{r}", args, pp, record)
                walls[name].append(wall)
                reps[name].append(rep)
                load.append(os.getloadavg()[0])
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    ref = {Path(p).name: r["table1"] for p, r in reps["serial"][0]["sessions"].items()}
    identical = {k: all(r["table1"] == ref[Path(p).name] and "error" not in r
                        for rep in rs for p, r in rep["sessions"].items()) for k, rs in reps.items()}
    durations = record.get("durations", [])
    w = statistics.median(durations) if durations else float("nan")
    c = record["overhead"]
    workers = {"serial": 1, "local": args.workers, "dask": record["workers"]}
    # one speed-up per repeat, from the legs of that repeat (run minutes apart, not hours)
    per = {k: [s / x for s, x in zip(walls["serial"], walls[k])] for k in ("local", "dask")}
    med = {k: statistics.median(v) for k, v in walls.items()}
    speedup = {k: statistics.median(v) for k, v in per.items()}
    return {
        "sessions": args.sessions, "session": {"players": args.players, "cameras": args.cameras,
                                               "frames": args.frames, "size": list(args.size), "voxel_m": args.voxel},
        "repeats": args.repeats,
        "workers": workers,
        "dask_address": args.address,
        "wall_s": {k: round(v, 2) for k, v in med.items()},
        "wall_s_runs": {k: [round(x, 2) for x in v] for k, v in walls.items()},
        "dask_startup_s": round(statistics.median(record["startup"]), 2),
        "speedup_vs": {"serial": {k: round(v, 3) for k, v in speedup.items()}},
        "efficiency": {k: round(v / workers[k], 3) for k, v in speedup.items()},
        "efficiency_runs": {k: [round(x / workers[k], 3) for x in v] for k, v in per.items()},
        "dask_workers_busy": round(statistics.median(record["busy"]), 3),
        "identical": identical,
        "tasks": {k: rs[0]["tasks"] for k, rs in reps.items()}, "retries": sum(r["retries"] for r in reps["dask"]),
        "task_s_median": round(w, 4), "tasks_timed": len(durations),
        "overhead_per_task_s": round(c, 5), "noop_tasks": args.noop_tasks,
        "projected_efficiency": {str(P): round(w / (w + P * c), 3) for P in (8, 32, 128)},
        "w_for_0.8_s": {str(P): round(4 * P * c, 3) for P in (8, 32, 128)},
        "model": "E(P) = w / (w + P c): w task work, c scheduler overhead per task, not overlapped",
        "load_average_1min": [round(x, 1) for x in load],
    }


def main(argv=None) -> int:
    from workbench.cli_args import parse_size

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="one JSON object as the last line")
    p.add_argument("--sessions", type=int, default=4)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--players", type=int, default=2)
    p.add_argument("--cameras", type=int, default=4)
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--size", type=parse_size, default=(320, 180))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--voxel", type=float, default=0.04, help="CVH voxel, m (default 0.04)")
    p.add_argument("--noop-tasks", type=int, default=400, dest="noop_tasks")
    p.add_argument("--repeats", type=int, default=3, help="timed runs of each leg, their order turning (default 3)")
    p.add_argument("--address", default=None,
                   help="join this Dask scheduler (workers started by hand, `dask worker ADDRESS`) "
                        "instead of starting a LocalCluster; --workers should then be its worker count")
    p.add_argument("--keep", default=None, help="keep the sessions in this folder")
    args = p.parse_args(argv)
    for flag, v in (("--repeats", args.repeats), ("--sessions", args.sessions), ("--workers", args.workers)):
        if v < 1:
            p.error(f"{flag} must be at least 1, not {v}")
    r = run(args)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"medians of {r['repeats']} runs per executor (their order turning)")
    for k in LEGS:
        sp = r["speedup_vs"]["serial"].get(k)
        extra = "" if sp is None else (f"  speedup_vs serial {sp:.2f}  efficiency {r['efficiency'][k]:.2f} "
                                       f"(runs {r['efficiency_runs'][k]})")
        print(f"{k:7s} {r['wall_s'][k]:8.1f} s  ({r['workers'][k]} workers){extra}  identical {r['identical'][k]}")
    print(f"dask workers busy {r['dask_workers_busy']:.0%} of the batch's wall time")
    print(f"dask start-up {r['dask_startup_s']} s, task median {r['task_s_median']} s over {r['tasks_timed']}, "
          f"overhead {1000 * r['overhead_per_task_s']:.2f} ms/task, retries {r['retries']}")
    print(f"projected efficiency ({r['model']}): {r['projected_efficiency']}")
    print(f"load average: {r['load_average_1min']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
