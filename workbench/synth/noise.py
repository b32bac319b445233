"""Degradation of a synthetic broadcast: the errors of real calibration and matting.

Every number is a :class:`NoiseParams` field with a realistic default (DESIGN.md section 5):

- Calibration: each camera's parameters are perturbed (rotation, focal length, principal
  point, position, radial distortion) in a random direction scaled so that the
  reprojection error of the players' joints is a chosen RMS in ``calib_rms_px``
  (1-2 px); operator cameras add a slow per-frame drift (their tracking is re-estimated every
  frame).
- Mattes: the boundary is eroded here and dilated there by 1-2 px (a smooth random field
  picks which), shot noise, clutter blobs, holes inside players.
- Phantom foreground that is consistent across cameras: a few 3D volumes (stewards,
  photographers, shadows on the run-off) that every camera sees, so the hull makes real
  phantom volumes.
- Unusable cameras: now and then one camera, for a second or two, is motion blurred or
  wrongly framed (its calibration for those frames is badly off).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from workbench.capture.camera import Camera, CameraSequence
from workbench.library.body import Shape, Skeleton

__all__ = ["NoiseParams", "degrade_calibration", "reprojection_rms", "degrade_matte", "smear_matte", "phantom_skeleton",
           "phantom_placements", "unusable_windows", "apply_framing_errors"]


@dataclass(frozen=True)
class NoiseParams:
    """The degradation's numbers.

    Attributes
    ----------
    calib_rms_px : tuple of float
        Range of the per-camera reprojection error RMS of the given calibration, pixels.
    operator_drift : float
        Per-frame drift of an operator camera's calibration, as a fraction of its error.
    boundary_px : tuple of int
        Matte boundary erosion / dilation range, pixels.
    boundary_scale_px : float
        Size of the smooth field deciding erosion vs dilation, pixels.
    shot_noise : float
        Fraction of pixels flipped at random (salt and pepper).
    clutter_per_image : float
        Mean number of clutter blobs per matte (Poisson).
    clutter_px : tuple of float
        Clutter blob radius range, pixels.
    holes_per_player : float
        Mean number of holes per foreground component (Poisson).
    hole_px : tuple of float
        Hole radius range, pixels.
    phantoms : int
        3D phantom volumes in the scene, seen consistently by every camera.
    unusable_rate : float
        Probability that a camera has one unusable window in the sequence.
    unusable_s : tuple of float
        Length range of an unusable window, seconds.
    blur_px : tuple of float
        Motion-blur length range, pixels.
    framing_error_deg : tuple of float
        Rotation error of a wrongly framed camera, degrees.
    seed : int
    """

    calib_rms_px: tuple = (1.0, 2.0)
    operator_drift: float = 0.3
    boundary_px: tuple = (1, 2)
    boundary_scale_px: float = 15.0
    shot_noise: float = 2e-4
    clutter_per_image: float = 2.0
    clutter_px: tuple = (2.0, 12.0)
    holes_per_player: float = 0.3
    hole_px: tuple = (1.0, 3.0)
    phantoms: int = 2
    unusable_rate: float = 0.15
    unusable_s: tuple = (0.6, 2.0)
    blur_px: tuple = (12.0, 30.0)
    framing_error_deg: tuple = (1.0, 2.5)
    seed: int = 0

    def __post_init__(self):
        from workbench.errors import check_pair, check_range

        src = "NoiseParams"
        check_pair(src, "calib_rms_px", self.calib_rms_px, lo=0, hi=100)
        check_range(src, "operator_drift", self.operator_drift, lo=0)
        check_pair(src, "boundary_px", self.boundary_px, lo=0, integer=True)
        check_range(src, "boundary_scale_px", self.boundary_scale_px, lo=0, lo_open=True)
        check_range(src, "shot_noise", self.shot_noise, lo=0, hi=1)
        for f in ("clutter_per_image", "holes_per_player"):
            check_range(src, f, getattr(self, f), lo=0)
        for f in ("clutter_px", "hole_px", "unusable_s", "blur_px", "framing_error_deg"):
            check_pair(src, f, getattr(self, f), lo=0)
        check_range(src, "phantoms", self.phantoms, lo=0, integer=True)
        check_range(src, "unusable_rate", self.unusable_rate, lo=0, hi=1)
        check_range(src, "seed", self.seed, lo=0, integer=True)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------
# Calibration


def reprojection_rms(true: Camera, given: Camera, points: np.ndarray) -> float:
    """RMS pixel distance between two cameras' projections of the points both see.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        World metres.

    Returns
    -------
    float
        Pixels; NaN when no point is in view.
    """
    uv0, z0 = true.project(points)
    uv1, z1 = given.project(points)
    m = true.in_image(uv0, z0) & (z1 > 0)
    if not m.any():
        return float("nan")
    return float(np.sqrt(((uv0[m] - uv1[m]) ** 2).sum(1).mean()))


def _perturbed(cam: Camera, d: np.ndarray, scale: float) -> Camera:
    """Camera with the perturbation vector d (9,) applied at ``scale``.

    d = (rotation vector (3, rad), focal (relative), principal point (2, px),
    position (2, m, horizontal), k1).
    """
    s = scale
    R = Rotation.from_rotvec(s * d[:3]).as_matrix() @ cam.R
    K = cam.K.copy()
    K[0, 0] *= 1 + s * d[3]
    K[1, 1] *= 1 + s * d[3]
    K[0, 2] += s * d[4]
    K[1, 2] += s * d[5]
    C = cam.centre + s * np.array([d[6], d[7], 0.0])
    dist = cam.dist.copy()
    dist[0] += s * d[8]
    return Camera(K, dist, R, -R @ C, cam.size, cam.name)


def _direction(rng) -> np.ndarray:
    """A random perturbation direction with the relative sizes of real calibration error."""
    return np.concatenate([rng.normal(0, 1e-3, 3), rng.normal(0, 2e-3, 1), rng.normal(0, 1.5, 2),
                           rng.normal(0, 0.05, 2), rng.normal(0, 5e-3, 1)])


def degrade_calibration(cams: list[CameraSequence], points: np.ndarray, params: NoiseParams = NoiseParams()):
    """The calibration the pipeline is given: each camera off by a chosen RMS.

    Parameters
    ----------
    cams : list of CameraSequence
        The true cameras.
    points : ndarray, shape (T, N, 3)
        Points whose reprojection error is controlled (the actors' joints), world metres;
        a 5 m grid of pitch points at 0 and 1.5 m is added, so a camera that frames no
        player is degraded too.
    params : NoiseParams

    Returns
    -------
    degraded : list of CameraSequence
    rms : ndarray, shape (C,)
        Measured RMS reprojection error of each degraded camera over all its frames, px.
    """
    rng = np.random.default_rng(params.seed + 104729)
    out, rms = [], []
    T = len(cams[0])
    # a camera framing no player still has to be off by the chosen RMS: points of the
    # pitch (a 5 m grid at 0 and 1.5 m height) are measured with the joints
    gx, gy, gz = np.meshgrid(np.arange(-50, 51, 5.0), np.arange(-30, 31, 5.0), [0.0, 1.5], indexing="ij")
    ground = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], 1)
    points = np.concatenate([np.asarray(points).reshape(T, -1, 3), np.repeat(ground[None], T, 0)], axis=1)
    for cs in cams:
        target = rng.uniform(*params.calib_rms_px)
        d = _direction(rng)
        drift = np.zeros((T, 9))
        if cs.kind == "operator":
            # slowly varying per-frame error on top of the constant one
            w = 8
            noise = np.stack([np.convolve(rng.normal(size=T + 2 * w), np.hanning(2 * w + 1), "same")[w:w + T]
                              for _ in range(9)], 1)
            noise /= max(noise.std(), 1e-12)
            drift = params.operator_drift * noise * np.abs(d)
        frames = range(T)

        def err(scale):
            e = [reprojection_rms(cs.at(t), _perturbed(cs.at(t), d + drift[t], scale), points[t].reshape(-1, 3))
                 for t in frames]
            e = np.array([x for x in e if np.isfinite(x)])
            return float(np.sqrt((e ** 2).mean())) if len(e) else float("nan")

        scale = 1.0
        for _ in range(3):  # the error is nearly linear in the scale: a few secant steps
            e = err(scale)
            if not np.isfinite(e) or e <= 0:
                break
            scale *= target / e
        seq = CameraSequence.from_cameras([_perturbed(cs.at(t), d + drift[t], scale) for t in range(T)],
                                          kind=cs.kind, name=cs.name)
        seq.meta = dict(cs.meta)
        e_all = [reprojection_rms(cs.at(t), seq.at(t), points[t].reshape(-1, 3)) for t in range(T)]
        e_all = np.array([x for x in e_all if np.isfinite(x)])
        rms.append(float(np.sqrt((e_all ** 2).mean())) if len(e_all) else float("nan"))
        out.append(seq)
    return out, np.array(rms)


# ---------------------------------------------------------------------------------------
# Mattes


def _smooth_field(rng, shape, scale_px: float) -> np.ndarray:
    """A smooth random field in [-1, 1] with features of about ``scale_px`` pixels."""
    h, w = shape
    small = (max(2, int(np.ceil(h / scale_px)) + 1), max(2, int(np.ceil(w / scale_px)) + 1))
    g = rng.uniform(-1, 1, size=small).astype(np.float32)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)


def degrade_matte(matte: np.ndarray, rng: np.random.Generator, params: NoiseParams = NoiseParams(),
                  blur: tuple | None = None) -> np.ndarray:
    """A realistic matte from an exact one.

    Parameters
    ----------
    matte : ndarray of bool, shape (H, W)
    rng : numpy Generator
    params : NoiseParams
    blur : (length_px, angle_rad), optional
        Motion blur of an unusable camera: the matte is smeared along the angle.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    m = matte.astype(np.uint8)
    H, W = m.shape
    bx, by, bw, bh = cv2.boundingRect(m)  # the players' bounding box (a full-frame nonzero costs ~10x more)
    if bw > 0:
        # boundary: eroded where a smooth field is negative, dilated where positive, each
        # by a radius in boundary_px; only the players' neighbourhood is processed
        pad = 2 * max(params.boundary_px) + 2
        y0, y1 = max(0, by - pad), min(H, by + bh - 1 + pad + 1)
        x0, x1 = max(0, bx - pad), min(W, bx + bw - 1 + pad + 1)
        crop = m[y0:y1, x0:x1]
        r = int(rng.integers(params.boundary_px[0], params.boundary_px[1] + 1))
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        field = _smooth_field(rng, crop.shape, params.boundary_scale_px)
        # erosion moves thick boundaries in by r; structures thinner than the kernel (a
        # distant player's limbs, a whole far player) lose one pixel less, so a keyer's
        # boundary error does not delete them outright
        eroded = cv2.erode(crop, k)
        thin = crop & ~cv2.morphologyEx(crop, cv2.MORPH_OPEN, k)
        if r > 1:
            k1 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r - 1, 2 * r - 1))
            thin = cv2.erode(thin, k1) | (thin & ~cv2.morphologyEx(thin, cv2.MORPH_OPEN, k1))
        out = np.where(field > 0, cv2.dilate(crop, k), eroded | thin)
        # holes inside the players
        n_comp, labels, stats, cents = cv2.connectedComponentsWithStats(crop, connectivity=8)
        for c in range(1, n_comp):
            for _ in range(rng.poisson(params.holes_per_player)):
                cy, cx = cents[c][::-1] + rng.normal(0, 0.25, 2) * stats[c, [3, 2]]
                cv2.circle(out, (int(cx), int(cy)), int(rng.uniform(*params.hole_px)), 0, -1)
        m = m.copy()
        m[y0:y1, x0:x1] = out
    # clutter blobs anywhere (mis-keyed pixels: boards, pitch-side objects)
    for _ in range(rng.poisson(params.clutter_per_image)):
        c = (int(rng.uniform(0, W)), int(rng.uniform(0, H)))
        ax = (int(rng.uniform(*params.clutter_px)), int(rng.uniform(*params.clutter_px)))
        cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    # shot noise: salt and pepper
    n = rng.binomial(H * W, params.shot_noise)
    if n:
        idx = rng.integers(0, H * W, size=n)
        flat = m.reshape(-1)
        flat[idx] = 1 - flat[idx]
    if blur is not None:
        return smear_matte(m, *blur)
    return m.astype(bool)


