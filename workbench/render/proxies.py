"""Synthetic proxies: the matched library pose of every player, placed on its track.

A proxy is the library body (:attr:`LibraryPoses.skeleton`) in the pose of the library
state matched to the player at each frame, turned and moved onto the track:

- turned about +Z, around its root, by ``yaw(t) - facing[state]`` so that the pose's
  facing (the root's forward) points along the track's heading;
- moved horizontally onto the track's position, keeping the clip's own root height (so
  a jump rises and a crouch sinks as captured). ``anchor="root"`` puts the root there;
  ``anchor="centroid"`` (the default for session tracks, whose positions are *volume*
  centroids of the hull) puts the pose's own volume centroid there, i.e. the root goes to
  ``position - R_z (centroid_state - root_state)`` horizontally. The two differ by 5-15
  cm depending on the pose (a kick's leg pulls the centroid forward).

:func:`place_proxy` does this for arrays; :func:`session_proxies` for a session's
matches (:func:`workbench.matching.match.load_matches`). Meshes are the body's collision
primitives (spheres, capsules, boxes: the same shapes that define the library's volume,
hence its histograms) posed rigidly per link, so they animate as rigid parts.

Exports
    :func:`export_ply`: one binary PLY per frame, ``proxies_0000.ply`` ..., holding all
    players of that frame as one mesh with per-vertex track colours; every frame has the
    same vertex and face order (player after player, in ``proxies.json``'s order), so the
    files also load as a mesh sequence. ``proxies.json`` beside them lists the tracks,
    their colours, vertex and face ranges, states and actions.

    :func:`export_glb`: one animated glTF 2.0 binary of all proxies over the sequence:
    one node per (player, link) holding that link's rigid mesh, animated by translation
    and rotation channels sampled at every frame (LINEAR), under a root node turning the
    workbench's Z-up world into glTF's Y-up; optionally the pitch and its markings. It
    opens in Blender (File > Import > glTF 2.0) and in browser viewers (three.js,
    Babylon.js sandbox). :func:`read_glb` reads one back.

Examples
--------
>>> from workbench.library.build import LibraryParams
>>> from workbench.library.poses import library_poses
>>> poses = library_poses(LibraryParams(clips=("walk",)))
>>> T = 10
>>> fr = place_proxy(poses, np.arange(T), np.c_[np.linspace(0, 1, T), np.zeros((T, 2))], np.zeros(T))
>>> fr.positions.shape, bool(np.allclose(fr.positions[:, 0, :2], np.c_[np.linspace(0, 1, T), np.zeros(T)]))
((10, 15, 3), True)
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.library.body import LinkFrames, forward_kinematics
from workbench.library.body_mesh import body_primitives
from workbench.render.style import track_colour

__all__ = ["place_proxy", "state_centroid_offsets", "Proxies", "proxies_from_arrays", "session_proxies",
           "proxy_mesh", "frame_mesh", "export_ply", "export_glb", "read_glb", "glb_animation_summary"]


def _rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about +Z by ``angle`` radians."""
    a = np.asarray(angle, float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


_CENTROID_CACHE: dict = {}


def state_centroid_offsets(poses, states) -> np.ndarray:
    """Volume centroid minus root of library states, in the clip's world, metres.

    The centroid of the body's shapes weighted by their volumes (spheres, capsules and
    boxes of the library body, :attr:`LibraryPoses.skeleton`); the overlaps at the
    joints are counted twice, which moves the centroid by well under a centimetre
    against a 1 cm voxelisation of the union (tested to 2 cm). Computed for every state
    of the library at once on first use (a few milliseconds) and cached per library.

    Parameters
    ----------
    poses : LibraryPoses
    states : array-like of int, shape (N,)

    Returns
    -------
    ndarray, shape (N, 3)
    """
    states = np.asarray(states, int).reshape(-1)
    key = id(poses)
    hit = _CENTROID_CACHE.get(key)
    if hit is None or hit[0] is not poses:
        sk = poses.skeleton
        fr = forward_kinematics(sk, poses.root, poses.rotations)
        link = np.array([sh.link for sh in sk.shapes])
        centre = np.array([sh.centre for sh in sk.shapes], float)
        vol = np.array([4 / 3 * np.pi * sh.radius ** 3 if sh.kind == "sphere" else
                        np.pi * sh.radius ** 2 * sh.length + 4 / 3 * np.pi * sh.radius ** 3 if sh.kind == "capsule"
                        else 8.0 * float(np.prod(sh.half_extents)) for sh in sk.shapes])
        c = fr.positions[:, link] + np.einsum("sjab,jb->sja", fr.rotations[:, link], centre)  # (S, shapes, 3)
        offsets = (c * vol[None, :, None]).sum(1) / vol.sum() - poses.root
        hit = (poses, offsets)
        _CENTROID_CACHE[key] = hit
    return hit[1][states]


def place_proxy(poses, states, positions, yaw, anchor: str = "root") -> LinkFrames:
    """World link frames of a proxy: library states turned to ``yaw`` and moved to ``positions``.

    ``p_j(t) = R_z(d) (q_j - r) + (x, y, r_z)`` and ``R_j(t) = R_z(d) Q_j`` with
    ``d = yaw(t) - facing[s]``, ``q_j, Q_j`` the clip-world frames of state ``s = states[t]``,
    ``r`` its root, and ``(x, y)`` the target (the position itself for ``anchor="root"``,
    the position minus the turned horizontal centroid offset for ``anchor="centroid"``).

    Parameters
    ----------
    poses : LibraryPoses
        :func:`workbench.library.poses.library_poses` of the library the states index.
    states : array-like of int, shape (T,)
        Library state per frame.
    positions : array-like, shape (T, 3)
        Where the player is, world metres (only x, y are used).
    yaw : array-like, shape (T,)
        Heading, radians about +Z from +X: where the proxy's facing should point.
    anchor : {'root', 'centroid'}
        Which point of the pose goes to ``positions`` (see the module notes;
        :func:`state_centroid_offsets`).

    Returns
    -------
    LinkFrames
        positions (T, J, 3) metres and rotations (T, J, 3, 3), world.

    Raises
    ------
    ValueError
        On mismatched lengths, a state outside the library, or non-finite inputs.
    """
    states = np.asarray(states).reshape(-1)
    T = len(states)
    positions = np.asarray(positions, float).reshape(T, -1)
    yaw = np.asarray(yaw, float).reshape(-1)
    if positions.shape[1] < 2 or len(yaw) != T:
        raise ValueError(f"place_proxy: {T} states but positions {positions.shape} and yaw {yaw.shape}")
    if not np.issubdtype(states.dtype, np.integer):
        if not np.all(np.isfinite(states)) or np.any(states != np.round(states)):
            raise ValueError("place_proxy: states must be integer library states")
        states = states.astype(int)
    if T and (states.min() < 0 or states.max() >= poses.n_states):
        raise ValueError(f"place_proxy: state out of range 0..{poses.n_states - 1} "
                         f"(got {int(states.min())}..{int(states.max())})")
    bad = ~(np.isfinite(positions[:, :2]).all(1) & np.isfinite(yaw))
    if bad.any():
        raise ValueError(f"place_proxy: position or yaw not finite at frame {int(np.argmax(bad))}")
    if anchor not in ("root", "centroid"):
        raise ValueError(f"anchor must be 'root' or 'centroid', not {anchor!r}")
    root = poses.root[states]
    fr = forward_kinematics(poses.skeleton, root, poses.rotations[states])
    Rz = _rot_z(yaw - poses.facing[states])
    target = np.c_[positions[:, :2], root[:, 2]]
    if anchor == "centroid":
        off = state_centroid_offsets(poses, states).copy()
        off[:, 2] = 0.0
        target -= np.einsum("tij,tj->ti", Rz, off)
    rel = fr.positions - root[:, None, :]
    pos = np.einsum("tij,tkj->tki", Rz, rel) + target[:, None, :]
    rot = Rz[:, None] @ fr.rotations
    return LinkFrames(pos, rot)


@dataclass
class Proxies:
    """The proxies of a sequence: one posed library body per player per frame.

    Attributes
    ----------
    track_ids : ndarray of int, shape (P,)
        Identities of the players' tracks (``Tracks.ids``).
    skeleton : Skeleton
        The library body.
    positions : ndarray, shape (T, P, J, 3)
        Link origins, world metres.
    rotations : ndarray, shape (T, P, J, 3, 3)
        Link-to-world rotations.
    states : ndarray of int, shape (T, P)
        Library state shown.
    actions : ndarray of str, shape (T, P)
        Action (clip without the mirror mark) of the state.
    rate_hz : float
    method : str
        The matching method the states come from.
    observed : ndarray of bool, shape (T, P)
        Whether the track had a volume at that frame (else the pose is carried by the model).
    frames : ndarray of int, shape (T,)
        The session frame of each row (``arange(T)`` unless a subset was asked for).
    filled : bool
        Draw the body with the abdomen and neck capsules the URDF's shapes lack (as the
        synthetic players have, :class:`~workbench.library.body.BodyVariation`); the
        pose, the link frames and the proportions are the library body's either way.
    """

    track_ids: np.ndarray
    skeleton: object
    positions: np.ndarray
    rotations: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    rate_hz: float
    method: str = ""
    observed: np.ndarray | None = None
    frames: np.ndarray | None = None
    filled: bool = True

    def __post_init__(self):
        if self.frames is None:
            self.frames = np.arange(self.positions.shape[0])
        self.frames = np.asarray(self.frames, int)

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_players(self) -> int:
        return self.positions.shape[1]

    def row(self, t: int) -> int:
        """Row of session frame ``t``."""
        hit = np.flatnonzero(self.frames == int(t))
        if not len(hit):
            raise KeyError(f"no proxies for frame {t} (have frames {self.frames.min()}..{self.frames.max()})")
        return int(hit[0])

    def column(self, track_id: int) -> int:
        """Column of the proxy of track ``track_id``."""
        hit = np.flatnonzero(np.asarray(self.track_ids) == int(track_id))
        if not len(hit):
            raise KeyError(f"no proxy for track {track_id} (proxies: {np.asarray(self.track_ids).tolist()})")
        return int(hit[0])

    def link_frames(self, p: int) -> LinkFrames:
        """World link frames of player column ``p`` over the sequence."""
        return LinkFrames(self.positions[:, p], self.rotations[:, p])

    @property
    def mesh_skeleton(self):
        """The skeleton whose shapes are drawn (the library body, filled when :attr:`filled`)."""
        return _filled_skeleton(self.skeleton) if self.filled else self.skeleton

    def primitives(self, segments: int = 16):
        """The drawn body's primitive meshes in the link frames
        (:func:`workbench.library.body_mesh.body_primitives`)."""
        return body_primitives(self.mesh_skeleton, segments)

    def mesh(self, t: int, p: int, segments: int = 16):
        """Triangle mesh (trimesh) of player column ``p`` at frame ``t``, world metres."""
        return proxy_mesh(self.primitives(segments), self.positions[t, p], self.rotations[t, p])

    def meshes(self, t: int, segments: int = 16) -> list:
        """Meshes of every player at frame ``t``, in column order."""
        return [self.mesh(t, p, segments) for p in range(self.n_players)]

    def top(self, t: int, p: int) -> np.ndarray:
        """Highest point above the player (x, y of the root, z of the top of the head), metres."""
        prims = self.primitives(8)
        pos, rot = self.positions[t, p], self.rotations[t, p]
        link = prims.shape_link
        c = pos[link] + np.einsum("sij,sj->si", rot[link], prims.shape_centre)
        reach = prims.shape_radius + prims.shape_half_length + np.linalg.norm(prims.shape_half_extents, axis=1)
        z = float((c[:, 2] + reach).max())
        return np.array([pos[0, 0], pos[0, 1], z])


_FILLED: dict = {}


def _filled_skeleton(sk):
    """``sk`` with the trunk fill (abdomen, neck) added, same object per skeleton."""
    from workbench.library.body import BodyVariation

    hit = _FILLED.get(id(sk))
    if hit is None or hit[0] is not sk:
        hit = (sk, sk.varied(BodyVariation()))
        _FILLED[id(sk)] = hit
    return hit[1]


def proxies_from_arrays(poses, track_ids, states, positions, yaw, rate_hz: float, method: str = "",
                        observed=None, anchor: str = "root", frames=None) -> Proxies:
    """:class:`Proxies` from per-player arrays (the pure path; :func:`session_proxies` feeds it).

    Parameters
    ----------
    poses : LibraryPoses
    track_ids : array-like of int, shape (P,)
    states : array-like of int, shape (T, P)
    positions : array-like, shape (T, P, 3)
        World metres.
    yaw : array-like, shape (T, P)
        Radians.
    rate_hz : float
    method : str
    observed : array-like of bool, shape (T, P), optional
    anchor : {'root', 'centroid'}
    frames : array-like of int, shape (T,), optional
        Session frame of each row.

    Returns
    -------
    Proxies
    """
    track_ids = np.asarray(track_ids, int).reshape(-1)
    states = np.asarray(states, int).reshape(-1, len(track_ids))
    T, P = states.shape
    positions = np.asarray(positions, float).reshape(T, P, 3)
    yaw = np.asarray(yaw, float).reshape(T, P)
    J = poses.skeleton.n_links
    pos = np.empty((T, P, J, 3))
    rot = np.empty((T, P, J, 3, 3))
    for p in range(P):
        fr = place_proxy(poses, states[:, p], positions[:, p], yaw[:, p], anchor=anchor)
        pos[:, p], rot[:, p] = fr.positions, fr.rotations
    actions = poses.action(states) if T * P else np.zeros((T, P), str)
    obs = np.ones((T, P), bool) if observed is None else np.asarray(observed, bool).reshape(T, P)
    return Proxies(track_ids, poses.skeleton, pos, rot, states, np.asarray(actions).reshape(T, P), float(rate_hz),
                   method, obs, frames)


def session_proxies(session, method: str = "action+pose", anchor: str = "centroid", matches=None,
                    frames=None) -> Proxies:
    """The proxies of a session's matched players.

    Parameters
    ----------
    session : Session
        With ``matches`` (:func:`workbench.matching.match.match_session`).
    method : str
        One of the matches' methods (``'shape'``, ``'action'``, ``'action+pose'``, ...).
    anchor : {'centroid', 'root'}
        ``'centroid'``: the pose's volume centroid goes to the track centroid (what the
        track measures); ``'root'``: the root does.
    matches : Matches, optional
        Already loaded matches.
    frames : array-like of int, optional
        Only these session frames (a single render needs one; default all).

    Returns
    -------
    Proxies

    Raises
    ------
    KeyError
        The session has no matches, or the method was not run.
    """
    from workbench.library.poses import library_poses
    from workbench.matching.match import load_matches

    m = matches if matches is not None else load_matches(session)
    if method not in m.methods:
        raise KeyError(f"session {session.name!r}: method {method!r} was not matched (have {list(m.methods)})")
    poses = library_poses(m.library_params)
    ids = np.asarray(m.track_ids, int)
    T = m.n_frames
    rows = np.arange(T) if frames is None else np.asarray(frames, int).reshape(-1)
    if len(rows) and (rows.min() < 0 or rows.max() >= T):
        raise KeyError(f"session {session.name!r}: frames {rows.min()}..{rows.max()} outside 0..{T - 1}")
    n = len(rows)
    states = np.stack([m.state(method, i)[rows] for i in ids], 1) if len(ids) else np.zeros((n, 0), int)
    pos = np.stack([m.position(i)[rows] for i in ids], 1) if len(ids) else np.zeros((n, 0, 3))
    yaw = np.stack([m.yaw(i)[rows] for i in ids], 1) if len(ids) else np.zeros((n, 0))
    obs = np.stack([m.observed(i)[rows] for i in ids], 1) if len(ids) else np.zeros((n, 0), bool)
    return proxies_from_arrays(poses, ids, states, pos, yaw, session.rate_hz, method, obs, anchor=anchor,
                               frames=rows)


# ---------------------------------------------------------------------------------------
# Meshes


def proxy_mesh(prims, positions: np.ndarray, rotations: np.ndarray, colour=None):
    """The posed primitives of one body as a trimesh (world metres).

    Parameters
    ----------
    prims : BodyPrimitives
        :func:`workbench.library.body_mesh.body_primitives` of the skeleton.
    positions : ndarray, shape (J, 3)
    rotations : ndarray, shape (J, 3, 3)
    colour : (r, g, b), optional
        0-255, as vertex colours.

    Returns
    -------
    trimesh.Trimesh
        A union of closed primitive shells (they overlap at the joints; not one watertight
        surface: :func:`workbench.library.body.body_mesh` gives that, 20x slower).
    """
    import trimesh

    link_v = prims.shape_link[prims.vertex_shape]
    v = np.einsum("vij,vj->vi", rotations[link_v], prims.vertices) + positions[link_v]
    m = trimesh.Trimesh(v, prims.faces, process=False)
    if colour is not None:
        m.visual.vertex_colors = np.tile(np.r_[np.asarray(colour, np.uint8)[:3], 255], (len(v), 1))
    return m


def frame_mesh(proxies: Proxies, t: int, colours=None, segments: int = 16):
    """All players of frame ``t`` as one mesh with per-vertex track colours.

    Returns
    -------
    mesh : trimesh.Trimesh
    vertex_ranges, face_ranges : ndarray of int, shape (P, 2)
        Each player's ``[start, stop)`` of vertices and faces.
    """
    import trimesh

    prims = proxies.primitives(segments)
    P = proxies.n_players
    colours = colours if colours is not None else [track_colour(i) for i in proxies.track_ids]
    nv, nf = len(prims.vertices), len(prims.faces)
    link_v = prims.shape_link[prims.vertex_shape]
    V = np.empty((P * nv, 3))
    F = np.empty((P * nf, 3), np.int64)
    C = np.empty((P * nv, 4), np.uint8)
    for p in range(P):
        pos, rot = proxies.positions[t, p], proxies.rotations[t, p]
        V[p * nv:(p + 1) * nv] = np.einsum("vij,vj->vi", rot[link_v], prims.vertices) + pos[link_v]
        F[p * nf:(p + 1) * nf] = prims.faces + p * nv
        C[p * nv:(p + 1) * nv] = np.r_[np.asarray(colours[p], np.uint8)[:3], 255]
    m = trimesh.Trimesh(V, F, process=False)
    m.visual.vertex_colors = C
    vr = np.stack([np.arange(P) * nv, np.arange(1, P + 1) * nv], 1)
    fr = np.stack([np.arange(P) * nf, np.arange(1, P + 1) * nf], 1)
    return m, vr, fr


def export_ply(proxies: Proxies, out_dir, prefix: str = "proxies", frames=None, segments: int = 16) -> list[Path]:
    """Write one binary PLY per frame (all players, vertex colours) and ``<prefix>.json``.

    Parameters
    ----------
    proxies : Proxies
    out_dir : path-like
        Folder (made if missing).
    prefix : str
        File names ``<prefix>_0000.ply`` ... and ``<prefix>.json``.
    frames : iterable of int, optional
        Frames to write (default all).
    segments : int
        Vertices around each sphere / capsule ring.

    Returns
    -------
    list of Path
        The PLY files, then the JSON index.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames = range(proxies.n_frames) if frames is None else [int(t) for t in frames]
    colours = [track_colour(i) for i in proxies.track_ids]
    paths = []
    vr = fr = None
    for t in frames:
        m, vr, fr = frame_mesh(proxies, t, colours, segments)
        p = out / f"{prefix}_{t:04d}.ply"
        tmp = p.with_suffix(".ply.tmp")
        tmp.write_bytes(m.export(file_type="ply", encoding="binary"))
        tmp.replace(p)
        paths.append(p)
    index = {
        "format": "workbench.proxies_ply/1",
        "units": "metres, world Z up",
        "rate_hz": proxies.rate_hz,
        "method": proxies.method,
        "frames": [int(t) for t in frames],
        "files": [p.name for p in paths],
        "tracks": [{"track_id": int(i), "colour": list(map(int, colours[k])),
                    "vertices": vr[k].tolist() if vr is not None else None,
                    "faces": fr[k].tolist() if fr is not None else None,
                    "states": proxies.states[:, k].tolist(), "actions": proxies.actions[:, k].tolist()}
                   for k, i in enumerate(proxies.track_ids)],
    }
    j = out / f"{prefix}.json"
    j.write_text(json.dumps(index, indent=1))
    return paths + [j]


# ---------------------------------------------------------------------------------------
# glTF 2.0 binary (GLB), written directly: JSON + one binary buffer


_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_Z_UP_TO_Y_UP = [-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)]  # -90 degrees about X: (x, y, z) -> (x, z, -y)


class _GLBWriter:
    def __init__(self):
        self.blob = bytearray()
        self.views: list = []
        self.accessors: list = []

    def add(self, data: np.ndarray, kind: str, ctype: int, target: int | None = None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(data)
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": data.nbytes}
        if target is not None:
            view["target"] = target
        self.blob.extend(data.tobytes())
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": ctype, "count": int(data.shape[0]), "type": kind}
        if minmax:
            flat = data.reshape(data.shape[0], -1)
            acc["min"] = flat.min(0).astype(float).tolist()
            acc["max"] = flat.max(0).astype(float).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _continuous_quats(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotations (T, 3, 3), signs chosen so neighbours agree."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()
    for t in range(1, len(q)):
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] = -q[t]
    return q


def _pitch_meshes():
    """A pitch for the GLB: grass (with its run-off) and the painted markings, as (V, F) pairs."""
    from workbench.capture.pitch import Pitch

    pitch = Pitch()
    ax, ay = pitch.boards
    grass_v = np.array([[-ax, -ay, 0], [ax, -ay, 0], [ax, ay, 0], [-ax, ay, 0]], float)
    grass_f = np.array([[0, 1, 2], [0, 2, 3]])
    return (grass_v, grass_f), pitch.marking_mesh(0.01)


def export_glb(proxies: Proxies, path, segments: int = 12, pitch: bool = True, name: str = "proxies") -> Path:
    """Write all proxies over the sequence as one animated glTF 2.0 binary (GLB).

    Structure: scene -> root node ``world (Z up)`` (rotation -90 degrees about X, so
    glTF's +Y is the world's +Z) -> one node per player, ``track <id>`` -> one node per
    link, ``track <id> <link>``, holding the link's rigid primitives (shared geometry,
    a material per player in its track colour). Animation ``<name>``: for every link node
    a translation (VEC3) and a rotation (VEC4, x y z w) channel sampled at every frame,
    times ``(frame - first frame) / rate_hz`` seconds, LINEAR interpolation (rotations are
    slerped), so the animation of T consecutive frames lasts ``(T - 1) / rate_hz`` seconds. ``asset.extras`` holds the track ids,
    the method and the frame rate.

    Parameters
    ----------
    proxies : Proxies
    path : path-like
        The ``.glb`` file to write (atomically).
    segments : int
        Vertices around each sphere / capsule ring (12 keeps the file small).
    pitch : bool
        Include the pitch (grass to the boards and the markings).
    name : str
        Animation name.

    Returns
    -------
    Path
    """
    import trimesh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    T = proxies.n_frames
    sk = proxies.skeleton
    prims = proxies.primitives(segments)
    w = _GLBWriter()
    materials = []
    for tid in proxies.track_ids:
        c = np.asarray(track_colour(tid), float) / 255.0
        materials.append({"name": f"track {int(tid)}", "pbrMetallicRoughness": {
            "baseColorFactor": [*c.tolist(), 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.75}})
    # one geometry per link: its primitives in the link frame
    link_geom = {}
    for j in range(sk.n_links):
        shapes = np.flatnonzero(prims.shape_link == j)
        if not len(shapes):
            continue
        vs, fs, n = [], [], 0
        for s in shapes:
            v0, v1 = prims.vertex_start[s], prims.vertex_start[s + 1]
            f0, f1 = prims.face_start[s], prims.face_start[s + 1]
            vs.append(prims.vertices[v0:v1])
            fs.append(prims.faces[f0:f1] - v0 + n)
            n += v1 - v0
        m = trimesh.Trimesh(np.concatenate(vs), np.concatenate(fs), process=False)
        pos = w.add(m.vertices.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True)
        nrm = w.add(m.vertex_normals.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER)
        idx = w.add(m.faces.astype(np.uint32).reshape(-1), "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER)
        link_geom[j] = (pos, nrm, idx)
    meshes, nodes = [], [{"name": "world (Z up)", "rotation": _Z_UP_TO_Y_UP, "children": []}]
    fr = np.asarray(proxies.frames, float)
    times = w.add(((fr - fr[0]) / proxies.rate_hz).astype(np.float32), "SCALAR", _FLOAT, minmax=True)
    samplers, channels = [], []
    for k, tid in enumerate(proxies.track_ids):
        pnode = {"name": f"track {int(tid)}", "children": [], "extras": {"track_id": int(tid)}}
        nodes.append(pnode)
        nodes[0]["children"].append(len(nodes) - 1)
        for j, (pos, nrm, idx) in link_geom.items():
            meshes.append({"name": f"track {int(tid)} {sk.names[j]}", "primitives": [
                {"attributes": {"POSITION": pos, "NORMAL": nrm}, "indices": idx, "material": k}]})
            q = _continuous_quats(proxies.rotations[:, k, j])
            tr = proxies.positions[:, k, j]
            node = {"name": f"track {int(tid)} {sk.names[j]}", "mesh": len(meshes) - 1,
                    "translation": tr[0].tolist(), "rotation": q[0].tolist()}
            nodes.append(node)
            ni = len(nodes) - 1
            pnode["children"].append(ni)
            if T > 1:
                a_t = w.add(tr.astype(np.float32), "VEC3", _FLOAT)
                a_r = w.add(q.astype(np.float32), "VEC4", _FLOAT)
                samplers.append({"input": times, "output": a_t, "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": ni, "path": "translation"}})
                samplers.append({"input": times, "output": a_r, "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": ni, "path": "rotation"}})
    if pitch:
        (gv, gf), (lv, lf) = _pitch_meshes()
        materials.append({"name": "grass", "pbrMetallicRoughness": {
            "baseColorFactor": [0.16, 0.42, 0.18, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
        materials.append({"name": "markings", "pbrMetallicRoughness": {
            "baseColorFactor": [0.95, 0.95, 0.95, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
        for label, (v, f), mat in (("pitch", (gv, gf), len(materials) - 2), ("markings", (lv, lf), len(materials) - 1)):
            pa = w.add(v.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True)
            na = w.add(np.tile(np.float32([0, 0, 1]), (len(v), 1)), "VEC3", _FLOAT, _ARRAY_BUFFER)
            ia = w.add(f.astype(np.uint32).reshape(-1), "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER)
            meshes.append({"name": label, "primitives": [
                {"attributes": {"POSITION": pa, "NORMAL": na}, "indices": ia, "material": mat}]})
            nodes.append({"name": label, "mesh": len(meshes) - 1})
            nodes[0]["children"].append(len(nodes) - 1)
    doc = {
        "asset": {"version": "2.0", "generator": "workbench.render.proxies",
                  "extras": {"track_ids": [int(i) for i in proxies.track_ids], "method": proxies.method,
                             "rate_hz": float(proxies.rate_hz), "n_frames": int(T), "units": "metres"}},
        "scene": 0, "scenes": [{"name": name, "nodes": [0]}], "nodes": nodes, "meshes": meshes,
        "materials": materials, "accessors": w.accessors, "bufferViews": w.views,
        "buffers": [{"byteLength": len(w.blob)}],
    }
    if channels:
        doc["animations"] = [{"name": name, "samplers": samplers, "channels": channels}]
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    blob = bytes(w.blob) + b"\0" * (-len(w.blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    data = (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(blob), b"BIN\0") + blob)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def read_glb(path) -> tuple[dict, bytes]:
    """The JSON document and binary chunk of a GLB file.

    Raises
    ------
    DataError
        Naming the file if it is not a glTF 2.0 binary.
    """
    from workbench.errors import DataError

    data = Path(path).read_bytes()
    if len(data) < 20:
        raise DataError(path, "too short for a GLB file")
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or total != len(data):
        raise DataError(path, f"not a glTF 2.0 binary (magic {magic!r}, version {version}, length {total})")
    n, kind = struct.unpack_from("<I4s", data, 12)
    if kind != b"JSON":
        raise DataError(path, "first chunk is not JSON")
    doc = json.loads(data[20:20 + n])
    blob = b""
    off = 20 + n
    if off < len(data):
        m, kind = struct.unpack_from("<I4s", data, off)
        if kind != b"BIN\0":
            raise DataError(path, "second chunk is not BIN")
        blob = data[off + 8:off + 8 + m]
    return doc, blob


def glb_animation_summary(path) -> dict:
    """What a GLB's animations hold: channels, key counts, duration (for checks and the CLI).

    Returns
    -------
    dict
        ``animations`` (names), ``channels`` (count), ``paths`` (count per target path),
        ``keys`` (distinct key counts), ``duration_s``, ``nodes``, ``meshes``.
    """
    doc, blob = read_glb(path)
    acc = doc.get("accessors", [])
    views = doc.get("bufferViews", [])
    out = {"animations": [], "channels": 0, "paths": {}, "keys": set(), "duration_s": 0.0,
           "nodes": len(doc.get("nodes", [])), "meshes": len(doc.get("meshes", []))}
    for a in doc.get("animations", []):
        out["animations"].append(a.get("name", ""))
        for ch in a["channels"]:
            out["channels"] += 1
            p = ch["target"]["path"]
            out["paths"][p] = out["paths"].get(p, 0) + 1
            s = a["samplers"][ch["sampler"]]
            inp = acc[s["input"]]
            out["keys"].add(int(inp["count"]))
            v = views[inp["bufferView"]]
            t = np.frombuffer(blob, np.float32, inp["count"], v.get("byteOffset", 0) + inp.get("byteOffset", 0))
            out["duration_s"] = max(out["duration_s"], float(t.max()) if len(t) else 0.0)
    out["keys"] = sorted(out["keys"])
    return out
