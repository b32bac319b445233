"""The tracked hull in a view: the session's tracks and proxies, CVH meshes, track labels.

What both the camera views (:mod:`workbench.render.split`) and the virtual view
(:mod:`workbench.render.virtual_view`) draw of the tracks:

- :func:`session_tracks`: the session's tracks with their voxel index
  (:func:`~workbench.reconstruct.tracks.track_voxels`), :func:`proxies_for` its proxies;
- :func:`voxel_surface`: a voxel set's exposed faces, the hull exactly as carved;
  :func:`cvh_meshes`: one mesh per tracked component of a frame;
- :func:`label_points` / :func:`project_labels`: where each track's id tag goes.
"""

from __future__ import annotations

import numpy as np

from workbench.capture.camera import Camera
from workbench.reconstruct.tracks import load_track_classes, track_voxels
from workbench.render.style import track_colour

__all__ = ["session_tracks", "voxel_surface", "cvh_meshes", "unmatched_tracks", "proxies_for", "label_points",
           "project_labels"]


# ---------------------------------------------------------------------------------------
# Session glue and meshes


def session_tracks(session):
    """The session's tracks with their voxel index (:func:`~workbench.reconstruct.tracks.track_voxels`,
    read once per stored version), or None without tracks."""
    return track_voxels(session) if session.has("tracks") else None


_FACE_CORNERS = (  # (direction, the unit cube's corners on that face, counter-clockwise from outside)
    ((1, 0, 0), ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1))),
    ((-1, 0, 0), ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0))),
    ((0, 1, 0), ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0))),
    ((0, -1, 0), ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1))),
    ((0, 0, 1), ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))),
    ((0, 0, -1), ((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0))),
)


def voxel_surface(indices: np.ndarray, voxel: float):
    """The exposed faces of a voxel set as a quad mesh: the hull exactly as carved.

    A face is kept where the neighbouring voxel is empty. Faster to build than marching
    cubes (no field, no vertex merging; about 0.3 us a voxel) and exact to the voxel:
    what the CVH holds, blocky as it is.

    Parameters
    ----------
    indices : ndarray of int, shape (n, 3)
        Lattice indices; voxel ``(i, j, k)`` spans ``[i, i + 1) * voxel`` on each axis.
    voxel : float
        Edge, metres.

    Returns
    -------
    pyvista.PolyData
        Quads, world metres, outward orientation (vertices not shared between faces).
    """
    import pyvista as pv

    ind = np.asarray(indices, np.int64).reshape(-1, 3)
    if not len(ind):
        return pv.PolyData()
    lo = ind.min(0) - 1
    q = ind - lo
    dims = q.max(0) + 2
    key = (q[:, 0] * dims[1] + q[:, 1]) * dims[2] + q[:, 2]
    occ = np.zeros(int(dims.prod()), bool)
    occ[key] = True
    quads = []
    for d, corners in _FACE_CORNERS:
        exposed = ~occ[key + (d[0] * dims[1] + d[1]) * dims[2] + d[2]]
        quads.append(q[exposed][:, None, :] + np.array(corners)[None])
    Q = np.concatenate(quads)
    n = len(Q)
    pts = ((Q.reshape(-1, 3) + lo) * float(voxel)).astype(np.float64)
    faces = np.c_[np.full(n, 4), np.arange(4 * n).reshape(n, 4)].ravel()
    return pv.PolyData(pts, faces)


