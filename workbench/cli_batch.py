"""The ``workbench batch`` command: the pipeline over many sessions on one executor
(registered by :mod:`workbench.cli`).

::

    workbench batch SESSION_OR_GLOB... [--executor serial|local|dask[:ADDRESS]] [--workers N]
                    [--from STAGE] [--params FILE] [--out DIR] [--json]

``--executor dask`` starts a local Dask cluster of N worker processes; ``dask:ADDRESS``
joins a running scheduler (``dask scheduler`` / ``dask worker ADDRESS``). The Dask
dashboard's address is printed (on stderr), and one progress bar runs over the tasks of
every session. ``--json`` prints, last, ``{"executor", "workers", "sessions": {PATH:
{"seconds", "stages_run", "table1"}}, "tasks", "retries", "seconds"}``. A session that
fails is reported with its ``error``, the others go on, and the status is 2.
"""

from __future__ import annotations

import json
import sys

from workbench.cli_args import executor_spec, output_folder, positive_int

__all__ = ["add_batch_command"]


def _cmd_batch(args) -> int:
    from workbench.batch import expand_sessions, run_batch
    from workbench.executor import DaskExecutor, get_executor
    from workbench.pipeline import load_params

    paths = expand_sessions(args.sessions)       # a glob matching nothing fails before any cluster starts
    params = load_params(args.params)
    log = None if args.json else print
    with get_executor(args.executor, args.workers) as ex:     # a dask client is closed on exit and Ctrl-C
        workers = ex.workers                                   # at the start (a dead worker may not come back)
        if isinstance(ex, DaskExecutor):
            print(f"dask: {workers} workers, dashboard {ex.dashboard_link}", file=sys.stderr, flush=True)
        rep = run_batch(paths, params, executor=ex, from_stage=args.from_stage, out=args.out,
                        progress=not args.json, log=log)
    failed = {p: r["error"] for p, r in rep["sessions"].items() if "error" in r}
    if args.json:
        print(json.dumps({"executor": args.executor, "workers": workers, "sessions": rep["sessions"],
                          "tasks": rep["tasks"], "retries": rep["retries"], "seconds": rep["seconds"]}))
    else:
        for p, r in rep["sessions"].items():
            what = f"error: {r['error']}" if "error" in r else (", ".join(r["stages_run"]) or "all current")
            print(f"{p}: {r['seconds']:.1f} s, {what}")
        print(f"{len(paths)} sessions, {rep['tasks']} tasks, {rep['retries']} retried, {rep['seconds']:.1f} s "
              f"on {args.executor} ({workers} workers)")
    for p, why in failed.items():
        print(f"workbench: error: {p}: {why}", file=sys.stderr)
    return 2 if failed else 0


def add_batch_command(sub) -> None:
    """Register ``workbench batch`` on the command line's sub-parsers."""
    from workbench.pipeline import STAGES

    ba = sub.add_parser("batch", help="the pipeline over many sessions (globs), on a local pool or a Dask cluster",
                        description="Run the pipeline over many sessions on one executor; on Dask the frames and "
                                    "tracks of all sessions are tasks on the cluster at once. Current stages are "
                                    "skipped, as in `run`.")
    ba.add_argument("sessions", nargs="+", metavar="SESSION_OR_GLOB",
                    help="session folders or globs of them (quote a glob to keep the shell off it)")
    ba.add_argument("--executor", type=executor_spec, default="local",
                    help="local (default: a process pool), serial, dask (a local cluster of --workers processes) "
                         "or dask:ADDRESS (a running scheduler)")
    ba.add_argument("--workers", type=positive_int, default=None,
                    help="processes of the local pool or of the local Dask cluster (default: the cores, at most 4)")
    ba.add_argument("--from", dest="from_stage", default=None, choices=STAGES, help="force a rerun from this stage")
    ba.add_argument("--params", default=None, help="TOML or YAML file of stage parameters (every session)")
    ba.add_argument("--out", type=output_folder, default=None,
                    help="folder for the render stages (OUT/<session name>; no renders without it)")
    ba.add_argument("--json", action="store_true", help="print, last, the batch report as one JSON object")
    ba.set_defaults(func=_cmd_batch)
