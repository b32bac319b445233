"""Calibration over a sequence: static cameras once, operator cameras tracked frame to frame.

A static camera is refined in full (:data:`~workbench.capture.calibrate.FREE_FULL`) on its
first frame and that camera holds for the sequence. An operator camera is refined in full
on its first frame, then tracked: each frame starts from the previous solution moved on
at the previous frame's pan, tilt and zoom rates, and refines zoom and rotation only
(:data:`~workbench.capture.calibrate.FREE_PTZ`; the camera's position and lens stay
those of the first frame). A frame whose fit leaves the model lines off the line pixels
is a *lost track*: the camera is re-initialised from a wider search (a grid of pan, tilt
and zoom offsets about the last good camera, each scored on the distance transform, the
best refined), and only when the camera it gives tracks well over the next frames
(:data:`CONFIRM_FRAMES`). A frame in motion blur (its :func:`sharpness` a fraction of the
recent frames') is never re-initialised: a weak fit near the prediction is kept, or the
camera is held and the window interpolated once the track is found after it. A frame with
no visible markings keeps the previous camera and says so.

:func:`calibrate_session` runs this for every camera with footage of a session and
:func:`store_calibration` makes the estimate the calibration the pipeline uses.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.capture import calibrate as cb
from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError

__all__ = ["FrameStatus", "TrackedCamera", "track_camera", "calibrate_session", "reprojection_errors",
           "store_calibration", "read_session_init", "run_session_calibration", "sharpness", "LOST_RESIDUAL_PX",
           "LOST_FOUND", "BLUR_RATIO", "WEAK_FOUND", "WEAK_REACH_PX", "CONFIRM_FRAMES", "EXPLAINED_RATIO",
           "explained"]

LOST_RESIDUAL_PX = 1.5
"""A fit whose median line residual exceeds this (pixels) has lost the track."""
LOST_FOUND = 0.5
"""A fit with fewer of its visible model points on a line than this fraction has lost the track."""


@dataclass
class FrameStatus:
    """What happened at one frame: ``status`` is 'refined', 'reinitialised', 'kept', 'lost' or 'interpolated'."""

    frame: int
    status: str
    residual_px: float | None
    found: float
    note: str = ""

    def as_dict(self) -> dict:
        return {"frame": self.frame, "status": self.status,
                "residual_px": None if self.residual_px is None else round(float(self.residual_px), 4),
                "found": round(float(self.found), 4), "note": self.note}


@dataclass
class TrackedCamera:
    """A camera's estimate over the sequence and how each frame went."""

    cameras: CameraSequence
    frames: list = field(default_factory=list)

    @property
    def reinitialisations(self) -> int:
        return sum(f.status == "reinitialised" for f in self.frames)

    @property
    def kept(self) -> int:
        """Frames without a fit of their own ('kept', 'lost' or 'interpolated')."""
        return sum(f.status in ("kept", "lost", "interpolated") for f in self.frames)


def _predict(prev: Camera, prev2: Camera | None) -> Camera:
    """The previous camera moved on at its last pan/tilt/roll and zoom rates."""
    if prev2 is None:
        return prev
    dR = prev.R @ prev2.R.T
    R = dR @ prev.R
    K = prev.K.copy()
    s = prev.K[0, 0] / prev2.K[0, 0]
    K[0, 0] *= s
    K[1, 1] *= s
    C = prev.centre
    return Camera(K, prev.dist, R, -R @ C, prev.size, prev.name)


def _rotated(cam: Camera, pan: float, tilt: float, zoom: float) -> Camera:
    """``cam`` turned by ``pan`` and ``tilt`` radians about its own axes and zoomed by ``zoom``."""
    import cv2

    d = cv2.Rodrigues(np.array([tilt, pan, 0.0]).reshape(3, 1))[0]   # camera axes: x right, y down
    R = d @ cam.R
    K = cam.K.copy()
    K[0, 0] *= zoom
    K[1, 1] *= zoom
    return Camera(K, cam.dist, R, -R @ cam.centre, cam.size, cam.name)


