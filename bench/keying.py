"""Benchmark of the keying stage (``workbench.capture.keying``) against OpenCV's background subtractors.

One synthetic session with footage for every camera (default: the demo scene,
``workbench.demo.demo_synth_params`` with ``rgb_cameras=None``, synthesised in a temporary
folder: 8 players, 12 cameras at 1920 x 1080, 6 static and 6 operator, ``--frames``
frames), keyed three ways on the same frames:

* **ours**: ``iter_keyed(session)`` with the default ``KeyingParams``: per static camera a
  plate (the session's given empty-scene plate ``plate_<camera>`` when it has one, which the
  synthesiser writes for every static camera; else the median of medians of 9 frames,
  players who stood painted over) and the difference key; per operator camera the ECC registration of nearby frames and the warped
  plate. Timed in all: decoding, colour models, plates, registration, keying
  (``ms_per_camera_frame`` = wall time / camera-frames; the ``timings`` breakdown is printed).
* **MOG2**: ``cv2.createBackgroundSubtractorMOG2()`` (defaults: history 500, shadows
  detected), one per camera, fed the frames in order; foreground = 255 (shadows, 127, are
  background). Timed with decoding.
* **KNN**: ``cv2.createBackgroundSubtractorKNN()``, the same way.

All three are scored by ``evaluate_keying`` against the exact truth mattes with the
pitch-side stewards left out (they are people in the footage, absent from the truth) and
the motion-blurred windows skipped: pooled IoU and the median boundary distance (pixels),
per camera kind. When static cameras have given plates, they are keyed a second time with
``plate="median"`` (the given plates ignored) and reported apart as
``static_without_given_plate`` (``iou``, ``boundary_median_px``, ``ms_per_camera_frame``),
while ``static_plate`` says which plate ``iou.static`` was keyed with. ``speedup_vs`` is the median
over ``--repeats`` of (peer time / our time),
each repeat running the three methods one after the other (order rotated), so the shared
machine's load hits them alike. ``--workers N`` keys the cameras of each method on N
processes at once (one camera per task, as the pipeline's keying stage maps them), so
``ms_per_camera_frame`` is the wall time of N cores; the default 1 is one process (OpenCV's
own threads aside). The box is 2 shared vCPUs (/work/shared/RECIPES.md):
compare figures within a run; the load average is printed.

    python bench/keying.py [--session PATH] [--frames 40] [--cameras all|static|operator|0,3,7]
                           [--repeats 1] [--workers 1] [--seed 0] [--footage-codec mjpeg|ffv1]
                           [--codec-parts] [--json]

``--footage-codec ffv1`` synthesises the scene with lossless footage (the default is the
demo's Motion-JPEG q92, 4:2:0 chroma): the same keyer on the same scene, so the difference is
what the compression costs; ``footage_fourcc`` in the JSON says which footage was keyed.

``--codec-parts`` (the bench's own synthesis, Motion-JPEG) also synthesises the same scene
losslessly and keys the static cameras again on footage assembled from the two: each
frame's luma from one and its chroma from the other, or the lossless chroma averaged per
2 x 2 block and repeated (4:2:0 without the DCT), each with its own session's plate (the
lossy one's when any part is lossy). ``codec_parts`` in the JSON gives IoU, precision and
recall per row: which part of the compression costs the static cameras what.

``--json`` prints exactly one JSON object as the last line of stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from workbench.capture.keying import KeyingParams, iter_keyed
from workbench.capture.keying.chroma import _block_mean
from workbench.session import open_session
from workbench.session.video import CODECS


def med(v):
    return statistics.median(v) if v else float("nan")


def make_session(folder: str, frames: int, seed: int, codec: str = "mjpeg") -> str:
    """The demo scene with footage for all 12 cameras, ``frames`` frames, in ``codec``
    (:data:`workbench.session.video.CODECS`)."""
    from workbench.demo import demo_synth_params
    from workbench.synth.generate import synthesize_session

    out = os.path.join(folder, "session")
    params = dataclasses.replace(demo_synth_params(frames=frames, seed=seed), rgb_cameras=None,
                                 footage_codec=codec)
    synthesize_session(out, params, progress=False)
    return out


def footage_fourcc(session) -> str | None:
    """The FourCC of the first camera's video ("MJPG", "FFV1", ...), None without videos."""
    return session.footage_fourcc(0)


