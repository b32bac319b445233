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
survivors, so the work follows the occupied surface, not the pitch area. It starts two
levels above ``CVHParams.levels``' coarsest, on blocks of 2.56 m (:data:`_PRE_LEVELS`). Coarse levels
prune conservatively: a coarse voxel survives if any point of it could pass, i.e. its
distance is within the tolerance plus its own projected bounding-sphere radius (plus a
pixel of rounding), and a camera whose image the voxel might straddle counts as seeing
it without vetoing it. Only the finest level applies the exact rule. Lens distortion is
honoured by :meth:`Camera.project`.

Beyond the paper, ``max_rejections`` lets a voxel survive that many vetoes: a camera that
is wrongly framed or motion blurred for a while (as broadcast cameras now and then are)
then no longer cuts players apart; 0 is the paper's rule. Two consensus checks handle such
cameras more selectively: a camera that disagrees with the others (with it, the hull no
longer explains their silhouettes: a reframe its calibration has not followed,
:mod:`~workbench.reconstruct.consistency`) is left out for the frame
(:func:`camera_agreement`, on by default; :func:`fault_windows` filters the verdicts over
time), and one that alone cuts
into a region that every other camera keeps gets a wider tolerance in that region
(:func:`region_consensus`, ``CVHParams.consensus``, off by default: see there).

Speed: each voxel carries the cameras still undecided for it. A coarse level decides a
camera for a voxel when the voxel's projected disc misses the image, lies within the
tolerance everywhere or wholly on foreground (a summed-area table of the background,
:func:`background_integral`), or nowhere within it; descendants test only the
undecided cameras, and a voxel every camera has decided is kept whole. The decisions are
bounds (chamfer distances are 1.02-Lipschitz, lens distortion is bounded), so the hull
equals the one that tests every camera at the finest level (tested, and checked against
a dense projection in ``bench/cvh.py``). :func:`project_soa` is
:meth:`Camera.project`'s arithmetic on coordinate arrays.

Examples
--------
>>> hull = conservative_visual_hull(cameras, mattes, CVHParams(voxel=0.02, tolerance_px=3))  # doctest: +SKIP
>>> hull.volume()                                                                          # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

from workbench.capture.camera import Camera
from workbench.errors import DataError
from workbench.reconstruct.hull import Hull

__all__ = ["CVHParams", "distance_to_foreground", "background_integral", "project_soa", "carve_level",
           "conservative_visual_hull", "classic_visual_hull", "inconsistent_cameras", "camera_agreement",
           "fault_windows", "parse_exclusion", "consensus_probe",
           "ConsensusProbe", "region_consensus", "DEFAULT_REGION"]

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
        Coarse-to-fine levels; the coarsest voxel is ``voxel * 2 ** (levels - 1)``, and
        the region is carved on its lattice (the carving starts :data:`_PRE_LEVELS`
        coarser, on blocks of those voxels; the hull is the same).
    region : tuple
        ((x0, x1), (y0, y1), (z0, z1)) carved, metres.
    exclude_cameras : bool
        Leave out, frame by frame, a camera that disagrees with the hull of the others
        (:func:`camera_agreement`): a wrongly framed or badly blurred broadcast camera
        would otherwise carve players away.
    consistency_cameras : int
        Rigs of at most this many cameras in use are checked by silhouette consistency,
        larger ones by the veto share (:func:`camera_agreement` says why; 0: always the
        veto share). 6: the rigs it was measured better on. On the tests' 8-camera scene
        (960 x 540, 4 players, a camera blurred 26 px all through, no framing fault) it
        kept 0.834 of the bodies against 0.706 by leaving the blurred camera out of every
        frame, but the reconstruction took 96 s against 35 s for 6 frames (each probe
        costs about 0.4 s there, and a frame with two cameras in doubt tries up to 37).
    fault_harm : float
        The consistency check's bar (:func:`_consistency_agreement`): a camera is left out
        when its vetoes uncover more than this share of another camera's silhouette
        pixels near the probe that the hull without it covers
        (:mod:`~workbench.reconstruct.consistency`). 0.06: on the keyed mattes of an
        exported 6-camera recording sound cameras measured 95th percentile 0.06 (at
        most 0.12; the temporal filter passes single frames), the 2 wrongly framed ones
        0.10-1.0 (median 0.57). A camera's score there is its harm over this. The check
        first tries the sets without one camera, then two, in order of the harm of those
        left out, and takes the first whose worst harm is under the bar (else the least
        it found): with two of six cameras wrong, the hull of all is cut nearly empty and
        a sound camera's vetoes seem to harm as much as the wrong ones'.
    exclude_veto_fraction : float
        The veto-share check (:func:`_veto_share_agreement`, larger rigs): a camera is
        left out when it vetoes more than this share of the voxels of the others'
        consensus hull that it sees and that no other camera in use vetoes (0.6: a good
        camera vetoes 2-16 % of them in a 29-player frame, trimming what only it can
        see, but up to ~45 % in a sparse 4-player scene whose hull is mostly excess; one
        framed 1-2 degrees off, 40-90 %).
    fault_shift_gain : float
        Both checks: a camera is also left out when shifting its image would lower its
        share of vetoes of the voxels the others agree on by more than this
        (:func:`_alignment_gain`: 0.077-0.083 for a camera framed 1.5 degrees off among
        25 players 0.75 m apart, at most 0.03 for good cameras of a 29-player frame). The
        veto-share check scores every camera by the larger of its two measures over
        their thresholds; the consistency check tests the most harmful camera under its
        bar, and those left out.
    fault_release : float
        Hysteresis of the temporal filter (:func:`fault_windows`): a camera found faulty
        stays out while its (median-filtered) score stays above this (1 starts a fault).
    fault_median_frames : int
        Width of the running median over frames of each camera's share, frames (faults
        last for windows of a second or two; single-frame spikes are ignored).
    fault_min_frames : int
        Shortest fault the temporal filter reports, frames (at most the sequence's
        length): a shorter run of the filtered verdict is dropped. The running median
        passes a camera that scores over 1 on every other frame (on the demo's keyed
        mattes cam05 scores 1.61, 0.11, 1.02, 0.11, 1.04 at frames 47-51, a sound
        camera) for one frame; a wrong framing lasts as long as the calibration lags.
    skip_interior : bool
        Let coarse levels decide a camera for voxels whose grown projected disc is wholly
        foreground in it (:func:`background_integral`), so their descendants skip that
        camera. The hull is the same either way (tested); False only costs time.
    consensus : bool
        Per-region camera consensus (:func:`region_consensus`): in a connected region of
        the consensus hull (a player, or players touching), a camera that alone vetoes a
        good share of the voxels that all other seeing cameras keep is taken to be wrong
        there (a camera rolled by a degree or two cuts into the players far from its
        image centre, yet vetoes too little of the frame to be left out) and its
        tolerance there is widened by how far off it is. Only with
        ``max_rejections == 0``; the hull with the consensus holds the hull without it
        (tested). Off by default: on a 29-player frame with a camera rolled 1.9 deg it
        raises the true volume kept from 0.58 to 0.92 (excess 3.5 -> 5.7 true volumes),
        but on the default session, whose wrongly framed cameras the frame exclusion
        already leaves out, it overrules good tele cameras now and then, keeps 0.9812
        instead of 0.9805 of the true volume for 5 % more excess, and the extra volume
        costs the tracker identity switches (1 -> 11).
    consensus_fraction : float
        Share of a region's voxels one camera must veto alone to be overruled there
        (0.15: a good camera alone trims up to about a fifth of a region's excess, and
        must also be out-vetoed, see ``consensus_dominance``).
    consensus_max_fraction : float
        Above this share the region is left to the camera: a region one camera refutes
        entirely is more likely a ghost of the other cameras' cones than a body.
    consensus_dominance : float
        The camera must veto alone at least this many times as many of the region's
        voxels as any other camera does ("one camera alone", not one of several
        trimming excess).
    consensus_min_views : int
        Other cameras (at least ``min_views``) that must see a voxel, and keep it, for
        its lone veto to count: where few cameras look, the one that refutes a ghost is
        as likely right as wrong.
    consensus_cell : float
        Voxel edge of the consensus hull whose components are the regions, metres (the
        finest voxel times a power of two; 8 cm: touching limbs join their body).
    consensus_min_volume : float
        Smallest region, cubic metres, the consensus considers (a player's consensus
        hull is 0.4-1.2 m^3 at the default tolerance).
    blur : bool
        Find motion-blurred cameras from their mattes and widen their tolerance
        (:func:`~workbench.reconstruct.blur.blurred_cameras`): kept and down-weighted,
        not left out. On the 29-player benchmark frame a camera smeared 18 px cuts a
        distant player's torso away (the worst body keeps 0.51 of itself) unless widened.
    blur_ratio : float
        A camera is blurred when its matte's chord floor, in metres, is at least this
        many times the median of the other cameras' (3: blurred cameras 3.6-7.7, sharp
        ones at most 2.2 on the benchmark frame and the demo).
    blur_min_px : float
        ... and at least this many pixels (5). A smear under 12 px leaves chords under
        8 px and cuts little a 3 px tolerance does not cover, but not in a wide camera
        whose players are 10 px wide: the fault-heavy scene's camera 3, smeared 12 px, has
        a floor of 6-8 px, 4.3-6.4 times the others' in metres (sharp mattes: at most 1.8
        times), and carves distant players' legs away; 5 finds it, 8 (the default until
        session 8) does not (see ``blur_drop_m``). On the 29-player benchmark frame and
        on the demo's keyed mattes 5 finds what 8 finds, the same hull.
    blur_widen : float
        Tolerance added to a blurred camera, pixels per pixel of its chord floor (0.75:
        the floor is about 0.7 of the smear, the lost structures lie within about half
        the smear of what remains).
    blur_max_widen_px : float
        The most a blurred camera's tolerance is widened, pixels.
    blur_drop_m : float
        A blurred camera whose chord floor in metres is at least this (0.26; 0: never) is
        left out of the frame instead of widened. Its smear is then about as long
        as a player is wide, so its matte loses distant players' limbs outright and no
        widening of what is left brings them back: on the fault-heavy scene, camera 3
        (0.26-0.37 m over its window; cameras kept widened: 0.18-0.27 m there, 0.255 m on
        the 29-player frame, 0.235 m in the blurred-camera test) widened 4.5-6 px keeps
        0.955 of the truth at frame 50, left out 0.990. With ``blur_min_px=5,
        blur_drop_m=0.26`` the scene's hull keeps 0.9915 of the truth over its 10
        evaluated frames (worst body 0.90; 0.938 and 0.02 with 8 and 0), with 2 identity
        switches since the tracker drops tracks of ghost volume that clings to a player
        (:func:`~workbench.reconstruct.tracking._clinging`; 20 before).
    """

    voxel: float = 0.02
    tolerance_px: float = 3.0
    min_views: int = 3
    radius: bool = True
    max_rejections: int = 0
    levels: int = 6
    region: tuple = DEFAULT_REGION
    exclude_cameras: bool = True
    consistency_cameras: int = 6
    fault_harm: float = 0.06
    exclude_veto_fraction: float = 0.6
    fault_shift_gain: float = 0.045
    fault_release: float = 0.6
    fault_median_frames: int = 5
    fault_min_frames: int = 3
    skip_interior: bool = True
    consensus: bool = False
    consensus_fraction: float = 0.15
    consensus_max_fraction: float = 0.95
    consensus_dominance: float = 2.0
    consensus_min_views: int = 5
    consensus_cell: float = 0.08
    consensus_min_volume: float = 0.1
    blur: bool = True
    blur_ratio: float = 3.0
    blur_min_px: float = 5.0
    blur_widen: float = 0.75
    blur_max_widen_px: float = 16.0
    blur_drop_m: float = 0.26

    #: field -> the value records made before it imply: :func:`~workbench.records.record_doc` leaves it out then
    RECORDED_WHEN_SET: ClassVar[dict] = {"fault_min_frames": 1}   # 3 changes faults: recorded

    def __post_init__(self):
        from workbench.errors import check_range

        src = "CVHParams"
        check_range(src, "voxel", self.voxel, lo=0, lo_open=True, hi=1.0)
        check_range(src, "tolerance_px", self.tolerance_px, lo=0, hi=1000)
        check_range(src, "min_views", self.min_views, lo=1, integer=True)
        check_range(src, "max_rejections", self.max_rejections, lo=0, integer=True)
        check_range(src, "levels", self.levels, lo=1, hi=12, integer=True)
        check_range(src, "fault_median_frames", self.fault_median_frames, lo=0, integer=True)
        check_range(src, "fault_min_frames", self.fault_min_frames, lo=1, integer=True)
        check_range(src, "fault_harm", self.fault_harm, lo=0, lo_open=True, hi=1)
        check_range(src, "fault_shift_gain", self.fault_shift_gain, lo=0, lo_open=True, hi=1)
        check_range(src, "consistency_cameras", self.consistency_cameras, lo=0, integer=True)
        check_range(src, "exclude_veto_fraction", self.exclude_veto_fraction, lo=0, hi=1)
        for f in ("consensus_fraction", "consensus_max_fraction"):
            check_range(src, f, getattr(self, f), lo=0, hi=1)
        check_range(src, "consensus_dominance", self.consensus_dominance, lo=0, lo_open=True)
        check_range(src, "consensus_min_views", self.consensus_min_views, lo=1, integer=True)
        check_range(src, "consensus_cell", self.consensus_cell, lo=0, lo_open=True)
        check_range(src, "consensus_min_volume", self.consensus_min_volume, lo=0)
        check_range(src, "blur_ratio", self.blur_ratio, lo=0, lo_open=True)
        for f in ("blur_min_px", "blur_widen", "blur_max_widen_px"):
            check_range(src, f, getattr(self, f), lo=0, hi=1000)
        check_range(src, "blur_drop_m", self.blur_drop_m, lo=0, hi=100)
        _check_region(src, self.region)

    def classic(self) -> CVHParams:
        """The classic visual hull with the same grid: tolerance 0, centre test, no consensus, no blur widening."""
        return dataclasses.replace(self, tolerance_px=0.0, radius=False, consensus=False, blur=False)

    def as_dict(self) -> dict:
        """The stage record's document (:func:`~workbench.records.record_doc`)."""
        from workbench.records import record_doc

        return record_doc(self)