def _min_line_pixels(rgb: np.ndarray) -> int:
    """Line pixels an image must show before a wide search is worth it (a 1080p frame: 2000)."""
    return int(1e-3 * rgb.shape[0] * rgb.shape[1])


REINIT_FOUND = 0.7
"""A wide search's fit is taken only with at least this fraction of its model points on a line
(a stricter bar than tracking's: a wrong re-initialisation is worse than a kept camera)."""


def _good_reinit(r: cb.Refinement | None) -> bool:
    return r is not None and _good(r) and r.found >= REINIT_FOUND


def _good(r: cb.Refinement) -> bool:
    return r.ok and r.residual_px is not None and r.residual_px <= LOST_RESIDUAL_PX and r.found >= LOST_FOUND


def _wide_search(cam: Camera, lines: cb.LineImage, model: cb.PitchModel, reach: float = 1.0) -> cb.Refinement:
    """Re-initialise about ``cam``: score a grid of pan, tilt, zoom offsets on the distance transform, refine the best.

    ``reach`` scales the grid (1: pan within 0.4 and tilt within 0.3 of the half field of
    view, zoom by 15 %); after a stretch of frames without a fit the camera may have moved further.
    """
    P, _ = model.samples(0.5)
    hfov = np.arctan(cam.width / 2 / cam.K[0, 0])
    cands = []
    n = 5 if reach <= 1 else 9
    zooms = (1.0, 0.85, 1.15) if reach <= 1 else (1.0, 0.8, 0.65, 1.25, 1.5)
    for zoom in zooms:
        for pan in np.linspace(-0.4, 0.4, n) * hfov * reach:
            for tilt in np.linspace(-0.3, 0.3, 3 if reach <= 1 else 5) * hfov * reach:
                c = _rotated(cam, pan, tilt, zoom)
                v = cb._visible(c, P)
                if v.sum() < 30:
                    continue
                d = cb._sample(lines.distance, c.project(P[v])[0], cb._DIST_CLIP_PX)
                cands.append((float(np.mean(np.minimum(d, cb._DIST_CLIP_PX))), c))
    cands.sort(key=lambda x: x[0])
    best = None
    for _, c in cands[:8]:                 # the best-scoring starts; the fit that puts most of the model on a line
        r = cb.refine_camera(c, lines, model, free=cb.FREE_PTZ, search_px=(16.0, 8.0, 4.0, 3.0))
        # a fit that ran off in zoom or turned far from its start matched some other lines
        zoom = r.camera.K[0, 0] / c.K[0, 0]
        turn = np.arccos(np.clip((np.trace(r.camera.R @ c.R.T) - 1) / 2, -1.0, 1.0))
        if not (0.8 < zoom < 1.25 and turn < 0.5 * hfov):
            continue
        if r.ok and (best is None or (r.found, -(r.residual_px or 99)) > (best.found, -(best.residual_px or 99))):
            best = r
    return best


def _search(cam: Camera, lines: cb.LineImage, model: cb.PitchModel, streak: int) -> cb.Refinement | None:
    """The wide search about ``cam``, then a wider one if that fails (at once after 5 frames without a fit)."""
    w = _wide_search(cam, lines, model, 1.0) if streak < 5 else None
    if w is None or not _good(w):
        w2 = _wide_search(cam, lines, model, 2.5)
        if w2 is not None and (w is None or _good(w2) or w2.found > w.found):
            w = w2
    return w