def _in_view(camera: Camera, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether a world box may be seen by ``camera`` (its corners' projected box meets the image)."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv, z = camera.project(corners)
    if np.all(z <= 0):
        return False
    if np.any(z <= 0):
        return True  # straddles the camera plane: keep
    W, H = camera.size
    return bool(uv[:, 0].max() >= -0.5 and uv[:, 0].min() < W - 0.5 and uv[:, 1].max() >= -0.5
                and uv[:, 1].min() < H - 0.5)


def cvh_meshes(session, t: int, smooth: float = 0.0, voxels=None, meshes: bool = True, camera=None,
               only=None) -> list[dict]:
    """Meshes of the frame's tracked hull components, one per component.

    A component shared by merged tracks is meshed once and given to the lowest track id.

    Parameters
    ----------
    session : Session
    t : int
        Frame.
    smooth : float
        0 (default): the exposed voxel faces (:func:`voxel_surface`), as carved; > 0:
        marching cubes of the occupancy smoothed by a Gaussian of that many voxels
        (:func:`~workbench.reconstruct.mesh.component_mesh`; slower).
    voxels : TrackVoxels, optional
        The session's tracks and voxel index (:func:`~workbench.reconstruct.tracks.track_voxels`),
        if already at hand.
    meshes : bool
        False: only ids, kinds and tops (``mesh`` None), no meshing.
    camera : Camera, optional
        Mesh only the components this camera may see (the others get ``mesh`` None).
    only : set of int, optional
        Only the components of these track ids (the others' voxels are not asked for; the
        ones asked for are read in one slice, :meth:`~workbench.reconstruct.tracks.TrackVoxels.frame`).

    Returns
    -------
    list of dict
        ``track_id``, ``kind`` ('player' / 'ball' / 'clutter': the class of the track,
        drawn dimmed, unlabelled), ``tracks`` (ids sharing it), ``mesh``
        (pyvista.PolyData or trimesh, world metres), ``top`` (3,) the highest point above
        its centroid.
    """
    from workbench.reconstruct.mesh import Component

    acc = voxels if voxels is not None else session_tracks(session)
    if acc is None or not acc.has_voxels:
        return []
    tracks = acc.tracks
    labels = [int(lab) for lab in tracks.label[int(t)]]
    kinds = _kinds(session, tracks)
    ids = [int(i) for i in tracks.ids]
    v = acc.voxel
    wanted = {lab for lab in labels if lab >= 0 and (
        only is None or any(ids[q] in only for q, lq in enumerate(labels) if lq == lab))}
    parts = acc.frame(t, wanted)                    # the frame's components in one read
    out, seen = [], {}
    for p, lab in enumerate(labels):
        if lab < 0:
            continue
        if lab in seen:
            out[seen[lab]]["tracks"].append(ids[p])
            continue
        if lab not in parts:
            continue
        ind = np.asarray(parts[lab], np.int64)
        if not len(ind):
            continue
        if not meshes or (camera is not None and not _in_view(camera, ind.min(0) * v, (ind.max(0) + 1) * v)):
            mesh = None
        elif smooth > 0:
            mesh = Component.from_indices(ind, v, frame=int(t), label=int(lab)).mesh(smooth)
        else:
            mesh = voxel_surface(ind, v)
        cen = (ind.mean(0) + 0.5) * v
        top = np.array([cen[0], cen[1], (ind[:, 2].max() + 1) * v])
        seen[lab] = len(out)
        out.append({"track_id": ids[p], "kind": kinds[p], "tracks": [ids[p]], "mesh": mesh, "top": top})
    for d in out:
        d["track_id"] = min(d["tracks"])
    return out


def _kinds(session, tracks) -> list[str]:
    """Per track column: ``'ball'``, ``'clutter'`` (its class, :func:`~workbench.reconstruct.tracks.load_track_classes`)
    or ``'player'``; the tracker's kinds when the classes cannot be read."""
    try:
        classes = load_track_classes(session)
    except KeyError:      # no stored tracks (an accessor made by hand): the tracker's kinds
        return list(tracks.kinds)
    return ["clutter" if int(i) in classes and classes[int(i)].is_clutter else k for i, k in zip(tracks.ids, tracks.kinds)]


def unmatched_tracks(tracks, proxies) -> set:
    """Player tracks without a proxy (their labels go on their hull component)."""
    have = set() if proxies is None else {int(i) for i in proxies.track_ids}
    return {int(i) for i, k in zip(tracks.ids, tracks.kinds) if k == "player" and int(i) not in have}


def proxies_for(session, t: int, method: str, proxies):
    """``proxies`` if given, else the session's proxies of ``method`` at frame ``t``
    (:func:`~workbench.render.proxies.session_proxies`; KeyError without matches)."""
    if proxies is not None:
        return proxies
    from workbench.render.proxies import session_proxies

    return session_proxies(session, method, frames=[int(t)])


# ---------------------------------------------------------------------------------------
# Labels


def label_points(session, t: int, proxies, cvh: list, tracks) -> list[tuple]:
    """(track_id, kind, top (3,)) of every labelled track: matched players at their proxy's
    head, other player tracks at their component's top (clutter tracks are not labelled)."""
    pts, done = [], set()
    if proxies is not None and proxies.n_players:
        r = proxies.row(t)
        for p, tid in enumerate(proxies.track_ids):
            top = proxies.top(r, p)
            top[2] += 0.12
            pts.append((int(tid), "player", top))
            done.add(int(tid))
    for d in cvh:
        for tid in d["tracks"]:
            if tid in done or d["kind"] != "player":
                continue
            top = d["top"].copy()
            top[2] += 0.12
            pts.append((tid, "player", top))
            done.add(tid)
    if tracks is not None:  # bridged player tracks (no component this frame) at their interpolated position
        kinds = _kinds(session, tracks)
        for p, tid in enumerate(tracks.ids):
            if int(tid) in done or kinds[p] != "player":
                continue
            cen = np.asarray(tracks.centroid[int(t), p], float)
            if np.all(np.isfinite(cen)):
                pts.append((int(tid), "player", np.array([cen[0], cen[1], 2.0])))
    return pts


def project_labels(camera: Camera, points) -> tuple[list, list, list]:
    """:func:`label_points` in ``camera``'s image: anchors (u, v) pixels (NaN behind the
    camera), texts (the track ids) and colours, for :func:`~workbench.render.style.draw_labels`."""
    if not points:
        return [], [], []
    P = np.array([p[2] for p in points])
    uv, z = camera.project(P)
    uv[z <= 0] = np.nan
    return [tuple(u) for u in uv], [str(p[0]) for p in points], [track_colour(p[0], p[1]) for p in points]