def _check_region(src: str, region) -> None:
    from workbench.errors import ParameterError, check_pair

    try:
        axes = list(region)
    except TypeError:
        axes = []
    if len(axes) != 3:
        raise ParameterError(src, "region", f"must be three (low, high) pairs (x, y, z), metres, got {region!r}")
    for name, pair in zip("xyz", axes):
        check_pair(src, f"region.{name}", pair)
        if pair[0] == pair[1]:
            raise ParameterError(src, f"region.{name}", f"is empty: {tuple(pair)!r}")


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
    bg = np.equal(m, 0)            # 1 on background: the transform's distance to the nearest 0
    if bg.all():
        return np.full(m.shape, np.inf, dtype=np.float32)
    # the 5x5 chamfer mask: within 0.4 px of the exact distance below 20 px, twice as fast
    return cv2.distanceTransform(bg.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)


def background_integral(distance: np.ndarray, tolerance_px: float = 0.0) -> np.ndarray:
    """Summed-area table of a camera's pixels beyond the tolerance, for the interior test.

    Parameters
    ----------
    distance : ndarray of float32, shape (H, W)
        :func:`distance_to_foreground` of the matte (0 on foreground).
    tolerance_px : float
        Pixels farther than this from the foreground are counted (0: the background).
        The carving's tolerance, or less: a coarse voxel whose projected disc, grown by
        the rounding allowance, holds none of them projects every descendant within the
        tolerance of the foreground in that camera, so every descendant passes there
        (whatever its radius credit or widening, which only add to the tolerance) and
        that camera need not test them. With the tolerance (not 0) the test also decides
        the voxels along the silhouettes' edges, where the hull's surface is.

    Returns
    -------
    ndarray of int32, shape (H + 1, W + 1)
        ``cv2.integral`` of ``distance > tolerance_px``: the count in any axis-aligned box
        in four lookups.
    """
    return cv2.integral((np.asarray(distance) > tolerance_px).view(np.uint8))


def _magnification(cam: Camera) -> float:
    """Bound (>= 1) on how much the lens distortion enlarges small image discs.

    The largest singular value of the distortion's Jacobian (normalised coordinates) over
    a 33 x 19 grid covering 1.25 times the image's pinhole extent, grown by 1 %: coarse
    levels multiply their projected bounding-sphere radius by it, so pincushion
    distortion cannot make the pruning or the interior skipping drop a voxel the finest
    rule keeps. 1 without distortion or with barrel distortion (which shrinks discs).
    """
    if not np.any(cam.dist):
        return 1.0
    key = (tuple(np.asarray(cam.K, float).ravel()), tuple(np.asarray(cam.dist, float).ravel()), tuple(cam.size))
    return _magnification_cached(key)


