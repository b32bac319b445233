"""The virtual view: proxies on a drawn pitch from a free camera (kind ``'virtual'`` of
:func:`workbench.render.split.render_view`)."""

from __future__ import annotations

import numpy as np

from workbench.capture.camera import Camera
from workbench.render.camera_view import check_camera, fit_orbit_camera, render_in_camera, scaled_camera
from workbench.render.hull_view import (
    _in_view,
    cvh_meshes,
    label_points,
    project_labels,
    proxies_for,
    session_tracks,
    unmatched_tracks,
)
from workbench.render.style import draw_caption, draw_labels, track_colour

__all__ = ["virtual_view", "pitch_items"]


def pitch_items(extent_margin: float = 0.0) -> list[dict]:
    """The pitch to draw in a virtual view: mown grass bands to the boards, and the markings.

    Returns
    -------
    list of dict
        Items for :func:`workbench.render.camera_view.render_in_camera`: the surround
        beyond the boards (dark), grass with face colours, the markings as 12 cm ribbons
        1 cm above the grass.
    """
    import trimesh

    from workbench.capture.pitch import Pitch

    pitch = Pitch()
    bx, by = pitch.boards
    bx, by = bx + extent_margin, by + extent_margin
    a = pitch.length / 2
    edges = np.r_[-bx, np.arange(-a, a + 1e-6, pitch.stripe_width), bx]
    vs, fs, cols = [], [], []
    light, dark, runoff = (74, 140, 62), (62, 124, 52), (58, 112, 50)
    for k in range(len(edges) - 1):
        x0, x1 = edges[k], edges[k + 1]
        n = len(vs) * 4
        vs.append([[x0, -by, 0], [x1, -by, 0], [x1, by, 0], [x0, by, 0]])
        fs += [[n, n + 1, n + 2], [n, n + 2, n + 3]]
        inside = -a - 1e-6 <= x0 and x1 <= a + 1e-6
        c = (light if (k % 2) else dark) if inside else runoff
        cols += [c, c]
    grass = trimesh.Trimesh(np.concatenate(vs).astype(float), np.array(fs), process=False)
    lines = trimesh.Trimesh(*pitch.marking_mesh(0.01), process=False)
    sx, sy = bx + 60.0, by + 60.0  # the stadium's surround, beyond the boards, a little below the grass
    ring = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy], [-bx, -by], [bx, -by], [bx, by], [-bx, by]])
    surround = trimesh.Trimesh(np.c_[ring, np.full(8, -0.02)],
                               np.array([[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6],
                                         [3, 0, 4], [3, 4, 7]]), process=False)
    return [{"mesh": surround, "color": (44, 48, 56), "ambient": 0.6, "diffuse": 0.4, "specular": 0.0},
            {"mesh": grass, "face_colors": np.array(cols, np.uint8), "ambient": 0.55, "diffuse": 0.5,
             "specular": 0.0},
            {"mesh": lines, "color": (236, 240, 236), "ambient": 0.7, "diffuse": 0.35, "specular": 0.0}]


def _shadow_disc(xy, radius: float = 0.45, n: int = 24):
    import trimesh

    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.c_[np.r_[xy[0], xy[0] + radius * np.cos(a)], np.r_[xy[1], xy[1] + radius * 0.8 * np.sin(a)],
              np.full(n + 1, 0.02)]
    f = np.c_[np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n]
    return trimesh.Trimesh(v, f, process=False)