def sharpness(rgb: np.ndarray) -> float:
    """Mean squared Sobel gradient of the half-size luma (grey levels squared per pixel).

    Motion blur takes most of it away: on the demo's blurred windows it falls to a
    fifth or a tenth of the frames before (a 14 px blur: 4600 -> 1000; 28 px: 6300 -> 500),
    while pan and zoom change it by a few percent a frame.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
        The frame.

    Returns
    -------
    float
        Mean of ``gx**2 + gy**2`` over the (H // 2, W // 2) grey image, grey levels squared
        (0 for a flat image).
    """
    import cv2

    g = cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY)
    g = cv2.resize(g, (max(g.shape[1] // 2, 1), max(g.shape[0] // 2, 1)), interpolation=cv2.INTER_AREA)
    g = g.astype(np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    return float(np.mean(gx * gx + gy * gy))


BLUR_RATIO = 0.5
"""A frame is *blurred* when its :func:`sharpness` is below this fraction of the median of
the last few frames that fitted well."""
WEAK_FOUND = 0.15
"""In a blurred frame, a fit from the prediction is kept with this fraction of its model points
on a line (the blur wipes the lines across its direction; those along it still hold the camera)."""
WEAK_REACH_PX = 10.0
"""... and only if it moved the model points at most this far (median, pixels) from the prediction."""
MAX_BLUR_HOLD = 75
"""A camera is held through at most this many blurred frames in a row without a fit (3 s at
25 Hz; a whip pan's blur lasts well under that, the synthetic scenes' windows at most 50
frames). A blur that lasts longer is taken as the camera's new sharpness (a zoom in, a change
of light or of what is in shot): the sharpness reference starts again from that frame, which is
then fitted as a sharp one (the wide search, confirmed). Without this cap a camera lost as its
sharpness dropped for good would be held to the end."""
CONFIRM_FRAMES = 3
"""A re-initialisation is taken only if the camera it gives is tracked well on this many following
frames (every one a good fit from the frame before's prediction)."""


EXPLAINED_RATIO = 0.5
"""A re-initialisation must explain at least this fraction of what the last good fit explained
(:func:`explained`): a camera turned to see a corner of the model fits its few lines well
and leaves most of the line pixels unexplained (on the 150-frame default scene after cam07's
blur window, 0.06 against 0.70 for the true camera)."""


def explained(cam: Camera, lines: cb.LineImage, model: cb.PitchModel, px: int = 4) -> float:
    """Fraction of the line pixels within ``px`` pixels of the model as ``cam`` projects it.

    Parameters
    ----------
    cam : Camera
    lines : workbench.capture.calibrate.LineImage
        The frame's line pixels (``mask`` (H, W) bool, ``count``).
    model : workbench.capture.calibrate.PitchModel
        The pitch markings, sampled every 0.25 m.
    px : int
        Reach, pixels: the projected samples are dilated by a disc of this radius.

    Returns
    -------
    float
        In [0, 1]; 0 when the frame has no line pixels.
    """
    import cv2

    P, _ = model.samples(0.25)
    v = cb._visible(cam, P, margin=50.0)
    h, w = lines.mask.shape
    near = np.zeros((h, w), np.uint8)
    ij = np.round(cam.project(P[v])[0]).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    near[ij[ok, 1], ij[ok, 0]] = 1
    near = cv2.dilate(near, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))) > 0
    return float((lines.mask & near).sum() / max(lines.count, 1))


def _moved_px(a: Camera, b: Camera, model: cb.PitchModel) -> float:
    """Median distance (px) between the model points two cameras project (those ``a`` sees)."""
    P, _ = model.samples(1.0)
    v = cb._visible(a, P)
    if not v.any():
        return float("inf")
    return float(np.median(np.linalg.norm(a.project(P[v])[0] - b.project(P[v])[0], axis=1)))


class _Frames:
    """The frames with their line pixels and sharpness, read once each (re-initialisation looks ahead)."""

    def __init__(self, frames, T: int):
        self._frames, self.T, self._cache = frames, T, {}

    def __call__(self, t: int):
        """``(rgb, lines, sharpness)`` of frame ``t``."""
        if t not in self._cache:
            rgb, ex = self._frames(t)
            self._cache[t] = (rgb, cb.line_pixels(rgb, ex), sharpness(rgb))
        return self._cache[t]

    def forget_before(self, t: int) -> None:
        for k in [k for k in self._cache if k < t]:
            del self._cache[k]


def _track_step(guess: Camera, lines: cb.LineImage, model: cb.PitchModel) -> cb.Refinement:
    """The frame-to-frame fit: the precise fit alone from the prediction, the wider basin only if that fails."""
    r = cb.refine_camera(guess, lines, model, free=cb.FREE_PTZ, search_px=(8.0, 4.0, 3.0), coarse=False)
    if r.ok and not _good(r):
        r = cb.refine_camera(guess, lines, model, free=cb.FREE_PTZ, search_px=(10.0, 5.0, 3.0))
    return r


def _confirmed(w: cb.Refinement, t: int, get: _Frames, model: cb.PitchModel, blurred,
               reference: float | None = None) -> tuple[bool, str]:
    """Is a re-initialisation right? It must explain the line pixels and track well forward.

    ``reference`` is the fraction of the line pixels the last good fit explained
    (:func:`explained`); the candidate must reach :data:`EXPLAINED_RATIO` of it. Then it is
    tracked forward over :data:`CONFIRM_FRAMES` frames: a wrong re-initialisation (the
    model laid on other lines that happen to match here) does not survive the next
    frames' fits; the right one does. At the end of the sequence, with fewer frames left,
    those left decide (none left: the candidate's own fraction on a line, :data:`REINIT_FOUND`)."""
    if reference is not None:
        e = explained(w.camera, get(t)[1], model)
        if e < EXPLAINED_RATIO * reference:
            return False, (f"not confirmed: it explains {e:.0%} of the line pixels, the last good fit "
                           f"{reference:.0%}")
    cam, prev = w.camera, None
    n = 0
    for k in range(1, CONFIRM_FRAMES + 1):
        if t + k >= get.T:
            break
        _, lines, sharp = get(t + k)
        if blurred(sharp):
            return False, f"not confirmed: frame {t + k} is blurred"
        r = _track_step(_predict(cam, prev), lines, model)
        if not _good(r):
            return False, (f"not confirmed: at frame {t + k} the fit from it has "
                           f"{r.found:.0%} on a line (residual {r.residual_px or float('nan'):.2f} px)")
        cam, prev = r.camera, cam
        n += 1
    if n == 0 and w.found < REINIT_FOUND:
        return False, f"not confirmed: no frame left and only {w.found:.0%} on a line"
    return True, f"confirmed on the next {n} frame(s)"


def _interpolate(a: Camera, b: Camera, u: float) -> Camera:
    """The camera a fraction ``u`` of the way from ``a`` to ``b``: rotation slerped, focal length log-linear."""
    from scipy.spatial.transform import Rotation, Slerp

    R = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a.R, b.R])))([u]).as_matrix()[0]
    K = a.K.copy()
    K[0, 0] = K[1, 1] = float(np.exp((1 - u) * np.log(a.K[0, 0]) + u * np.log(b.K[0, 0])))
    C = (1 - u) * a.centre + u * b.centre
    return Camera(K, a.dist, R, -R @ C, a.size, a.name)


