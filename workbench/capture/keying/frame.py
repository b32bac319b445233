"""Keying of one frame (:func:`key_frame`): chroma key, difference key and clean-up combined.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.capture.keying.checks import _check_mask, check_frame
from workbench.capture.keying.chroma import restore_chroma_at
from workbench.capture.keying.cleaning import _reach_mask, clean_matte, grass_area, keep_supported
from workbench.capture.keying.colour import GRASS, PAINT, PitchColourModel
from workbench.capture.keying.difference import mixing_alpha, plate_difference_key, unmix_alpha, unsure_band
from workbench.capture.keying.params import KeyingParams
from workbench.capture.keying.plates import BackgroundPlate
from workbench.capture.keying.registration import WarpedPlate, _warped_stage1, _warped_stage2, warped_samples

__all__ = ["key_frame", "refine_boundary", "darker_than_shadow", "sample_median"]


def key_frame(frame: np.ndarray, model: PitchColourModel, region: np.ndarray | None = None,
              plate: BackgroundPlate | WarpedPlate | None = None, markings: np.ndarray | None = None,
              params: KeyingParams = KeyingParams(), source: str = "frame", details: bool = False,
              support: np.ndarray | None = None):
    """Key one frame: chroma key, difference key against the plate, combination, clean-up.

    A static camera's plate (:class:`BackgroundPlate`): :func:`plate_difference_key`
    (every pixel that differs from the plate beyond a shadow's change, its boundary by
    unmixing), then :func:`clean_matte` (small pieces within ``keep_near_px`` of a kept
    component stay). Otherwise (an operator camera's :class:`WarpedPlate`, or no plate)
    the rules (see the module docstring), per pixel of the ground region that is not grass
    (the grass is background; the pixels are tested as lists, not whole-image masks):

    - over a plate that is grass: foreground (the warped plate's samples may hold a slow
      player, so the colour decides);
    - over a plate that is not grass: foreground if it differs from the plate;
    - paint-coloured over a plate that shows paint is line (background), except, when the
      projected ``markings`` agree with the frame (:func:`marking_agreement` at least
      ``marking_trust``), off the markings inside the area the grass encloses;
    - a plate that is neither grass nor paint (or paint off trusted markings) inside the
      area the grass encloses is a player who stood still while the plate was taken: the
      colour decides, and his white parts within ``stood_reach`` are taken back;
    - without a plate (or where the warped plate has no sample): foreground inside the
      area the grass encloses (``chroma_area_px``), minus paint on trusted markings;
    - of the grass's colour class but darker than any shadow of the plate's grass
      (:func:`darker_than_shadow`, ``dark_ratio``): foreground (black boots, hair).

    Pixels keyed by the difference alone, and paint-coloured pixels where the warped
    plate showed paint, must survive an opening of radius ``diff_open_px`` of the whole
    foreground; then :func:`clean_matte`, and (operator) :func:`refine_boundary`.

    Last, with ``support``, components that do not stand on the ground go
    (:func:`keep_supported`, within :meth:`KeyingParams.support_reach_px` of one that does).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    model : PitchColourModel
    region : ndarray of bool, shape (H, W), optional
        Ground region (:func:`ground_region`); default the whole image.
    plate : BackgroundPlate or WarpedPlate, optional
        A static camera's plate, or an operator camera's warped frames (nearest first).
    markings : ndarray of bool, shape (H, W), optional
        :func:`marking_mask` of the given calibration.
    params : KeyingParams
        ``open_px=None`` (automatic) means no opening here: :func:`key_session` resolves
        it per camera.
    source : str
        Named in errors.
    details : bool
        Also return the intermediate masks.
    support : ndarray of bool, shape (H, W), optional
        The image of the grass up to ``support_height_m`` (:func:`ground_region`); default
        none: every component stays.

    Returns
    -------
    matte : ndarray of bool, shape (H, W)
    parts : dict, only with ``details``
        ``not_grass``, ``settled`` (agreeing with the plate at first sight),
        ``candidates`` (tested pixel by pixel), ``raw`` (before clean-up), ``unsure``
        (:func:`unsure_band` of the matte: the pixels next to it that differ from the
        plate; the static path gives only ``raw``, ``trusted`` and ``unsure``), all (H, W)
        bool; ``trusted`` (bool): whether the markings were used.

    Raises
    ------
    DataError
        A frame that is not (H, W, 3) uint8 or is all black, or a plate / region /
        markings / support of another size.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.capture.keying.colour import fit_pitch_colour_model
    >>> frame = np.empty((100, 120, 3), np.uint8); frame[:] = (70, 130, 55)
    >>> frame[30:70, 50:60] = (200, 30, 40)
    >>> model = fit_pitch_colour_model(frame)
    >>> int(key_frame(frame, model).sum())
    400
    """
    import cv2

    frame = check_frame(frame, source)
    shape = frame.shape[:2]
    Ww = shape[1]
    sup = _check_mask(support, shape, source, "support") if support is not None else None
    reach = params.support_reach_px(Ww)
    if isinstance(plate, BackgroundPlate):
        reg = _check_mask(region, shape, source, "region") if region is not None else None
        raw = plate_difference_key(frame, plate, params, reg, source)
        matte = clean_matte(raw, params.opening_for(None), params.close_px, params.area_floor(shape),
                            params.hole_ceiling(shape), params.keep_near_px)
        matte = keep_supported(matte, sup, reach, source)
        if details:
            img = plate.image
            return matte, {"raw": raw, "trusted": False,
                           "unsure": unsure_band(frame, matte, lambda ys, xs: img[ys, xs], params, reg)}
        return matte
    code = model.classify(frame)
    is_grass = code == GRASS
    not_grass = ~is_grass
    reg = _check_mask(region, shape, source, "region") if region is not None else None
    if reg is not None:
        not_grass &= reg
    cur_paint = code == PAINT
    # the area the grass encloses (lines bridged): players, lines, shadows; no boards
    inside = grass_area(is_grass, params.grass_area_px * Ww / 1920.0)
    mk = _check_mask(markings, shape, source, "markings") if markings is not None else None
    trusted = False
    if mk is not None:
        on_pitch = cur_paint & inside & not_grass
        n_paint = int(np.count_nonzero(on_pitch))
        trusted = n_paint > 0 and np.count_nonzero(on_pitch & mk) / n_paint >= params.marking_trust
    off_marks = np.zeros(shape, bool)
    if trusted:
        # clearly off the markings: the calibration is worse towards the image edges
        r = max(1, int(round(params.off_marks * Ww)))
        off_marks = cv2.dilate(mk.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) == 0

    solid = np.zeros(shape, bool)         # foreground as it is
    fragile = np.zeros(shape, bool)       # foreground if it survives the opening
    stood_seed = np.zeros(shape, bool)
    white = np.zeros(shape, bool)
    settled = cand_mask = None
    no_plate_px = None

    warped = isinstance(plate, WarpedPlate) and len(plate) > 0
    if warped:
        plate.ensure(model, params.range_tolerance)
        # only the pixels that are not grass are decided: as lists, not whole-image masks
        gy, gx = _nonzero(not_grass)
        g_paint, g_ins, g_off = _flags_at(gy, gx, cur_paint, inside, off_marks)
        g_settled, paint_count, n1 = _warped_stage1(frame, gy, gx, plate)
        z_pp = paint_count >= params.plate_paint_fraction * n1
        # settled pixels agree with the plate: background, unless (inside the grass) the
        # plate holds a player who stood still
        zone = g_settled & g_ins
        z_line = zone & g_paint & z_pp & ~g_off
        z_stood = zone & (~z_pp | g_off)
        stood_seed[gy[z_stood], gx[z_stood]] = True
        white[gy[z_line], gx[z_line]] = True
        solid[gy[z_stood], gx[z_stood]] = True
        # the rest is tested pixel by pixel
        cand = ~g_settled
        ys, xs = gy[cand], gx[cand]
        cp, ins, off = g_paint[cand], g_ins[cand], g_off[cand]
        if details:
            settled = np.zeros(shape, bool)
            settled[gy[g_settled], gx[g_settled]] = True
            cand_mask = np.zeros(shape, bool)
            cand_mask[ys, xs] = True
        pg, pp, matched, no_plate, pfrac, n_match = _warped_stage2(frame, xs, ys, plate, model, params)
        differs = ~matched
        # thin far lines and board edges alias and flicker: paint here in some plate
        # frames, or matching some of them, and grass in the others
        fr_paint = (cp & (pfrac > 0)) | (n_match > 0)
        nb = ~pg & ~no_plate
        # over grass the samples of a warped plate may hold a slow player, so colour alone decides
        by_chroma = pg.copy()
        by_diff = nb & differs
        line = cp & pp & ~(ins & off)
        stood = nb & ins & (~pp | off)
        by_chroma |= stood
        by_diff &= ~stood
        by_chroma &= ~line
        by_diff &= ~line
        wh = line & nb & ins
        stood_seed[ys[stood], xs[stood]] = True
        white[ys[wh], xs[wh]] = True
        f = by_diff | (by_chroma & fr_paint)
        sc = by_chroma & ~f
        solid[ys[sc], xs[sc]] = True
        fragile[ys[f], xs[f]] = True
        if no_plate.any():
            no_plate_px = (ys[no_plate], xs[no_plate])
        if params.dark_ratio > 0:
            # "grass" darker than any shadow of the plate's grass: dark kit (fragile: specks go)
            # (candidates: green below dark_ratio of the brightest grass, by OpenCV masks)
            lim = int(min(255.0, params.dark_ratio * model.max_brightness * model.green))
            low = cv2.inRange(frame, (0, 0, 0), (255, max(lim - 1, 0), 255)) if lim > 0 else None
            if low is not None:
                cv2.bitwise_and(low, is_grass.view(np.uint8), dst=low)
                if reg is not None:
                    cv2.bitwise_and(low, reg.view(np.uint8), dst=low)
            dy, dx = _nonzero(low.view(bool)) if low is not None else (np.zeros(0, np.int32),) * 2
            dk = darker_than_shadow(frame, dy, dx, plate, model, params.dark_ratio)
            fragile[dy[dk], dx[dk]] = True
    else:
        no_plate_px = _nonzero(not_grass)
    if no_plate_px is not None and len(no_plate_px[0]):
        # no plate: what the grass encloses (boards and stands are not grass either),
        # minus paint on trusted markings
        enclosed = grass_area(is_grass, params.chroma_area_px * Ww / 1920.0)
        py, px = no_plate_px
        keep = enclosed[py, px]
        if trusted:
            keep &= ~(mk[py, px] & cur_paint[py, px])
        solid[py[keep], px[keep]] = True
    # a standing player's white parts look like line paint to the plate
    reach = int(round(params.stood_reach * Ww))
    if reach > 0 and stood_seed.any() and white.any():
        back = _reach_mask(stood_seed, white, reach)
        solid |= back
    if fragile.any() and params.diff_open_px > 0:
        both = (solid | fragile).view(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * params.diff_open_px + 1,) * 2)
        fragile &= cv2.morphologyEx(both, cv2.MORPH_OPEN, k).view(bool)
    raw = solid | fragile
    matte = clean_matte(raw, params.opening_for(None), params.close_px, params.area_floor(shape),
                        params.hole_ceiling(shape))
    if warped and params.refine_px > 0:
        matte = refine_boundary(frame, matte, plate, params, model) & (region if region is not None else True)
    matte = keep_supported(matte, sup, reach, source)
    if details:
        if settled is None:
            settled = cand_mask = np.zeros(shape, bool)
        return matte, {"not_grass": not_grass, "settled": settled, "candidates": cand_mask,
                       "raw": raw, "trusted": bool(trusted),
                       "unsure": unsure_band(frame, matte, _background_at(plate if warped else None), params, reg)}
    return matte


def _nonzero(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero`` of a (H, W) bool mask (the same pixels, in the same row-major order)
    by ``cv2.findNonZero``, a fraction of the time on a full-HD mask; int32 (ys, xs)."""
    import cv2

    pts = cv2.findNonZero(np.ascontiguousarray(mask).view(np.uint8))
    if pts is None:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    pts = pts.reshape(-1, 2)
    return pts[:, 1].copy(), pts[:, 0].copy()


def _flags_at(ys: np.ndarray, xs: np.ndarray, *masks: np.ndarray) -> list[np.ndarray]:
    """Several (H, W) bool masks at pixels (N,): a list of (N,) bool, one a mask."""
    pos = ys.astype(np.intp) * masks[0].shape[1] + xs
    return [np.take(np.ascontiguousarray(m).reshape(-1), pos) for m in masks]


def _background_at(plate: WarpedPlate | None):
    """``background_at(ys, xs)`` for :func:`unsure_band`: the per-channel median of a warped
    plate's valid samples (NaN where none, and everywhere without a plate)."""
    def at(ys, xs):
        if plate is None:
            return np.full((len(ys), 3), np.nan, np.float32)
        smp, val = warped_samples(np.stack([xs, ys], axis=1), plate.frames, plate.homographies)
        out = np.full((len(ys), 3), np.nan, np.float32)
        has = val.any(axis=0)
        if has.any():
            out[has] = sample_median(smp[:, has], val[:, has])
        return out

    return at


def sample_median(samples: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The per-channel median of each pixel's valid warped samples.

    ``np.nanmedian``'s value exactly (the two middle samples' mean where their number is
    even), from one sort of the samples with the invalid ones last.

    Parameters
    ----------
    samples : ndarray of uint8, shape (S, N, 3)
        :func:`~workbench.capture.keying.registration.warped_samples`.
    valid : ndarray of bool, shape (S, N)
        Which samples count; at least one per pixel.

    Returns
    -------
    ndarray of float32, shape (N, 3)
        RGB, grey levels (halves where two samples are averaged).
    """
    s = np.where(valid[:, :, None], samples.astype(np.uint16), np.uint16(256))
    s.sort(axis=0)
    n, i = valid.sum(axis=0), np.arange(valid.shape[1])
    return (s[(n - 1) // 2, i].astype(np.float32) + s[n // 2, i].astype(np.float32)) * np.float32(0.5)


def _grass_samples(samples: np.ndarray, valid: np.ndarray, model: PitchColourModel | None) -> np.ndarray:
    """``valid`` narrowed to the samples the colour model calls grass, for each pixel that has
    one (S, N) bool: a player who stood in some plate frames is not the background there."""
    if model is None:
        return valid
    grass = (model.classify(samples) == GRASS) & valid
    return np.where(grass.any(axis=0)[None], grass, valid)


def darker_than_shadow(frame: np.ndarray, ys: np.ndarray, xs: np.ndarray, plate: WarpedPlate,
                       model: PitchColourModel, ratio: float) -> np.ndarray:
    """Which pixels are darker than any shadow of their background: ``f.p / p.p < ratio``.

    A shadow scales the background's colour (RGB) by the light it keeps; a pixel that keeps
    less than ``ratio`` of its background's brightness is no shadow but a dark object: black
    boots, hair, shorts, whose 4:2:0 chroma carries a tint of the grass and which the
    colour model calls shadowed grass. ``p`` is the per-channel median of the pixel's warped
    plate samples that are grass (of all valid ones where none is), ``f`` its colour.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    ys, xs : ndarray of int, shape (N,)
        The pixels to test.
    plate : WarpedPlate
    model : PitchColourModel
    ratio : float
        ``KeyingParams.dark_ratio``, dimensionless.

    Returns
    -------
    ndarray of bool, shape (N,)
        False where the pixel has no valid sample.
    """
    out = np.zeros(len(ys), bool)
    if not len(ys) or len(plate) == 0:
        return out
    smp, val = warped_samples(np.stack([xs, ys], axis=1), plate.frames, plate.homographies)
    has = val.any(axis=0)
    if not has.any():
        return out
    use = _grass_samples(smp[:, has], val[:, has], model)
    p = sample_median(smp[:, has], use)
    f = frame[ys[has], xs[has]].astype(np.float32)
    a = np.einsum("nk,nk->n", f, p) / (np.einsum("nk,nk->n", p, p) + np.float32(1.0))
    out[has] = a < np.float32(ratio)
    return out


def refine_boundary(frame: np.ndarray, matte: np.ndarray, plate: WarpedPlate, params: KeyingParams = KeyingParams(),
                    model: PitchColourModel | None = None) -> np.ndarray:
    """An operator camera's matte with its boundary pixels decided again by unmixing.

    The per-pixel rules of :func:`key_frame` decide a pixel by its colour class and by
    whether it matches the warped plate; a boundary pixel, half player and half grass,
    falls either way. Here every pixel within ``refine_px`` of the boundary (either
    side) is unmixed as ``F = alpha Fg + beta P`` in YCrCb with the chroma weighted by
    ``unmix_chroma`` (as :func:`unmix_key`): ``P`` the per-channel median of its warped
    plate samples (:func:`warped_samples`) that the colour model calls grass (of all its
    valid samples where none is: a slow player in some plate frames is not the
    background), ``Fg`` the colour of the nearest pixel at
    least ``refine_px + 1`` inside the matte. ``alpha`` is that fit's (:func:`unmix_alpha`,
    ``beta`` free), or the pure mix's (:func:`mixing_alpha`, ``beta = 1 - alpha``) where
    that is larger and the pure mix explains the pixel within ``mix_residual``: with
    ``beta`` free, the edge of dark hair or a dark boot, a mix of a colour close to black
    and the grass, reads as shadowed grass; a shadow next to a bright kit is no mix of the
    two and stays a shadow. Where ``Fg`` is darker than any shadow of ``P`` (brightness
    ratio below ``dark_ratio``), a shadow and a mix with ``Fg`` are the same direction and
    the free fit says nothing (the block's 4:2:0 chroma, half black, puts its alpha at
    0.5-1.3 on the grass outside a black edge): the pure mix's alpha is used.
    It is foreground when ``alpha`` exceeds ``alpha_threshold``
    and it differs from ``P`` by ``min_diff``. With ``restore_chroma``
    ``"on"`` the band is decided a second time with ``F`` and ``Fg`` in their chroma
    re-estimated from the luma (:func:`restore_chroma_at`), and a pixel is foreground when
    either decision keeps it: the restored chroma finds limb pixels that the 2 x 2 block's
    chroma hid, and no pixel the decoded chroma keeps is lost (the conservative hull is
    carved by every miss). Pixels with no valid
    sample, or with no such inner pixel within ``2 refine_px + 1`` (limbs thinner than
    the band), keep the rules' answer.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3)
        RGB.
    matte : ndarray of bool, shape (H, W)
        :func:`key_frame` of the frame against ``plate``.
    plate : WarpedPlate
    params : KeyingParams
    model : PitchColourModel, optional
        Which plate samples are grass; without it all valid samples make ``P``.

    Returns
    -------
    ndarray of bool, shape (H, W)
        A refined copy.
    """
    import cv2

    r = int(params.refine_px)
    if r <= 0 or len(plate) == 0 or not matte.any():
        return matte
    m8 = np.ascontiguousarray(matte, np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    band = cv2.dilate(m8, k) > cv2.erode(m8, k)
    inner = cv2.erode(m8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 3, 2 * r + 3)))
    if not inner.any():
        return matte
    ys, xs = _nonzero(band)
    if len(ys) == 0:
        return matte
    # the nearest inner pixel within 2 refine_px + 1 of each band pixel: offsets nearest first
    H, W = matte.shape
    R = 2 * r + 1
    pad = np.zeros((H + 2 * R, W + 2 * R), np.uint8)
    pad[R:R + H, R:R + W] = inner
    offs = sorted(((dy, dx) for dy in range(-R, R + 1) for dx in range(-R, R + 1) if 0 < dy * dy + dx * dx <= R * R),
                  key=lambda o: (o[0] * o[0] + o[1] * o[1], o))
    gy = np.full(len(xs), -1, np.int64)
    gx = np.full(len(xs), -1, np.int64)
    todo = np.ones(len(xs), bool)
    for dy, dx in offs:
        hit = todo & (pad[ys + R + dy, xs + R + dx] > 0)
        gy[hit], gx[hit] = ys[hit] + dy, xs[hit] + dx
        todo &= ~hit
        if not todo.any():
            break
    near = gy >= 0
    ys, xs, gy, gx = ys[near], xs[near], gy[near], gx[near]
    if not len(ys):
        return matte
    smp, val = warped_samples(np.stack([xs, ys], axis=1), plate.frames, plate.homographies)
    has = val.any(axis=0)
    if not has.any():
        return matte
    ys, xs, gy, gx = ys[has], xs[has], gy[has], gx[has]
    # the background: the median of the samples that are grass (a player who stood in
    # some plate frames is not it), of all valid ones where none is
    use = _grass_samples(smp[:, has], val[:, has], model)
    p_rgb = np.clip(np.round(sample_median(smp[:, has], use)), 0, 255).astype(np.uint8)
    yc = lambda rgb: cv2.cvtColor(rgb.reshape(-1, 1, 3), cv2.COLOR_RGB2YCrCb).reshape(-1, 3).astype(np.float32)  # noqa: E731
    sw = np.array([1.0, params.unmix_chroma, params.unmix_chroma], np.float32)
    centre = np.array([0.0, 128.0, 128.0], np.float32)
    pv = (yc(p_rgb) - centre) * sw
    p32 = p_rgb.astype(np.float32)
    p2 = np.einsum("nk,nk->n", p32, p32) + np.float32(1.0)

    def decide(f_rgb, g_rgb):
        """(sep, fg) of the band pixels of colours (N, 3), their inner pixels' (N, 3)."""
        fv = (yc(f_rgb) - centre) * sw
        gv = (yc(g_rgb) - centre) * sw
        # the larger of the two fits where the pure mix explains the pixel: with beta free a
        # dark player's edge reads as shadow (a shadow next to a bright kit is no such mix)
        alpha = unmix_alpha(fv, gv, pv)
        if params.mix_residual > 0:
            am = mixing_alpha(fv, gv, pv)
            res = fv - pv - np.clip(am, 0, 1)[:, None] * (gv - pv)
            fits = np.einsum("nk,nk->n", res, res) < np.float32(params.mix_residual ** 2)
            alpha = np.where(fits, np.maximum(alpha, am), alpha)
            if params.dark_ratio > 0:
                # an inner colour darker than any shadow of the plate: a shadow and a mix
                # with it are one direction, and the free beta's alpha is noise (4:2:0
                # chroma mixed over the block pushes it past 1 outside a black edge)
                g32 = g_rgb.astype(np.float32)
                dark = np.einsum("nk,nk->n", g32, p32) / p2 < np.float32(params.dark_ratio)
                alpha = np.where(dark, am, alpha)
        dn2 = np.einsum("nk,nk->n", fv - pv, fv - pv)
        # the inner pixel must itself stand out from the plate, else the unmixing is meaningless
        sep = np.einsum("nk,nk->n", gv - pv, gv - pv) > np.float32(params.core_diff ** 2)
        return sep, (alpha > params.alpha_threshold) & (dn2 > np.float32(params.min_diff ** 2))

    sep, fg = decide(frame[ys, xs], frame[gy, gx])
    out = matte.copy()
    out[ys[sep], xs[sep]] = fg[sep]
    if params.restore_chroma == "on":
        # foreground by either chroma (the union of the two refinements): the restored chroma
        # finds limb pixels the block's hid, and nothing the decoded chroma keeps is lost
        n = len(ys)
        rgb = restore_chroma_at(frame, np.concatenate([ys, gy]), np.concatenate([xs, gx]),
                                eps=params.restore_chroma_eps)
        sep, fg = decide(rgb[:n], rgb[n:])
        alt = matte.copy()
        alt[ys[sep], xs[sep]] = fg[sep]
        out |= alt
    return out
