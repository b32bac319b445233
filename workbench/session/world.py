"""The world frame of an imported recording: one similarity transform into metres, z up.

A calibration's frame can be anything: a checkerboard on the floor (often z into the
floor, millimetres), a surveyed pitch, a motion-capture room. The pipeline's convention
(DESIGN.md section 3) is metres, right-handed, z up, the ground on z = 0. An imported
session stores one similarity from the calibration frame into it::

    X_world = scale * rotation @ X_calibration + translation

and its cameras already transformed (``R' = R rotation^T``, ``t' = scale t - R' translation``;
K and distortion unchanged: a similarity moves no pixel).

What a recording does not say is inferred (:func:`infer_world`), and said:

- **up**: the calibration axis (one of +-x, +-y, +-z) the cameras stand above: the axis
  along which every camera centre lies on the same side of the calibration plane; when
  several do (cameras on one stand), the one closest to the cameras' own image-up
  direction (``-R[1]``, cameras are mounted roughly upright); when none does, that
  direction alone.
- **units**: from the median distance between camera centres: a rig whose cameras are
  more than 500 units apart is millimetres, else metres (a room is 2-10 m across, a
  stadium up to ~250 m: the two ranges do not overlap; centimetres are never inferred).
- **ground**: the calibration plane (the up axis' coordinate 0), unless given.

:func:`capture_volume` finds the ground region that at least ``min_views`` cameras see,
up to a height: the box the visual hull carves (``CVHParams.region``).

Examples
--------
>>> import numpy as np
>>> w = WorldTransform.from_axes(up="-z", units="mm")
>>> w.apply_points(np.array([[1000.0, 0.0, -2000.0]])).round(6).tolist()
[[1.0, 0.0, 2.0]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.capture.camera import CameraSequence
from workbench.errors import DataError

__all__ = ["WorldTransform", "UNITS", "AXES", "infer_world", "capture_volume", "transform_camera",
           "rotation_up_to_z"]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per unit."""

AXES = ("x", "-x", "y", "-y", "z", "-z")

MM_SPACING = 500.0
"""Median camera spacing (calibration units) above which a rig is taken to be in millimetres."""