def _fill_blur_gaps(cams: list, frames: list, blur: list) -> None:
    """Frames without a fit through a blurred window, with fitted frames on both sides, get the cameras between.

    The operator's pan, tilt and zoom over a window of a second or two are smooth; the
    camera interpolated between the last fit before and the first after is nearer than
    the one held (on the demo's 2 s window of cam07, on the true cameras: at most 17 px
    against 104 px). A run of unfitted frames with no blurred frame in it (no markings
    in view) keeps the previous camera, as it says."""
    fitted = [f.status in ("refined", "reinitialised") for f in frames]
    T = len(cams)
    t = 0
    while t < T:
        if fitted[t]:
            t += 1
            continue
        a = t
        while t < T and not fitted[t]:
            t += 1
        b = t                                        # frames a .. b-1 without a fit
        if a == 0 or b >= T or not any(blur[a:b]):
            continue
        for k in range(a, b):
            u = (k - (a - 1)) / (b - (a - 1))
            cams[k] = _interpolate(cams[a - 1], cams[b], u)
            f = frames[k]
            frames[k] = FrameStatus(k, "interpolated", None, f.found,
                                    f"no fit in or after motion blur; interpolated between frames {a - 1} and {b} "
                                    f"({f.note})")


def track_camera(frames, initial: Camera, model: cb.PitchModel, kind: str = "operator", n_frames: int | None = None,
                 progress=None, max_blur_hold: int = MAX_BLUR_HOLD) -> TrackedCamera:
    """Calibrate one camera over a sequence.

    Parameters
    ----------
    frames : callable
        ``frames(t) -> (rgb (H, W, 3) uint8, exclude (H, W) bool or None)``: the image at
        frame ``t`` and the pixels to leave out (players). It may be asked for a frame
        ahead of the one being fitted (a re-initialisation is confirmed on the next frames).
    initial : Camera
        The camera at frame 0 (from correspondences, or a given calibration).
    model : PitchModel
    kind : str
        'static' (one fit, held) or 'operator' (tracked).
    n_frames : int
    progress : callable, optional
        Called with no argument after each frame.
    max_blur_hold : int
        Blurred frames in a row without a fit the camera is held through
        (:data:`MAX_BLUR_HOLD`).

    Returns
    -------
    TrackedCamera
        Every frame has a camera; a frame whose fit failed says so in its status:
        'kept' (the previous camera held: no markings, motion blur, or a failed fit whose
        wide search found nothing), 'lost' (a fit was made but was poor, and the wide search
        found nothing better), 'interpolated' (a frame of a run without a fit that has
        blurred frames in it, between two fitted frames: its camera interpolated between
        theirs), 'reinitialised' (a confirmed wide search).

    Notes
    -----
    An operator camera's frame is fitted from the prediction (:func:`_predict`). A frame
    in motion blur (:func:`sharpness` below :data:`BLUR_RATIO` of the recent good frames')
    is never re-initialised: its fit is kept if it is weak but near the prediction
    (:data:`WEAK_FOUND`, :data:`WEAK_REACH_PX`), else the camera is held and, once the
    blur is over and the track found again, interpolated; a blur that outlasts
    ``max_blur_hold`` frames becomes the new sharpness reference. A sharp frame whose fit fails
    gets the wide search, and its result is taken only when the next frames confirm it
    (:data:`CONFIRM_FRAMES`).
    """
    T = int(n_frames)
    cams: list[Camera] = []
    out = TrackedCamera(None)
    get = _Frames(frames, T)
    rgb, lines, sharp0 = get(0)
    r = cb.refine_camera(initial, lines, model, free=cb.FREE_FULL)
    if r.ok and not _good(r):
        w = _wide_search(initial, lines, model)
        if w is not None and (w.found, -(w.residual_px or 99)) > (r.found, -(r.residual_px or 99)):
            w = cb.refine_camera(w.camera, lines, model, free=cb.FREE_FULL)
            r = w if w.ok else r
    first = r.camera
    out.frames.append(FrameStatus(0, "refined" if r.ok else "kept", r.residual_px, r.found,
                                  r.reason or ("" if _good(r) else "poor fit at the first frame")))
    cams.append(first)
    if progress:
        progress()
    if kind == "static":
        for t in range(1, T):
            cams.append(first)
            out.frames.append(FrameStatus(t, "refined", r.residual_px, r.found, "static: the first frame's fit"))
            if progress:
                progress()
    else:
        sharp_ref = [sharp0] if (sharp0 is not None and _good(r)) else []
        blur_flags = [False]

        def blurred(s):
            return len(sharp_ref) > 0 and s < BLUR_RATIO * float(np.median(sharp_ref[-5:]))

        last_good, prev2, streak = first, None, 0
        held_in_blur = 0                                   # blurred frames in a row without a fit
        good_frame = [0 if _good(r) else None, None]       # the last sharp good fit's frame, its explained fraction
        kept_lines = {0: lines}

        def reference():
            if good_frame[0] is None:
                return None
            if good_frame[1] is None:
                good_frame[1] = explained(cams[good_frame[0]], kept_lines[good_frame[0]], model)
            return good_frame[1]

        for t in range(1, T):
            get.forget_before(t)
            rgb, lines, sharp = get(t)
            # a view of bare grass is as unsharp as a blur, but shows no line pixels: it keeps the camera
            blur = blurred(sharp) and lines.count >= _min_line_pixels(rgb)
            rebased = ""
            if blur and held_in_blur >= max_blur_hold:
                # blurred for longer than a pan lasts: this is how sharp the camera now is
                rebased = (f"blurred for {held_in_blur} frames without a fit: sharpness {sharp:.0f} "
                           "taken as the camera's new reference; ")
                sharp_ref[:] = [sharp]
                blur, held_in_blur = False, 0
            if not blur:
                held_in_blur = 0                           # "in a row": any frame that is not blurred ends it
            blur_flags.append(blur)
            guess = _predict(cams[-1], prev2)
            r = _track_step(guess, lines, model)
            if _good(r):
                cams.append(r.camera)
                out.frames.append(FrameStatus(t, "refined", r.residual_px, r.found))
                prev2 = cams[-2]
                last_good, streak, held_in_blur = r.camera, 0, 0
                if not blur:
                    sharp_ref.append(sharp)
                    good_frame[:] = [t, None]
                    kept_lines.clear()
                    kept_lines[t] = lines
            elif blur:
                why = f"motion blur (sharpness {sharp:.0f}, {sharp / np.median(sharp_ref[-5:]):.0%} of the recent frames')"
                moved = _moved_px(guess, r.camera, model) if r.ok else float("inf")
                if (r.ok and r.residual_px is not None and r.residual_px <= LOST_RESIDUAL_PX
                        and r.found >= WEAK_FOUND and moved <= WEAK_REACH_PX):
                    cams.append(r.camera)
                    out.frames.append(FrameStatus(t, "refined", r.residual_px, r.found,
                                                  f"{why}: a weak fit ({r.found:.0%} on a line, {moved:.1f} px "
                                                  "from the prediction) kept"))
                    prev2 = cams[-2]
                    last_good, streak, held_in_blur = r.camera, 0, 0
                else:
                    cams.append(cams[-1])
                    held_in_blur += 1
                    fit = r.reason or f"{r.found:.0%} on a line"
                    out.frames.append(FrameStatus(t, "kept", r.residual_px, r.found,
                                                  f"{why}: no fit near the prediction ({fit}); "
                                                  "the camera is held, no wide search in a blurred frame"))
                    prev2 = None
                    streak += 1
            elif not r.ok and lines.count < _min_line_pixels(rgb):
                cams.append(cams[-1])
                out.frames.append(FrameStatus(t, "kept", None, r.found, r.reason))
                prev2 = None
                streak += 1
            else:
                # line pixels, but the model is off them: the camera moved while it was not fitted
                w = _search(last_good, lines, model, streak)
                ok, why = (_confirmed(w, t, get, model, blurred, reference()) if _good_reinit(w)
                           else (False, "the wide search found no fit"))
                lost = (r.reason.split(';')[0] if not r.ok else
                        f"track lost (residual {r.residual_px or float('nan'):.2f} px, {r.found:.0%} on a line)")
                if ok:
                    cams.append(w.camera)
                    out.frames.append(FrameStatus(t, "reinitialised", w.residual_px, w.found,
                                                  f"{rebased}{lost} after {streak} frame(s) without a fit; "
                                                  f"re-initialised by a wide search, {why}"))
                    last_good, streak = w.camera, 0
                else:
                    cams.append(cams[-1])
                    out.frames.append(FrameStatus(t, "kept" if not r.ok else "lost", r.residual_px, r.found,
                                                  f"{rebased}{lost}; {why}; the previous camera is kept"))
                    streak += 1
                prev2 = None
            if progress:
                progress()
        _fill_blur_gaps(cams, out.frames, blur_flags)
    out.cameras = CameraSequence.from_cameras(cams, kind=kind, name=initial.name)
    out.cameras.meta = {"calibrated": "pitch markings"}
    return out


