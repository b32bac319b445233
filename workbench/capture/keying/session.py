"""Keying of a session: plates per static camera, registration per operator camera.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Iterator

import numpy as np

from workbench.capture.keying.checks import check_frame
from workbench.capture.keying.cleaning import grass_area
from workbench.capture.keying.colour import GRASS, fit_pitch_colour_model
from workbench.capture.keying.frame import key_frame
from workbench.capture.keying.geometry import (
    enclosed_paint,
    ground_regions,
    marking_agreement,
    marking_mask,
    player_height_px,
)
from workbench.capture.keying.params import KeyingParams
from workbench.capture.keying.plates import background_plate, temporal_median
from workbench.capture.keying.registration import (
    WarpedPlate,
    _calib_homography,
    _grey_small,
    _register_pair,
    frame_sharpness,
    plate_bounds,
    register_homography,
    sharp_plate_frames,
    warped_background,
)
from workbench.errors import DataError

__all__ = ["iter_keyed", "key_session"]


def _static_camera(seq):
    """One camera for a static camera's whole sequence: the per-frame median of its parameters.

    The given calibration of a static camera may be wrong in a window of frames (wrong
    framing); the median over frames is the calibration of the majority.
    """
    from scipy.spatial.transform import Rotation

    from workbench.capture.camera import Camera

    K = np.median(seq.K, axis=0)
    dist = np.median(seq.dist, axis=0)
    C = np.median(seq.centres, axis=0)
    R = Rotation.from_matrix(seq.R).mean().as_matrix() if len(seq.R) > 1 else seq.R[0]
    # a robust mean: drop frames far from the mean rotation, average again
    if len(seq.R) > 2:
        ang = np.linalg.norm((Rotation.from_matrix(seq.R) * Rotation.from_matrix(R).inv()).as_rotvec(), axis=1)
        good = ang <= np.median(ang) * 3 + 1e-6
        R = Rotation.from_matrix(seq.R[good]).mean().as_matrix()
    return Camera(K, dist, R, -R @ C, tuple(seq.size), seq.name)


def _calibration_candidates(seq, max_candidates: int = 4, tol_deg: float = 0.05, median=None):
    """Distinct calibrations of a static camera's sequence: its median camera (``median``,
    :func:`_static_camera`, when it is at hand), then one per cluster of rotations."""
    from scipy.spatial.transform import Rotation

    out = [median if median is not None else _static_camera(seq)]
    rots = Rotation.from_matrix(seq.R)
    reps: list[int] = []
    for t in range(len(seq.R)):
        if all(np.degrees((rots[t] * rots[r].inv()).magnitude()) > tol_deg for r in reps):
            reps.append(t)
        if len(reps) >= max_candidates:
            break
    out += [seq.at(t) for t in reps]
    return out


def _frames_in_order(session, c: int, wanted: Iterable[int]) -> Iterator[tuple[int, np.ndarray]]:
    """Read the wanted frames of one camera in increasing order, decoding forward (no seeks)."""
    wanted = sorted(set(int(t) for t in wanted))
    if not wanted:
        return
    last = wanted[-1]
    want = set(wanted)
    # MJPEG: decoding a frame costs ~13 ms at 1080p, a seek ~85 ms; read through gaps under 6
    t = wanted[0]
    while t <= last:
        if t in want:
            yield t, session.frame(t, c)
            t += 1
            continue
        nxt = min(x for x in wanted if x > t)
        if nxt - t < 6:
            session.frame(t, c)
            t += 1
        else:
            t = nxt


LOSSLESS_FOURCC = ("FFV1",)
"""Video codecs (FourCC) whose footage keeps full-resolution chroma: ``KeyingParams.restore_chroma``
``"auto"`` leaves them as decoded."""


def _chroma_for(session, c: int, params: KeyingParams) -> KeyingParams:
    """``params`` with ``restore_chroma`` ``"auto"`` resolved for camera ``c``: ``"on"`` when its
    footage is a video in a lossy codec (4:2:0 chroma), ``"off"`` for lossless footage."""
    if params.restore_chroma != "auto":
        return params
    fourcc = session.footage_fourcc(c)
    on = fourcc is not None and fourcc.upper() not in LOSSLESS_FOURCC
    return dataclasses.replace(params, restore_chroma="on" if on else "off")


def iter_keyed(session, cameras=None, frames=None, params: KeyingParams = KeyingParams(), plate: str = "auto",
               progress: bool = False, timings: dict | None = None, levels: bool = False
               ) -> Iterator[tuple[int, int, np.ndarray]]:
    """Key a session's footage, one camera after another; yields ``(t, c, matte)``.

    The ground region and the support of every calibration stand on the grass rectangle of
    the pitch (centred on the origin: a synthetic session), or on an imported recording's
    capture volume (``meta["capture_volume"]``), whose world origin may be anywhere; an
    inferred volume (a box that takes in the stands around a pitch) is further limited, per
    image, to the floor it shows (:func:`_floor_limit`).

    Static cameras: a colour model and a plate from ``plate_frames`` frames spread over
    the sequence; of the distinct calibrations the session gives the camera (a
    wrong-framing window makes two), the one whose projected markings fit the plate
    (:func:`marking_agreement`) gives the ground region and the markings; then every
    frame is keyed against the plate. Operator cameras: per frame, the region and
    markings from that frame's given calibration, a colour model from the first frame,
    and a warped plate from the "hub" frames (every ``plate_stride_s``) within
    ``plate_window_s``, registered to the keyed frame by ECC (frame -> nearest hub ->
    hub; hub links initialised by chains of shorter ones). Frames are decoded forward
    only (a seek in Motion-JPEG costs about six decodes), so an operator camera holds the
    frames of one ``plate_window_s`` plus ``2 plate_window_s / plate_stride_s`` hub frames
    in memory (about 36 frames, 220 MB, at 25 Hz and 1920 x 1080).

    Parameters
    ----------
    session : workbench.session.model.Session
        With RGB footage (``Session.frame``).
    cameras : sequence of int or str, optional
        Default all.
    frames : sequence of int, optional
        Default all.
    params : KeyingParams
    plate : {"auto", "median", "none"}
        ``"auto"``: plates for every camera (a static camera's given plate,
        ``plate_<camera>``, when the session has one, else the temporal median; operator
        warped); ``"median"``: the same, but a static camera's given plate is ignored (the
        temporal median always); ``"none"``: chroma key and projected markings only.
    progress : bool
        A progress bar over frames.
    timings : dict, optional
        Filled with seconds spent: ``read_s`` (decoding), ``model_s`` (colour models and
        their tables), ``plate_s`` (static plates; operator plate bounds), ``register_s``
        (ECC), ``geometry_s`` (regions, markings, calibration choice), ``key_s``
        (:func:`key_frame`), with ``key_frame_s`` the list of per-frame times,
        ``frames`` keyed and ``calibration_agreement`` per static camera.
    levels : bool
        Yield matte levels instead of the matte: uint8, 2 the matte (sure foreground), 1
        its unsure band (:func:`~workbench.capture.keying.difference.unsure_band`), 0
        background.

    Yields
    ------
    t : int
    c : int
        Camera index.
    matte : ndarray of bool, shape (H, W)
        (uint8 levels with ``levels``)
    """
    from tqdm import tqdm

    if plate not in ("auto", "median", "none"):
        raise ValueError(f"plate must be 'auto', 'median' or 'none', got {plate!r}")
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    for t in sel:
        if not 0 <= t < T:
            raise IndexError(f"frame {t} outside 0..{T - 1}")
    tm = timings if timings is not None else {}
    for k in ("model_s", "plate_s", "register_s", "geometry_s", "key_s", "read_s"):
        tm.setdefault(k, 0.0)
    tm.setdefault("frames", 0)
    bar = tqdm(total=len(sel) * len(cams), desc="key", unit="frame", disable=not progress)
    try:
        for c in cams:
            seq = session.cameras[c]
            p_c = _chroma_for(session, c, params)
            if seq.kind == "static":
                gen = _key_static(session, c, sel, p_c, plate, tm, levels)
            else:
                gen = _key_operator(session, c, sel, p_c, plate, tm, levels)
            for t, m in gen:
                bar.update(1)
                tm["frames"] += 1
                yield t, c, m
    finally:
        bar.close()


def _ground_rect(session):
    """The ground rectangle the keying's regions stand on: an imported recording's capture
    volume (``meta["capture_volume"]["region"]``, given or inferred by ``workbench import``:
    its world origin may be anywhere, a corner flag or a checkerboard), else None (the
    pitch's boards, centred on the origin: a synthetic session)."""
    vol = (session.meta.get("capture_volume") or {}).get("region")
    if vol is None:
        return None
    (x0, x1), (y0, y1) = vol[0], vol[1]
    return (float(x0), float(x1)), (float(y0), float(y1))


def _region_for(cam, params: KeyingParams, rect=None):
    """The ground region of a calibration (:func:`ground_region`) and the image of the grass
    up to ``support_height_m`` (:func:`keep_supported`; None when 0), the rays cast once,
    over ``rect`` (:func:`_ground_rect`; None: the pitch)."""
    W = cam.size[0]
    vols = [(params.region_height_m, params.region_margin * W)]
    if params.support_height_m > 0:
        vols.append((params.support_height_m, params.support_margin * W))
    out = ground_regions(cam, vols, rect=rect)
    return out[0], (out[1] if len(out) > 1 else None)


def _floor_only(session) -> bool:
    """Whether the keying's regions are limited to the floor the footage shows
    (:func:`_floor_limit`): an imported recording whose capture volume was inferred (the
    ground seen by enough cameras, a box that takes in the stands around a pitch)."""
    return (session.meta.get("capture_volume") or {}).get("source") == "inferred"


def _floor_limit(image: np.ndarray, model, params: KeyingParams, player_px: float) -> np.ndarray:
    """The floor an image shows, and a person's height above it: where a player may be.

    The area the floor's colour encloses (:func:`~workbench.capture.keying.cleaning.grass_area`
    of the colour model's grass, closed over ``chroma_area_px``: lines, players and their
    shadows inside; boards and stands out), grown upwards in the image by 1.5 times
    ``player_px``, so that a player in front of the boards keeps his head.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        RGB: a static camera's plate, or an operator camera's frame.
    model : PitchColourModel
    params : KeyingParams
    player_px : float
        A person's height in the image, pixels (:func:`player_height_px`); NaN: not grown.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    W = image.shape[1]
    floor = grass_area(model.classify(image) == GRASS, params.chroma_area_px * W / 1920.0)
    up = int(np.ceil(1.5 * player_px)) if np.isfinite(player_px) and player_px > 0 else 0
    if up > 0:
        # anchored at the kernel's top row: a floor pixel sets the pixels above it
        floor = cv2.dilate(floor.view(np.uint8), np.ones((up + 1, 1), np.uint8), anchor=(0, 0)) > 0
    return floor


def _given_plate(session, c: int) -> np.ndarray | None:
    """The session's given plate of camera c (``plate_<camera>``, from ``workbench import``),
    RGB (H, W, 3) uint8, or None (:func:`workbench.session.recording.session_plate`)."""
    from workbench.session.recording import session_plate

    return session_plate(session, c)


def _levels(res, levels: bool):
    """:func:`key_frame`'s matte, or (``levels``, called with ``details``) its uint8 levels."""
    if not levels:
        return res
    m, parts = res
    return m.view(np.uint8) * np.uint8(2) + parts["unsure"].view(np.uint8)


def _key_static(session, c, sel, params, plate_mode, tm, levels=False):
    T = session.n_frames
    name = session.camera_names[c]
    cam = _static_camera(session.cameras[c])
    ph = player_height_px(cam)
    params = dataclasses.replace(params, open_px=params.opening_for(ph))
    t0 = time.perf_counter()
    rect = _ground_rect(session)
    region, support = _region_for(cam, params, rect)
    tm["geometry_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    given = _given_plate(session, c) if plate_mode == "auto" else None
    if given is not None:
        check_frame(given, f"{session.name} plate_{name}", size=cam.size)
        imgs, ids = [], []
    else:
        n = min(params.plate_frames, T)
        ids = sorted(set(np.linspace(0, T - 1, n).round().astype(int).tolist()))
        imgs = [f for _, f in _frames_in_order(session, c, ids)]
    tm["read_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = given if given is not None else (temporal_median(imgs) if plate_mode != "none" else imgs[len(imgs) // 2])
    tm["plate_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    # the colour model from the plate (no players in it), in the ground region
    model = fit_pitch_colour_model(ref, region=region, params=params, source=f"{session.name} {name}")
    tm["model_s"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    # the given calibration of a static camera may hold two (a wrong-framing window):
    # take the one whose markings fit the footage
    best = None
    paint = enclosed_paint(ref, model)
    for cand in _calibration_candidates(session.cameras[c], median=cam):
        mk = marking_mask(cand, tolerance_px=params.line_tolerance_px)
        a = marking_agreement(ref, model, mk, paint=paint)
        a = -1.0 if not np.isfinite(a) else a
        if best is None or a > best[0]:
            best = (a, cand, mk)
    if best is not None and best[1] is not cam:
        cam = best[1]
        region, support = _region_for(cam, params, rect)
    markings = best[2] if best is not None else marking_mask(cam, tolerance_px=params.line_tolerance_px)
    if _floor_only(session):
        floor = _floor_limit(ref, model, params, ph)
        region = region & floor
        support = support & floor if support is not None else None
    agree = best[0] if best is not None else float("nan")
    tm.setdefault("calibration_agreement", {})[name] = round(agree, 3) if best is not None else None
    tm["geometry_s"] += time.perf_counter() - t0
    bp = None
    t0 = time.perf_counter()
    if plate_mode != "none":
        # a given plate is the empty scene: nothing to paint over (a small object on the
        # pitch would otherwise be painted over and key in every frame)
        area = params.stood_area * ph * ph if np.isfinite(ph) and given is None else 0.0
        # white kits standing still look like paint: off markings that fit, they are players
        trusted = agree >= params.marking_trust
        bp = background_plate([], model, ids, source=f"{session.name} {name} plate", repair_area_px=area,
                              image=ref, markings=markings if trusted else None,
                              off_px=params.off_marks * cam.size[0])
        tm.setdefault("stood_px", {})[name] = int(bp.stood.sum()) if bp.stood is not None else 0
    tm["plate_s"] += time.perf_counter() - t0
    del imgs
    for t, f in _frames_in_order(session, c, sel):
        t0 = time.perf_counter()
        m = _levels(key_frame(f, model, region, plate=bp, markings=markings, params=params, source=f"{name} frame {t}",
                              details=levels, support=support), levels)
        tm["key_s"] += time.perf_counter() - t0
        tm.setdefault("key_frame_s", []).append(time.perf_counter() - t0)
        yield t, m


def _key_operator(session, c, sel, params, plate_mode, tm, levels=False):
    T = session.n_frames
    name = session.camera_names[c]
    seq = session.cameras[c]
    rate = float(session.rate_hz)
    stride = max(1, int(round(params.plate_stride_s * rate)))
    W_ = max(stride, int(round(params.plate_window_s * rate)))
    gap = max(1, int(round(params.plate_min_gap_s * rate)))
    use_plate = plate_mode != "none"
    hubs_all = list(range(0, T, stride))
    rect = _ground_rect(session)
    floor_only = _floor_only(session)

    def hubs_for(t):
        """Plate frames of frame t, nearest first."""
        return sorted((h for h in hubs_all if gap <= abs(h - t) <= W_), key=lambda h: (abs(h - t), h))

    def nearest_hub(t):
        return min(hubs_all, key=lambda h: (abs(h - t), h))

    need_hubs = sorted({h for t in sel for h in hubs_for(t)}) if use_plate else []
    # the nearest hub of a keyed frame is its registration anchor, even when too close to sample
    anchors = sorted({nearest_hub(t) for t in sel}) if use_plate else []
    wanted = sorted(set(sel) | set(need_hubs) | set(anchors))
    sel_set = set(sel)
    hub_full: dict[int, np.ndarray] = {}
    hub_range: dict[int, tuple] = {}
    small: dict[int, np.ndarray] = {}
    sharp: dict[int, float] = {}        # frame_sharpness of the reduced grey frames
    pending: dict[int, np.ndarray] = {}
    links: dict[tuple, tuple] = {}      # (a, b) -> (H a->b, ecc)
    model = None
    scale = params.register_scale

    def hub_link(a, b):
        """H hub a -> hub b (direct ECC, initialised by the chain of neighbouring links)."""
        if (a, b) in links:
            return links[(a, b)]
        if a == b:
            return np.eye(3), 1.0
        if (b, a) in links:
            # the link the other way, inverted: half the hub links without an ECC of their own
            Hr, cc = links[(b, a)]
            Hm = np.linalg.inv(Hr)
            links[(a, b)] = (Hm / Hm[2, 2], cc)
            return links[(a, b)]
        step = stride if b > a else -stride
        if abs(b - a) <= stride:
            Hm, cc = _register_pair(small[a], small[b], _calib_homography(seq, a, b), scale, params.register_eps)
        else:
            Hp, ccp = hub_link(a, b - step)
            Hs, ccs = hub_link(b - step, b)
            init = Hs @ Hp
            Hm, cc = register_homography(small[a], small[b], init=init, scale=scale, pre_scaled=True,
                                         eps=params.register_eps)
            if cc < min(ccp, ccs) - 0.05:
                Hm, cc = init / init[2, 2], min(ccp, ccs)
        links[(a, b)] = (Hm, cc)
        return Hm, cc

    def key_one(t):
        nonlocal model
        f = pending.pop(t)
        cam = seq.at(t)
        t0 = time.perf_counter()
        region, support = _region_for(cam, params, rect)
        markings = marking_mask(cam, tolerance_px=params.line_tolerance_px)
        tm["geometry_s"] += time.perf_counter() - t0
        if model is None:
            t0 = time.perf_counter()
            model = fit_pitch_colour_model(f, region=region, params=params, source=f"{session.name} {name}")
            tm["model_s"] += time.perf_counter() - t0
        if floor_only:
            t0 = time.perf_counter()
            floor = _floor_limit(f, model, params, player_height_px(cam))
            region = region & floor
            support = support & floor if support is not None else None
            tm["geometry_s"] += time.perf_counter() - t0
        wp = None
        hs = hubs_for(t) if use_plate else []
        if hs:
            t0 = time.perf_counter()
            h0 = nearest_hub(t)
            H_t, cc_t = (np.eye(3), 1.0) if h0 == t else _register_pair(small[t], small[h0],
                                                                         _calib_homography(seq, t, h0), scale,
                                                                         params.register_eps)
            frames_, homs = [], []
            if cc_t >= params.min_ecc:
                for h in hs:
                    Hh, cch = hub_link(h0, h)
                    if cch >= params.min_ecc:
                        frames_.append(h)
                        homs.append(Hh @ H_t)
            # smeared plate frames (a fast pan) show no lines: left out
            keep = sharp_plate_frames([sharp[h] for h in frames_], params.plate_min_sharpness)
            frames_, homs = [frames_[i] for i in keep], [homs[i] for i in keep]
            tm["register_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            if params.operator_key == "rules":
                for h in frames_:
                    if h not in hub_range:
                        hub_range[h] = plate_bounds(hub_full[h], model, params.range_tolerance)
                wp = WarpedPlate([hub_full[h] for h in frames_], homs, list(frames_),
                                 [hub_range[h] for h in frames_])
            else:
                wp = WarpedPlate([hub_full[h] for h in frames_], homs, list(frames_))
            tm["plate_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ph = player_height_px(cam)
        p_t = dataclasses.replace(params, open_px=params.opening_for(ph))
        if params.operator_key == "unmix" and wp is not None and len(wp):
            bp = warped_background(f, wp, model, region, markings, p_t, ph, source=f"{name} frame {t}")
            tm["plate_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            m = _levels(key_frame(f, model, region, plate=bp, params=p_t, source=f"{name} frame {t}", details=levels,
                                  support=support), levels)
        else:
            m = _levels(key_frame(f, model, region, plate=wp, markings=markings, params=p_t, source=f"{name} frame {t}",
                                  details=levels, support=support), levels)
        tm["key_s"] += time.perf_counter() - t0
        tm.setdefault("key_frame_s", []).append(time.perf_counter() - t0)
        return m

    t_read = time.perf_counter()
    for k, f in _frames_in_order(session, c, wanted):
        small[k] = _grey_small(f, scale)
        sharp[k] = frame_sharpness(small[k])
        if k in sel_set:
            pending[k] = f
        if use_plate and k in need_hubs:
            hub_full[k] = f
        tm["read_s"] += time.perf_counter() - t_read
        # key every pending frame whose plate frames have all been read
        for t in sorted(pending):
            if not use_plate or max(hubs_for(t), default=-1) <= k:
                yield t, key_one(t)
            else:
                break
        # forget what no pending or future frame needs
        lo = min(list(pending) + [x for x in sel if x > k], default=T) - W_ - stride
        for d in (hub_full, small, sharp, hub_range):
            for key in [x for x in d if x < lo]:
                del d[key]
        for key in [x for x in links if x[0] < lo or x[1] < lo]:
            del links[key]
        t_read = time.perf_counter()
    for t in sorted(pending):
        yield t, key_one(t)


def key_session(session, cameras=None, frames=None, params: KeyingParams = KeyingParams(), plate: str = "auto",
                progress: bool = False, store: str | None = None, timings: dict | None = None):
    """Key a session: mattes from its RGB footage (:func:`iter_keyed`).

    Parameters
    ----------
    session : workbench.session.model.Session
    cameras : sequence of int or str, optional
        Default all.
    frames : sequence of int, optional
        Default all (in increasing order in the result).
    params : KeyingParams
    plate : {"auto", "median", "none"}
    progress : bool
    store : str, optional
        Write the mattes (all frames and cameras required) as a session array of this
        name, e.g. ``"mattes_keyed"``, and return the stored array instead of holding the
        stack in memory. Not a stage record: the pipeline's ``keying`` stage
        (:func:`workbench.capture.keying_stage.key_footage`) writes its arrays (the
        matte and, with a band, the matte plus its unsure band), and only that is what
        :func:`workbench.pipeline.record` records as the stage.
    timings : dict, optional
        See :func:`iter_keyed`.

    Returns
    -------
    ndarray of bool, shape (T', C', H, W)
        Frames and cameras in the order asked (frames sorted), or the stored array.
    """
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    size = session.image_size
    if size is None:
        raise DataError(session.path, "cameras have different image sizes; key them one at a time")
    W, H = size
    ti = {t: i for i, t in enumerate(sel)}
    ci = {c: j for j, c in enumerate(cams)}
    gen = iter_keyed(session, cams, sel, params=params, plate=plate, progress=progress, timings=timings)
    if store is None:
        out = np.zeros((len(sel), len(cams), H, W), bool)
        for t, c, m in gen:
            out[ti[t], ci[c]] = m
        return out
    if len(sel) != T or len(cams) != session.n_cameras or cams != list(range(session.n_cameras)):
        raise ValueError("store= needs every frame and every camera, in order")
    with session.writer(store, (T, session.n_cameras, H, W), bool, layout="image",
                        attrs={"stage": "keying", "plate": plate}) as w:
        for t, c, m in gen:
            w[t, c] = m
    return session.array(store)
