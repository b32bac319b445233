"""The conservative visual hull (paper section 3.2; Kilner et al.'s shape-from-silhouette).

A voxel stays when, in every camera whose image holds its projection, the projection lies
within ``tolerance_px`` plus the voxel's projected radius of a foreground pixel; cameras
that do not see it abstain, and at least ``min_views`` cameras must see it (DESIGN.md
section 4). The classic visual hull is the same code with ``tolerance_px = 0`` and no
radius term: the voxel centre must project onto foreground in every camera that sees it.

The test is a lookup: one ``cv2.distanceTransform`` of each inverted matte gives, for
every pixel, the distance (px) to the nearest foreground pixel.

Carving runs coarse to fine over the ground region the cameras look at (by default the
pitch and its run-off, 2.56 m high): a level tests the children of the previous level's
survivors, so the work follows the occupied surface, not the pitch area. Coarse levels
prune conservatively: a coarse voxel survives if any point of it could pass, i.e. its
distance is within the tolerance plus its own projected bounding-sphere radius (plus a
pixel of rounding), and a camera whose image the voxel might straddle counts as seeing
it without vetoing it. Only the finest level applies the exact rule. Lens distortion is
honoured by :meth:`Camera.project`.

Beyond the paper, ``max_rejections`` lets a voxel survive that many vetoes: a camera that
is wrongly framed or motion blurred for a while (as broadcast cameras now and then are)
then no longer cuts players apart; 0 is the paper's rule.

Examples
--------
>>> hull = conservative_visual_hull(cameras, mattes, CVHParams(voxel=0.02, tolerance_px=3))  # doctest: +SKIP
>>> hull.volume()                                                                          # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from workbench.capture.camera import Camera
from workbench.errors import DataError
from workbench.reconstruct.hull import Hull

__all__ = ["CVHParams", "distance_to_foreground", "carve_level", "conservative_visual_hull",
           "classic_visual_hull", "inconsistent_cameras", "DEFAULT_REGION"]

DEFAULT_REGION = ((-57.5, 57.5), (-39.0, 39.0), (0.0, 2.56))
"""x, y, z ranges (m) carved by default: the pitch, its run-off, 2.56 m of height."""

_CHILDREN = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int32)


@dataclass(frozen=True)
class CVHParams:
    """Parameters of the (conservative) visual hull.

    Attributes
    ----------
    voxel : float
        Finest voxel edge, metres (2 cm: MOCAP.md).
    tolerance_px : float
        Distance to foreground a projection may have, pixels (3: calibration and matting
        errors of 1-2 px each). 0 with ``radius=False`` is the classic visual hull.
    min_views : int
        Cameras that must see a voxel.
    radius : bool
        Add the voxel's projected bounding-sphere radius to the tolerance at the finest
        level (the conservative hull); False tests the centre only (classic).
    max_rejections : int
        Seeing cameras allowed to veto a voxel without removing it (0: every camera must
        agree, the paper's rule).
    levels : int
        Coarse-to-fine levels; the coarsest voxel is ``voxel * 2 ** (levels - 1)``.
    region : tuple
        ((x0, x1), (y0, y1), (z0, z1)) carved, metres.
    exclude_cameras : bool
        Leave out, frame by frame, a camera that disagrees with the others
        (:func:`inconsistent_cameras`): a wrongly framed or badly blurred broadcast camera
        would otherwise carve every player away.
    exclude_veto_fraction : float
        A camera is left out when it vetoes more than this fraction of the consensus hull
        it sees.
    """

    voxel: float = 0.02
    tolerance_px: float = 3.0
    min_views: int = 3
    radius: bool = True
    max_rejections: int = 0
    levels: int = 6
    region: tuple = DEFAULT_REGION
    exclude_cameras: bool = True
    exclude_veto_fraction: float = 0.6

    def classic(self) -> "CVHParams":
        """The classic visual hull with the same grid: tolerance 0, centre test."""
        return dataclasses.replace(self, tolerance_px=0.0, radius=False)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def distance_to_foreground(matte: np.ndarray) -> np.ndarray:
    """Distance (px) from every pixel to the nearest foreground pixel; 0 on foreground.

    Parameters
    ----------
    matte : ndarray of bool or uint8, shape (H, W)
        Nonzero = foreground.

    Returns
    -------
    ndarray of float32, shape (H, W)
        ``inf`` everywhere for an empty matte. OpenCV's 5x5 chamfer approximation of the
        Euclidean distance (within 0.4 px of it up to 20 px, half the time of the exact
        transform; the tolerance covers it).
    """
    m = np.asarray(matte)
    if m.ndim != 2:
        raise ValueError(f"a matte must be 2-D (H, W), got shape {m.shape}")
    fg = m != 0
    if not fg.any():
        return np.full(m.shape, np.inf, dtype=np.float32)
    # the 5x5 chamfer mask: within 0.4 px of the exact distance below 20 px, twice as fast
    return cv2.distanceTransform((~fg).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)


def carve_level(cameras: list[Camera], distances: list[np.ndarray], centres: np.ndarray, half_edge: float,
                tolerance_px: float, min_views: int, radius: bool, exact: bool,
                max_rejections: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Which voxels of one level survive, and which surely hold only surviving children.

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray, each (H, W) float32
        :func:`distance_to_foreground` of each camera's matte.
    centres : ndarray, shape (N, 3)
        Voxel centres, world metres.
    half_edge : float
        Half the voxel edge, metres.
    tolerance_px : float
    min_views : int
    radius : bool
        Add the fine voxels' projected radius at the finest level (the conservative rule).
    exact : bool
        The finest level's rule (True) or the conservative pruning of coarser ones.
    max_rejections : int

    Returns
    -------
    keep : ndarray of bool, shape (N,)
    sure : ndarray of bool, shape (N,)
        Coarse levels: voxels whose every point passes in every camera that could see
        them (the distance is 1-Lipschitz: ``D(centre) + r <= tolerance`` bounds it over
        the voxel's projection) and that every such camera sees whole; their descendants
        need no test. Always False at the finest level.
    """
    N = len(centres)
    seen = np.zeros(N, np.int16)
    vetoes = np.zeros(N, np.int16)
    sure = np.full(N, not exact)
    alive = np.arange(N)  # voxels not yet vetoed out: later cameras only test these
    R = half_edge * np.sqrt(3.0)
    for cam, D in zip(cameras, distances):
        if len(alive) == 0:
            break
        uv, z = cam.project(centres[alive])
        H, W = D.shape
        f = max(cam.K[0, 0], cam.K[1, 1])
        if exact:
            inside = cam.in_image(uv, z)
            r_px = f * R / np.maximum(z, 1e-9) if radius else 0.0
            on = inside
        else:
            # a camera may see part of a coarse voxel whose centre is just off the image:
            # it then counts as seeing it but cannot veto it
            front = z > R
            # the bounding sphere's image radius, off axis too: f R / (z - R) bounds it
            r_px = np.where(front, f * R / np.maximum(z - R, 1e-9), np.inf)
            u, v = uv[:, 0], uv[:, 1]
            inside = front & (u >= -0.5 - r_px) & (u < W - 0.5 + r_px) & (v >= -0.5 - r_px) & (v < H - 0.5 + r_px)
            on = inside & (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
            whole = front & (u >= r_px) & (u < W - 1 - r_px) & (v >= r_px) & (v < H - 1 - r_px)
        seen[alive] += inside
        i = np.flatnonzero(on)
        iu = np.clip(np.rint(uv[i, 0]).astype(np.intp), 0, W - 1)
        iv = np.clip(np.rint(uv[i, 1]).astype(np.intp), 0, H - 1)
        d = D[iv, iu]
        r_i = r_px[i] if np.ndim(r_px) else r_px
        # + rounding to the nearest pixel centre, at this level and at the finest (2 x 0.71)
        limit = tolerance_px + r_i + (0.0 if exact else 1.42)
        if not exact:
            # sure in this camera: wholly in the image and every point within tolerance
            ok = np.zeros(len(alive), bool)
            ok[i] = d + r_i + 1.42 <= tolerance_px
            sure[alive] &= (ok & whole) | ~inside
        bad = d > limit
        if not exact:
            # a voxel that sticks out of the image cannot be vetoed: its children outside
            # the image would abstain
            bad &= whole[i]
        veto = alive[i[bad]]
        vetoes[veto] += 1
        if len(veto):
            alive = alive[vetoes[alive] <= max_rejections]
    keep = (seen >= min_views) & (vetoes <= max_rejections)
    return keep, sure & keep & (vetoes == 0)


def _top_level(region, edge: float) -> np.ndarray:
    """Lattice indices (N, 3) of the coarsest level's voxels covering the region."""
    lo = np.floor(np.array([r[0] for r in region]) / edge).astype(int)
    hi = np.ceil(np.array([r[1] for r in region]) / edge).astype(int)
    axes = [np.arange(lo[k], hi[k]) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.int32)


def conservative_visual_hull(cameras: list[Camera], mattes, params: CVHParams = CVHParams(),
                             distances: list[np.ndarray] | None = None, stats: dict | None = None) -> Hull:
    """Carve the (conservative) visual hull of one frame.

    Parameters
    ----------
    cameras : list of Camera
        The calibration of this frame (degraded, for a synthetic session).
    mattes : sequence of ndarray, each (H, W) bool
        One per camera, the camera's image size.
    params : CVHParams
    distances : list of ndarray, optional
        Precomputed :func:`distance_to_foreground` maps (the conservative and the classic
        hull share them).
    stats : dict, optional
        Filled with the number of voxels tested per level.

    Returns
    -------
    Hull
        Occupied voxels at ``params.voxel``; empty when no foreground agrees.

    Raises
    ------
    DataError
        When a matte does not match its camera's image size, or a camera is not finite.
    """
    if len(cameras) != len(mattes):
        raise DataError("cvh", f"{len(cameras)} cameras but {len(mattes)} mattes")
    for cam, m in zip(cameras, mattes):
        if np.asarray(m).shape != (cam.height, cam.width):
            raise DataError("cvh", f"camera {cam.name!r}: matte shape {np.asarray(m).shape} does not match the "
                                   f"image size {cam.width}x{cam.height}")
        cam.validate(f"cvh: camera {cam.name!r}")
    if distances is None:
        distances = [distance_to_foreground(m) for m in mattes]
    excluded = inconsistent_cameras(cameras, distances, params) if params.exclude_cameras else []
    if excluded:
        use = [i for i in range(len(cameras)) if i not in excluded]
        cameras = [cameras[i] for i in use]
        distances = [distances[i] for i in use]
    if stats is not None:
        stats["excluded_cameras"] = excluded
    # the most selective cameras first (longest focal length: the finest pixels), so the
    # voxels they veto are never projected into the others
    order = np.argsort([-max(c.K[0, 0], c.K[1, 1]) for c in cameras], kind="stable")
    cameras = [cameras[i] for i in order]
    distances = [distances[i] for i in order]
    levels = max(1, int(params.levels))
    edge = params.voxel * 2 ** (levels - 1)
    idx = _top_level(params.region, edge)
    accepted = np.zeros((0, 3), np.int32)  # descendants of sure voxels: kept without tests
    tested = []
    for level in range(levels):
        exact = level == levels - 1
        centres = ((idx + 0.5) * edge).astype(np.float32)  # float32: 4 um at 60 m, twice as fast
        tested.append(len(idx))
        keep, sure = carve_level(cameras, distances, centres, edge / 2, params.tolerance_px, params.min_views,
                                 params.radius, exact, params.max_rejections)
        if exact:
            idx = np.concatenate([idx[keep], accepted])
            break
        accepted = np.concatenate([accepted, idx[sure]])
        idx = idx[keep & ~sure]
        idx = (idx[:, None, :] * 2 + _CHILDREN[None]).reshape(-1, 3)
        accepted = (accepted[:, None, :] * 2 + _CHILDREN[None]).reshape(-1, 3)
        edge /= 2
    if stats is not None:
        stats["tested_per_level"] = tested
        stats["kept"] = int(len(idx))
    return Hull(params.voxel, idx)


def inconsistent_cameras(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                         level_voxel: float = 0.08) -> list[int]:
    """Cameras that disagree with the others in this frame (wrongly framed, badly blurred).

    A consensus hull is carved at ``level_voxel`` with one veto allowed (so a single bad
    camera cannot empty it); each camera's share of vetoes over the consensus voxels it
    sees is then measured with the conservative rule. A good camera vetoes only the
    consensus hull's excess (thin limbs it saw eroded, the blur of the others), a camera
    whose matte and calibration disagree vetoes most of it. Cameras above
    ``params.exclude_veto_fraction`` are returned, the worst first, keeping at least
    ``min_views`` cameras.

    Returns
    -------
    list of int
        Indices into ``cameras``.
    """
    if len(cameras) <= params.min_views:
        return []
    levels = max(1, int(round(np.log2(level_voxel / params.voxel))) + 1)
    probe = dataclasses.replace(params, voxel=params.voxel * 2 ** (levels - 1), levels=max(1, params.levels - levels + 1),
                                max_rejections=1, exclude_cameras=False)
    hull = conservative_visual_hull(cameras, [np.zeros((c.height, c.width), bool) for c in cameras], probe,
                                    distances=distances)
    if len(hull) == 0:
        return []
    centres = hull.points()
    half = hull.voxel / 2
    share = []
    for cam, D in zip(cameras, distances):
        uv, z = cam.project(centres)
        seen = cam.in_image(uv, z)
        if seen.sum() < 10:
            share.append(0.0)
            continue
        iu = np.rint(uv[seen, 0]).astype(np.intp)
        iv = np.rint(uv[seen, 1]).astype(np.intp)
        r = max(cam.K[0, 0], cam.K[1, 1]) * half * np.sqrt(3) / z[seen]
        share.append(float((D[iv, iu] > params.tolerance_px + r).mean()))
    order = np.argsort(share)[::-1]
    bad = [int(i) for i in order if share[i] > params.exclude_veto_fraction]
    return bad[:max(0, len(cameras) - params.min_views)]


def classic_visual_hull(cameras: list[Camera], mattes, params: CVHParams = CVHParams(),
                        distances: list[np.ndarray] | None = None) -> Hull:
    """The classic visual hull on the same grid (tolerance 0, centre test): Figure 2, left."""
    return conservative_visual_hull(cameras, mattes, params.classic(), distances)