def reprojection_errors(est: CameraSequence, true: CameraSequence, model: cb.PitchModel,
                        spacing: float = 0.5, frames=None) -> np.ndarray:
    """Pixel distances between the model's points as the estimated and true cameras project them.

    Every frame's (or those of ``frames``) model points inside the true camera's image
    count; shape (N,) pixels.
    """
    P, _ = model.samples(spacing)
    out = []
    for t in (range(len(true)) if frames is None else frames):
        ct, ce = true.at(t), est.at(t)
        v = cb._visible(ct, P)
        if v.any():
            out.append(np.linalg.norm(ct.project(P[v])[0] - ce.project(P[v])[0], axis=1))
    return np.concatenate(out) if out else np.zeros(0)


def read_session_init(path: str | Path, session) -> dict:
    """``{camera index: (frame, image (N, 2), pitch (N, 2))}`` from ``{"cameras": {NAME: {"frame", "points"}}}``."""
    path = Path(path)
    doc = cb.read_json(path)
    cams = doc.get("cameras") if isinstance(doc, dict) else None
    if not isinstance(cams, dict):
        raise DataError(path, "field 'cameras' must map camera names to {\"frame\": F, \"points\": [...]}")
    out = {}
    for name, entry in cams.items():
        if name not in session.camera_names:
            raise DataError(path, f"field 'cameras.{name}': the session has no such camera "
                                  f"({', '.join(session.camera_names)})")
        f = entry.get("frame", 0) if isinstance(entry, dict) else None
        if f != 0:
            raise DataError(path, f"field 'cameras.{name}.frame' is {f!r}; tracking starts at frame 0")
        uv, xy = cb.correspondences_from(entry, path, f"cameras.{name}.points")
        out[session.camera_index(name)] = (0, uv, xy)
    return out


