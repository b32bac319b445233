"""The paper's figures, rendered from a session.

- :func:`figure2`: one player reconstructed by the classic visual hull (left) and the
  conservative visual hull (right), each over the true body: the classic hull truncates
  limbs under calibration and matting error, the conservative one keeps them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workbench.plots import figure, save_figure

__all__ = ["figure2", "pick_player"]


def pick_player(truth, t: int) -> int:
    """A player to show at frame t: the in-library player nearest the middle of the others."""
    roles = [a.role for a in truth.actors]
    players = [a for a, r in enumerate(roles) if r == "player"]
    root = truth.truth.root[t, players, :2]
    centre = np.median(root, axis=0)
    order = np.argsort(np.linalg.norm(root - centre, axis=1))
    return int(players[order[0]])


def figure2(session, out: str | Path, t: int | None = None, actor: int | None = None, params=None,
            mattes: str | None = None) -> dict:
    """Write Figure 2: classic beside conservative hull of one player, over the true body.

    Parameters
    ----------
    session : Session
        A synthetic session (the true body is drawn).
    out : path-like
        PNG path.
    t : int, optional
        Frame (default: the middle).
    actor : int, optional
        Actor index (default: :func:`pick_player`).
    params : CVHParams, optional
    mattes : {'degraded', 'true', 'keyed'}, optional
        Default: the mattes the session's hull was carved from (its ``reconstruct``
        stage), else ``degraded``.

    Returns
    -------
    dict
        ``png``, ``frame``, ``actor``, ``mattes`` (the source carved), and the fraction of
        the body each hull keeps.
    """
    from workbench.library.body import body_mesh
    from workbench.reconstruct.cvh import (
        CVHParams,
        classic_visual_hull,
        conservative_visual_hull,
        distance_to_foreground,
    )
    from workbench.reconstruct.hull import Hull
    from workbench.reconstruct.run import truth_volume_kept
    from workbench.reconstruct.sources import MATTE_SOURCES, carved_array
    from workbench.render.offscreen import render_meshes
    from workbench.session.truth import SessionTruth

    truth = SessionTruth(session)
    t = session.n_frames // 2 if t is None else int(t)
    a = pick_player(truth, t) if actor is None else int(actor)
    root = truth.truth.root[t, a]
    params = params or CVHParams()
    region = ((root[0] - 1.5, root[0] + 1.5), (root[1] - 1.5, root[1] + 1.5), (0.0, 2.56))
    p = dataclasses.replace(params, region=region)
    cams = [session.camera(c, t) for c in range(session.n_cameras)]
    rec = session.stages.get("reconstruct", {}).get("params", {})
    if mattes is None:
        carved = rec.get("mattes")
        mattes = carved if carved in MATTE_SOURCES and session.has(MATTE_SOURCES[carved]) else "degraded"
    # keyed: the matte plus its unsure band, as the reconstruction carved it
    arr = session.array(carved_array(session, mattes, bool(rec.get("unsure_band", False))))
    ms = [np.asarray(arr[t, c]) != 0 for c in range(session.n_cameras)]
    d = [distance_to_foreground(m) for m in ms]
    hulls = {"classic": classic_visual_hull(cams, ms, p, distances=d),
             "conservative": conservative_visual_hull(cams, ms, p, distances=d)}
    body = truth.body_voxels(t, a, params.voxel)
    true_mesh = body_mesh(truth.actors[a].skeleton, truth.link_frames(t, a), 0, resolution=0.01)
    facing = truth.truth.facing[t, a]
    side = np.array([-np.sin(facing), np.cos(facing), 0.0])  # the body's left: a side view
    view = 0.6 * side + 0.8 * np.array([np.cos(facing), np.sin(facing), 0.0])
    focal = root.copy()
    focal[2] = 0.9
    cam = (focal + 4.2 * view + [0, 0, 0.6], focal, (0, 0, 1))
    images, kept = {}, {}
    for name, h in hulls.items():
        # the component around the player only: voxels within 1 m of the root horizontally
        near = np.linalg.norm(h.points()[:, :2] - root[:2], axis=1) < 1.0
        sub = Hull(h.voxel, h.indices[near])
        kept[name] = truth_volume_kept(sub, [body])["kept"]
        items = [{"mesh": true_mesh, "color": (0.85, 0.25, 0.2), "opacity": 1.0}]
        if len(sub):
            items.append({"mesh": sub.dense().mesh(), "color": (0.75, 0.78, 0.85),
                          "opacity": 0.55 if name == "conservative" else 0.85, "smooth": False})
        images[name] = render_meshes(items, size=(560, 760), camera=cam)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = figure(figsize=(9.0, 6.4), dpi=110)
    for k, name in enumerate(("classic", "conservative")):
        ax = fig.add_subplot(1, 2, k + 1)
        ax.imshow(images[name])
        ax.axis("off")
        rule = "tolerance 0, centre test" if name == "classic" else f"tolerance {params.tolerance_px:g} px + voxel radius"
        ax.set_title(f"{name} visual hull ({rule})\n{kept[name] * 100:.0f}% of the true body inside", fontsize=10)
    fig.suptitle(f"Figure 2: player {a} at frame {t}, {params.voxel * 100:g} cm voxels, {mattes} mattes and the "
                 "given (degraded) calibration; the true body in red", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    save_figure(fig, out)
    return {"png": str(out), "frame": t, "actor": a, "mattes": mattes, "kept": kept}