@functools.lru_cache(maxsize=256)
def _magnification_cached(key: tuple) -> float:
    """:func:`_magnification` of ``(K, dist, size)`` as tuples (a frame's static cameras repeat)."""
    from workbench.capture.camera import distort_normalised

    K = np.array(key[0]).reshape(3, 3)
    dist = np.array(key[1])
    w, h = key[2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    gx = np.linspace(-0.5 - cx, w - 0.5 - cx, 33) * 1.25 / fx
    gy = np.linspace(-0.5 - cy, h - 0.5 - cy, 19) * 1.25 / fy
    xy = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    e = 1e-6
    dx = (distort_normalised(xy + [e, 0], dist) - distort_normalised(xy - [e, 0], dist)) / (2 * e)
    dy = (distort_normalised(xy + [0, e], dist) - distort_normalised(xy - [0, e], dist)) / (2 * e)
    s = np.linalg.norm(np.stack([dx, dy], axis=2), ord=2, axis=(1, 2))
    return float(max(1.0, s.max() * 1.01))


def project_soa(cam: Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """:meth:`Camera.project` on separate coordinate arrays, fewer temporaries.

    Bit for bit :meth:`Camera.project`'s arithmetic (the same float32 operations in the
    same order; terms with a zero coefficient, which add exactly 0, are skipped), so the
    hull equals the one carved with :meth:`Camera.project` (tested).

    Parameters
    ----------
    cam : Camera
    x, y, z : ndarray of float32, shape (N,)
        World metres.

    Returns
    -------
    u, v, depth : ndarray of float32, shape (N,)
        Pixels and camera z; ``u``, ``v`` are meaningless where ``depth <= 0``.
    """
    R, t = cam.R.tolist(), cam.t.tolist()
    out = []
    for i in range(3):
        a = R[i][0] * x
        a += R[i][1] * y
        a += R[i][2] * z
        a += t[i]
        out.append(a)
    xn, yn, depth = out
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = np.divide(1.0, depth, dtype=depth.dtype)
        if len(depth) and not depth.min() > 1e-12:   # one pass when every point is in front (most calls)
            bad = np.abs(depth) <= 1e-12
            if bad.any():
                inv[bad] = np.float32(1e12) if depth.dtype == np.float32 else 1e12
        xn *= inv
        yn *= inv
        if np.any(cam.dist):
            k1, k2, p1, p2, k3 = (list(map(float, cam.dist)) + [0.0] * 5)[:5]
            r2 = xn * xn
            r2 += yn * yn
            # radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            if k3:
                q = r2 * k3
                q += k2
                q *= r2
            else:
                q = r2 * k2
            q += k1
            q *= r2
            q += 1
            # x_d = x radial + 2 p1 x y + p2 (r2 + 2 x x); y_d = y radial + p1 (r2 + 2 y y) + 2 p2 x y
            xd = xn * q
            yd = yn * q
            if p1 or p2:
                xy1 = (2 * p1) * xn
                xy1 *= yn
                xd += xy1
                s = 2 * xn
                s *= xn
                s += r2
                s *= p2
                xd += s
                s = 2 * yn
                s *= yn
                s += r2
                s *= p1
                yd += s
                xy2 = (2 * p2) * xn
                xy2 *= yn
                yd += xy2
            xn, yn = xd, yd
        K = cam.K.tolist()
        u = K[0][0] * xn
        if K[0][1]:
            u += K[0][1] * yn
        u += K[0][2]
        v = K[1][1] * yn
        v += K[1][2]
    return u, v, depth


# chamfer 5x5 distances exceed the Euclidean by at most ~2 % + 0.2 px along some directions
_LIPSCHITZ = 1.02
_LIPSCHITZ_PX = 0.2
_ROUNDING = 1.42  # rounding to the nearest pixel centre, at this level and at the finest (2 x 0.71)
_CHUNK = 32768  # voxels a camera tests at a time: ~10 float32 temporaries of them stay in the L2 cache


def carve_level(cameras: list[Camera], distances: list[np.ndarray], centres, half_edge: float,
                tolerance_px: float, min_views: int, radius: bool, exact: bool,
                max_rejections: int = 0, pending: np.ndarray | None = None, seen: np.ndarray | None = None,
                vetoes: np.ndarray | None = None, backgrounds: list[np.ndarray] | None = None,
                fine_half_edge: float | None = None, magnification: list[float] | None = None,
                widen: dict | None = None, widen_exact: bool = False, memo: dict | None = None) -> dict:
    """Which voxels of one level survive, and which cameras their descendants still need.

    Each voxel carries, from its parent, the cameras still undecided for it
    (``pending``), the cameras already known to see and pass all of it (counted in
    ``seen``) and the vetoes already known for all of it (``vetoes``); only undecided
    cameras project it.

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray, each (H, W) float32
        :func:`distance_to_foreground` of each camera's matte.
    centres : ndarray (N, 3) or tuple of three ndarray (N,)
        Voxel centres, world metres (float32: the carving's precision).
    half_edge : float
        Half the voxel edge, metres.
    tolerance_px : float
    min_views : int
    radius : bool
        Add the fine voxels' projected radius at the finest level (the conservative rule).
    exact : bool
        The finest level's rule (True) or the conservative pruning of coarser ones.
    max_rejections : int
    pending : ndarray of bool, shape (C, N), optional
        Cameras still undecided per voxel (default: all).
    seen, vetoes : ndarray of int16, shape (N,), optional
        Decided seeing (passing) cameras and decided vetoes inherited (default: 0).
    backgrounds : list of ndarray, optional
        :func:`background_integral` per camera: coarse levels then decide cameras in whose
        image the voxel is wholly foreground.
    fine_half_edge : float, optional
        Half the finest voxel edge (the radius credit of the finest rule when deciding a
        camera at a coarse level; default: no credit).
    magnification : list of float, optional
        :func:`_magnification` per camera (default 1).
    widen : dict, optional
        Camera position -> float32 (N,): pixels added to that camera's tolerance per
        voxel (the consensus, :func:`region_consensus`: 0 outside the regions where it
        is overruled).
    widen_exact : bool
        ``widen`` holds every descendant's own widening (voxels no larger than the
        regions' cells). Otherwise it holds the largest over the voxel's cells: coarse
        vetoes use it, deciding a camera passes everything uses none.
    memo : dict, optional
        Kept across the carves of one frame (:func:`conservative_visual_hull` and its
        probes): a camera's coarse verdicts on the top level (``pending`` None), whose
        lattice every carve of the frame shares, are found once.

    Returns
    -------
    dict
        ``keep`` (bool (N,)); at coarse levels also ``pending`` (bool (C, N): cameras the
        descendants must still test), ``seen`` and ``vetoes`` (int16 (N,): decided ones,
        for the descendants), ``projections`` (voxel-camera projections made). A camera is
        decided for a coarse voxel when its bounding disc misses the image (it sees none
        of the descendants), lies wholly in the image and every point of it is within the
        tolerance (the distance is Lipschitz: ``D(centre) + r`` bounds it over the disc) or
        wholly on foreground (``backgrounds``) (every descendant passes), or lies wholly in
        the image and no point of it is within the tolerance (every descendant is vetoed).
    """
    if isinstance(centres, tuple):
        cx, cy, cz = centres
    else:
        c = np.asarray(centres, np.float32)
        cx, cy, cz = (np.ascontiguousarray(c[:, k]) for k in range(3))
    N = len(cx)
    C = len(cameras)
    seen_now = np.zeros(N, np.int16) if seen is None else seen.copy()  # this level's seeing cameras
    seen_dec = None if exact else seen_now.copy()  # decided seeing (and passing) cameras
    vetoes = np.zeros(N, np.int16) if vetoes is None else vetoes.copy()
    alive = vetoes <= max_rejections
    pend_out = None
    if not exact:
        pend_out = np.ones((C, N), bool) if pending is None else pending.copy()
    R = half_edge * np.sqrt(3.0)
    Rf = (fine_half_edge if fine_half_edge is not None else 0.0) * np.sqrt(3.0)
    mags = [1.0] * C if magnification is None else list(magnification)
    # the top level's lattice is the same in every carve of the frame: each camera's
    # verdicts on all of it are found once (the same as on any part): the projections
    # once for every carve, the verdicts once per radius credit
    tops = [None] * C
    if memo is not None and not exact and pending is None:
        for ci, (cam, D) in enumerate(zip(cameras, distances)):
            if widen and widen.get(ci) is not None:
                continue
            lattice = (id(cam), id(D), N, half_edge, mags[ci],
                       float(cx[0]), float(cy[0]), float(cz[0]), float(cx[-1]), float(cy[-1]), float(cz[-1]))
            key = ("top",) + lattice + (Rf, tolerance_px, backgrounds is not None, radius)
            if key not in memo:
                pkey = ("top-projection",) + lattice
                if pkey not in memo:
                    memo[pkey] = (cam, D, _coarse_projection(cam, D, cx, cy, cz, R, mags[ci]))
                memo[key] = (cam, D, _coarse_camera(cam, D, None if backgrounds is None else backgrounds[ci], cx, cy, cz,
                                                     R, Rf, mags[ci], tolerance_px, None, widen_exact, radius,
                                                     projection=memo[pkey][2]))
            tops[ci] = memo[key][2]
    # a voxel whose inherited seeing cameras are min_views already is kept or not by its
    # vetoes alone: its count need not grow
    need = seen_now < min_views

    def carve_range(lo: int, hi: int) -> int:
        """Carve voxels lo..hi-1 (views of the level's arrays); the projections made."""
        sl = slice(lo, hi)
        x, y, zc = cx[sl], cy[sl], cz[sl]
        al, vt, sn, nd = alive[sl], vetoes[sl], seen_now[sl], need[sl]
        if 2 * np.count_nonzero(nd) > len(nd):   # most still need counting (coarse levels): count all
            nd = None
        sd = None if exact else seen_dec[sl]
        po = None if exact else pend_out[:, sl]
        n_proj = 0
        for ci, (cam, D) in enumerate(zip(cameras, distances)):
            sel = al if pending is None else al & pending[ci, sl]
            i_all = np.flatnonzero(sel)
            if len(i_all) == 0:
                continue
            n_proj += len(i_all)
            H, W = D.shape
            f = max(cam.K[0, 0], cam.K[1, 1])
            Dflat = D.reshape(-1)
            flat_f32 = H * W < 2 ** 24   # row * W + column exact in float32
            wid = widen.get(ci) if widen else None
            if wid is not None:
                wid = wid[sl]
            top = None if tops[ci] is None else [m[sl] for m in tops[ci]]
            vetoed = []
            # in chunks that stay in the cache: every step is elementwise over the voxels, and
            # a camera's verdicts do not depend on one another, so the verdicts are the same
            for s0 in range(0, len(i_all), _CHUNK):
                i = i_all[s0:s0 + _CHUNK]
                if exact:
                    u, v, z = project_soa(cam, np.take(x, i), np.take(y, i), np.take(zc, i))
                    inside = (z > 0) & (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
                    _count_seen(sn, nd, i, inside)
                    if inside.all():
                        ik = i
                    else:
                        k = np.flatnonzero(inside)
                        ik = i[k]
                        u, v, z = u[k], v[k], z[k]
                    if flat_f32:
                        ru = np.rint(u)
                        rv = np.rint(v)
                        rv *= W
                        rv += ru
                        d = Dflat[rv.astype(np.intp)]
                    else:
                        iu = np.rint(u).astype(np.intp)
                        iv = np.rint(v).astype(np.intp)
                        iv *= W
                        iv += iu
                        d = Dflat[iv]
                    if radius:
                        limit = f * R / z
                        limit += tolerance_px
                    else:
                        limit = tolerance_px
                    if wid is not None:
                        limit = limit + wid[ik]
                    vetoed.append(ik[d > limit])
                else:
                    if top is not None:
                        inside, abstain, bad, sure = (m[i] for m in top)
                    else:
                        inside, abstain, bad, sure = _coarse_camera(
                            cam, D, None if backgrounds is None else backgrounds[ci], np.take(x, i), np.take(y, i),
                            np.take(zc, i), R, Rf, mags[ci], tolerance_px, None if wid is None else wid[i], widen_exact,
                            radius)
                    _count_seen(sn, nd, i, inside)
                    # seen by no descendant: decided (abstains)
                    po[ci, i[abstain]] = False
                    # every descendant is vetoed
                    veto = i[bad]
                    po[ci, veto] = False
                    sd[veto] += 1  # a vetoing camera sees every descendant too
                    vetoed.append(veto)
                    # every descendant passes
                    ks = i[sure]
                    po[ci, ks] = False
                    sd[ks] += 1
            veto = np.concatenate(vetoed) if len(vetoed) > 1 else vetoed[0]
            if len(veto):
                vt[veto] += 1
                al[veto] = vt[veto] <= max_rejections
        return n_proj

    # each voxel's verdicts depend on it alone: disjoint ranges of voxels carve side by
    # side (the same arrays as one range), on as many threads as OpenCV may use
    threads = min(_carve_threads(), max(1, N // _MIN_RANGE))
    if threads > 1:
        from concurrent.futures import ThreadPoolExecutor

        bounds = np.linspace(0, N, threads + 1).astype(int)
        with ThreadPoolExecutor(threads) as pool:
            n_proj = sum(pool.map(carve_range, bounds[:-1], bounds[1:]))
    else:
        n_proj = carve_range(0, N)
    keep = (seen_now >= min_views) & (vetoes <= max_rejections)
    out = {"keep": keep, "projections": n_proj}
    if not exact:
        out.update(pending=pend_out, seen=seen_dec, vetoes=vetoes)
    return out


_MIN_RANGE = 65536  # voxels: a level with fewer than twice as many carves on one thread


def _carve_threads() -> int:
    """Threads a level may carve on: OpenCV's thread count (1 in a pool's worker, :mod:`workbench.threads`)."""
    return max(1, int(cv2.getNumThreads()))


def _count_seen(seen: np.ndarray, need: np.ndarray | None, i: np.ndarray, inside: np.ndarray) -> None:
    """``seen[i] += inside`` where ``need[i]`` (voxels not yet seen by min_views cameras; None: all), in place."""
    if need is None:
        seen[i] += inside
        return
    nd = need[i]
    if nd.all():
        seen[i] += inside
    elif nd.any():
        j = np.flatnonzero(nd)
        seen[i[j]] += inside[j]


def _coarse_projection(cam: Camera, D: np.ndarray, x, y, z, R: float, mag: float) -> tuple:
    """The part of :func:`_coarse_camera` that does not depend on the tolerance or the radius credit.

    Parameters
    ----------
    cam, D, x, y, z, R, mag
        As :func:`_coarse_camera`.

    Returns
    -------
    tuple
        ``inside``, ``abstain`` (bool (M,)), ``k`` (intp (K,): the voxels wholly in the
        image), their rounded pixel ``iu``, ``iv`` (intp (K,)), bounding radius ``rk``
        (float32 (K,), pixels), depth ``zk`` (float32 (K,), metres) and distance ``d``
        (float32 (K,), pixels).
    """
    zw = z
    u, v, z = project_soa(cam, x, y, zw)
    H, W = D.shape
    f = max(cam.K[0, 0], cam.K[1, 1])
    # a camera may see part of a coarse voxel whose centre is just off the image:
    # it then counts as seeing it but cannot veto it
    front = z > R
    # the bounding sphere's image radius, off axis too: f R |c| / (z (z - R)) bounds it,
    # |c| the centre's distance from the camera ((c + e)_xy / (z + e_z) - c_xy / z is
    # (z e_xy - e_z c_xy) / (z (z + e_z)), whose numerator is at most |c| R for |e| <= R;
    # f R / (z - R) holds on the axis only, 1 / cos of the angle off it too small)
    o = cam.centre.tolist()
    dist = (x - o[0]) ** 2
    dist += (y - o[1]) ** 2
    dist += (zw - o[2]) ** 2
    np.sqrt(dist, out=dist)
    r_px = np.where(front, (mag * f * R) * dist / (z * np.maximum(z - R, 1e-9)), np.inf)
    inside = front & (u >= -0.5 - r_px) & (u < W - 0.5 + r_px) & (v >= -0.5 - r_px) & (v < H - 0.5 + r_px)
    # ... and so may a camera whose depth plane cuts the bounding sphere (no disc bounds
    # its image there): a block of the top levels is metres wide
    inside |= ~front & (z > -R)
    abstain = front & ~inside
    whole = front & (u >= r_px) & (u < W - 1 - r_px) & (v >= r_px) & (v < H - 1 - r_px)
    # only voxels wholly in the image can be decided by their pixels: a voxel that
    # sticks out of the image cannot be vetoed (its children outside would abstain)
    k = np.flatnonzero(whole)
    iu = np.rint(u[k]).astype(np.intp)
    iv = np.rint(v[k]).astype(np.intp)
    d = D.reshape(-1)[iv * W + iu]
    return inside, abstain, k, iu, iv, r_px[k], z[k], d


def _coarse_camera(cam: Camera, D: np.ndarray, S: np.ndarray | None, x, y, z, R: float, Rf: float, mag: float,
                   tolerance_px: float, wid, widen_exact: bool, radius: bool, projection: tuple | None = None) -> tuple:
    """One camera's verdicts on coarse voxels (the coarse rule of :func:`carve_level`).

    Parameters
    ----------
    cam : Camera
    D : ndarray (H, W) float32
        Its distance map.
    S : ndarray (H + 1, W + 1) or None
        Its :func:`background_integral`.
    x, y, z : ndarray (M,) float32
        Voxel centres, world metres.
    R, Rf : float
        Bounding-sphere radius of these voxels and of the finest ones, metres.
    mag : float
        :func:`_magnification`.
    tolerance_px : float
    wid : ndarray (M,) float32 or None
        Widening of the tolerance per voxel (the consensus).
    widen_exact, radius : bool
        As :func:`carve_level`.

    Returns
    -------
    inside, abstain, veto, sure : ndarray (M,) bool
        Seen (by part of the voxel, at least); seen by no descendant; every descendant
        vetoed; every descendant passes.
    """
    inside, abstain, k, iu, iv, rk, zk, d = (_coarse_projection(cam, D, x, y, z, R, mag) if projection is None
                                              else projection)
    H, W = D.shape
    f = max(cam.K[0, 0], cam.K[1, 1])
    M = len(inside)
    # every descendant is vetoed: no point of the disc is within the tolerance
    tol_k = tolerance_px if wid is None else tolerance_px + wid[k]
    veto = np.zeros(M, bool)
    veto[k[d > tol_k + _LIPSCHITZ * (rk + _ROUNDING) + _LIPSCHITZ_PX]] = True
    # every descendant passes: within the tolerance everywhere ...
    credit = (f * Rf) / (zk + R) if (radius and Rf > 0) else 0.0
    tol_sure = tol_k if widen_exact else tolerance_px
    sure_k = d + _LIPSCHITZ * (rk + _ROUNDING) + _LIPSCHITZ_PX <= tol_sure + credit
    if S is not None:
        # ... or wholly within the tolerance of the foreground (the box around the grown
        # disc holds no pixel beyond it: S counts those beyond ``tolerance_px`` or less)
        m = np.flatnonzero(~sure_k & (d <= tolerance_px))
        if len(m):
            SW = W + 1
            g = np.ceil(rk[m] + _ROUNDING).astype(np.intp)
            top = np.clip(iv[m] - g, 0, H)
            bot = np.clip(iv[m] + g + 1, 0, H)
            lef = np.clip(iu[m] - g, 0, W)
            rig = np.clip(iu[m] + g + 1, 0, W)
            Sf = S.reshape(-1)
            n_bg = Sf[bot * SW + rig] - Sf[top * SW + rig] - Sf[bot * SW + lef] + Sf[top * SW + lef]
            sure_k[m[n_bg == 0]] = True
    sure = np.zeros(M, bool)
    sure[k[sure_k]] = True
    return inside, abstain, veto, sure


_PRE_LEVELS = 2
"""Levels carved above the coarsest of ``CVHParams.levels``, on blocks of 2 x 2 x 2 and 4 x 4 x 4
of its voxels: a pitch is mostly empty, and a block is vetoed in one test where its 64
voxels took 64 (at 6 levels, 1472 blocks of 2.56 m instead of 87840 voxels of 0.64 m on
the default region). The hull is the same (the coarse rules hold for any cube); only the
voxels on the region's lattice (:func:`_lattice_box`) are carved below."""


def _lattice_box(region, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """The region's lattice at ``edge``: lattice indices ``lo`` (inclusive) and ``hi`` (exclusive), int (3,) each."""
    lo = np.floor(np.array([r[0] for r in region]) / edge).astype(int)
    hi = np.ceil(np.array([r[1] for r in region]) / edge).astype(int)
    return lo, hi


def _top_level(region, edge: float) -> np.ndarray:
    """Lattice indices (N, 3) of the voxels of edge ``edge`` covering the region (:func:`_lattice_box`)."""
    lo, hi = _lattice_box(region, edge)
    axes = [np.arange(lo[k], hi[k]) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.int32)


def _children(idx: np.ndarray) -> np.ndarray:
    """The 8 children (N * 8, 3) of voxels ``idx`` (N, 3), one lattice finer, in :data:`_CHILDREN` order.

    ``(idx[:, None, :] * 2 + _CHILDREN[None]).reshape(-1, 3)``, as one add of rows of 24
    (a broadcast whose inner dimension is 3 is twice as slow).
    """
    idx = np.asarray(idx, np.int32)
    return (np.tile(idx * 2, (1, 8)) + _CHILDREN.reshape(-1)).reshape(-1, 3)


def _repeat8(a: np.ndarray) -> np.ndarray:
    """``np.repeat(a, 8, axis=1)`` of a bool (C, N) array, four times as fast.

    Each byte times 0x0101010101010101 is eight copies of it (any byte order).
    """
    a = np.ascontiguousarray(a, bool)
    x = a.view(np.uint8).astype(np.uint64)
    x *= np.uint64(0x0101010101010101)
    return x.view(np.uint8).reshape(a.shape[0], -1).view(bool)


def _child_centres(parents: np.ndarray, edge: float) -> tuple:
    """``_centres(_children(parents), edge)`` without the children's indices.

    A child's coordinate along an axis is ``2 p + 0.5`` or ``2 p + 1.5`` lattice steps
    (``p`` its parent's index), so each parent gives two values an axis, the same float32
    numbers :func:`_centres` computes, spread over its 8 children in :data:`_CHILDREN`
    order (x the slowest, z the fastest).
    """
    m = len(parents)
    out = []
    for k in range(3):
        col = parents[:, k].astype(np.float64) * 2
        lo = ((col + 0.5) * edge).astype(np.float32)
        hi = ((col + 1.5) * edge).astype(np.float32)
        c = np.empty((m, 2, 2, 2), np.float32)
        sel = [slice(None)] * 4
        for half, val in ((0, lo), (1, hi)):
            sel[1 + k] = half
            c[tuple(sel)] = val[:, None, None]
        out.append(c.reshape(-1))
    return tuple(out)


def _centres(idx: np.ndarray, edge: float) -> tuple:
    """Voxel centres as three contiguous float32 arrays (4 um at 60 m, twice as fast as float64)."""
    return tuple(((idx[:, k] + 0.5) * edge).astype(np.float32) for k in range(3))


def _prepare(cameras: list[Camera], mattes, params: CVHParams, distances=None, backgrounds=None) -> tuple:
    """Each camera's distance map, chord floor and interior table, the cameras side by side.

    The three are per image and independent of the other cameras, and OpenCV and numpy
    release the GIL on whole images, so up to :func:`_carve_threads` threads compute
    them (one in a worker process of a pool, whose libraries run on one thread:
    :mod:`workbench.threads`; the results are the same either way).

    Parameters
    ----------
    cameras : list of Camera
    mattes : sequence of ndarray, each (H, W) bool
    params : CVHParams
        ``blur`` (chord floors wanted), ``skip_interior`` and ``tolerance_px`` (the tables).
    distances, backgrounds : list of ndarray, optional
        Given ones are kept, not computed.

    Returns
    -------
    distances : list of ndarray (H, W) float32
        :func:`distance_to_foreground` per camera.
    floors : list of dict or None, or None
        :func:`~workbench.reconstruct.blur.chord_floor` per camera (None without ``blur``).
    backgrounds : list of ndarray or None
        :func:`background_integral` per camera (None without ``skip_interior``).
    """
    from workbench.reconstruct.blur import chord_floor

    need_d = distances is None
    need_s = backgrounds is None and params.skip_interior

    def one(c: int) -> tuple:
        D = distance_to_foreground(mattes[c]) if need_d else distances[c]
        fl = chord_floor(mattes[c], cameras[c]) if params.blur else None
        S = background_integral(D, params.tolerance_px) if need_s else None
        return D, fl, S

    n = len(cameras)
    threads = min(n, _carve_threads())
    if threads > 1 and (need_d or need_s or params.blur):
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(threads) as pool:
            out = list(pool.map(one, range(n)))
    else:
        out = [one(c) for c in range(n)]
    distances = [o[0] for o in out]
    floors = [o[1] for o in out] if params.blur else None
    if need_s:
        backgrounds = [o[2] for o in out]
    return distances, floors, backgrounds


def conservative_visual_hull(cameras: list[Camera], mattes, params: CVHParams = CVHParams(),
                             distances: list[np.ndarray] | None = None, stats: dict | None = None,
                             backgrounds: list[np.ndarray] | None = None, exclude=(),
                             detect: bool | None = None, memo: dict | None = None) -> Hull:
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
        Filled with the number of voxels tested per level (``tested_per_level``, the
        :data:`_PRE_LEVELS` first), the voxel-camera projections per level
        (``projections_per_level``), the cameras left
        out (``excluded_cameras``: given and detected; ``detected_cameras``: found by
        :func:`camera_agreement`), each camera's disagreement share (``camera_scores``,
        None where not measured), the voxels kept and what the consensus overruled
        (``consensus``: :func:`region_consensus`'s summary; None when it is off) and
        the motion-blurred cameras kept with a wider tolerance (``blurred_cameras``:
        :func:`~workbench.reconstruct.blur.blurred_cameras`, camera index -> widening).
    backgrounds : list of ndarray, optional
        Precomputed :func:`background_integral` tables (computed from ``distances``
        otherwise).
    exclude : sequence of int
        Cameras left out whatever they show (the analyst's exclusions, or the temporal
        filter's decisions, :func:`fault_windows`).
    detect : bool, optional
        Look for further cameras to leave out (:func:`camera_agreement`); default
        ``params.exclude_cameras``.
    memo : dict, optional
        Shared by the carves of this frame (the camera check's probes and the hull):
        what they have in common is found once (:func:`carve_level`). Only for the
        same cameras, distance maps and region.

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
    distances, floors, backgrounds = _prepare(cameras, mattes, params, distances, backgrounds)
    blurred = {}
    if params.blur:
        from workbench.reconstruct.blur import blurred_cameras, widened_distances

        blurred = blurred_cameras(cameras, mattes, params, floors=floors)
        if blurred:
            distances = widened_distances(distances, blurred)
            if backgrounds is not None:
                backgrounds = [background_integral(distances[i], params.tolerance_px) if i in blurred else b
                               for i, b in enumerate(backgrounds)]
    if stats is not None:
        stats["blurred_cameras"] = blurred
    if memo is None:
        memo = {}
    n_cameras = len(cameras)
    consensus = bool(params.consensus) and params.max_rejections == 0
    probe = None
    excluded = sorted({int(i) for i in exclude})
    if any(not 0 <= i < n_cameras for i in excluded):
        raise DataError("cvh", f"exclude: camera indices {excluded} outside 0..{n_cameras - 1}")
    scores = [float("nan")] * n_cameras
    if (params.exclude_cameras if detect is None else detect) and n_cameras - len(excluded) > params.min_views:
        found, scores, probe = camera_agreement(cameras, distances, params, backgrounds=backgrounds, exclude=excluded,
                                                memo=memo)
        excluded = sorted(set(excluded) | set(found))
        if stats is not None:
            stats["detected_cameras"] = found
    # a blurred camera whose smear is as wide as a player (params.blur_drop_m) is left out
    for c in sorted(c for c, b in blurred.items() if b["left_out"]):
        if c in excluded:                           # left out already, for another reason
            blurred[c]["left_out"] = False
        elif n_cameras - len(excluded) - 1 >= params.min_views:
            excluded = sorted(excluded + [c])
        else:
            blurred[c]["left_out"] = False
    use = [i for i in range(n_cameras) if i not in excluded]
    if probe is not None and len(probe.seen) != len(use):
        probe = None
    # the consensus: cameras overruled, region by region, on the cameras in use
    flags, cinfo, cell_edge = [], None, params.consensus_cell
    if consensus and len(use) > params.min_views:
        if probe is None or not np.isclose(probe.voxel, params.consensus_cell):
            sub = [cameras[i] for i in use]
            probe = consensus_probe(sub, [distances[i] for i in use], params, level_voxel=params.consensus_cell,
                                    backgrounds=None if backgrounds is None else [backgrounds[i] for i in use],
                                    memo=memo)
        ids = use
        flags, cinfo = region_consensus(probe, params)
        cell_edge = probe.voxel
        flags = [(ids[c], cells, delta) for c, cells, delta in flags]
        for o in cinfo["overruled"]:
            o["camera"] = ids[o["camera"]]
    elif consensus:
        cinfo = {"regions": 0, "overruled": []}
    if stats is not None:
        stats["excluded_cameras"] = excluded
        stats["camera_scores"] = [None if not np.isfinite(x) else round(float(x), 4) for x in scores]
        stats["consensus"] = cinfo
    # the most selective cameras first (longest focal length: the finest pixels), so the
    # voxels they veto are never projected into the others
    order = sorted(use, key=lambda i: -max(cameras[i].K[0, 0], cameras[i].K[1, 1]))
    cameras = [cameras[i] for i in order]
    distances = [distances[i] for i in order]
    backgrounds = [backgrounds[i] for i in order] if (backgrounds is not None and params.skip_interior) else None
    flags = {order.index(c): (cells, delta) for c, cells, delta in flags}
    mags = [_magnification(c) for c in cameras]
    levels = max(1, int(params.levels))
    # the region's lattice is that of the coarsest of params.levels; the carving starts
    # _PRE_LEVELS coarser still, on blocks of its voxels, and keeps of their children
    # those on the region's lattice
    pre = _PRE_LEVELS if levels >= 2 else 0
    box_lo, box_hi = _lattice_box(params.region, params.voxel * 2 ** (levels - 1))
    levels += pre
    edge = params.voxel * 2 ** (levels - 1)
    idx = _top_level(params.region, edge)
    accepted = np.zeros((0, 3), np.int32)  # descendants of decided voxels: kept without tests
    tested, projections = [], []
    pending = seen = vetoes = widen = None
    parents = None  # the finest level's voxels as the children of these (idx is then None)
    for level in range(levels):
        exact = level == levels - 1
        tested.append(len(idx) if parents is None else 8 * len(parents))
        # the consensus: overruled cameras' tolerance widened in their regions; looked up
        # down to the regions' cell, then handed down to the children
        fine = edge <= cell_edge * (1 + 1e-9)
        if flags and widen is None:
            if parents is not None:
                idx, parents = _children(parents), None
            looked = {ci: _widening(idx, edge, cells, delta, cell_edge) for ci, (cells, delta) in flags.items()}
            if fine:
                widen = looked
        centres = _centres(idx, edge) if parents is None else _child_centres(parents, edge)
        r = carve_level(cameras, distances, centres, edge / 2, params.tolerance_px, params.min_views,
                        params.radius, exact, params.max_rejections, pending=pending, seen=seen, vetoes=vetoes,
                        backgrounds=backgrounds, fine_half_edge=params.voxel / 2, magnification=mags,
                        widen=widen if widen is not None else (looked if flags else None), widen_exact=fine,
                        memo=memo)
        del centres
        projections.append(r["projections"])
        keep = r["keep"]
        if exact:
            if parents is not None:   # the kept children only, a column at a time
                j = np.flatnonzero(keep)
                p_of, c_of = j >> 3, j & 7
                idx = np.empty((len(j), 3), np.int32)
                for k in range(3):
                    idx[:, k] = (np.ascontiguousarray(parents[:, k]) * 2)[p_of] + _CHILDREN[:, k][c_of]
            else:
                idx = idx[keep]
            idx = np.concatenate([idx, accepted])
            break
        done = keep & ~r["pending"].any(axis=0)  # every camera decided: all descendants kept
        go = keep & ~done
        accepted = np.concatenate([accepted, idx[done]])
        if level == levels - 2:
            parents, idx = idx[go], None
        else:
            idx = _children(idx[go])
        pending = _repeat8(r["pending"][:, go])
        seen = np.repeat(r["seen"][go], 8)
        vetoes = np.repeat(r["vetoes"][go], 8)
        if widen is not None:
            widen = {ci: np.repeat(w[go], 8) for ci, w in widen.items()}
        accepted = _children(accepted)
        if level == pre - 1:   # the next level is the region's lattice: the blocks' children outside it go
            inb = np.all((idx >= box_lo) & (idx < box_hi), axis=1)
            idx, pending, seen, vetoes = idx[inb], pending[:, inb], seen[inb], vetoes[inb]
            if widen is not None:
                widen = {ci: w[inb] for ci, w in widen.items()}
            accepted = accepted[np.all((accepted >= box_lo) & (accepted < box_hi), axis=1)]
        edge /= 2
    if stats is not None:
        stats["tested_per_level"] = tested
        stats["projections_per_level"] = projections
        stats["kept"] = int(len(idx))
    return Hull(params.voxel, idx)


def _cell_keys(idx: np.ndarray) -> np.ndarray:
    idx = np.asarray(idx, np.int64)
    return ((idx[:, 0] + 2 ** 20) << 42) | ((idx[:, 1] + 2 ** 20) << 21) | (idx[:, 2] + 2 ** 20)


def _cell_indices(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_cell_keys`: (N, 3) int64 lattice indices."""
    keys = np.asarray(keys, np.int64)
    m = (1 << 21) - 1
    return np.stack([(keys >> 42) & m, (keys >> 21) & m, keys & m], axis=1) - 2 ** 20


def _widening(idx: np.ndarray, edge: float, cells: np.ndarray, delta: np.ndarray, cell_edge: float) -> np.ndarray:
    """Per voxel (lattice ``edge``), the widening (px) of the cells (lattice ``cell_edge``) it overlaps.

    The largest over the cells a voxel covers when voxels are larger than cells; 0 where
    it overlaps none. Both edges are the finest voxel times powers of two, so one
    lattice nests in the other.

    Returns
    -------
    ndarray of float32, shape (N,)
    """
    out = np.zeros(len(idx), np.float32)
    if len(idx) == 0 or len(cells) == 0:
        return out
    ratio = cell_edge / edge
    if ratio >= 1:  # a voxel lies in one cell
        keys = _cell_keys(np.floor_divide(idx, int(round(ratio))))
        ck, cd = _cell_keys(cells), np.asarray(delta, np.float32)
    else:  # a voxel covers g^3 cells: the largest of theirs
        ck, inv = np.unique(_cell_keys(np.floor_divide(cells, int(round(1 / ratio)))), return_inverse=True)
        cd = np.zeros(len(ck), np.float32)
        np.maximum.at(cd, inv.reshape(-1), np.asarray(delta, np.float32))
        keys = _cell_keys(idx)
    o = np.argsort(ck)
    ck, cd = ck[o], cd[o]
    pos = np.clip(np.searchsorted(ck, keys), 0, len(ck) - 1)
    hit = ck[pos] == keys
    out[hit] = cd[pos[hit]]
    return out


@dataclass
class ConsensusProbe:
    """A frame's consensus hull at a coarse voxel and every camera's verdict on it.

    Attributes
    ----------
    voxel : float
        Edge, metres.
    indices : ndarray of int32, shape (M, 3)
        Lattice indices of the consensus voxels (one veto forgiven), in the order of
        :func:`_cell_keys` (x, then y, then z).
    seen, veto : ndarray of bool, shape (C, M)
        Per camera: whether the voxel centre projects into its image, and whether it
        vetoes the voxel (the conservative rule at this voxel).
    distance : ndarray of float32, shape (C, M)
        The camera's distance to foreground (px) at the voxel centre; NaN where unseen.
    """

    voxel: float
    indices: np.ndarray
    seen: np.ndarray
    veto: np.ndarray
    distance: np.ndarray


def consensus_probe(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                    level_voxel: float = 0.08, backgrounds: list[np.ndarray] | None = None,
                    verdicts=None, memo: dict | None = None) -> ConsensusProbe:
    """Carve the consensus hull at ``level_voxel`` (one veto forgiven) and ask every camera.

    A single bad camera cannot empty the consensus hull; :func:`inconsistent_cameras`
    (the whole frame) and :func:`region_consensus` (region by region) read each camera's
    vetoes over it.

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray
        :func:`distance_to_foreground` per camera.
    params : CVHParams
        Tolerance, ``min_views``, region and finest voxel; the probe's levels are the
        coarsest ones of ``params``.
    level_voxel : float
        Probe voxel edge, metres: the finest voxel times a power of two.
    backgrounds : list of ndarray, optional
    verdicts : callable, optional
        ``verdicts(indices)`` -> the cameras' (distance, seen, veto) on those probe voxels
        (:func:`_camera_vetoes`; a :class:`_VerdictCache` of earlier probes of the
        frame); default: :func:`_camera_vetoes`.
    memo : dict, optional
        The frame's carving memo (:func:`conservative_visual_hull`).

    Returns
    -------
    ConsensusProbe
    """
    levels = max(1, int(round(np.log2(level_voxel / params.voxel))) + 1)
    probe = dataclasses.replace(params, voxel=params.voxel * 2 ** (levels - 1), levels=max(1, params.levels - levels + 1),
                                max_rejections=1, exclude_cameras=False, consensus=False, blur=False)
    hull = conservative_visual_hull(cameras, [np.zeros((c.height, c.width), bool) for c in cameras], probe,
                                    distances=distances, backgrounds=backgrounds, memo=memo)
    # in lattice order: the carving's order follows which coarse voxels it decided whole,
    # and the camera check (which reads the verdicts by voxel) must not depend on that
    hull.indices = hull.indices[np.argsort(_cell_keys(hull.indices), kind="stable")]
    if verdicts is None:
        dist, seen, veto = _camera_vetoes(cameras, distances, hull.points(), hull.voxel, params.tolerance_px)
    else:
        dist, seen, veto = verdicts(hull.indices)
    return ConsensusProbe(hull.voxel, hull.indices, seen, veto, dist)


class _VerdictCache:
    """Every camera's :func:`_camera_vetoes` verdict on probe voxels, each voxel computed once.

    :func:`camera_agreement` carves the probe again each time it leaves a camera out;
    the new probe holds mostly the old one's voxels, and a camera's verdict on a voxel
    depends on the two alone. So each voxel's verdicts, of every camera of the frame
    (those left out are still scored), are computed the first time it appears and
    looked up after: the same arrays as computing them afresh (tested).

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray
        :func:`distance_to_foreground` per camera.
    voxel : float
        The probe voxel edge, metres.
    tolerance_px : float
    """

    def __init__(self, cameras, distances, voxel: float, tolerance_px: float):
        self.cameras, self.distances = cameras, distances
        self.voxel, self.tolerance_px = voxel, tolerance_px
        C = len(cameras)
        self.keys = np.zeros(0, np.int64)
        self.dist = np.zeros((C, 0), np.float32)
        self.seen = np.zeros((C, 0), bool)
        self.veto = np.zeros((C, 0), bool)

    def get(self, indices: np.ndarray, rows=None) -> tuple:
        """(distance, seen, veto) of cameras ``rows`` (default all; (len(rows), M) each) on voxels ``indices`` (M, 3)."""
        keys = _cell_keys(indices)
        pos = np.searchsorted(self.keys, keys)
        hit = pos < len(self.keys)
        hit[hit] = self.keys[pos[hit]] == keys[hit]
        if not hit.all():
            new, first = np.unique(keys[~hit], return_index=True)
            idx_new = np.asarray(indices)[np.flatnonzero(~hit)[first]]
            d, sn, v = _camera_vetoes(self.cameras, self.distances, Hull(self.voxel, idx_new).points(),
                                      self.voxel, self.tolerance_px)
            allk = np.concatenate([self.keys, new])
            o = np.argsort(allk, kind="stable")
            self.keys = allk[o]
            self.dist = np.concatenate([self.dist, d], axis=1)[:, o]
            self.seen = np.concatenate([self.seen, sn], axis=1)[:, o]
            self.veto = np.concatenate([self.veto, v], axis=1)[:, o]
            pos = np.searchsorted(self.keys, keys)
        r = slice(None) if rows is None else np.asarray(rows, np.intp)
        return self.dist[r][:, pos], self.seen[r][:, pos], self.veto[r][:, pos]


def _camera_vetoes(cameras, distances, centres: np.ndarray, voxel: float, tolerance_px: float):
    """Each camera's verdict on voxel centres: the CVH test of :func:`conservative_visual_hull`.

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray
        :func:`distance_to_foreground` per camera, pixels.
    centres : (M, 3) ndarray
        Voxel centres, metres.
    voxel : float
        Voxel edge, metres (its projected radius widens the tolerance).
    tolerance_px : float

    Returns
    -------
    dist : (C, M) float32 ndarray
        Distance to the nearest foreground pixel (NaN where the camera does not see it).
    seen, veto : (C, M) bool ndarray
        Whether the camera sees the voxel, and whether it would carve it away.
    """
    C, M = len(cameras), len(centres)
    seen = np.zeros((C, M), bool)
    veto = np.zeros((C, M), bool)
    dist = np.full((C, M), np.nan, np.float32)
    if M == 0:
        return dist, seen, veto
    half = voxel / 2
    X = np.asarray(centres)
    X = X if X.dtype == np.float32 else X.astype(np.float64, copy=False)
    cols = [np.ascontiguousarray(X[:, k]) for k in range(3)]
    for c, (cam, D) in enumerate(zip(cameras, distances)):
        H, W = D.shape
        f = max(cam.K[0, 0], cam.K[1, 1]) * half * np.sqrt(3)
        for s0 in range(0, M, _CHUNK):
            sl = slice(s0, s0 + _CHUNK)
            # Camera.project and Camera.in_image, on coordinate arrays, a chunk at a time
            u, v, z = project_soa(cam, cols[0][sl], cols[1][sl], cols[2][sl])
            s = (z > 0) & (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
            k = np.flatnonzero(s)
            d = D.reshape(-1)[np.rint(v[k]).astype(np.intp) * W + np.rint(u[k]).astype(np.intp)]
            seen[c, sl] = s
            k += s0
            dist[c, k] = d
            veto[c, k] = d > tolerance_px + f / z[k - s0]
    return dist, seen, veto


def region_consensus(probe: ConsensusProbe, params: CVHParams = CVHParams()) -> tuple[list, dict]:
    """Per-region camera consensus: which cameras to overrule, where, and by how much.

    The regions are the 26-connected components of the consensus hull (a player, or
    players touching). In a region of at least ``params.consensus_min_volume`` cubic
    metres, a camera that alone vetoes more than ``params.consensus_fraction`` (and at
    most ``params.consensus_max_fraction``) of the region's voxels, where at least
    ``min_views`` other cameras see and keep those voxels, disagrees with every other
    camera there about a good part of it: it is taken to be wrong in that region (a
    camera rolled by a degree or two is right near its image centre and cuts the
    players far from it apart). Its tolerance there is widened by how far off it is: the
    90th percentile, over the voxels it alone vetoes, of their distance to its
    foreground beyond the tolerance, plus a pixel. A good camera alone vetoes only a
    slice of excess the others cannot see, a smaller share; a region one camera
    refutes entirely is more likely a ghost of the other cameras' cones (players
    crossing in their views) than a body, and is left to that camera.

    Parameters
    ----------
    probe : ConsensusProbe
        :func:`consensus_probe` of the frame (its voxel is the cell of the regions).
    params : CVHParams

    Returns
    -------
    flags : list of (int, ndarray, ndarray)
        (camera, cells, widening): the probe-lattice cells (K, 3) where that camera is
        overruled (its regions grown by one cell) and the pixels (K,) added to its
        tolerance there.
    info : dict
        ``regions`` (count) and ``overruled`` (one ``{"camera", "region_m3",
        "vetoed_alone_m3", "share", "widen_px"}`` per overruled camera and region).
    """
    from workbench.reconstruct.mesh import label_voxels

    info = {"regions": 0, "overruled": []}
    M = len(probe.indices)
    if M == 0:
        return [], info
    nveto = probe.veto.sum(axis=0)
    others = probe.seen.sum(axis=0) - 1
    alone = probe.veto & ((nveto == 1) & (others >= max(params.min_views, params.consensus_min_views)))[None]
    lab, n = label_voxels(probe.indices, 26)
    size = np.bincount(lab, minlength=n)
    v3 = probe.voxel ** 3
    info["regions"] = int(n)
    flags = []
    ind = np.asarray(probe.indices, np.int64)
    order = np.argsort(lab, kind="stable")
    starts = np.searchsorted(lab[order], np.arange(n + 1))
    counts = np.stack([np.bincount(lab[a], minlength=n) for a in alone])  # (C, n)
    for c in range(len(probe.veto)):
        cnt = counts[c]
        share = cnt / np.maximum(size, 1)
        rival = np.delete(counts, c, axis=0).max(axis=0) if len(counts) > 1 else np.zeros(n, np.int64)
        hit = np.flatnonzero((share > params.consensus_fraction) & (share <= params.consensus_max_fraction)
                             & (cnt >= params.consensus_dominance * rival) & (size * v3 >= params.consensus_min_volume))
        if len(hit) == 0:
            continue
        keys, deltas = [], []
        for h in hit:
            members = order[starts[h]:starts[h + 1]]
            off = probe.distance[c, members[alone[c, members]]] - params.tolerance_px
            delta = float(np.percentile(off, 90)) + 1.0
            keys.append(_cell_keys(_grow_cells(ind[members])))
            deltas.append(np.full(len(keys[-1]), delta, np.float32))
            info["overruled"].append({"camera": int(c), "region_m3": round(float(size[h] * v3), 4),
                                      "vetoed_alone_m3": round(float(cnt[h] * v3), 4),
                                      "share": round(float(share[h]), 3), "widen_px": round(delta, 2)})
        keys, deltas = np.concatenate(keys), np.concatenate(deltas)
        uk, inv = np.unique(keys, return_inverse=True)
        ud = np.zeros(len(uk), np.float32)
        np.maximum.at(ud, inv.reshape(-1), deltas)
        flags.append((c, _cell_indices(uk), ud))
    return flags, info


def _grow_cells(cells: np.ndarray) -> np.ndarray:
    """Cells (N, 3) and their 26 neighbours, unique (separable: three 1-D growths)."""
    out = np.asarray(cells, np.int64)
    for axis in range(3):
        step = np.zeros(3, np.int64)
        step[axis] = 1
        out = _cell_indices(np.unique(_cell_keys(np.concatenate([out - step, out, out + step]))))
    return out


def _alignment_gain(cam: Camera, D: np.ndarray, centres: np.ndarray, voxel: float, params: CVHParams,
                    reach_px: float = 48.0, max_points: int = 1500, unshifted_only: bool = False) -> float:
    """How much a camera's vetoes of the others' agreed hull drop when its image is shifted.

    The voxels (centres (N, 3), edge ``voxel``) are looked up in the camera's distance
    map ``D`` shifted by every offset of a grid (``reach_px`` each way, 6 px steps,
    then 1 px steps around the best): a camera whose calibration is right vetoes fewest
    of them unshifted; one framed a degree or two off vetoes far fewer once shifted
    back (in a crowd its shifted silhouettes overlap other players, so its share alone
    can stay small: 0.08 among 25 players 0.75 m apart). At most ``max_points`` voxels
    (a fixed random subset).

    Returns
    -------
    float
        share(0) - min over shifts of share(shift), a fraction of the voxels, counted
        only when the shift removes most of the vetoes (the best share at most
        ``_SHIFT_RESIDUAL`` of the unshifted one: a good camera trimming the excess of a
        sparse scene trades some vetoes for others); NaN with fewer than 10 voxels.
        With ``unshifted_only``, share(0) itself: a bound on the gain, found with one
        lookup of the voxels instead of 370.
    """
    if len(centres) < 10:
        return float("nan")
    if len(centres) > max_points:
        centres = centres[np.sort(np.random.default_rng(0).choice(len(centres), max_points, replace=False))]
    uv, z = cam.project(centres)
    lim = _float32_below(params.tolerance_px + max(cam.K[0, 0], cam.K[1, 1]) * voxel / 2 * np.sqrt(3)
                         / np.maximum(z, 1e-9))
    H, W = D.shape

    iu0 = uv[:, 0]
    iv0 = uv[:, 1]
    n_pts = len(iu0)

    def shares(dxs, dys):
        """The veto share at every shift (dx, dy) of the grid ``dxs`` x ``dys``, shape (X, Y).

        1 where the shift puts the voxels mostly off the image (no evidence). One gather of
        (X, Y, M) lookups: the shifts are in whole pixels, so shifting the rounded
        projection is shifting the projection and rounding.
        """
        iu = np.rint(iu0[None, :] + dxs[:, None]).astype(np.intp)          # (X, M)
        iv = np.rint(iv0[None, :] + dys[:, None]).astype(np.intp)          # (Y, M)
        oku = (iu >= 0) & (iu < W)
        okv = (iv >= 0) & (iv < H)
        Df = D.reshape(-1)
        # the voxels inside the image at every shift need no bounds tests (most of them)
        a = oku.all(axis=0) & okv.all(axis=0)
        flat = (iv[:, a] * W)[None, :, :] + iu[:, a][:, None, :]                        # (X, Y, Ma)
        # counts as int32 sums of the comparisons (count_nonzero along an axis sums intp)
        nveto = np.add.reduce(Df[flat] > lim[a], axis=2, dtype=np.int32)
        n = np.full(nveto.shape, int(a.sum()))
        b = ~a
        if b.any():
            iub, ivb = iu[:, b], iv[:, b]
            flat = np.clip(ivb, 0, H - 1)[None, :, :] * W + np.clip(iub, 0, W - 1)[:, None, :]
            ok = oku[:, b][:, None, :] & okv[:, b][None, :, :]
            nveto += np.add.reduce((Df[flat] > lim[b]) & ok, axis=2, dtype=np.int32)
            n += np.add.reduce(ok, axis=2, dtype=np.int32)
        out = nveto / np.maximum(n, 1)
        out[n < 0.8 * n_pts] = 1.0
        return out

    s0 = float(shares(np.zeros(1), np.zeros(1))[0, 0])
    if unshifted_only:
        return s0
    steps = np.arange(-reach_px, reach_px + 1, 6.0)
    grid = shares(steps, steps)
    k = int(np.argmin(grid))              # the first least in scan order (dx-major), as a scan finds it
    best, arg = s0, (0.0, 0.0)
    if grid.flat[k] < best:
        best, arg = float(grid.flat[k]), (float(steps[k // len(steps)]), float(steps[k % len(steps)]))
    fine = np.arange(-4, 5)
    best = min(best, float(shares(fine + arg[0], fine + arg[1]).min()))
    return s0 - best if best <= _SHIFT_RESIDUAL * s0 else 0.0


_SHIFT_RESIDUAL = 0.35


def _float32_below(x: np.ndarray) -> np.ndarray:
    """The largest float32 at most each float64 of ``x``: ``d > x`` and ``d > _float32_below(x)`` agree for float32 ``d``.

    So float32 distances are compared with float64 limits without casting the distances
    to float64 (a float32 above the rounded-down limit is above the limit itself).
    """
    x = np.asarray(x, np.float64)
    out = x.astype(np.float32)
    up = out.astype(np.float64) > x
    out[up] = np.nextafter(out[up], np.float32(-np.inf))
    return out


def _scores(cameras, distances, probe: ConsensusProbe, params: CVHParams, use: list[int],
            cache: _VerdictCache | None = None, worst_only: bool = False) -> np.ndarray:
    """Each camera's disagreement with the hull of the cameras in use, 1 = the threshold.

    ``max(share / exclude_veto_fraction, gain / fault_shift_gain)``: the share of the
    voxels the others agree on (seen, and vetoed by no other camera in use) that it
    vetoes, and how much shifting its image would lower that share
    (:func:`_alignment_gain`). Cameras not in use are judged on the voxels every camera
    in use keeps. NaN where a camera sees fewer than 10 such voxels. ``cache``: the
    frame's :class:`_VerdictCache`, for the cameras not in use.

    ``worst_only``: when the worst camera in use scores above 1, only it is sure to
    be scored (and any camera that might score as much; the others may be NaN): the
    shift search, most of the time, is run on the cameras in use in the order of a
    bound on their score (the share unshifted bounds the gain) until none left can
    beat the worst found. The worst camera (the first of equals) and its score are
    those of the full scoring; when it is not above 1 every camera is scored.
    """
    from workbench.reconstruct.hull import Hull as _Hull

    C = len(cameras)
    out = np.full(C, np.nan)
    if len(probe.indices) == 0:
        return out
    centres = _Hull(probe.voxel, probe.indices).points()
    nveto = probe.veto.sum(axis=0)
    out_cams = [i for i in range(C) if i not in use]
    todo = []
    if out_cams and cache is not None:
        _, seen_o, veto_o = cache.get(probe.indices, out_cams)
    elif out_cams:
        _, seen_o, veto_o = _verdicts([cameras[i] for i in out_cams], [distances[i] for i in out_cams], probe, params)
    for c in range(C):
        if c in use:
            j = use.index(c)
            conf = probe.seen[j] & (nveto - probe.veto[j] == 0)
            vetoed = probe.veto[j, conf]
        else:
            j = out_cams.index(c)
            conf = seen_o[j] & (nveto == 0)
            vetoed = veto_o[j, conf]
        if conf.sum() < 10:
            continue
        todo.append((c, float(vetoed.mean()), conf))

    def score(c, share, conf):
        gain = _alignment_gain(cameras[c], distances[c], centres[conf], probe.voxel, params)
        return max(share / params.exclude_veto_fraction, (gain if np.isfinite(gain) else 0.0) / params.fault_shift_gain)

    if worst_only:
        useset = set(use)
        bound = {c: max(share / params.exclude_veto_fraction,
                        _alignment_gain(cameras[c], distances[c], centres[conf], probe.voxel, params,
                                        unshifted_only=True) / params.fault_shift_gain)
                 for c, share, conf in todo if c in useset}
        best = -np.inf
        for c, share, conf in sorted((x for x in todo if x[0] in useset), key=lambda x: -bound[x[0]]):
            if bound[c] < best:
                break
            out[c] = score(c, share, conf)
            best = max(best, out[c])
        if best > 1.0:
            return out
    for c, share, conf in todo:
        if np.isnan(out[c]):
            out[c] = score(c, share, conf)
    return out


def _veto_share_agreement(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                          level_voxel: float = 0.08, backgrounds: list[np.ndarray] | None = None,
                          exclude=(), memo: dict | None = None) -> tuple[list[int], np.ndarray, ConsensusProbe | None]:
    """The camera check of a rig of more than ``params.consistency_cameras`` cameras: the veto share of the others' hull.

    The consensus hull of the cameras in use is carved at ``level_voxel`` with one veto
    forgiven (:func:`consensus_probe`). A camera's *share* is the fraction of the probe
    voxels it sees, and that no other camera in use vetoes, which it vetoes: those
    voxels are the others' hull where the others agree, so a good camera vetoes only
    the excess that it alone can see (2-16 % in a 29-player frame), while a camera
    whose calibration is a degree or two off (a reframe the calibration has not
    followed) cuts the players it sees apart (40-90 %), even when, in a crowd, its
    shifted silhouettes still overlap other players (the test against the whole
    consensus hull that this replaces caught only the worst of three such cameras).
    In a crowd, a wrongly framed camera's shifted silhouettes still overlap other
    players, so its share can stay small; then shifting its image lowers the share a
    lot (:func:`_alignment_gain`), which a good camera's does not. The worst camera
    whose score (:func:`_scores`) is above 1 is left out and the hull of
    the others is carved again, until none is above it or only ``min_views`` cameras
    are left: with several faulty cameras at once, each is judged against a hull its
    fellows no longer cut.

    Parameters and returns as :func:`camera_agreement`; ``scores`` here are each camera's
    score against the final hull of the others (:func:`_scores`: 1 at the thresholds; NaN
    where it sees too few voxels of it).
    """
    C = len(cameras)
    use = [i for i in range(C) if i not in set(exclude)]
    if backgrounds is None and params.skip_interior and len(use) > params.min_views:
        backgrounds = [background_integral(D, params.tolerance_px) for D in distances]  # once, not a probe
    found: list[int] = []
    shares = np.full(C, np.nan)
    probe = None
    cache = None
    while len(use) > params.min_views:
        sub_b = None if backgrounds is None else [backgrounds[i] for i in use]
        if cache is None:
            levels = max(1, int(round(np.log2(level_voxel / params.voxel))) + 1)
            cache = _VerdictCache(cameras, distances, params.voxel * 2 ** (levels - 1), params.tolerance_px)
        probe = consensus_probe([cameras[i] for i in use], [distances[i] for i in use], params, level_voxel, sub_b,
                                verdicts=functools.partial(cache.get, rows=list(use)), memo=memo)
        if len(probe.indices) == 0:
            shares = np.full(C, np.nan)
            break
        # a camera left out here leaves another round: only the worst need be scored
        shares = _scores(cameras, distances, probe, params, use, cache, worst_only=len(use) - 1 > params.min_views)
        s = np.where(np.isfinite(shares[use]), shares[use], -1.0)
        worst = int(np.argmax(s))
        if s[worst] <= 1.0:
            break
        found.append(use.pop(worst))
        probe = None
    return found, shares, probe


def _verdicts(cameras, distances, probe: ConsensusProbe, params: CVHParams):
    """Distance, seen and veto of further cameras on a probe's voxels ((C, M) each)."""
    from workbench.reconstruct.hull import Hull as _Hull

    centres = _Hull(probe.voxel, probe.indices).points()
    return _camera_vetoes(cameras, distances, centres, probe.voxel, params.tolerance_px)


def camera_agreement(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                     level_voxel: float = 0.08, backgrounds: list[np.ndarray] | None = None,
                     exclude=(), memo: dict | None = None) -> tuple[list[int], np.ndarray, ConsensusProbe | None]:
    """The cameras that disagree with the others in this frame, left out one at a time; each camera's score.

    A rig of at most ``params.consistency_cameras`` cameras in use is judged by silhouette
    consistency (:func:`_consistency_agreement`), a larger one by the veto share of the
    others' hull and the shift test (:func:`_veto_share_agreement`). The veto share needs
    the others' hull to be tight, which takes many cameras: on an exported 6-camera
    recording with 2 cameras framed off all through it left sound cameras out (precision
    0.56, the hull kept 0.48 of the bodies), and it found the pair in 24 of 30 cases on
    the tests' 6-camera rig; the consistency check found them (P/R 1.0, the hull 0.965,
    as with the two left out by hand; 30 of 30). On the 12-camera, 29-player fault-heavy
    scene the consistency check falsely left out a sound camera in 3 windows (precision
    0.75 against 1.0; 14 identity switches against 2) and was slower (7.7 s a frame
    against 1.3 s, the box shared with a test run): large rigs keep the veto share.

    Parameters
    ----------
    cameras, distances, params, level_voxel, backgrounds
        As :func:`consensus_probe`.
    exclude : sequence of int
        Cameras already left out (by the analyst): never in the hull, still scored.
    memo : dict, optional
        The frame's carving memo (:func:`conservative_visual_hull`).

    Returns
    -------
    excluded : list of int
        The cameras found to disagree, in the order they were left out (``exclude`` not
        repeated).
    scores : ndarray of float, shape (C,)
        Each camera's score (1 at the bar; the two checks' own measures); NaN where not
        measured.
    probe : ConsensusProbe or None
        The final probe, of the cameras in use (in index order); None when none was
        carved.
    """
    n_use = len(cameras) - len(set(exclude))
    check = _consistency_agreement if n_use <= params.consistency_cameras else _veto_share_agreement
    return check(cameras, distances, params, level_voxel, backgrounds, exclude, memo)


def _consistency_agreement(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                           level_voxel: float = 0.08, backgrounds: list[np.ndarray] | None = None,
                           exclude=(), memo: dict | None = None) -> tuple[list[int], np.ndarray, ConsensusProbe | None]:
    """The camera check of a small rig: the cameras whose vetoes leave the others' silhouettes unexplained.

    The consensus hull of the cameras in use is carved at ``level_voxel`` with one veto
    forgiven (:func:`consensus_probe`); its voxels no camera in use vetoes are the hull
    of those cameras at that voxel. Each camera's *harm*
    (:func:`~workbench.reconstruct.consistency.camera_harm`) is how much of another
    camera's silhouettes its vetoes uncover. Of the cameras in use whose harm is above
    ``params.fault_harm``, the one that harms a second camera most is left out (a sound
    camera facing a wrongly framed one shows harm too, to the wrong one's silhouettes
    alone). In a crowd a wrongly framed camera's shifted silhouettes overlap other
    players, and its harm can stay under the bar (0.049 for a camera framed 1.5 degrees
    off among 25 players 0.75 m apart, sound cameras at most 0.005): so the most harmful
    camera under the bar is also tested for a shift (:func:`_alignment_gain`: how much
    shifting its image lowers its share of vetoes of the voxels the others agree on; over
    ``params.fault_shift_gain`` it is left out). The probe is carved again
    without it, and so on until none is above the bar or only ``min_views`` cameras are
    left. With two cameras wrongly framed at once the hull of all is cut nearly empty and
    every camera seems to harm, so when the first probe shows harm the sets without one
    camera, then two, are tried first (``CVHParams.fault_harm``).

    Parameters and returns as :func:`camera_agreement`; ``scores`` here: each camera's
    harm to the cameras in use at the end, over ``params.fault_harm`` (1 at the bar; a
    camera left out: the harm of putting it back), or for the one tested for a shift,
    its gain over ``params.fault_shift_gain`` if larger; NaN where not measured (no
    probe, or too few pixels near it).
    """
    import itertools

    from workbench.reconstruct.consistency import SilhouetteCoverage, camera_harm

    C = len(cameras)
    use = [i for i in range(C) if i not in set(exclude)]
    if backgrounds is None and params.skip_interior and len(use) > params.min_views:
        backgrounds = [background_integral(D, params.tolerance_px) for D in distances]  # once, not a probe
    levels = max(1, int(round(np.log2(level_voxel / params.voxel))) + 1)
    cache = _VerdictCache(cameras, distances, params.voxel * 2 ** (levels - 1), params.tolerance_px)

    def judge(use: list[int]) -> dict | None:
        """The probe of the cameras ``use`` and every camera's harm to them (None: an empty probe)."""
        sub_b = None if backgrounds is None else [backgrounds[i] for i in use]
        probe = consensus_probe([cameras[i] for i in use], [distances[i] for i in use], params, level_voxel, sub_b,
                                verdicts=functools.partial(cache.get, rows=list(use)), memo=memo)
        if len(probe.indices) == 0:
            return None
        _, seen, veto = cache.get(probe.indices)                # every camera's, those left out too
        centres = Hull(probe.voxel, probe.indices).points()
        cover = SilhouetteCoverage(cameras, distances, centres, probe.voxel, seen)
        harm, second = camera_harm(cover, probe.veto, probe.seen, use, veto, params.min_views)
        worst = np.nanmax(harm[use]) if np.isfinite(harm[use]).any() else 0.0
        return {"use": list(use), "probe": probe, "seen": seen, "centres": centres, "harm": harm, "second": second,
                "worst": float(worst)}

    def shift_score(state: dict, x: int) -> float:
        """Camera x's shift gain (:func:`_alignment_gain`) over the bar, on the voxels the others in use agree on."""
        probe, use = state["probe"], state["use"]
        others = probe.veto.sum(axis=0)
        if x in use:
            agreed = probe.seen[use.index(x)] & (others - probe.veto[use.index(x)] == 0)
        else:
            agreed = state["seen"][x] & (others == 0)
        gain = _alignment_gain(cameras[x], distances[x], state["centres"][agreed], probe.voxel, params)
        return gain / params.fault_shift_gain if np.isfinite(gain) else np.nan

    found: list[int] = []
    state = judge(use) if len(use) >= params.min_views else None
    if state is not None and state["worst"] > params.fault_harm:
        # a small rig: the sets without one camera, then two, until one agrees
        # (more than min_views cameras each: with min_views, no voxel can lose a veto and stay)
        # in order of the harm of those left out (the first that agrees is taken: the search
        # mostly stops early)
        pool, start = list(use), state
        h0 = np.nan_to_num(start["harm"], nan=0.0)
        for k in range(1, min(2, len(pool) - params.min_views - 1) + 1):
            for out in sorted(itertools.combinations(pool, k), key=lambda o: -sum(h0[c] for c in o)):
                t = judge([c for c in pool if c not in out])
                if t is not None and t["worst"] < state["worst"]:
                    use, state = t["use"], t
                if state["worst"] <= params.fault_harm:
                    break
            if state["worst"] <= params.fault_harm:
                break
        if state is not start:
            found += sorted((c for c in pool if c not in use), key=lambda c: -state["harm"][c])
    while state is not None:
        harm, second = state["harm"], state["second"]
        scores = harm / params.fault_harm
        over = [c for c in use if scores[c] > 1.0]
        if not over:
            # the most harmful camera under the bar: is what it vetoes of the others' hull a shift?
            below = [c for c in use if np.isfinite(harm[c]) and harm[c] > 0]
            if below:
                x = max(below, key=lambda c: harm[c])
                scores[x] = np.fmax(scores[x], shift_score(state, x))
                over = [x] if scores[x] > 1.0 else []
        if not over or len(use) == params.min_views:
            # the cameras left out under the bar: is what they veto of the hull a shift?
            for x in (c for c in range(C) if c not in use and not scores[c] > 1.0):
                scores[x] = np.fmax(scores[x], shift_score(state, x))
            return found, scores, state["probe"]
        # of the cameras over the bar, the one that harms a second camera most (then the first)
        worst = max(over, key=lambda c: (second[c], harm[c]))
        found.append(worst)
        use = [c for c in use if c != worst]
        state = judge(use)
    return found, np.full(C, np.nan), None


def inconsistent_cameras(cameras: list[Camera], distances: list[np.ndarray], params: CVHParams = CVHParams(),
                         level_voxel: float = 0.08, backgrounds: list[np.ndarray] | None = None,
                         exclude=()) -> list[int]:
    """Cameras that disagree with the hull of the others in this frame (:func:`camera_agreement`).

    Returns
    -------
    list of int
        Indices into ``cameras``, in the order they were left out (the worst first),
        keeping at least ``min_views`` cameras.
    """
    if len(cameras) <= params.min_views:
        return []
    return camera_agreement(cameras, distances, params, level_voxel, backgrounds, exclude)[0]


def fault_windows(shares: np.ndarray, params: CVHParams = CVHParams()) -> np.ndarray:
    """Camera faults over time: a running median of each camera's share, with hysteresis.

    Faults of broadcast cameras last for windows (a reframe the calibration lags, a whip
    pan), not single frames. Each camera's per-frame score (:func:`camera_agreement`, 1
    at the thresholds) is median-filtered over ``params.fault_median_frames`` frames
    (frames where it was not measured left out of the median); a fault starts where the
    filtered score exceeds 1 and lasts while it stays above ``params.fault_release``;
    a fault shorter than ``params.fault_min_frames`` (or than the sequence, if that is
    shorter) is dropped. At most ``C - params.min_views`` cameras are faulty in a frame
    (those of the highest filtered scores), as in the frame's own check.

    Parameters
    ----------
    shares : ndarray of float, shape (T, C)
        Scores; NaN where not measured.
    params : CVHParams

    Returns
    -------
    ndarray of bool, shape (T, C)
        True where the camera is faulty.
    """
    x = np.asarray(shares, float)
    T, C = x.shape
    h = max(0, int(params.fault_median_frames) // 2)
    med = np.full((T, C), np.nan)
    for t in range(T):
        w = x[max(0, t - h):t + h + 1]
        ok = np.isfinite(w)
        for c in range(C):
            if ok[:, c].any():
                med[t, c] = float(np.median(w[ok[:, c], c]))
    out = np.zeros((T, C), bool)
    for c in range(C):
        on = False
        for t in range(T):
            m = med[t, c]
            if np.isfinite(m):
                on = m > 1.0 if not on else m > params.fault_release
            out[t, c] = on
    shortest = min(int(params.fault_min_frames), T)
    for c in range(C):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], out[:, c].astype(np.int8), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            if stop - start < shortest:
                out[start:stop, c] = False
    most = max(0, C - int(params.min_views))
    for t in np.flatnonzero(out.sum(axis=1) > most):
        on = np.flatnonzero(out[t])
        keep = on[np.argsort(-np.nan_to_num(med[t, on], nan=-np.inf), kind="stable")[:most]]
        out[t] = False
        out[t, keep] = True
    return out


def parse_exclusion(spec: str, camera_names: list[str] | None = None, n_frames: int | None = None,
                    where: str = "reconstruct.exclude") -> tuple[str, int, int | None]:
    """An analyst's camera exclusion ``CAMERA[:START[:STOP]]``: that camera left out of frames START..STOP-1.

    ``cam03`` leaves the camera out of every frame, ``cam03:10`` from frame 10 on,
    ``cam03:10:40`` in frames 10 to 39 (Python's slice convention; an empty START is 0).

    Parameters
    ----------
    spec : str
    camera_names : list of str, optional
        When given, the camera must be one of them.
    n_frames : int, optional
        When given, START must be a frame of the session.
    where : str
        The file or field named in errors.

    Returns
    -------
    (camera, start, stop)
        ``stop`` None: to the end.

    Raises
    ------
    DataError
        Naming ``where`` and the bad part of the spec.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise DataError(where, f"a camera exclusion is CAMERA[:START[:STOP]], got {spec!r}")
    parts = spec.strip().split(":")
    if len(parts) > 3 or not parts[0]:
        raise DataError(where, f"a camera exclusion is CAMERA[:START[:STOP]], got {spec!r}")
    name = parts[0]
    try:
        start = int(parts[1]) if len(parts) > 1 and parts[1] != "" else 0
        stop = int(parts[2]) if len(parts) > 2 and parts[2] != "" else None
    except ValueError:
        raise DataError(where, f"{spec!r}: START and STOP must be frame numbers") from None
    if start < 0 or (stop is not None and stop <= start):
        raise DataError(where, f"{spec!r}: needs 0 <= START < STOP")
    if camera_names is not None and name not in camera_names:
        raise DataError(where, f"{spec!r}: no camera {name!r}; cameras: {', '.join(camera_names)}")
    if n_frames is not None and start >= n_frames:
        raise DataError(where, f"{spec!r}: START {start} is past the last frame ({n_frames - 1})")
    return name, start, stop


def classic_visual_hull(cameras: list[Camera], mattes, params: CVHParams = CVHParams(),
                        distances: list[np.ndarray] | None = None) -> Hull:
    """The classic visual hull on the same grid (tolerance 0, centre test, no consensus): Figure 2, left."""
    return conservative_visual_hull(cameras, mattes, params.classic(), distances)
