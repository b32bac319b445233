"""A contact sheet of a synthetic session: camera frames, mattes and a top view.

:func:`contact_sheet` writes one PNG: for a few cameras (a wide static shot and operator
shots) the RGB frame and the degraded matte the pipeline gets (with the exact silhouette's
outline over it), and a top view of the pitch with every actor's path, the ball, the
camera positions and their viewing directions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from workbench.plots import figure, save_figure

__all__ = ["contact_sheet", "summary"]


def _pick_cameras(session, n: int) -> list[int]:
    kinds = [c.kind for c in session.cameras]
    static = [i for i, k in enumerate(kinds) if k == "static"]
    op = [i for i, k in enumerate(kinds) if k != "static"]
    pick = static[:1] + op[:n - 1]
    return (pick + [i for i in range(len(kinds)) if i not in pick])[:n]


def _draw_pitch(ax, pitch) -> None:
    for line in pitch.markings():
        ax.plot(line[:, 0], line[:, 1], color="white", lw=0.8)
    from matplotlib.patches import Rectangle

    L, W = pitch.length / 2, pitch.width / 2
    ax.add_patch(Rectangle((-L - 4, -W - 4), 2 * L + 8, 2 * W + 8, color="#3d8b3d", zorder=-2))


def contact_sheet(session, out: str | Path, frame: int | None = None, n_cameras: int = 3) -> Path:
    """Write the contact sheet PNG of a session.

    Parameters
    ----------
    session : workbench.session.model.Session
    out : path-like
        The PNG to write.
    frame : int, optional
        Frame shown (default: the middle one).
    n_cameras : int
        Cameras shown.

    Returns
    -------
    Path
    """
    import cv2

    from workbench.capture.pitch import Pitch

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    T = session.n_frames
    t = T // 2 if frame is None else int(frame)
    cams = _pick_cameras(session, n_cameras)
    fig = figure(figsize=(6.0 * n_cameras, 12.5), dpi=100)
    gs = fig.add_gridspec(3, n_cameras, height_ratios=[1, 1, 1.45])
    for j, c in enumerate(cams):
        cs = session.cameras[c]
        ax = fig.add_subplot(gs[0, j])
        if session.frames is not None or session.has_video():
            ax.imshow(session.frame(t, c))
        else:
            ax.imshow(np.zeros((cs.size[1], cs.size[0], 3), np.uint8))
        f = cs.K[t, 0, 0]
        ax.set_title(f"{cs.name} ({cs.kind}{', ' + cs.meta.get('shot', '') if cs.meta else ''}), frame {t}, "
                     f"f = {f:.0f} px", fontsize=9)
        ax.axis("off")
        ax = fig.add_subplot(gs[1, j])
        m = session.matte(t, c)
        mt = session.matte(t, c, true=True) if session.mattes_true is not None else None
        show = np.zeros(m.shape + (3,), np.uint8)
        show[m] = (235, 235, 235)
        if mt is not None:
            edge = cv2.morphologyEx(mt.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).astype(bool)
            show[edge] = (255, 60, 60)
        ax.imshow(show)
        ax.set_title("matte given to the pipeline (white); exact outline (red)", fontsize=9)
        ax.axis("off")

    ax = fig.add_subplot(gs[2, :])
    pitch = Pitch()
    _draw_pitch(ax, pitch)
    truth = session.meta.get("truth", {})
    actors = truth.get("actors", [])
    if session.has("truth_root"):
        root = session.array("truth_root")[:]
        colours = {0: "#d62728", 1: "#1f3a93", -1: "#f0c419"}
        for a, act in enumerate(actors):
            col = colours.get(act.get("team", -1), "k")
            ax.plot(root[:, a, 0], root[:, a, 1], color=col, lw=1.2, alpha=0.9)
            ax.plot(root[t, a, 0], root[t, a, 1], "o", color=col, ms=5, mec="k", mew=0.5)
            ax.annotate(str(a), root[t, a, :2], fontsize=7, xytext=(3, 3), textcoords="offset points")
        if session.has("truth_ball"):
            ball = session.array("truth_ball")[:]
            ax.plot(ball[:, 0], ball[:, 1], color="white", lw=0.6, ls=":")
            ax.plot(ball[t, 0], ball[t, 1], "o", color="white", ms=4, mec="k")
    for cs in session.cameras:
        cam = cs.at(t)
        C = cam.centre
        view = cam.R[2]
        col = "#444444" if cs.kind == "static" else "#aa00aa"
        ax.plot(C[0], C[1], "s", color=col, ms=6)
        ax.arrow(C[0], C[1], 12 * view[0], 12 * view[1], color=col, width=0.25, head_width=2.0, alpha=0.8)
        ax.annotate(cs.name, C[:2], fontsize=7, xytext=(4, -9), textcoords="offset points", color=col)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"top view at frame {t}: paths of the players (red / blue teams), referee (yellow), ball (dotted), "
                 "static cameras (grey) and operator cameras (purple) with their view directions", fontsize=9)
    fig.suptitle(f"session {session.name}: {len(actors)} actors, {session.n_cameras} cameras, {T} frames "
                 f"at {session.rate_hz:g} Hz", fontsize=12)
    fig.tight_layout()
    save_figure(fig, out)
    return out


def _check_meta(session) -> None:
    """The parts of the free ``meta`` field that :func:`summary` reads have the shapes it expects."""
    from numbers import Real

    from workbench.errors import DataError

    meta = session.meta
    src = session.session_file

    def need(ok: bool, field: str, what: str, value) -> None:
        if not ok:
            raise DataError(src, f"field 'meta.{field}' must be {what}, got {json.dumps(value)[:60]}")

    for key in ("truth", "noise", "scene", "rig"):
        if key in meta:
            need(isinstance(meta[key], dict), key, "an object", meta[key])
    truth = meta.get("truth", {})
    if "actors" in truth:
        need(isinstance(truth["actors"], list) and all(isinstance(a, dict) for a in truth["actors"]),
             "truth.actors", "a list of objects", truth["actors"])
    if "actions" in truth:
        need(isinstance(truth["actions"], list), "truth.actions", "a list of names", truth["actions"])
    rms = meta.get("calibration_rms_px")
    if rms is not None:
        need(isinstance(rms, list) and all(isinstance(v, Real) and not isinstance(v, bool) for v in rms),
             "calibration_rms_px", "a list of numbers (px)", rms)
    for key in ("shot_noise", "clutter_per_image"):
        if key in meta.get("noise", {}):
            v = meta["noise"][key]
            need(isinstance(v, Real) and not isinstance(v, bool), f"noise.{key}", "a number", v)
    if "unusable" in meta:
        need(isinstance(meta["unusable"], list) and all(isinstance(w, dict) for w in meta["unusable"]),
             "unusable", "a list of objects", meta["unusable"])


def summary(session) -> dict:
    """What ``workbench info`` prints: cameras, frames, players, actions, noise; for an imported
    session, where it came from (``import``: source, units, up axis, volume, per camera its
    calibration file and what the import did to its images, the import's warnings).

    Returns
    -------
    dict
        JSON-ready; ``players``, ``cameras``, ``frames`` and ``reprojection_rms_px`` (the
        mean over cameras of the degraded calibration's RMS error) among its keys.
    """
    meta = session.meta
    _check_meta(session)
    truth = meta.get("truth", {})
    actors = truth.get("actors", [])
    out = {
        "name": session.name, "path": str(session.path), "frames": session.n_frames, "rate_hz": session.rate_hz,
        "duration_s": round(session.n_frames / session.rate_hz, 3), "cameras": session.n_cameras,
        "image_size": list(session.image_size) if session.image_size else None,
        "camera_kinds": {k: sum(c.kind == k for c in session.cameras) for k in sorted({c.kind for c in session.cameras})},
        "players": sum(a.get("role") == "player" for a in actors) if actors else None,
        "referees": sum(a.get("role") == "referee" for a in actors) if actors else None,
        "synthetic": bool(meta.get("synthetic")),
        "arrays": session.array_names, "products": session.product_names,
        "stages": sorted(session.stages),
    }
    rms = meta.get("calibration_rms_px")
    if rms:
        out["reprojection_rms_px"] = round(float(np.mean(rms)), 3)
        out["reprojection_rms_px_per_camera"] = rms
    if session.has("truth_action"):
        act = session.array("truth_action")[:]
        names = truth.get("actions", [])
        counts = np.bincount(act.ravel(), minlength=len(names))
        total = counts.sum()
        out["actions"] = {n: round(float(c) / total, 4) for n, c in zip(names, counts) if c}
        inlib = session.array("truth_in_library")[:]
        out["in_library_fraction"] = round(float(inlib.mean()), 4)
    for key in ("noise", "scene", "rig"):
        if key in meta:
            out[key] = meta[key]
    imp = meta.get("import")
    if imp:
        world, vol = meta.get("world", {}), meta.get("capture_volume", {})
        out["import"] = {"source": imp.get("source"), "manifest": imp.get("manifest"),
                         "units": world.get("units"), "up": world.get("up"), "volume": vol.get("region"),
                         "volume_source": vol.get("source"), "cameras": imp.get("cameras", {}),
                         "warnings": [n["why"] for n in imp.get("inferred", []) if n.get("warning")]}
    if "unusable" in meta:
        out["unusable_windows"] = meta["unusable"]
    if "views_min" in truth:
        out["views_per_actor"] = {"min": truth["views_min"], "mean": truth["views_mean"]}
    return out
