"""A small demo session for the dashboard's tests and for trying it out, made in seconds.

The full pipeline (``workbench synth`` then ``workbench reconstruct``) takes minutes even on
a small scene, mostly in the visual hull. The dashboard only needs what the pipeline leaves
behind, so this module makes it directly: a few players walking / jogging / standing
(library clips posed on the library body, voxelised on the 2-4 cm lattice), three or four
static cameras around them, mattes and RGB frames made by splatting the voxels into every
camera, one component per player per frame, tracks linked by the real tracker
(:func:`~workbench.reconstruct.tracking.track_components`) and then *broken on purpose*
(one player's track split in two halfway, a spurious track added from a clutter blob), so
there is something for the analyst to correct; then the real matching
(:func:`~workbench.matching.match.match_session`) when it is available, and a simple
stand-in for the automatic judge (the true clip of each player is known here), stored as
``judge`` in the judge's format so the agreement panel has something to compare.

It is not a synthetic scene with ground truth in the sense of :mod:`workbench.synth`: no
noise model, no calibration error, no truth arrays.

Examples
--------
>>> import tempfile
>>> s = make_demo_session(tempfile.mkdtemp() + "/demo", match=False)   # doctest: +SKIP
>>> s.json("tracks")["ids"]                                             # doctest: +SKIP
[0, 1, 2, 3, 4]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["make_demo_session", "DEMO_CLIPS"]

DEMO_CLIPS = ("walk", "jog", "walk~m", "stand")
"""Clip of each demo player, in order."""


def _player_points(clip_name: str, n_frames: int, rate_hz: float, voxel: float, offset, yaw: float):
    """Voxel lattice indices (per frame) and the state frame of one player."""
    from workbench.library.body import voxelize_body
    from workbench.library.clips import load_clip
    from workbench.library.mocap import resample

    base = load_clip(clip_name)
    seq = resample(base, rate_hz, duration=n_frames / rate_hz) if base.loop == "wrap" else resample(base, rate_hz)
    fr = seq.link_frames()
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    start = seq.root_position[0] * [1, 1, 0]
    out = []
    for t in range(n_frames):
        k = min(t, seq.n_frames - 1)
        pts = voxelize_body(seq.skeleton, fr, voxel, k).points()
        pts = (pts - start) @ Rz.T + np.asarray(offset, float)
        idx = np.unique(np.floor(pts / voxel).astype(np.int32), axis=0)
        out.append(idx)
    return out


def _cameras(n_cameras: int, n_frames: int, size, centre):
    from workbench.capture.camera import Camera, CameraSequence

    cams = []
    w, h = size
    for i in range(n_cameras):
        a = np.deg2rad(-90 + 360.0 * i / n_cameras + 15)
        pos = np.asarray(centre) + [16 * np.cos(a), 16 * np.sin(a), 7.0]
        cam = Camera.look_at(pos, np.asarray(centre) + [0, 0, 0.9], focal_px=1.5 * w, size=(w, h), name=f"cam{i:02d}")
        cams.append(CameraSequence.from_cameras([cam] * n_frames, kind="static", name=f"cam{i:02d}"))
    return cams


def _splat(cam, pts: np.ndarray, h: int, w: int) -> np.ndarray:
    uv, z = cam.project(pts)
    ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= 0) & (uv[:, 1] < h - 0.5)
    uv = np.rint(uv[ok]).astype(int)
    m = np.zeros((h, w), np.uint8)
    m[uv[:, 1], uv[:, 0]] = 1
    return m


def make_demo_session(path: str | Path, n_frames: int = 30, n_cameras: int = 3, size=(320, 180),
                      voxel: float = 0.04, rate_hz: float = 25.0, match: bool = True, overwrite: bool = True):
    """Write the demo session at ``path`` and return it (a few seconds; matching adds some).

    Parameters
    ----------
    path : path-like
        The session folder.
    n_frames, n_cameras : int
    size : (int, int)
        Image (width, height).
    voxel : float
        Lattice edge, metres.
    rate_hz : float
    match : bool
        Run :func:`~workbench.matching.match.match_session` (skipped with a note in
        ``meta["demo"]["match"]`` if matching is not available).

    Returns
    -------
    Session
    """
    import cv2

    from workbench.reconstruct.mesh import Component
    from workbench.reconstruct.tracking import track_components
    from workbench.reconstruct.tracks import save_tracks
    from workbench.session import create_session

    w, h = size
    centre = np.array([0.0, 0.0, 0.0])
    offsets = [(-3.0, -2.0, 0.0), (-3.5, 1.5, 0.0), (3.0, 3.0, 0.0), (1.5, -0.5, 0.0)]
    yaws = [0.0, 0.15, np.pi, 0.0]
    players = [_player_points(c, n_frames, rate_hz, voxel, o, y) for c, o, y in zip(DEMO_CLIPS, offsets, yaws)]
    # a clutter blob (a steward's bag, a matting error) for a third of the sequence
    rng = np.random.default_rng(0)
    blob_c = np.array([4.5, -3.0, 0.3])
    g = np.stack(np.meshgrid(*[np.arange(-6, 7)] * 3, indexing="ij"), -1).reshape(-1, 3)
    blob = g[(g ** 2).sum(1) <= 36] + np.floor(blob_c / voxel).astype(int)
    blob_frames = range(n_frames // 3, 2 * n_frames // 3 + 1)

    cams = _cameras(n_cameras, n_frames, size, centre)
    s = create_session(path, cams, rate_hz=rate_hz, name=Path(path).name, overwrite=overwrite,
                       meta={"demo": {"clips": list(DEMO_CLIPS), "voxel": voxel,
                                      "note": "dashboard demo session (workbench.dashboard.demo): no truth arrays"}})
    frames_components = []
    yy, xx = np.mgrid[0:h, 0:w]
    pitch = np.stack([40 + 20 * (yy / h), 110 + 40 * (yy / h), 45 + 10 * np.sin(xx / 23.0)], -1).astype(np.uint8)
    shirts = [(200, 40, 40), (40, 60, 200), (220, 200, 40), (230, 230, 230)]
    kernel = np.ones((3, 3), np.uint8)
    with s.writer("mattes", (n_frames, n_cameras, h, w), np.uint8) as wm, \
            s.writer("frames", (n_frames, n_cameras, h, w, 3), np.uint8) as wf:
        for t in range(n_frames):
            comps, parts = [], [p[t] for p in players]
            if t in blob_frames:
                parts.append(blob)
            order = rng.permutation(len(parts))        # the component labels of a frame carry no identity
            for lab, k in enumerate(order):
                comps.append(Component.from_indices(parts[k], voxel, frame=t, label=lab))
            frames_components.append(comps)
            mat = np.zeros((n_cameras, h, w), np.uint8)
            img = np.repeat(pitch[None], n_cameras, 0).copy()
            for c, seq in enumerate(cams):
                cam = seq.at(t)
                depth_order = sorted(range(len(parts)), key=lambda k: -float(
                    cam.to_camera(((parts[k].mean(0) + 0.5) * voxel)[None])[0, 2]))
                for k in depth_order:
                    m = cv2.dilate(_splat(cam, (parts[k] + 0.5) * voxel, h, w), kernel)
                    colour = shirts[k] if k < len(shirts) else (120, 90, 60)
                    img[c][m > 0] = colour
                    mat[c] |= m
            wm[t] = mat * 255
            wf[t] = img
    tracks = track_components(frames_components, rate_hz, track_ball=False)
    # break one player's track in two halfway (the tracker lost them), as a real run would
    order = np.argsort(tracks.centroid[0, :, 0] + 100 * (tracks.kinds != "player"))
    p = int(order[0])
    if (tracks.label[: n_frames // 2, p] >= 0).any() and (tracks.label[n_frames // 2:, p] >= 0).any():
        tracks = tracks.split(p, n_frames // 2)
    # the components' tops, as the reconstruct stage stores them, so the track classes see
    # heights (the clutter blob is low: clutter); then the classes, stored
    s.put_json("cvh_frames", [{"t": t, "components": [{"label": int(c.label), "height": float(c.height)} for c in comps]}
                              for t, comps in enumerate(frames_components)])
    save_tracks(s, tracks, frames_components)
    from workbench.reconstruct.tracks import classify_session

    classify_session(s)
    s.meta["demo"]["match"] = "not run"
    s.save()
    if match:
        _match_and_judge(s, players, voxel)
    return s


def _match_and_judge(s, players, voxel: float) -> None:
    """Real matching (if available) and a stand-in judge from the known clips."""
    try:
        from workbench.matching.match import load_matches
        from workbench.pipeline import run_stage
    except ImportError as e:  # matching not built yet
        s.meta["demo"]["match"] = f"matching unavailable: {e}"
        s.save()
        return
    from workbench.reconstruct.tracks import load_tracks

    run_stage(s, "match", progress=False)
    m = load_matches(s)
    lib = m.library()
    tracks = load_tracks(s)
    true_xy = np.array([[((p[t].mean(0) + 0.5) * voxel)[:2] for t in range(s.n_frames)] for p in players])
    rows_by_method = {}
    for method in m.methods:
        rows = []
        for t in range(0, s.n_frames, 10):
            for a, clip in enumerate(DEMO_CLIPS):
                d = np.linalg.norm(tracks.centroid[t, :, :2] - true_xy[a, t], axis=1)
                q = int(np.argmin(d))
                tid = int(tracks.ids[q])
                if d[q] > 0.75 or tid not in set(m.track_ids.tolist()):
                    rows.append({"t": t, "actor": a, "track_id": None, "label": "miss", "pose_error_cm": None})
                    continue
                st = int(m.state(method, tid)[t])
                lab = lib.clip_labels[lib.state_clip[st]]
                same = lab.removesuffix("~m") == clip.removesuffix("~m")
                mirrored = lab.endswith("~m") != clip.endswith("~m")
                label = "miss" if not same else ("mirror" if mirrored and clip != "stand" else
                                                 ("exact" if abs(int(lib.state_frame[st]) - t % max(
                                                     1, int(np.sum(lib.state_clip == lib.state_clip[st])))) <= 3
                                                  else "near"))
                rows.append({"t": t, "actor": a, "track_id": tid, "label": label, "pose_error_cm": None})
        rows_by_method[method] = rows
    s.put_json("judge", {"every": 10, "methods": rows_by_method,
                         "note": "demo stand-in: label from the known clip, not workbench.evaluate.judge"})
    s.meta["demo"]["match"] = "matched"
    s.save()