def _axis_vector(axis: str) -> np.ndarray:
    if axis not in AXES:
        raise ValueError(f"up axis must be one of {', '.join(AXES)}, got {axis!r}")
    v = np.zeros(3)
    v["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    return v


def rotation_up_to_z(axis: str) -> np.ndarray:
    """The proper rotation (3, 3) taking the calibration axis ``axis`` to world +z.

    +z: identity; -z: half a turn about x; +-x, +-y: a cyclic permutation of the axes
    (with a sign so the determinant is +1).
    """
    up = _axis_vector(axis)
    if axis == "z":
        return np.eye(3)
    if axis == "-z":
        return np.diag([1.0, -1.0, -1.0])
    # world x, y, z as rows in calibration coordinates: z = up, x = the next axis cyclically
    i = "xyz".index(axis[-1])
    ex = np.zeros(3)
    ex[(i + 1) % 3] = 1.0
    ey = np.cross(up, ex)
    return np.stack([ex, ey, up])


@dataclass(frozen=True)
class WorldTransform:
    """A similarity from the calibration frame into the world frame (metres, z up, ground z = 0).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        Proper rotation, calibration axes to world axes.
    translation : ndarray, shape (3,)
        Metres, added after rotating and scaling.
    scale : float
        Metres per calibration unit.
    units : str
        'm', 'cm' or 'mm'.
    up : str
        The calibration axis that points up ('z', '-z', 'x', ...).
    ground : float
        The calibration-frame coordinate along the (unsigned) up axis of the floor, in
        calibration units (0: the calibration plane).
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    units: str = "m"
    up: str = "z"
    ground: float = 0.0

    @classmethod
    def from_axes(cls, up: str = "z", units: str = "m", ground: float = 0.0) -> WorldTransform:
        """The transform of a calibration with ``up`` axis, ``units``, and the floor at
        coordinate ``ground`` (calibration units) along the up axis' letter.

        With ``up='-z'`` and ``ground=750`` the floor is the plane z_cal = 750.
        """
        if units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
        rot = rotation_up_to_z(up)
        s = UNITS[units]
        floor = np.zeros(3)
        floor["xyz".index(up[-1])] = ground
        # world z of the floor must be 0: translation = -s rot floor (only its z is non-zero)
        tr = -s * (rot @ floor)
        return cls(rot, tr, s, units, up, float(ground))

    @property
    def is_identity(self) -> bool:
        return bool(np.allclose(self.rotation, np.eye(3)) and np.allclose(self.translation, 0) and self.scale == 1.0)

    def apply_points(self, X: np.ndarray) -> np.ndarray:
        """Calibration-frame points (N, 3) to world metres (N, 3)."""
        return self.scale * np.asarray(X, float) @ self.rotation.T + self.translation

    def apply_camera(self, cam: CameraSequence) -> CameraSequence:
        """The camera (calibration frame) in the world frame: same pixels for the same points."""
        return transform_camera(cam, self.rotation, self.translation, self.scale)

    def inverse_camera(self, cam: CameraSequence) -> CameraSequence:
        """A world-frame camera back in the calibration frame (its units and axes)."""
        rinv = self.rotation.T
        return transform_camera(cam, rinv, -rinv @ self.translation / self.scale, 1.0 / self.scale)

    def as_dict(self) -> dict:
        """JSON for ``session.meta["world"]``."""
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist(),
                "scale": float(self.scale), "units": self.units, "up": self.up, "ground": self.ground,
                "convention": "X_world = scale * rotation @ X_calibration + translation (metres, z up, ground z = 0)"}


def transform_camera(cam: CameraSequence, rotation: np.ndarray, translation: np.ndarray, scale: float) -> CameraSequence:
    """A camera under ``X' = scale * rotation @ X + translation``.

    ``x_cam = R X + t`` becomes (in the new units) ``x_cam' = R rotation^T X' + scale t -
    R rotation^T translation``.

    Parameters
    ----------
    cam : CameraSequence
        K (T, 3, 3), dist (T, 5), R (T, 3, 3), t (T, 3).
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
    scale : float

    Returns
    -------
    CameraSequence
    """
    R2 = np.einsum("tij,kj->tik", cam.R, rotation)
    t2 = scale * cam.t - np.einsum("tij,j->ti", R2, np.asarray(translation, float))
    return CameraSequence(cam.name, cam.kind, cam.K.copy(), cam.dist.copy(), R2, t2, tuple(cam.size),
                          meta=dict(cam.meta))


def _centres(cameras: list[CameraSequence]) -> np.ndarray:
    """Mean optical centre of each camera over its frames (C, 3), calibration frame."""
    return np.stack([(-np.einsum("tji,tj->ti", c.R, c.t)).mean(axis=0) for c in cameras])


def infer_world(cameras: list[CameraSequence], units: str | None = None, up: str | None = None,
                ground: float | None = None) -> tuple[WorldTransform, list[dict]]:
    """The world transform of a rig, inferring what is not given.

    Parameters
    ----------
    cameras : list of CameraSequence
        In the calibration frame.
    units : {'m', 'cm', 'mm'}, optional
    up : str, optional
        One of :data:`AXES`.
    ground : float, optional
        Floor coordinate along the up axis' letter, calibration units (default 0).

    Returns
    -------
    WorldTransform
    inferred : list of dict
        One ``{"what", "value", "why", "warning"}`` per inferred quantity.

    Raises
    ------
    DataError
        When the cameras end up below the floor (a wrong up axis or ground).
    """
    centres = _centres(cameras)
    inferred = []
    if up is None:
        img_up = np.stack([-c.R[:, 1, :].mean(axis=0) for c in cameras]).mean(axis=0)
        g = 0.0 if ground is None else float(ground)
        above = []
        for a in AXES:
            i = "xyz".index(a[-1])
            if np.all((centres[:, i] - g) * _axis_vector(a)[i] > 0):
                above.append(a)
        score = {a: float(img_up @ _axis_vector(a)) for a in AXES}
        pool = above or list(AXES)
        up = max(pool, key=lambda a: score[a])
        why = (f"every camera centre is on the {up} side of the calibration plane"
               + (f" (so are they on {', '.join(x for x in above if x != up)}; {up} is nearest the cameras' "
                  f"image-up direction)" if len(above) > 1 else "")
               if above else f"no axis has every camera on one side; {up} is nearest the cameras' image-up direction")
        inferred.append({"what": "up", "value": up, "why": why, "warning": not above})
    if units is None:
        C = len(centres)
        d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(C, 1)] if C > 1 else \
            np.linalg.norm(centres, axis=1)
        spacing = float(np.median(d))
        units = "mm" if spacing > MM_SPACING else "m"
        metres = spacing * UNITS[units]
        why = (f"median distance between camera centres is {spacing:.4g} calibration units: a rig {metres:.3g} m "
               f"across in {units}" + (f" ({spacing:.3g} m in metres is too large for a rig)" if units == "mm" else
                                       f" ({spacing / 1000:.3g} m if it were mm)"))
        inferred.append({"what": "units", "value": units, "why": why + "; pass --units (m, cm or mm) if not",
                         "warning": True})
    if ground is None:
        ground = 0.0
        inferred.append({"what": "ground", "value": 0.0, "why": f"the calibration plane ({up[-1]} = 0)",
                         "warning": False})
    world = WorldTransform.from_axes(up, units, ground)
    heights = world.apply_points(centres)[:, 2]
    if np.any(heights <= 0):
        c = int(np.argmin(heights))
        raise DataError(cameras[c].meta.get("calibration_file", cameras[c].name),
                        f"camera {cameras[c].name!r} is {heights[c]:.2f} m below the floor with up = {up!r}, "
                        f"ground = {ground:g} {units}; give the up axis (--up) or the ground (--ground)")
    return world, inferred


PERSON_M = 1.8
"""Height of the person whose image size decides whether a camera sees a place, metres."""

MIN_PERSON_FRACTION = 0.02
"""A camera sees a place when a person there is at least this fraction of the image height
tall (22 px at 1080): farther away (the stands behind a pitch, the far end of a corridor) a
body covers too few pixels to carve."""


RIG_REACH_FACTOR = 2.0
RIG_REACH_MIN_M = 10.0
"""An inferred volume reaches at most ``max(RIG_REACH_MIN_M, RIG_REACH_FACTOR x span)`` from a
camera, ``span`` the largest distance between two camera centres: cameras that look across a
room (a studio's ring at 2 m) see its floor continue past the walls to the horizon, which the
calibration cannot know; a real EasyMocap studio rig of six cameras on one wall (span 3.9 m)
inferred a 140 x 160 m volume without it (session 17). A stadium's cameras span 100-200 m."""


def _seen_counts(cameras, xs: np.ndarray, ys: np.ndarray, height: float) -> np.ndarray:
    """Cameras (per frame: any frame) seeing the bottom or top of each vertical column, near
    enough that a person there is :data:`MIN_PERSON_FRACTION` of the image height."""
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    counts = np.zeros(X.shape, np.int32)
    for cam in cameras:
        frames = range(len(cam)) if cam.kind != "static" else [0]
        frames = list(frames)[:: max(1, len(frames) // 8)]
        seen = np.zeros(X.shape, bool)
        for f in frames:
            c = cam.at(f)
            for z in (0.0, height):
                P = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
                uv, depth = c.project(P)
                with np.errstate(divide="ignore", invalid="ignore"):
                    near = c.K[1, 1] * PERSON_M / depth >= MIN_PERSON_FRACTION * c.size[1]
                seen |= (c.in_image(uv, depth) & near).reshape(X.shape)
        counts += seen
    return counts


def capture_volume(cameras: list[CameraSequence], min_views: int = 3, height: float = 2.5,
                   reach: float = 300.0, cells: int = 200) -> tuple[tuple, dict]:
    """The box the hull carves: the ground region at least ``min_views`` cameras see, to ``height``.

    A ground point (x, y) counts for a camera when the bottom (z = 0) or the top (z =
    ``height``) of the column above it projects into the image (any frame of a moving
    camera), near enough that a person there would be at least
    :data:`MIN_PERSON_FRACTION` of the image height. The count is taken on a grid over the
    region the image grid's rays reach (cut where a person would be too small, at most
    ``reach`` metres from a camera, and at most :data:`RIG_REACH_FACTOR` times the rig's span,
    :data:`RIG_REACH_MIN_M` at least), then twice again on finer grids over the cells that
    reached ``min_views``; the box of those cells, one cell wider, is the volume (its edges
    to 1/200 of its size, from a room to a stadium).

    Parameters
    ----------
    cameras : list of CameraSequence
        World frame (metres, z up).
    min_views : int
    height : float
        Metres.
    reach : float
        Metres.
    cells : int
        Grid cells along the longer side per pass.

    Returns
    -------
    region : ((x0, x1), (y0, y1), (z0, z1))
        Metres.
    info : dict
        ``area_m2`` seen by ``min_views`` cameras, ``max_views`` and ``reach_m`` (the distance
        from a camera the volume was looked for in).

    Raises
    ------
    DataError
        When no ground is seen by ``min_views`` cameras.
    """
    centres = np.array([cam.at(0).centre for cam in cameras])
    span = float(np.linalg.norm(centres[:, None] - centres[None], axis=-1).max()) if len(centres) > 1 else 0.0
    reach = min(float(reach), max(RIG_REACH_MIN_M, RIG_REACH_FACTOR * span))
    pts = []
    for cam in cameras:
        c = cam.at(0)
        w, h = c.size
        u, v = np.meshgrid(np.linspace(0, w - 1, 17), np.linspace(0, h - 1, 10))
        uv = np.stack([u.ravel(), v.ravel()], 1)
        rays = c.rays(uv)
        o = c.centre
        # farther than this a person is below MIN_PERSON_FRACTION of the image height
        near = min(reach, c.K[1, 1] * PERSON_M / (MIN_PERSON_FRACTION * h))
        for z in (0.0, height):
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (z - o[2]) / rays[:, 2]
            ok = np.isfinite(s) & (s > 0)
            hit = o + s[ok, None] * rays[ok]
            far = np.linalg.norm(hit[:, :2] - o[:2], axis=1)
            hit = np.concatenate([hit[far <= near], o + (near / np.maximum(far[far > near], 1e-9))[:, None]
                                  * (hit[far > near] - o)])
            pts.append(hit[:, :2])
        pts.append(o[None, :2])
    pts = np.concatenate(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    region = None
    for _ in range(3):
        step = max(float((hi - lo).max()) / cells, 1e-3)
        xs = np.arange(lo[0], hi[0] + step, step)
        ys = np.arange(lo[1], hi[1] + step, step)
        counts = _seen_counts(cameras, xs, ys, height)
        good = counts >= min_views
        if not good.any():
            raise DataError("calibration", f"no ground region is seen by {min_views} cameras (most: "
                                           f"{int(counts.max())}); check the calibrations and the up axis, "
                                           f"or give the volume (--volume X0 X1 Y0 Y1 Z1)")
        ix, iy = np.nonzero(good)
        lo = np.array([xs[ix.min()] - step, ys[iy.min()] - step])
        hi = np.array([xs[ix.max()] + step, ys[iy.max()] + step])
        region = ((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])), (0.0, float(height)))
        info = {"area_m2": round(float(good.sum()) * step * step, 3), "max_views": int(counts.max()),
                "grid_m": round(step, 4), "reach_m": round(reach, 3)}
    return region, info