def _blur_line(length: float, angle: float) -> np.ndarray:
    """The motion-blur kernel: a one-pixel line of ``length`` px at ``angle`` rad through the
    centre of an L x L float32 square (L = max(3, int(length))), ones on the line."""
    L = max(3, int(length))
    kern = np.zeros((L, L), np.float32)
    c = (L - 1) / 2
    cv2.line(kern, (int(c - c * np.cos(angle)), int(c - c * np.sin(angle))),
             (int(c + c * np.cos(angle)), int(c + c * np.sin(angle))), 1.0, 1)
    return kern


def smear_matte(m: np.ndarray, length: float, angle: float) -> np.ndarray:
    """A matte smeared by motion blur: foreground where more than 0.3 of the blur line is.

    The fraction of the line's n taps (the kernel of :func:`_blur_line`, anchored at its
    centre, reflected borders) that fall on foreground, over 0.3; counted in integers by
    summing the n shifted mattes, which is exactly ``cv2.filter2D`` of the matte with the
    normalised kernel, thresholded at 0.3 (the filter's float error, ~1e-6, is far below the
    1 / (10 n) between a count's fraction and 0.3), and ~10x faster at 1080p. When 0.3 n is
    a whole number a count can equal it, where only the float filter itself decides: that
    case takes the filter.

    Parameters
    ----------
    m : ndarray of uint8 or bool, shape (H, W)
        0 / 1.
    length, angle : float
        Blur length, pixels, and direction, radians.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    kern = _blur_line(length, angle)
    m = np.asarray(m).astype(np.uint8)
    ys, xs = np.nonzero(kern)
    n = len(ys)
    if (3 * n) % 10 == 0:
        return cv2.filter2D(m.astype(np.float32), -1, kern / kern.sum()) > 0.3
    L = kern.shape[0]
    a = L // 2  # filter2D's default anchor; it correlates: out(y, x) = sum k(i, j) m(y + i - a, x + j - a)
    H, W = m.shape
    pad = cv2.copyMakeBorder(m, a, L - 1 - a, a, L - 1 - a, cv2.BORDER_REFLECT_101)
    count = np.zeros((H, W), np.uint8 if n < 256 else np.uint16)
    for i, j in zip(ys, xs):
        count += pad[i:i + H, j:j + W]
    return count > (3 * n) // 10


# ---------------------------------------------------------------------------------------
# Phantom volumes and unusable cameras


def phantom_skeleton(rng: np.random.Generator) -> Skeleton:
    """A one-link 'body' for a phantom volume: a capsule 0.5-1.8 m tall, standing."""
    height = rng.uniform(0.5, 1.8)
    r = rng.uniform(0.15, 0.45)
    length = max(height - 2 * r, 0.0)
    shape = Shape(0, "capsule", np.array([0.0, 0.0, r + length / 2]), np.eye(3), radius=r, length=length)
    return Skeleton(("phantom",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)), (shape,),
                    name="phantom")


def phantom_placements(rng: np.random.Generator, n: int, T: int, play_centre: np.ndarray) -> list[dict]:
    """Where the phantom volumes are, and what they are.

    About half are stewards or photographers on the run-off by a touchline (real people
    every camera sees and keys as foreground: drawn in the RGB frames too); the others
    are mis-keyed patches near the play (a shadow, a reflection) that drift slowly and
    exist in the mattes only.

    Returns
    -------
    list of dict
        ``{"kind": "steward" | "ghost", "positions": ndarray (T, 3)}``.
    """
    out = []
    for _ in range(n):
        if rng.random() < 0.5:
            p = np.array([rng.uniform(-45, 45), rng.choice([-1, 1]) * rng.uniform(34.8, 36.5), 0.0])
            out.append({"kind": "steward", "positions": np.repeat(p[None], T, 0)})
        else:
            p = np.array([*(play_centre[T // 2] + rng.uniform(-15, 15, 2)), 0.0])
            v = np.array([*rng.normal(0, 0.3, 2), 0.0])
            out.append({"kind": "ghost", "positions": p + np.arange(T)[:, None] / 25.0 * v})
    return out


def unusable_windows(rng: np.random.Generator, cams: list[CameraSequence], T: int, rate_hz: float,
                     params: NoiseParams = NoiseParams()) -> list[dict]:
    """Which cameras are unusable when, and why.

    Returns
    -------
    list of dict
        ``{"camera": index, "start": frame, "stop": frame, "kind": "motion_blur" | "wrong_framing",
        "blur_px", "angle_rad"}`` (the last two for blur) or ``"rotation_deg"`` (framing).
    """
    out = []
    for c in range(len(cams)):
        if rng.random() >= params.unusable_rate:
            continue
        n = int(rng.uniform(*params.unusable_s) * rate_hz)
        start = int(rng.integers(0, max(1, T - n)))
        if rng.random() < 0.5:
            out.append({"camera": c, "start": start, "stop": min(T, start + n), "kind": "motion_blur",
                        "blur_px": float(rng.uniform(*params.blur_px)), "angle_rad": float(rng.uniform(0, np.pi))})
        else:
            out.append({"camera": c, "start": start, "stop": min(T, start + n), "kind": "wrong_framing",
                        "rotation_deg": float(rng.uniform(*params.framing_error_deg)),
                        "axis": rng.normal(size=3).tolist()})
    return out


def apply_framing_errors(cams: list[CameraSequence], windows: list[dict]) -> list[CameraSequence]:
    """Degraded cameras with the wrong-framing windows applied (rotation error in the window)."""
    out = [dataclasses.replace(c, R=c.R.copy(), t=c.t.copy()) for c in cams]
    for w in windows:
        if w["kind"] != "wrong_framing":
            continue
        c = out[w["camera"]]
        axis = np.asarray(w["axis"]) / np.linalg.norm(w["axis"])
        dR = Rotation.from_rotvec(np.deg2rad(w["rotation_deg"]) * axis).as_matrix()
        for t in range(w["start"], w["stop"]):
            C = -c.R[t].T @ c.t[t]
            c.R[t] = dR @ c.R[t]
            c.t[t] = -c.R[t] @ C
    return out
