"""Geometry the dashboard's panels draw: proxies placed on tracks, projections, hull meshes.

Pure functions on arrays (no session, no screen), so the panels' content is testable.

- :func:`proxy_joints`: a matched library pose placed on a track (its ground position and
  heading), world metres;
- :func:`bones`: the (child, parent) joint pairs of a skeleton, for drawing sticks;
- :func:`project`: world points into a camera, with a visibility mask;
- :func:`voxel_mesh`: a hull component's surface from its lattice voxels (VTK flying
  edges), optionally on a coarser lattice for the overview;
- :func:`overview_camera`: a fixed 3-D viewpoint that frames every track of a sequence;
- :func:`track_colour`: one colour per track identity, the same in every panel and in
  the workbench's other renders.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PALETTE", "track_colour", "proxy_joints", "bones", "project", "voxel_mesh", "overview_camera",
           "side_camera", "rot_z"]

from workbench.render.style import PALETTE  # noqa: E402  (the project's track colours)
from workbench.voxels import lattice_surface  # noqa: E402

SELECTED = (255, 176, 0)
"""The one selection colour of every panel: the selected player's label outline and proxy in
the camera view, its proxy in the 3-D view, its row in the track list (amber, over a black edge)."""


def track_colour(track_id: int) -> tuple[int, int, int]:
    """The colour of a track identity (RGB 0-255), stable under corrections: the same as
    every other render of the workbench (:func:`workbench.render.style.track_colour`)."""
    from workbench.render.style import track_colour as _tc

    return tuple(int(c) for c in _tc(int(track_id)))


def rot_z(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` radians about +Z, (3, 3)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def proxy_joints(joints: np.ndarray, root: np.ndarray, facing: float, position, yaw: float) -> np.ndarray:
    """A library pose placed on a track: root over the track's ground position, facing its heading.

    Parameters
    ----------
    joints : ndarray, shape (J, 3)
        The library state's link origins in its clip's world (metres, Z up).
    root : ndarray, shape (3,)
        The state's root position; its height is kept (the clip's feet stay on the ground).
    facing : float
        The state's facing yaw, radians.
    position : array-like, shape (3,)
        The track's position (centroid), world metres; only x and y are used.
    yaw : float
        The track's heading, radians about +Z from +X.

    Returns
    -------
    ndarray, shape (J, 3)
        World metres.

    Examples
    --------
    >>> j = np.array([[0.0, 0, 1], [0.5, 0, 1]])     # root, and a point ahead of it
    >>> proxy_joints(j, j[0], 0.0, [10, 5, 0.9], np.pi / 2).round(3)
    array([[10. ,  5. ,  1. ],
           [10. ,  5.5,  1. ]])
    """
    from workbench.library.joints import aligned_joints

    rel = aligned_joints(np.asarray(joints, float), np.asarray(root, float), float(facing))
    out = rel @ rot_z(float(yaw)).T
    out += [float(position[0]), float(position[1]), float(root[2])]
    return out


def bones(parents) -> np.ndarray:
    """(K, 2) pairs (joint, parent) of a skeleton's ``parents`` array (-1 for the root)."""
    p = np.asarray(parents, int)
    j = np.flatnonzero(p >= 0)
    return np.stack([j, p[j]], 1) if len(j) else np.zeros((0, 2), int)


def project(camera, X: np.ndarray, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of world points in a camera and whether each is in front and inside the image.

    Returns
    -------
    uv : ndarray, shape (N, 2)
    visible : ndarray of bool, shape (N,)
    """
    X = np.asarray(X, float).reshape(-1, 3)
    if len(X) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    uv, z = camera.project(X)
    return uv, camera.in_image(uv, z, margin=margin)


def voxel_mesh(indices: np.ndarray, voxel: float, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Surface of a set of lattice voxels (centres at ``(i + 0.5) * voxel``), VTK flying edges.

    Parameters
    ----------
    indices : ndarray of int, shape (N, 3)
    voxel : float
        Lattice edge, metres.
    step : int
        Merge ``step``^3 blocks first (a coarser, lighter mesh for the overview).

    Returns
    -------
    points : ndarray of float32, shape (V, 3)
        World metres.
    faces : ndarray of int64, shape (F, 3)
        Triangles.
    """
    return lattice_surface(indices, voxel, step)


def overview_camera(positions: np.ndarray, azimuth_deg: float = -65.0, elevation_deg: float = 35.0,
                    fov_deg: float = 30.0, aspect: float = 1.6):
    """A fixed viewpoint that frames every position of a sequence.

    Parameters
    ----------
    positions : ndarray, shape (..., 3)
        World metres (NaN ignored), e.g. every track centroid of every frame.

    Returns
    -------
    (position, focal_point, view_up) : tuple of 3-tuples
    """
    P = np.asarray(positions, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    if len(P) == 0:
        P = np.zeros((1, 3))
    lo, hi = P.min(0), P.max(0)
    c = 0.5 * (lo + hi)
    c[2] = 0.9
    r = max(2.5, 0.5 * float(np.linalg.norm((hi - lo)[:2])) + 1.5)
    d = r / np.tan(np.deg2rad(fov_deg) / 2) * 0.75
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    eye = c + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return tuple(eye), tuple(c), (0.0, 0.0, 1.0)


def side_camera(centre, yaw: float, distance: float = 5.0, height: float = 1.0):
    """A viewpoint looking at ``centre`` from the player's right side, so that their heading
    ``yaw`` points to the right of the image: where a gait's left / right scissor shows best."""
    c = np.asarray(centre, float)
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    eye = c + distance * right + [0.0, 0.0, 0.3]
    focal = c.copy()
    focal[2] = height
    eye[2] = max(eye[2], height + 0.3)
    return tuple(eye), tuple(focal), (0.0, 0.0, 1.0)
