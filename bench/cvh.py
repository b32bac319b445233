"""Benchmark of the conservative visual hull (``workbench.reconstruct.cvh``) against peers.

One frame of a synthetic session (default: synthesised in a temporary folder with
``workbench synth --players 29 --cameras 12 --frames 1 --no-rgb --seed 0``: 29 players and
a referee, 12 cameras at 1920x1080), with the degraded calibration and degraded mattes the
pipeline uses. In one run:

**Full frame: the "under 2 s" target figure.** ``conservative_visual_hull`` with the
default ``CVHParams`` (2 cm, 3 px, min 3 views, 6 levels, region = pitch + run-off
115 x 78 x 2.56 m, inconsistent-camera exclusion on, per-region consensus off) on all
cameras, timed with the distance transforms inside the call (``distances=None``: the
target figure) and with them precomputed, and with the per-region consensus on
(``consensus=True``, distance transforms inside); the distance transforms and
``inconsistent_cameras`` are timed alone too. On a synthetic session both hulls are
scored against the true bodies (``truth_volume_kept``: fraction kept, excess), with the
worst body and the share of its true voxels each camera in use vetoes (who carved it).

**One dense grid, three methods.** A dense pitch-wide 2 cm grid is ~1e9 voxels, beyond the
peers, so all methods carve one box: the ``--box`` (x, y metres, 0-2.56 m high) holding the
most actor roots (each at least 0.3 m inside), its corners on the coarsest lattice of our
coarse-to-fine at the largest ``--voxel``, so our carving tests exactly that box. The same
dense grid (printed in voxels) at each ``--voxel`` size, the same cameras, the same mattes:

* **ours**: ``conservative_visual_hull(..., CVHParams(voxel, region=box,
  exclude_cameras=False, consensus=False), distances=D)`` (coarse to fine,
  distance-transform lookups; the paper's rule, as the peers apply it), and
  the classic rule ``CVHParams.classic()`` (tolerance 0, centre test). ``ours_with_dt``:
  the same call with ``distances=None`` (the transforms inside).
* **numpy dense**: every voxel centre of the grid projected into every camera
  (``Camera.project``, float32, chunks of 2^20 voxels), no coarse-to-fine, no pruning of
  vetoed voxels. Classic: the matte at the rounded centre; conservative: the precomputed
  distance transform against ``tolerance_px + f R / z`` (R: the voxel's bounding-sphere
  radius). Both exactly our finest level's rules, ``min_views`` included (cameras whose
  image holds the centre).
* **Open3D**: ``VoxelGrid.create_dense`` on the same grid, then ``carve_silhouette(float32
  mask, PinholeCameraParameters (intrinsic; extrinsic = world->camera [R t]),
  keep_voxels_outside_image=True)`` per camera; timed as ``create_dense`` + all carves
  (both printed). Its rule: a voxel survives a camera if any of its 8 corners projects onto
  the mask (bilinearly sampled, > 0: about a 1 px dilation) or outside the image; there is
  no ``min_views`` (a voxel no camera sees is kept). That is neither our classic nor our
  conservative rule, so only volumes are compared (it should fall between the two).

The headline ``speedup_vs`` compares carving with the per-image preparation left out on
both sides: ours and numpy dense with the distance transforms precomputed, Open3D with its
masks converted to float32 (and undistorted) beforehand. ``open3d_vs_with_dt`` and
``numpy_dense_with_dt_vs_with_dt`` charge the transforms (all of the image, for a small box)
to ours. The speed-ups are medians of per-repeat ratios (paired samples); times are
medians.

Open3D's pinhole has no lens distortion. ``--distortion undistort`` (default): ours and
numpy use the calibration with its distortion and the raw mattes; Open3D gets the mattes
undistorted onto the same K (``cv2.initUndistortRectifyMap`` + nearest-neighbour
``remap``, so a mask stays binary). ``--distortion zero``: all three use the cameras with
``dist`` zeroed and the raw mattes (one projection everywhere, slightly inconsistent with
the rendered mattes off-axis).

Cameras of the dense comparison (``--camera-set``): ``usable`` (default) leaves out the
cameras the session's meta marks unusable at this frame (wrongly framed, motion blurred),
for every method, since a wrongly framed camera carves players away from all of them;
``kept``: those our full-frame exclusion keeps; ``all``. Ours runs with
``exclude_cameras=False, consensus=False`` on that set, so its result must equal numpy
dense's.

Correctness, in the run: ours classic / conservative against numpy dense classic /
conservative voxel for voxel (voxels kept by one only, each way); ours on the default
region restricted to the box against the box run; Open3D's Jaccard index against both;
``Camera.project`` (float32) against ``cv2.projectPoints`` (float64) on grid centres.

Timing: the box methods are interleaved inside one repeat loop (order rotated every
repeat), so the shared machine's noise hits them alike; numpy dense and Open3D get
``min(--repeats, 3)`` repeats and no separate warm-up (their first timed run gives the
checked result); the others one untimed warm-up call. The box is 2 shared vCPUs
(/work/shared/RECIPES.md): compare figures within a run; the load average is printed.

    python bench/cvh.py [--session PATH] [--frame 0] [--repeats 5] [--voxel 0.02 0.04]
                        [--box 5.12 5.12] [--distortion undistort|zero]
                        [--camera-set usable|kept|all] [--players 29] [--cameras 12]
                        [--seed 0] [--json]

``--json`` prints exactly one JSON object as the last line of stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from workbench.capture.camera import Camera
from workbench.reconstruct.cvh import (
    DEFAULT_REGION,
    CVHParams,
    conservative_visual_hull,
    distance_to_foreground,
    inconsistent_cameras,
)
from workbench.session import open_session

CHUNK = 1 << 20


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def med(v):
    return statistics.median(v) if v else float("nan")


# ----------------------------------------------------------------------------- session

def make_session(folder: str, players: int, cameras: int, seed: int) -> str:
    out = os.path.join(folder, "session")
    cmd = [sys.executable, "-c", "import sys; from workbench.cli import main; sys.exit(main(sys.argv[1:]))",
           "synth", out, "--players", str(players), "--cameras", str(cameras), "--frames", "1", "--no-rgb",
           "--seed", str(seed), "--json"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return out


def choose_box(roots: np.ndarray, size_xy, edge: float, z_top: float):
    """The box of about ``size_xy`` metres, corners on the ``edge`` lattice, holding most actor roots.

    A root counts when it is at least 0.3 m inside the box (so the body is mostly inside);
    ties go to the box whose centre is nearest the roots' centroid.
    """
    sx, sy = (max(1, int(np.ceil(s / edge - 1e-9))) * edge for s in size_xy)
    xy = roots[:, :2]
    lo_min = np.floor((xy.min(0) - [sx, sy]) / edge).astype(int)
    lo_max = np.ceil(xy.max(0) / edge).astype(int)
    centroid = xy.mean(0)
    best = None
    for i in range(lo_min[0], lo_max[0] + 1):
        for j in range(lo_min[1], lo_max[1] + 1):
            lo = np.array([i, j]) * edge
            inside = np.all((xy >= lo + 0.3) & (xy <= lo + [sx, sy] - 0.3), axis=1)
            key = (int(inside.sum()), -float(np.linalg.norm(lo + [sx / 2, sy / 2] - centroid)))
            if best is None or key > best[0]:
                best = (key, lo)
    (n, _), lo = best
    zt = max(1, int(np.ceil(z_top / edge - 1e-9))) * edge
    return ((float(lo[0]), float(lo[0] + sx)), (float(lo[1]), float(lo[1] + sy)), (0.0, float(zt))), n


def zero_distortion(cam: Camera) -> Camera:
    return dataclasses.replace(cam, dist=np.zeros(5))


# ----------------------------------------------------------------------------- numpy dense

def grid_centres(lo_idx: np.ndarray, shape, voxel: float, start: int, stop: int) -> np.ndarray:
    """Centres (float32, as our finest level computes them) of flat voxels start..stop (C order)."""
    flat = np.arange(start, stop)
    ijk = np.stack(np.unravel_index(flat, shape), axis=1).astype(np.int32) + lo_idx.astype(np.int32)
    return ((ijk + 0.5) * voxel).astype(np.float32)


def numpy_dense(cameras, images, lo_idx, shape, voxel, tolerance_px, min_views, conservative):
    """Dense carving: every voxel centre into every camera; bool occupancy of ``shape``.

    ``images`` are mattes (classic: veto where the centre's pixel is background) or distance
    transforms (conservative: veto where D > tolerance + f R / z).
    """
    n = int(np.prod(shape))
    keep = np.empty(n, bool)
    R = voxel / 2 * np.sqrt(3.0)
    for s in range(0, n, CHUNK):
        X = grid_centres(lo_idx, shape, voxel, s, min(n, s + CHUNK))
        seen = np.zeros(len(X), np.int16)
        veto = np.zeros(len(X), bool)
        for cam, img in zip(cameras, images):
            uv, z = cam.project(X)
            inside = cam.in_image(uv, z)
            H, W = img.shape
            iu = np.clip(np.rint(uv[:, 0]).astype(np.intp), 0, W - 1)
            iv = np.clip(np.rint(uv[:, 1]).astype(np.intp), 0, H - 1)
            if conservative:
                f = max(cam.K[0, 0], cam.K[1, 1])
                bad = img[iv, iu] > tolerance_px + f * R / np.maximum(z, 1e-9)
            else:
                bad = img[iv, iu] == 0
            seen += inside
            veto |= inside & bad
        keep[s:s + len(X)] = (seen >= min_views) & ~veto
    return keep.reshape(shape)


# ----------------------------------------------------------------------------- Open3D

def open3d_inputs(o3d, cameras, mattes, mode):
    """(mask Image float32, PinholeCameraParameters) per camera; untimed preparation."""
    out = []
    for cam, m in zip(cameras, mattes):
        w, h = cam.size
        mask = (np.asarray(m) != 0).astype(np.float32)
        if mode == "undistort" and np.any(cam.dist):
            mx, my = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, (w, h), cv2.CV_32FC1)
            mask = cv2.remap(mask, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        p = o3d.camera.PinholeCameraParameters()
        p.intrinsic = o3d.camera.PinholeCameraIntrinsic(w, h, cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2])
        E = np.eye(4)
        E[:3, :3] = cam.R
        E[:3, 3] = cam.t
        p.extrinsic = E
        out.append((o3d.geometry.Image(np.ascontiguousarray(mask)), p))
    return out


def open3d_carve(o3d, inputs, origin, voxel, shape):
    """create_dense + carve_silhouette per camera; returns (grid, create s, carve s)."""
    t0 = time.perf_counter()
    vg = o3d.geometry.VoxelGrid.create_dense(np.asarray(origin, float), np.zeros(3), voxel,
                                             shape[0] * voxel, shape[1] * voxel, shape[2] * voxel)
    t1 = time.perf_counter()
    for img, p in inputs:
        vg.carve_silhouette(img, p, keep_voxels_outside_image=True)
    t2 = time.perf_counter()
    return vg, t1 - t0, t2 - t1


def open3d_occupancy(vg, shape) -> np.ndarray:
    idx = np.array([v.grid_index for v in vg.get_voxels()], dtype=np.int64).reshape(-1, 3)
    occ = np.zeros(shape, bool)
    ok = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    occ[tuple(idx[ok].T)] = True
    return occ


# ----------------------------------------------------------------------------- helpers

def hull_occupancy(hull, lo_idx, shape) -> tuple[np.ndarray, int]:
    occ = np.zeros(shape, bool)
    i = hull.indices.astype(np.int64) - lo_idx
    ok = np.all((i >= 0) & (i < np.array(shape)), axis=1)
    occ[tuple(i[ok].T)] = True
    return occ, int((~ok).sum())


def diff(a: np.ndarray, b: np.ndarray) -> dict:
    return {"a": int(a.sum()), "b": int(b.sum()), "only_a": int((a & ~b).sum()), "only_b": int((b & ~a).sum()),
            "jaccard": float((a & b).sum() / max(1, (a | b).sum()))}


def projection_check(cameras, lo_idx, shape, voxel, n=100_000, seed=0) -> float:
    """Max |Camera.project (float32) - cv2.projectPoints (float64)|, px, over sample centres."""
    rng = np.random.default_rng(seed)
    total = int(np.prod(shape))
    flat = np.sort(rng.choice(total, size=min(n, total), replace=False))
    ijk = np.stack(np.unravel_index(flat, shape), axis=1) + lo_idx
    X32 = ((ijk.astype(np.int32) + 0.5) * voxel).astype(np.float32)
    worst = 0.0
    for cam in cameras:
        uv, z = cam.project(X32)
        ref, _ = cv2.projectPoints(X32.astype(np.float64).reshape(-1, 1, 3), cv2.Rodrigues(cam.R)[0], cam.t,
                                   cam.K, cam.dist)
        ok = cam.in_image(uv, z)
        if ok.any():
            worst = max(worst, float(np.abs(uv[ok] - ref.reshape(-1, 2)[ok]).max()))
    return worst


# ----------------------------------------------------------------------------- run

def unusable_cameras(session, t: int) -> list[int] | None:
    """Cameras inside an unusable window at frame t (synthetic sessions' meta); None if unknown."""
    meta = getattr(session, "meta", None) or {}
    if "unusable" not in meta:
        return None
    return sorted({int(w["camera"]) for w in meta["unusable"] if w["start"] <= t < w["stop"]})


def run(args) -> dict:
    import open3d as o3d

    tmp = None
    path = args.session
    t_synth = None
    if path is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_cvh_")
        t_synth, path = timed(lambda: make_session(tmp.name, args.players, args.cameras, args.seed))
    session = open_session(path)
    t = args.frame
    C = session.n_cameras
    cams_all = [session.camera(c, t) for c in range(C)]
    mattes_all = [np.asarray(session.matte(t, c)) for c in range(C)]
    roots = np.asarray(session.array("truth_root")[t])
    repeats = max(1, args.repeats)
    slow_repeats = max(1, min(repeats, 3))
    voxels = list(args.voxel)
    v0 = voxels[0]

    # --- the full frame (the target figure): all cameras, default parameters ----------------
    dts = lambda: [distance_to_foreground(m) for m in mattes_all]  # noqa: E731
    D_all = dts()
    full_params = CVHParams(voxel=v0)
    plain_params = dataclasses.replace(full_params, consensus=True)  # the alternative
    st: dict = {}
    hull_full = conservative_visual_hull(cams_all, mattes_all, full_params, stats=st)  # warm-up
    st_plain: dict = {}
    hull_plain = conservative_visual_hull(cams_all, mattes_all, plain_params, stats=st_plain)
    excluded = list(st["excluded_cameras"])
    inconsistent_cameras(cams_all, D_all, full_params)
    s_full, s_full_nodt, s_plain, s_dt, s_excl = [], [], [], [], []
    for r in range(repeats):
        trio = [(s_full, lambda: conservative_visual_hull(cams_all, mattes_all, full_params)),
                (s_full_nodt, lambda: conservative_visual_hull(cams_all, mattes_all, full_params, distances=D_all)),
                (s_plain, lambda: conservative_visual_hull(cams_all, mattes_all, plain_params))]
        for samples_, f in trio[r % 3:] + trio[:r % 3]:
            samples_.append(timed(f)[0])
        s_dt.append(timed(dts)[0])
        s_excl.append(timed(lambda: inconsistent_cameras(cams_all, D_all, full_params))[0])
    full = {"voxel": v0, "region": [list(b) for b in DEFAULT_REGION], "with_dt_s": med(s_full),
            "without_dt_s": med(s_full_nodt), "distance_transforms_s": med(s_dt),
            "inconsistent_cameras_s": med(s_excl), "tested_per_level": st["tested_per_level"],
            "projections_per_level": st["projections_per_level"],
            "kept": st["kept"], "volume_m3": hull_full.volume(), "excluded_cameras": excluded,
            "blurred_cameras": {int(c): b for c, b in st.get("blurred_cameras", {}).items()},
            "consensus": st["consensus"],
            "consensus_on": {"with_dt_s": med(s_plain), "kept": st_plain["kept"], "volume_m3": hull_plain.volume(),
                             "tested_per_level": st_plain["tested_per_level"],
                             "projections_per_level": st_plain["projections_per_level"],
                             "consensus": st_plain["consensus"]},
            "truth": _truth_scores(session, t, v0, {"default": hull_full, "consensus_on": hull_plain}, cams_all, D_all,
                                   {k: [c for c in range(C) if c not in excl]
                                    for k, excl in (("default", excluded), ("consensus_on", st_plain["excluded_cameras"]))},
                                   full_params.tolerance_px),
            "samples_s": {"with_dt": s_full, "without_dt": s_full_nodt, "consensus_on_with_dt": s_plain,
                          "distance_transforms": s_dt, "inconsistent_cameras": s_excl}}
    del hull_full, hull_plain

    # --- the comparison set: cameras, mattes, box ------------------------------------------
    unusable = unusable_cameras(session, t)
    camera_set = args.camera_set
    if camera_set == "usable" and unusable is None:
        camera_set = "kept"
    drop = {"usable": unusable or [], "kept": excluded, "all": []}[camera_set]
    use = [c for c in range(C) if c not in drop]
    cams = [cams_all[c] for c in use]
    mattes = [mattes_all[c] for c in use]
    if args.distortion == "zero":
        cams = [zero_distortion(c) for c in cams]
    levels = CVHParams().levels
    edge_max = max(voxels) * 2 ** (levels - 1)
    box, n_roots = choose_box(roots, args.box, edge_max, DEFAULT_REGION[2][1])
    # our region, a hair inside the box: _top_level floors / ceils region / edge, and a bound
    # exactly on the lattice can round to the next coarse voxel in floating point
    region = tuple((b0 + 1e-6, b1 - 1e-6) for b0, b1 in box)
    t_prep, o3d_inputs = timed(lambda: open3d_inputs(o3d, cams, mattes, args.distortion))

    grids = []
    for v in voxels:
        lo_idx = np.round(np.array([b[0] for b in box]) / v).astype(np.int64)
        shape = tuple(int(round((b[1] - b[0]) / v)) for b in box)
        origin = lo_idx * v
        pc = CVHParams(voxel=v, region=region, exclude_cameras=False, consensus=False)
        pk = pc.classic()
        D = [distance_to_foreground(m) for m in mattes]

        methods = {
            "ours": lambda: conservative_visual_hull(cams, mattes, pc, distances=D),
            "ours_classic": lambda: conservative_visual_hull(cams, mattes, pk, distances=D),
            "ours_with_dt": lambda: conservative_visual_hull(cams, mattes, pc),
            "distance_transforms": lambda: [distance_to_foreground(m) for m in mattes],
            "numpy_dense": lambda: numpy_dense(cams, D, lo_idx, shape, v, pc.tolerance_px, pc.min_views, True),
            "numpy_dense_classic": lambda: numpy_dense(cams, mattes, lo_idx, shape, v, 0.0, pc.min_views, False),
            "open3d": lambda: open3d_carve(o3d, o3d_inputs, origin, v, shape),
        }
        slow = {"numpy_dense", "numpy_dense_classic", "open3d"}
        samples: dict[str, list[float]] = {name: [] for name in methods}
        o3d_create, o3d_carve = [], []
        # the fast methods get an untimed warm-up; the slow ones (seconds to minutes) do not:
        # their first timed run gives the result checked below
        results = {name: f() for name, f in methods.items() if name not in slow}
        paired: dict[str, list[float]] = {k: [] for k in (
            "open3d", "numpy_dense", "numpy_dense_classic", "open3d_vs_classic", "open3d_vs_with_dt",
            "numpy_dense_with_dt_vs_with_dt")}
        names = list(methods)
        for r in range(repeats):
            order = names[r % len(names):] + names[:r % len(names)]
            this = {}
            for name in order:
                if name in slow and r >= slow_repeats:
                    continue
                dt, out = timed(methods[name])
                this[name] = dt
                samples[name].append(dt)
                if name == "open3d":
                    o3d_create.append(out[1])
                    o3d_carve.append(out[2])
                    if r == 0:
                        occ_o3d = open3d_occupancy(out[0], shape)
                elif name in slow and r == 0:
                    results[name] = out
                del out
            if "open3d" in this:
                paired["open3d"].append(this["open3d"] / this["ours"])
                paired["open3d_vs_classic"].append(this["open3d"] / this["ours_classic"])
                paired["open3d_vs_with_dt"].append(this["open3d"] / this["ours_with_dt"])
                paired["numpy_dense"].append(this["numpy_dense"] / this["ours"])
                paired["numpy_dense_classic"].append(this["numpy_dense_classic"] / this["ours_classic"])
                paired["numpy_dense_with_dt_vs_with_dt"].append(
                    (this["numpy_dense"] + this["distance_transforms"]) / this["ours_with_dt"])

        occ_ours, out_ours = hull_occupancy(results["ours"], lo_idx, shape)
        occ_cls, out_cls = hull_occupancy(results["ours_classic"], lo_idx, shape)
        occ_np, occ_np_cls = results["numpy_dense"], results["numpy_dense_classic"]
        check = {
            "conservative_ours_vs_numpy": diff(occ_ours, occ_np),
            "classic_ours_vs_numpy": diff(occ_cls, occ_np_cls),
            "open3d_vs_numpy_classic": diff(occ_o3d, occ_np_cls),
            "open3d_vs_numpy_conservative": diff(occ_o3d, occ_np),
            "ours_outside_box": out_ours + out_cls,
            "projection_max_px_vs_cv2": projection_check(cams, lo_idx, shape, v),
        }
        if v == v0:  # our default region, same cameras, restricted to the box, against the box run
            whole = conservative_visual_hull(cams, mattes, CVHParams(voxel=v, exclude_cameras=False, consensus=False),
                                             distances=D)
            check["default_region_in_box_vs_box_run"] = diff(hull_occupancy(whole, lo_idx, shape)[0], occ_ours)
            del whole
        kept = {"ours": int(occ_ours.sum()), "ours_classic": int(occ_cls.sum()), "numpy_dense": int(occ_np.sum()),
                "numpy_dense_classic": int(occ_np_cls.sum()), "open3d": int(occ_o3d.sum())}
        times = {name: med(s) for name, s in samples.items()}
        times["open3d_create_dense"] = med(o3d_create)
        times["open3d_carve"] = med(o3d_carve)
        grids.append({
            "voxel": v, "box_m": [list(b) for b in box], "shape": list(shape), "voxels": int(np.prod(shape)),
            "origin": [float(x) for x in origin], "actor_roots_in_box": n_roots,
            "times_s": times,
            "speedup_vs": {k: med(x) for k, x in paired.items()},
            "speedup_vs_ratio_of_medians": {"open3d": times["open3d"] / times["ours"],
                                            "numpy_dense": times["numpy_dense"] / times["ours"]},
            "kept": kept, "volume_m3": {k: n * v ** 3 for k, n in kept.items()},
            "check": check, "samples_s": samples,
            "samples_open3d_s": {"create_dense": o3d_create, "carve": o3d_carve},
            "ours_tested_per_level": _tested(cams, mattes, pc, D),
        })
        del results, occ_ours, occ_cls, occ_np, occ_np_cls, occ_o3d

    g0 = grids[0]
    out = {
        "speedup_vs": {"open3d": g0["speedup_vs"]["open3d"], "numpy_dense": g0["speedup_vs"]["numpy_dense"]},
        "times_s": g0["times_s"],
        "grid": {k: g0[k] for k in ("voxel", "shape", "voxels", "box_m", "origin", "actor_roots_in_box")},
        "full_frame_s": full["with_dt_s"],
        "full_frame_includes_distance_transforms": True,
        "full_frame_without_dt_s": full["without_dt_s"],
        "full_frame_consensus_on_s": full["consensus_on"]["with_dt_s"],
        "full_frame": full,
        "grids": grids,
        "players": _players(session),
        "actors": int(len(roots)),
        "cameras": C,
        "camera_set": camera_set,
        "comparison_cameras": use,
        "unusable_cameras": unusable,
        "image_size": list(cams_all[0].size),
        "distortion": args.distortion,
        "open3d_mask_prep_s": t_prep,
        "session": None if tmp is not None else str(path),
        "synth_s": t_synth,
        "frame": t,
        "repeats": repeats,
        "slow_repeats": slow_repeats,
        "nproc": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "cv2_threads": cv2.getNumThreads(),
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "opencv": cv2.__version__,
                     "open3d": o3d.__version__},
    }
    if tmp is not None:
        tmp.cleanup()
    return out


def _truth_scores(session, t, voxel, hulls, cameras=None, distances=None, used=None,
                  tolerance_px: float = 3.0) -> dict | None:
    """``truth_volume_kept`` (kept, kept_min, excess) of each hull against the true bodies; None if not synthetic.

    With ``cameras``, ``distances`` (the frame's, all cameras) and ``used`` (per hull, the
    cameras it was carved from), also the worst body (``worst_body``: actor index) and
    who carved it (``worst_carved_by``: ``{camera: share}`` of its true voxels each camera
    in use vetoes, the CVH test at ``voxel``, shares of at least 1 %, largest first).
    """
    from workbench.reconstruct.cvh import _camera_vetoes
    from workbench.reconstruct.run import truth_volume_kept

    try:
        from workbench.session.truth import SessionTruth

        truth = SessionTruth(session)
    except KeyError:
        return None
    bodies = [truth.body_voxels(t, a, voxel) for a in range(len(truth.actors))]
    out = {}
    for k, h in hulls.items():
        sc = truth_volume_kept(h, bodies)
        out[k] = {"kept": sc["kept"], "kept_min": sc["kept_min"], "excess": sc["excess"]}
        if cameras is not None and used is not None and k in used and bodies:
            a = int(np.argmin(sc["kept_per_body"]))
            cen = (np.asarray(bodies[a], float) + 0.5) * voxel
            cams = [cameras[i] for i in used[k]]
            _, _, veto = _camera_vetoes(cams, [distances[i] for i in used[k]], cen, voxel, tolerance_px)
            share = veto.mean(axis=1) if len(cen) else np.zeros(len(cams))
            out[k]["worst_body"] = a
            out[k]["worst_carved_by"] = {int(used[k][j]): round(float(share[j]), 3)
                                         for j in np.argsort(-share) if share[j] >= 0.01}
    return out


def _tested(cams, mattes, params, D):
    st: dict = {}
    conservative_visual_hull(cams, mattes, params, distances=D, stats=st)
    return st["tested_per_level"]


def _players(session) -> int | None:
    scene = (getattr(session, "meta", None) or {}).get("scene") or {}
    for k in ("n_players", "players"):
        if isinstance(scene.get(k), int):
            return scene[k]
    return None


# ----------------------------------------------------------------------------- report

def report(r: dict) -> None:
    f = r["full_frame"]
    print(f"CVH benchmark: frame {r['frame']}, {r['cameras']} cameras {r['image_size'][0]}x{r['image_size'][1]}, "
          f"{r['players']} players ({r['actors']} actors with the referees)")
    load = ", ".join(f"{x:.1f}" for x in r["loadavg"]) if r["loadavg"] else "?"
    print(f"nproc {r['nproc']} (affinity {r['affinity']}), load average {load}, cv2 threads {r['cv2_threads']}; "
          f"repeats {r['repeats']} ({r['slow_repeats']} for numpy dense and Open3D); times are medians\n")
    rx, ry, rz = f["region"]
    n_dt = r["cameras"]
    print(f"full frame: ours, default CVHParams (voxel {f['voxel'] * 100:g} cm, region {rx[1] - rx[0]:g} x "
          f"{ry[1] - ry[0]:g} x {rz[1] - rz[0]:g} m, camera exclusion on), all {r['cameras']} cameras")
    print(f"  distance transforms inside     {f['with_dt_s']:8.3f} s   <- the target figure (< 2 s)")
    print(f"  distances precomputed          {f['without_dt_s']:8.3f} s")
    print(f"  the {n_dt} distance transforms   {f['distance_transforms_s']:8.3f} s")
    print(f"  inconsistent_cameras           {f['inconsistent_cameras_s']:8.3f} s   (part of both figures above)")
    nc = f["consensus_on"]
    print(f"  per-region consensus on, DTs   {nc['with_dt_s']:8.3f} s   (CVHParams(consensus=True))")
    print(f"  voxels tested per level {f['tested_per_level']}, voxel-camera projections {f['projections_per_level']}")
    print(f"  kept {f['kept']:,} ({f['volume_m3']:.3f} m^3; consensus on: {nc['kept']:,}, {nc['volume_m3']:.3f} m^3), "
          f"excluded cameras {f['excluded_cameras']}")
    bl = f.get("blurred_cameras") or {}
    print("  motion-blurred cameras (kept, tolerance widened; or left out, smear as wide as a player): "
          + (", ".join((f"{c}: left out" if b.get("left_out") else f"{c}: +{b['widen_px']:g} px")
                       + f" (chord floor {b['floor_px']:g} px, {b['floor_m']:g} m vs {b['others_floor_m']:g} m)"
                       for c, b in bl.items()) or "none"))
    ov = (nc["consensus"] or {}).get("overruled", [])
    cams_ov = sorted({o["camera"] for o in ov})
    print(f"  consensus on: {len(ov)} camera-region overrules (cameras {cams_ov}) of "
          f"{(nc['consensus'] or {}).get('regions', 0)} regions")
    for k, sc in (f.get("truth") or {}).items():
        print(f"  truth, {k:13s} true volume kept {sc['kept']:.4f} (min body {sc['kept_min']:.3f}), "
              f"excess {sc['excess']:.3f} true volumes")
        if "worst_body" in sc:
            print(f"  truth, {k:13s} worst body: actor {sc['worst_body']}, share of its true voxels each camera "
                  f"in use vetoes: {sc['worst_carved_by']}")
    print()
    why = {"usable": f"cameras not in an unusable window at this frame (session meta: unusable {r['unusable_cameras']})",
           "kept": "cameras our full-frame exclusion keeps", "all": "all cameras"}[r["camera_set"]]
    print(f"dense-grid comparison on cameras {r['comparison_cameras']}: {why}; "
          f"ours with exclude_cameras=False, consensus=False")
    print("  distortion: " + ("ours and numpy with the calibrated distortion, Open3D on undistorted masks "
                              "(same K, nearest-neighbour remap)" if r["distortion"] == "undistort"
                              else "dist = 0 for all three methods, raw mattes")
          + f"; Open3D mask preparation {r['open3d_mask_prep_s']:.2f} s, untimed")
    for g in r["grids"]:
        t, k, s, c = g["times_s"], g["kept"], g["speedup_vs"], g["check"]
        (x0, x1), (y0, y1), (z0, z1) = g["box_m"]
        nx, ny, nz = g["shape"]
        print(f"\ndense grid {nx} x {ny} x {nz} = {g['voxels']:,} voxels of {g['voxel'] * 100:g} cm: box x {x0:g}..{x1:g}, "
              f"y {y0:g}..{y1:g}, z {z0:g}..{z1:g} m ({g['actor_roots_in_box']} actor roots inside)")
        rows = [
            ("ours conservative", "ours", k["ours"], "1", "coarse-to-fine, DTs precomputed"),
            ("ours classic", "ours_classic", k["ours_classic"], f"{t['ours_classic'] / t['ours']:.2f}",
             "tolerance 0, centre test, DTs precomputed"),
            ("ours conservative + DTs", "ours_with_dt", k["ours"], f"{t['ours_with_dt'] / t['ours']:.2f}",
             "distances=None: DTs inside the call"),
            ("  the DTs alone", "distance_transforms", None, f"{t['distance_transforms'] / t['ours']:.2f}",
             f"{len(r['comparison_cameras'])} x cv2.distanceTransform, 5x5 mask"),
            ("numpy dense conservative", "numpy_dense", k["numpy_dense"], f"{s['numpy_dense']:.1f}",
             "DTs precomputed; paired ratio vs ours conservative"),
            ("numpy dense classic", "numpy_dense_classic", k["numpy_dense_classic"],
             f"{s['numpy_dense_classic']:.1f}", "matte lookup; paired ratio vs ours classic"),
            ("Open3D carve_silhouette", "open3d", k["open3d"], f"{s['open3d']:.1f}",
             f"create_dense {t['open3d_create_dense']:.2f} s + carve {t['open3d_carve']:.2f} s; any corner"),
        ]
        print(f"  {'method':<26}{'time':>10}{'kept':>12}{'m^3':>8}{'ratio':>8}  note")
        for label, key, n, ratio, note in rows:
            kept = f"{n:>12,}{n * g['voxel'] ** 3:>8.3f}" if n is not None else " " * 20
            print(f"  {label:<26}{t[key]:>8.3f} s{kept}{ratio:>8}  {note}")
        print(f"  speed-up vs Open3D: {s['open3d']:.1f}x (target >= 5x; our classic {s['open3d_vs_classic']:.1f}x, "
              f"ours with its DTs {s['open3d_vs_with_dt']:.1f}x); vs numpy dense: {s['numpy_dense']:.1f}x "
              f"(with DTs on both sides {s['numpy_dense_with_dt_vs_with_dt']:.1f}x)")
        cc, ck = c["conservative_ours_vs_numpy"], c["classic_ours_vs_numpy"]
        print(f"  check, ours vs numpy dense, same rule: conservative {cc['only_a']} only ours, {cc['only_b']} only "
              f"numpy; classic {ck['only_a']} only ours, {ck['only_b']} only numpy; ours outside the box "
              f"{c['ours_outside_box']}")
        oc, ocv = c["open3d_vs_numpy_classic"], c["open3d_vs_numpy_conservative"]
        print(f"  Open3D vs classic: Jaccard {oc['jaccard']:.3f} ({oc['only_a']:,} only Open3D, {oc['only_b']:,} only "
              f"classic); vs conservative: Jaccard {ocv['jaccard']:.3f} ({ocv['only_a']:,} only Open3D, "
              f"{ocv['only_b']:,} only conservative)")
        fb = c.get("default_region_in_box_vs_box_run")
        if fb is not None:
            print(f"  ours on the default region, inside the box, vs the box run: {fb['only_a']} only default "
                  f"region, {fb['only_b']} only box run")
        print(f"  Camera.project (float32) vs cv2.projectPoints: max {c['projection_max_px_vs_cv2']:.1e} px; "
              f"ours tested per level {g['ours_tested_per_level']}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--session", help="session folder (default: synthesise one in a temporary folder)")
    p.add_argument("--frame", type=int, default=0)
    p.add_argument("--repeats", type=int, default=5, help="timed repeats (numpy dense, Open3D: at most 3)")
    p.add_argument("--voxel", type=float, nargs="+", default=[0.02, 0.04],
                   help="voxel edges, metres; the first is the headline and the full-frame figure (default 0.02 0.04)")
    p.add_argument("--box", type=float, nargs=2, default=(5.12, 5.12), metavar=("X", "Y"),
                   help="box size, metres, rounded up to the coarsest lattice (default 5.12 5.12)")
    p.add_argument("--distortion", choices=("undistort", "zero"), default="undistort",
                   help="undistort: Open3D gets undistorted masks; zero: all methods use dist = 0")
    p.add_argument("--camera-set", choices=("usable", "kept", "all"), default="usable",
                   help="cameras of the dense comparison: usable (not in an unusable window per the session's meta; "
                        "default), kept (those our exclusion keeps), all")
    p.add_argument("--players", type=int, default=29, help="players of a synthesised session")
    p.add_argument("--cameras", type=int, default=12, help="cameras of a synthesised session")
    p.add_argument("--seed", type=int, default=0, help="seed of a synthesised session")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = p.parse_args(argv)
    r = run(args)
    report(r)
    if args.json:
        sys.stdout.flush()
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