def _packed(n_frames: int, n_cams: int, H: int, W: int) -> np.ndarray:
    return np.zeros((n_frames, n_cams, H, (W + 7) // 8), np.uint8)


def run_ours(session, cams, frames, params: KeyingParams, plate: str = "auto"):
    """Key with ours (``iter_keyed(..., plate=plate)``); returns (seconds, packed mattes (T, C, H, W/8), timings)."""
    W, H = session.image_size
    ti = {t: i for i, t in enumerate(frames)}
    ci = {c: j for j, c in enumerate(cams)}
    out = _packed(len(frames), len(cams), H, W)
    tm: dict = {}
    pack_s = 0.0
    t0 = time.perf_counter()
    for t, c, m in iter_keyed(session, cams, frames, params=params, plate=plate, timings=tm):
        t1 = time.perf_counter()
        out[ti[t], ci[c]] = np.packbits(m, axis=-1)
        pack_s += time.perf_counter() - t1
    return time.perf_counter() - t0 - pack_s, out, tm


def run_peer(session, cams, frames, kind: str):
    """Key with an OpenCV background subtractor (``"mog2"`` or ``"knn"``), decoding included."""
    import cv2

    W, H = session.image_size
    out = _packed(len(frames), len(cams), H, W)
    secs = 0.0
    for j, c in enumerate(cams):
        sub = cv2.createBackgroundSubtractorMOG2() if kind == "mog2" else cv2.createBackgroundSubtractorKNN()
        for i, t in enumerate(frames):
            t0 = time.perf_counter()
            f = session.frame(t, c)
            fg = sub.apply(f)
            secs += time.perf_counter() - t0
            out[i, j] = np.packbits(fg == 255, axis=-1)
    return secs, out


def _camera_task(args):
    """One method on one camera in a worker process: (seconds, packed mattes (T, 1, H, W/8), timings)."""
    path, name, c, frames, plate = args
    session = open_session(path)
    if name == "ours":
        return run_ours(session, [c], frames, KeyingParams(), plate=plate)
    return (*run_peer(session, [c], frames, name), {})


def run_parallel(path, name, cams, frames, workers: int, plate: str = "auto"):
    """A method on every camera, ``workers`` cameras at a time in processes: (wall seconds,
    packed mattes (T, C, H, W/8) in ``cams`` order, timings summed over the cameras)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        res = list(pool.map(_camera_task, [(path, name, c, frames, plate) for c in cams]))
    wall = time.perf_counter() - t0
    tm: dict = {}
    for _, _, t in res:
        for k, v in t.items():
            if isinstance(v, float):
                tm[k] = tm.get(k, 0.0) + v
    return wall, np.concatenate([p for _, p, _ in res], axis=1), tm


def score(session, cams, frames, packed) -> dict:
    """Per camera and per kind, the stewards left out, motion-blurred windows skipped.

    The same pooling as ``evaluate_keying`` (its accumulator), frame by frame, so memory
    stays at one frame.
    """
    from workbench.capture.keying import steward_mask, unusable_frames
    from workbench.capture.keying.evaluation import _Acc

    W = session.image_size[0]
    accs = {}
    skipped = {}
    for j, c in enumerate(cams):
        acc = accs[c] = _Acc()
        bad = unusable_frames(session, c)
        skipped[c] = sum(t in bad for t in frames)
        for i, t in enumerate(frames):
            if t in bad:
                continue
            p = np.unpackbits(packed[i, j], axis=-1, count=W).astype(bool)
            g = np.asarray(session.matte(t, c, true=True)).astype(bool)
            acc.add(p, g, steward_mask(session, t, c))
    out = {"cameras": {}}
    for c in cams:
        r = accs[c].result()
        out["cameras"][session.camera_names[c]] = {"kind": session.cameras[c].kind, **r, "frames_skipped": skipped[c]}
    for kind in ("static", "operator"):
        members = [c for c in cams if session.cameras[c].kind == kind]
        if not members:
            out[kind] = None
            continue
        acc = _Acc()
        for c in members:
            acc.merge(accs[c])
        out[kind] = {**acc.result(), "cameras": len(members)}
    return out


CODEC_PARTS = (  # (luma, chroma, restore_chroma): "lossy", "lossless" or "blocks" (lossless, 2 x 2 means)
    ("lossless", "lossless", "off"), ("lossy", "lossless", "off"), ("lossless", "blocks", "on"),
    ("lossless", "blocks", "off"), ("lossy", "blocks", "on"), ("lossless", "lossy", "on"), ("lossy", "lossy", "on"))


def _assembled(lossy, lossless, luma: str, chroma: str):
    """``Session.frame`` of footage whose luma and chroma (YCrCb, OpenCV's) come from the
    lossy or the lossless session's frames, or (chroma ``"blocks"``) the lossless chroma
    averaged per 2 x 2 block and repeated (the decoder's ``D`` of
    :mod:`workbench.capture.keying.chroma`)."""
    import cv2

    def frame(t, c):
        a, b = cv2.cvtColor(lossy(t, c), cv2.COLOR_RGB2YCrCb), cv2.cvtColor(lossless(t, c), cv2.COLOR_RGB2YCrCb)
        out = (a if luma == "lossy" else b).copy()
        if chroma == "blocks":
            for k in (1, 2):
                out[..., k] = np.rint(_block_mean(b[..., k].astype(np.float32))).astype(np.uint8)
        else:
            out[..., 1:] = (a if chroma == "lossy" else b)[..., 1:]
        return cv2.cvtColor(out, cv2.COLOR_YCrCb2RGB)
    return frame


def codec_parts(lossy_path: str, lossless_path: str, cams, frames) -> list[dict]:
    """The static cameras keyed on footage assembled from a lossy and a lossless synthesis of
    one scene (:data:`CODEC_PARTS`); per row ``luma``, ``chroma``, ``restore_chroma``, ``plate``
    (whose session's), ``iou``, ``precision``, ``recall``."""
    rows = []
    for luma, chroma, restore in CODEC_PARTS:
        lossy, lossless = open_session(lossy_path), open_session(lossless_path)
        plate_from = lossy if "lossy" in (luma, chroma) else lossless
        static = [c for c in cams if plate_from.cameras[c].kind == "static"]
        plate_from.frame = _assembled(lossy.frame, lossless.frame, luma, chroma)
        _, packed, _ = run_ours(plate_from, static, frames, dataclasses.replace(KeyingParams(), restore_chroma=restore))
        sc = score(plate_from, static, frames, packed)["static"] or {}
        rows.append({"luma": luma, "chroma": chroma, "restore_chroma": restore,
                     "plate": "lossy" if plate_from is lossy else "lossless",
                     **{k: sc.get(k) for k in ("iou", "precision", "recall")}})
    return rows


def run(args) -> dict:
    tmp = None
    path = args.session
    if path is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-keying-")
        t0 = time.perf_counter()
        path = make_session(tmp.name, args.frames, args.seed, args.footage_codec)
        print(f"synthesised the demo scene with footage for every camera in {time.perf_counter() - t0:.0f} s: {path}",
              flush=True)
    session = open_session(path)
    codec = footage_fourcc(session)
    T = session.n_frames
    frames = list(range(min(args.frames, T)))
    if args.cameras == "all":
        cams = list(range(session.n_cameras))
    elif args.cameras in ("static", "operator"):
        cams = [c for c in range(session.n_cameras) if session.cameras[c].kind == args.cameras]
    else:
        cams = [session.camera_index(int(x) if x.isdigit() else x) for x in args.cameras.split(",")]
    missing = [session.camera_names[c] for c in cams if not session.has_footage(c)]
    if missing:
        raise SystemExit(f"{path}: cameras {missing} have no footage (synthesise with footage for every camera)")
    n = len(frames) * len(cams)
    W, H = session.image_size
    params = KeyingParams()
    times = {"ours": [], "mog2": [], "knn": []}
    results = {}
    order = ["ours", "mog2", "knn"]
    tm_ours = None
    for r in range(args.repeats):
        for name in order[r % 3:] + order[:r % 3]:
            session = open_session(path)              # fresh readers: every method decodes from the start
            if args.workers > 1:
                s, packed, tm = run_parallel(path, name, cams, frames, args.workers)
                tm_ours = tm if name == "ours" else tm_ours
            elif name == "ours":
                s, packed, tm_ours = run_ours(session, cams, frames, params)
            else:
                s, packed = run_peer(session, cams, frames, name)
            times[name].append(s)
            if name not in results:
                results[name] = score(session, cams, frames, packed)
            del packed
    # the static cameras again, their given plates ignored (the temporal median): both figures, never mixed up
    from workbench.session.recording import session_plate

    static = [c for c in cams if session.cameras[c].kind == "static"]
    given = [session.camera_names[c] for c in static if session_plate(session, c) is not None]
    no_given = None
    if given:
        session = open_session(path)
        if args.workers > 1:
            s, packed, tm_med = run_parallel(path, "ours", static, frames, args.workers, plate="median")
        else:
            s, packed, tm_med = run_ours(session, static, frames, params, plate="median")
        sc = score(session, static, frames, packed)
        del packed
        no_given = {"iou": sc["static"]["iou"], "boundary_median_px": sc["static"]["boundary_median_px"],
                    "ms_per_camera_frame": 1000 * s / (len(frames) * len(static)),
                    "cameras": {k: v["iou"] for k, v in sc["cameras"].items()}}
    parts = None
    if args.codec_parts:
        t0 = time.perf_counter()
        twin = make_session(tempfile.mkdtemp(prefix="lossless-", dir=tmp.name), args.frames, args.seed, "ffv1")
        parts = {"frames": len(frames), "rows": codec_parts(path, twin, cams, frames),
                 "seconds": round(time.perf_counter() - t0, 1)}
    ours_ms = 1000 * med(times["ours"]) / n
    ratios = {k: med([a / b for a, b in zip(times[k], times["ours"])]) for k in ("mog2", "knn")}
    return {
        "session": path, "footage_fourcc": codec, "frames": len(frames), "cameras": [session.camera_names[c] for c in cams],
        "image_size": [W, H], "camera_frames": n, "repeats": args.repeats, "workers": args.workers,
        "load_average": list(os.getloadavg()),
        "iou": {k: (results["ours"][k] or {}).get("iou") for k in ("static", "operator")},
        "boundary_median_px": {k: (results["ours"][k] or {}).get("boundary_median_px") for k in ("static", "operator")},
        "static_plate": (f"given ({len(given)} of {len(static)} static cameras have one)" if given
                         else "temporal median (no static camera has a given plate)"),
        "static_without_given_plate": no_given,
        "ms_per_camera_frame": ours_ms,
        "speedup_vs": ratios,
        "peers": {k: {"iou": {kk: (results[k][kk] or {}).get("iou") for kk in ("static", "operator")},
                      "boundary_median_px": {kk: (results[k][kk] or {}).get("boundary_median_px")
                                             for kk in ("static", "operator")},
                      "ms_per_camera_frame": 1000 * med(times[k]) / n} for k in ("mog2", "knn")},
        "times_s": times,
        "ours_timings_s": {k: round(v, 3) for k, v in (tm_ours or {}).items() if isinstance(v, float)},
        "ours": results["ours"],
        "codec_parts": parts,
    }


def report(r: dict) -> None:
    la = ", ".join(f"{x:.1f}" for x in r["load_average"])
    print(f"keying {r['camera_frames']} camera-frames ({r['frames']} frames x {len(r['cameras'])} cameras, "
          f"{r['image_size'][0]}x{r['image_size'][1]}), {r['repeats']} repeat(s), {r['workers']} process(es) a "
          f"method; load average {la}")
    print(f"  {'method':<8}{'ms/camera-frame':>17}{'IoU static':>12}{'IoU operator':>14}{'bnd med static':>16}"
          f"{'bnd med operator':>18}")
    rows = [("ours", r["ms_per_camera_frame"], r["iou"], r["boundary_median_px"])]
    rows += [(k, p["ms_per_camera_frame"], p["iou"], p["boundary_median_px"]) for k, p in r["peers"].items()]

    def f(x, fmt):
        return format(x, fmt) if isinstance(x, (int, float)) and x == x else "-"

    for name, ms, iou, b in rows:
        print(f"  {name:<8}{f(ms, '.1f'):>17}{f(iou['static'], '.3f'):>12}{f(iou['operator'], '.3f'):>14}"
              f"{f(b['static'], '.2f'):>16}{f(b['operator'], '.2f'):>18}")
    print(f"  footage {r.get('footage_fourcc')}; static cameras' plate: {r['static_plate']}")
    ng = r["static_without_given_plate"]
    if ng is not None:
        print(f"  static cameras, given plates ignored (temporal median): IoU {f(ng['iou'], '.3f')}, boundary median "
              f"{f(ng['boundary_median_px'], '.2f')} px, {ng['ms_per_camera_frame']:.1f} ms/camera-frame; per camera "
              + ", ".join(f"{k} {f(v, '.3f')}" for k, v in ng["cameras"].items()))
    s = r["speedup_vs"]
    print(f"  speed-up of ours (median of repeats, peer time / ours): vs MOG2 {s['mog2']:.2f}x, vs KNN {s['knn']:.2f}x")
    print(f"  ours, where the time goes (s): {r['ours_timings_s']}")
    print("  per camera (ours, stewards left out):")
    for name, c in r["ours"]["cameras"].items():
        print(f"    {name} {c['kind']:<9} IoU {f(c['iou'], '.3f')}  P {f(c['precision'], '.3f')}  "
              f"R {f(c['recall'], '.3f')}  boundary median {f(c['boundary_median_px'], '.2f')} px  "
              f"frames {c['frames']} (skipped {c['frames_skipped']})")
    if r.get("codec_parts"):
        print(f"  static cameras on footage assembled from a lossy and a lossless synthesis "
              f"({r['codec_parts']['frames']} frames, {r['codec_parts']['seconds']:.0f} s):")
        print(f"    {'luma':<10}{'chroma':<10}{'restore':<9}{'plate':<10}{'IoU':>7}{'P':>7}{'R':>7}")
        for row in r["codec_parts"]["rows"]:
            print(f"    {row['luma']:<10}{row['chroma']:<10}{row['restore_chroma']:<9}{row['plate']:<10}"
                  f"{f(row['iou'], '.3f'):>7}{f(row['precision'], '.3f'):>7}{f(row['recall'], '.3f'):>7}")
    print("  targets (issue 11): IoU >= 0.90 static and operator, boundary median <= 1.5 px, <= 60 ms/camera-frame")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--session", help="session folder with footage for every camera (default: synthesise the demo "
                                     "scene with footage for all 12 cameras in a temporary folder)")
    p.add_argument("--frames", type=int, default=40, help="frames keyed (from 0; default 40)")
    p.add_argument("--cameras", default="all", help="all (default), static, operator, or a comma list of indices")
    p.add_argument("--repeats", type=int, default=1, help="timed repeats of each method (default 1)")
    p.add_argument("--workers", type=int, default=1, help="processes keying cameras at once, for every method "
                                                          "(default 1; 2 is 'on 2 cores')")
    p.add_argument("--seed", type=int, default=0, help="seed of a synthesised session")
    p.add_argument("--footage-codec", choices=sorted(CODECS), default="mjpeg", dest="footage_codec",
                   help="codec of a synthesised session's footage (default mjpeg, the demo's; ffv1 lossless)")
    p.add_argument("--codec-parts", action="store_true", dest="codec_parts",
                   help="also key the static cameras on footage assembled from this and a lossless synthesis of "
                        "the scene (luma and chroma from either): what each part of the compression costs")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = p.parse_args(argv)
    if args.frames < 1 or args.repeats < 1 or args.workers < 1:
        p.error("--frames, --repeats and --workers must be at least 1")
    if args.codec_parts and (args.session is not None or args.footage_codec != "mjpeg"):
        p.error("--codec-parts needs the bench's own Motion-JPEG synthesis (no --session, --footage-codec mjpeg)")
    r = run(args)
    report(r)
    if args.json:
        sys.stdout.flush()
        print(json.dumps(r, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