def calibrate_session(session, init: dict | None = None, model: cb.PitchModel | None = None,
                      cameras: list | None = None, progress: bool = True) -> dict:
    """Calibrate every camera with footage of a session from its pitch markings.

    Parameters
    ----------
    session : Session
    init : dict, optional
        :func:`read_session_init`; cameras it leaves out start from the session's
        calibration at frame 0.
    model : PitchModel, optional
    cameras : list of int, optional
        Camera indices (default: all with footage).
    progress : bool

    Returns
    -------
    dict
        ``{camera index: TrackedCamera}``.
    """
    from tqdm import tqdm

    model = model or cb.pitch_model()
    init = init or {}
    idx = [c for c in (cameras if cameras is not None else range(session.n_cameras)) if session.has_footage(c)]
    has_mattes = "mattes" in session.array_names
    bar = tqdm(total=len(idx) * session.n_frames, desc="calibrate", unit="frame", disable=not progress)
    out = {}
    try:
        for c in idx:
            seq = session.cameras[c]
            if c in init:
                _, uv, xy = init[c]
                cam0, _ = cb.initial_camera(uv, xy, tuple(seq.size), where=f"init: camera {seq.name}")
                cam0.name = seq.name
            else:
                g = seq.at(0)
                # the principal point prior: the image centre, whatever the given calibration says
                K = g.K.copy()
                K[0, 2], K[1, 2] = (g.width - 1) / 2, (g.height - 1) / 2
                cam0 = Camera(K, g.dist, g.R, g.t, g.size, seq.name)

            def frames(t, c=c):
                ex = np.asarray(session.matte(t, c)) if has_mattes else None
                return session.frame(t, c), ex

            bar.set_postfix_str(seq.name)
            out[c] = track_camera(frames, cam0, model, kind=seq.kind, n_frames=session.n_frames,
                                  progress=lambda: bar.update(1))
    finally:
        bar.close()
    return out