def virtual_view(session, frame: int, camera: Camera | None = None, method: str = "action+pose", size=None,
                 proxies=None, azimuth_deg: float = -90.0, elevation_deg: float = 25.0,
                 distance: float | None = None, show_cvh: bool = False, labels: bool = True,
                 caption: bool = True) -> tuple[np.ndarray, Camera]:
    """Proxies on the pitch from a free camera.

    Parameters
    ----------
    session : Session
    frame : int
    camera : Camera, optional
        The free camera; default an orbit camera at ``azimuth_deg`` / ``elevation_deg``
        about the players (-90 / 25: from the main stand, like a high broadcast camera), at
        ``distance`` metres or else the nearest that frames all of them (:func:`~workbench.render.camera_view.fit_orbit_camera`).
    size : (int, int), optional
        Image (width, height); default 1280 x 720 (or the given camera's).
    show_cvh : bool
        Also draw the CVH components, translucent.

    Returns
    -------
    image : ndarray of uint8, shape (H, W, 3)
    camera : Camera
        The camera used.
    """
    from workbench.render.camera_view import orbit_camera

    t = int(frame)
    if not 0 <= t < session.n_frames:
        raise KeyError(f"session {session.name!r}: frame {t} outside 0..{session.n_frames - 1}")
    prox = proxies_for(session, t, method, proxies)
    r = prox.row(t)
    acc = session_tracks(session)
    tracks = acc.tracks if acc is not None else None
    tops = [prox.top(r, p) for p in range(prox.n_players)]
    if camera is None:
        size = tuple(size or (1280, 720))
        pts = []
        for p in range(prox.n_players):
            x, y, z = tops[p]
            for dx in (-0.7, 0.7):
                for dy in (-0.7, 0.7):
                    pts += [[x + dx, y + dy, 0.0], [x + dx, y + dy, z + 0.5]]
        if not pts:
            pts = [[-5, -5, 0], [5, 5, 2]]
        pts = np.array(pts)
        if distance is None:
            camera = fit_orbit_camera(pts, azimuth_deg, elevation_deg, size)
        else:
            camera = orbit_camera(0.5 * (pts.min(0) + pts.max(0)), distance, azimuth_deg, elevation_deg, size)
    else:
        check_camera(camera, f"free camera {camera.name!r}")
        if size is not None:
            camera = scaled_camera(camera, size)
    # only what the camera may see is meshed and drawn (a follow camera sees a few players):
    # the hull components and proxies out of view are left out, and the shadow discs are
    # drawn as one mesh (one colour, drawn before the translucent hulls as they were)
    cvh = cvh_meshes(session, t, voxels=acc, meshes=show_cvh, camera=camera if show_cvh else None,
                     only=None if show_cvh else unmatched_tracks(tracks, prox)) if acc is not None else []
    items = pitch_items()
    discs = []
    for p, tid in enumerate(prox.track_ids):
        disc = _shadow_disc(prox.positions[r, p, 0, :2])
        if _in_view(camera, *disc.bounds):
            discs.append(disc)
        mesh = prox.mesh(r, p)
        if _in_view(camera, *mesh.bounds):
            items.append({"mesh": mesh, "color": track_colour(tid), "smooth": True})
    if discs:
        import trimesh

        items.insert(3, {"mesh": trimesh.util.concatenate(discs), "color": (30, 60, 28), "opacity": 0.55,
                         "lighting": False})
    if show_cvh:
        for d in cvh:
            if d["mesh"] is not None:
                items.append({"mesh": d["mesh"], "color": track_colour(d["track_id"], d["kind"]), "opacity": 0.35})
    W, H = camera.size
    sky = _sky(W, H)
    player_meshes = [it["mesh"] for it in items[3:]]
    from workbench.render.camera_view import clip_range

    near, far = clip_range(camera, player_meshes)
    far = max(far, 400.0)
    img = render_in_camera(items, camera, background=sky, near_far=(near, far), where=f"virtual camera {camera.name!r}")
    if labels:
        anchors, texts, colours = project_labels(camera, label_points(session, t, prox, cvh, tracks))
        img, _ = draw_labels(img, anchors, texts, colours)
    if caption:
        img, _ = draw_caption(img, f"virtual view  frame {t}  proxies ({prox.method or method})", (8, 8))
    return img, camera


def _sky(W: int, H: int) -> np.ndarray:
    top, bottom = np.array([28, 34, 46], float), np.array([70, 80, 96], float)
    a = np.linspace(0, 1, H)[:, None]
    col = top * (1 - a) + bottom * a
    return np.repeat(col[:, None, :], W, axis=1).astype(np.uint8)