def store_calibration(session, tracked: dict) -> None:
    """Make the estimate the session's calibration (the pipeline's), beside the true one.

    The calibration it replaces is kept, once, as the ``calibration_given`` JSON product;
    the per-frame statuses go to the ``calibration`` product (the command records the
    stage: :func:`workbench.pipeline.record_calibrate`).
    """
    from workbench.session import store as _store

    if not session.has("calibration_given"):
        session.put_json("calibration_given", {"cameras": [_store.camera_to_json(c) for c in session.cameras]})
    cams = list(session.cameras)
    for c, tr in tracked.items():
        cams[c] = tr.cameras
    session.cameras = cams
    session.put_json("calibration", {"method": "pitch markings (workbench.capture.calibrate)",
                                     "cameras": {session.camera_names[c]: {
                                         "reinitialisations": tr.reinitialisations, "kept": tr.kept,
                                         "frames": [f.as_dict() for f in tr.frames]} for c, tr in tracked.items()}})


def run_session_calibration(args, record=None) -> int:
    """``workbench calibrate SESSION [--init FILE] [--json]`` (see :mod:`workbench.capture.cli_calibrate`).

    ``record(session, camera_names)``, if given, records the stage once the estimate is stored
    (the command passes :func:`workbench.pipeline.record_calibrate`)."""
    from workbench.session import open_session
    from workbench.session.store import check_writable

    session = open_session(args.session)
    check_writable(session.path)
    length, width = cb.parse_pitch_size(args.pitch)
    model = cb.pitch_model(length, width)
    init = read_session_init(args.init, session) if args.init else None
    names = getattr(args, "cameras", None)
    idx = None
    if names:
        idx = []
        for n in names.split(","):
            if n not in session.camera_names:
                raise DataError(session.session_file, f"--cameras: the session has no camera {n!r} "
                                                      f"(field 'cameras': {', '.join(session.camera_names)})")
            idx.append(session.camera_index(n))
    if not any(session.has_footage(c) for c in (idx if idx is not None else range(session.n_cameras))):
        raise DataError(session.session_file, "no camera has footage (no 'frames' array, no 'video_<camera>' "
                                              "product): calibration reads the pitch markings in the images")
    given = [session.cameras[c] for c in range(session.n_cameras)]
    tracked = calibrate_session(session, init, model, idx, progress=not args.no_progress)
    report = {}
    for c, tr in tracked.items():
        name = session.camera_names[c]
        rec = {"kind": tr.cameras.kind, "reinitialisations": tr.reinitialisations, "kept_frames": tr.kept,
               "median_line_residual_px": _median([f.residual_px for f in tr.frames])}
        if session.cameras_true is not None:
            e = reprojection_errors(tr.cameras, session.cameras_true[c], model)
            g = reprojection_errors(given[c], session.cameras_true[c], model)
            T = len(tr.cameras)
            tenth = max(T // 10, 1)
            first = reprojection_errors(tr.cameras, session.cameras_true[c], model, frames=range(tenth))
            last = reprojection_errors(tr.cameras, session.cameras_true[c], model, frames=range(T - tenth, T))
            rec.update(median_px=_stat(e, 50), p95_px=_stat(e, 95),
                       given_median_px=_stat(g, 50), given_p95_px=_stat(g, 95),
                       first_tenth_median_px=_stat(first, 50), last_tenth_median_px=_stat(last, 50))
        report[name] = rec
    store_calibration(session, tracked)
    if record is not None:
        record(session, [session.camera_names[c] for c in tracked])
    if args.json:
        print(json.dumps({"session": str(session.path), "cameras": report}))
    else:
        for name, r in report.items():
            vs = (f"; against the truth median {r['median_px']:.2f} px, p95 {r['p95_px']:.2f} px "
                  f"(the given calibration: {r['given_median_px']:.2f}, {r['given_p95_px']:.2f})"
                  if "median_px" in r and r["median_px"] is not None else "")
            lr = r["median_line_residual_px"]
            print(f"{name} ({r['kind']}): line residual {'n/a' if lr is None else f'{lr:.2f}'} px, "
                  f"{r['reinitialisations']} re-initialisations, {r['kept_frames']} frames kept{vs}")
        print("the estimate is now the session's calibration (the given one kept as 'calibration_given')")
    return 0


def _stat(e: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(e, q)), 4) if len(e) else None


def _median(v) -> float | None:
    v = [x for x in v if x is not None]
    return round(float(np.median(v)), 4) if v else None
