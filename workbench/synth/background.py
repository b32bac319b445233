"""Background: the pitch texture seen through a camera (no bodies).

* :func:`render_background` -- the undistorted ray map on a coarse grid
  (:func:`ray_map`; :func:`exact_ray_map` is the reference), upsampled, then an exact plane
  homography per pixel and one ``cv2.remap`` (from a mip level chosen by the ground
  footprint); raked stands beyond the boards, sky above.

Colour images are RGB, uint8, shape (H, W, 3).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from workbench.capture.camera import Camera

__all__ = ["ray_map", "exact_ray_map", "render_background", "warm_texture", "clear_mip_cache"]

def exact_ray_map(camera: Camera, uv: np.ndarray | None = None) -> np.ndarray:
    """Undistorted normalised coordinates of pixels, by ``cv2.undistortPoints`` (the reference).

    Parameters
    ----------
    uv : ndarray, shape (N, 2), optional
        Pixels; default every pixel of the image.

    Returns
    -------
    ndarray
        (N, 2), or (height, width, 2) for the whole image.
    """
    if uv is None:
        W, H = camera.size
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        return camera.undistort_pixels(np.stack([u.ravel(), v.ravel()], 1)).reshape(H, W, 2)
    return camera.undistort_pixels(np.asarray(uv, float))


_GRID_CACHE: OrderedDict[bytes, np.ndarray] = OrderedDict()


def _coarse_grid(camera: Camera, step: int) -> np.ndarray:
    """Undistorted normalised coordinates on the coarse grid of :func:`ray_map`, shape
    (ny + 2, nx + 2, 2); cached per intrinsics (K, dist, size, step)."""
    W, H = camera.size
    s = int(step)
    key = np.concatenate([np.ravel(camera.K), np.ravel(camera.dist), [W, H, s]]).astype(np.float64).tobytes()
    hit = _GRID_CACHE.get(key)
    if hit is not None:
        _GRID_CACHE.move_to_end(key)
        return hit
    nx, ny = -(-W // s), -(-H // s)
    gx = s * np.arange(-1, nx + 1) + 0.5 * (s - 1)
    gy = s * np.arange(-1, ny + 1) + 0.5 * (s - 1)
    u, v = np.meshgrid(gx, gy)
    q = camera.undistort_pixels(np.stack([u.ravel(), v.ravel()], 1)).reshape(ny + 2, nx + 2, 2)
    q.setflags(write=False)
    _GRID_CACHE[key] = q
    while len(_GRID_CACHE) > 64:
        _GRID_CACHE.popitem(last=False)
    return q


def _upsample(coarse: np.ndarray, step: int, size: tuple, rows: tuple | None = None) -> np.ndarray:
    """Bilinear upsampling of a coarse-grid map to every pixel (grid aligned to pixel centres).

    Coarse sample ``(i, j)`` sits on pixel ``(step * (j - 1) + (step - 1) / 2,
    step * (i - 1) + (step - 1) / 2)``; ``cv2.resize`` by exactly ``step`` then maps each
    pixel centre onto the grid. ``rows = (r0, r1)`` returns only pixel rows r0..r1-1,
    upsampling only the coarse rows they need (``coarse`` is then still the whole grid).
    """
    import cv2

    W, H = size
    s = int(step)
    r0, r1 = (0, H) if rows is None else rows
    i0 = max(r0 // s, 0)  # coarse rows i0 .. i1-1 cover pixel rows s*(i0-1).. with a margin
    i1 = min(-(-r1 // s) + 2, coarse.shape[0])
    slab = np.ascontiguousarray(coarse[i0:i1], np.float32)
    gx = slab.shape[1]
    big = cv2.resize(slab, (s * gx, s * (i1 - i0)), interpolation=cv2.INTER_LINEAR)
    off = s - s * i0
    return big[r0 + off:r1 + off, s:s + W]


def ray_map(camera: Camera, step: int = 8) -> np.ndarray:
    """Undistorted normalised coordinates ``(x, y)`` of every pixel, from a coarse grid.

    ``cv2.undistortPoints`` on a grid every ``step`` pixels (one extra sample beyond each
    border; cached per intrinsics), bilinearly upsampled by ``cv2.resize`` with the grid
    aligned to pixel centres. The map is smooth (lens distortion is a low-order
    polynomial); with step 8 the error is ~1e-3 px for the rig's lenses (see the tests).
    The viewing ray of pixel ``(u, v)`` is ``R^T (x, y, 1)``.

    Returns
    -------
    ndarray of float32, shape (height, width, 2)
    """
    return _upsample(_coarse_grid(camera, step), step, camera.size)


_MIP_CACHE: OrderedDict[int, tuple] = OrderedDict()


def _mip(image: np.ndarray, level: int) -> np.ndarray:
    """Gaussian pyramid level of a texture (level 0 is the texture); texel i of level L is
    centred on texel ``i * 2**L`` of level 0 (cv2.pyrDown).

    A 3-channel texture's levels are kept with a fourth (padding) channel, shape
    (h, w, 4): ``cv2.remap`` samples four channels about 30 % faster than three (its SIMD
    path), and every filter here is per channel, so the first three are the RGB levels
    exactly.
    """
    import cv2

    key = id(image)
    hit = _MIP_CACHE.get(key)
    if hit is None or hit[0] is not image:
        base = cv2.cvtColor(image, cv2.COLOR_RGB2RGBA) if image.ndim == 3 and image.shape[2] == 3 else image
        hit = (image, [base])
        _MIP_CACHE[key] = hit
        while len(_MIP_CACHE) > 4:
            _MIP_CACHE.popitem(last=False)
    levels = hit[1]
    while len(levels) <= level:
        levels.append(cv2.pyrDown(levels[-1]))
    return levels[level]


def _ground_homography(camera: Camera, origin, res: float) -> np.ndarray:
    """3x3 H mapping undistorted normalised (x, y, 1) to texel (col, row, 1) on z = 0.

    ``H v`` has its third component ``d_z`` (the ray's world Z), negative where the ray
    goes down to the ground.
    """
    M = camera.R.T
    C = camera.centre
    h0 = ((C[0] - origin[0]) * M[2] - C[2] * M[0]) / res
    h1 = ((C[1] - origin[1]) * M[2] - C[2] * M[1]) / res
    return np.stack([h0, h1, M[2]])


def _stand_fold_map(camera: Camera, q: np.ndarray, pitch, origin, res: float) -> np.ndarray:
    """Texel coordinates (..., 2) of the stands seen along rays with normalised coords q.

    The stands are four planes rising at ``pitch.stand_slope_deg`` from the boards' foot;
    a camera outside a stand's half-space (inside or behind it) ignores that stand. A ray
    leaves the bowl through the stand it meets first; its hit point at height z is folded
    onto the texture band beyond the boards at ``z * surround / stand_height`` (above the
    top: beyond the texture, the sky). Rays that meet the ground first get the folded
    point of the extended stand plane when that lies within a few metres of the boards'
    foot (so the map is continuous across the far boards) and else their ground point.
    """
    C = camera.centre
    d = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], axis=-1) @ camera.R  # world directions
    bx, by = pitch.boards
    cot = 1.0 / np.tan(np.radians(pitch.stand_slope_deg))
    fold = pitch.surround / pitch.stand_height
    best_t = np.full(q.shape[:-1], np.inf)
    best_xy = np.full(q.shape[:-1] + (2,), np.nan)
    best_z = np.full(q.shape[:-1], np.nan)
    for o, B in (((1, 0), bx), ((-1, 0), bx), ((0, 1), by), ((0, -1), by)):
        o = np.array(o, float)
        fC = o @ C[:2] - B - C[2] * cot
        if fC >= 0:
            continue  # the camera is in (or behind) this stand
        g = d[..., :2] @ o - d[..., 2] * cot
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(g > 1e-12, -fC / g, np.inf)
        better = t < best_t
        with np.errstate(invalid="ignore"):
            P = C + np.where(np.isfinite(t), t, 0.0)[..., None] * d
        z = P[..., 2]
        xy = P[..., :2] + o * (z * (fold - cot))[..., None]
        best_t = np.where(better, t, best_t)
        best_xy = np.where(better[..., None], xy, best_xy)
        best_z = np.where(better, z, best_z)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(d[..., 2] < -1e-12, -C[2] / d[..., 2], np.inf)
    ground = C[:2] + tg[..., None] * d[..., :2]
    use_ground = (tg < best_t) & ~(best_z > -3.0)
    out = np.where(use_ground[..., None], ground, best_xy)
    # a ray that goes down to the ground on the camera's own side, beyond the texture,
    # looks into the stand the camera stands in (not drawn): show the crowd band there
    ex, ey = pitch.extent
    with np.errstate(invalid="ignore"):
        near = np.zeros(tg.shape, bool)
        for k, e in ((0, ex), (1, ey)):
            if abs(C[k]) > e:
                near |= np.isfinite(tg) & (np.abs(ground[..., k]) > e) & (np.sign(ground[..., k]) == np.sign(C[k]))
    if near.any():
        band = np.array([ex, ey]) - 0.5 * pitch.surround
        g = ground[near]
        out[near] = np.where(np.abs(g) > band, np.sign(g) * (band + 0.25 * pitch.surround), g)
    out = (out - origin) / res
    out[~np.isfinite(out)] = 1e6  # no ground, no stand: sky
    return out


_BG_CACHE: OrderedDict[tuple, tuple] = OrderedDict()
BACKGROUND_CACHE_SIZE = 16
"""How many rendered backgrounds :func:`render_background` keeps (static cameras repeat)."""


def render_background(camera: Camera, pitch_texture, step: int = 8, sky=(150, 170, 195),
                      mip: bool = True, pitch=None, cache: bool = True) -> np.ndarray:
    """The pitch and its stands as ``camera`` sees them, looked up in the pitch texture.

    Every pixel's viewing ray (undistorted normalised coordinates from :func:`ray_map`)
    meets the ground through an exact plane homography (``cv2.perspectiveTransform``,
    per pixel); inside the boards that ground point is looked up in the texture. Beyond
    them, when the texture knows its :class:`~workbench.capture.pitch.Pitch`, the ray meets
    a raked stand whose point is folded onto the texture's band beyond the boards (a
    smooth map, computed on the coarse grid and upsampled); above the stands' top, or
    beyond the texture, the sky. One ``cv2.remap`` draws it all.

    Parameters
    ----------
    camera : Camera
    pitch_texture : PitchTexture, tuple or Pitch
        ``(image, origin, resolution)`` from :meth:`Pitch.texture` (a :class:`Pitch`
        uses its default texture). A plain tuple without its pitch (and no ``pitch``)
        draws the flat texture only.
    step : int
        Ray map grid step, pixels (see :func:`ray_map`).
    sky : tuple of int
        RGB where no surface is met, or beyond the texture.
    mip : bool
        Sample the Gaussian pyramid level of the texture that matches the median ground
        footprint of a pixel (less aliasing on wide shots).
    pitch : Pitch, optional
        The stands' geometry, if ``pitch_texture`` does not carry it.
    cache : bool
        Keep the last ``BACKGROUND_CACHE_SIZE`` results, keyed by the camera's
        parameters and the texture, and return a copy when a camera repeats (a static
        camera's background is then ~1 ms).

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        RGB.
    """
    if hasattr(pitch_texture, "texture") and callable(pitch_texture.texture):
        pitch_texture = pitch_texture.texture()
    pitch = pitch if pitch is not None else getattr(pitch_texture, "pitch", None)
    image = pitch_texture[0]
    if not cache:
        return _render_background(camera, pitch_texture, step, sky, mip, pitch)
    key = (np.concatenate([np.ravel(camera.K), np.ravel(camera.dist), np.ravel(camera.R), np.ravel(camera.t)])
           .astype(np.float64).tobytes(), tuple(camera.size), int(step), tuple(int(c) for c in sky), bool(mip),
           pitch, id(image), np.asarray(pitch_texture[1], float).tobytes(), float(pitch_texture[2]))
    hit = _BG_CACHE.get(key)
    if hit is not None and hit[0] is image:
        _BG_CACHE.move_to_end(key)
        return hit[1].copy()
    out = _render_background(camera, pitch_texture, step, sky, mip, pitch)
    _BG_CACHE[key] = (image, out)
    while len(_BG_CACHE) > BACKGROUND_CACHE_SIZE:
        _BG_CACHE.popitem(last=False)
    return out.copy()


def _render_background(camera, pitch_texture, step, sky, mip, pitch) -> np.ndarray:
    import cv2

    image, origin, res = pitch_texture[:3]
    W, H = camera.size
    coarse = _coarse_grid(camera, step)
    q = _upsample(coarse, step, camera.size)
    Hm = _ground_homography(camera, origin, res)
    level = _mip_level(camera, Hm, image.shape) if mip else 0
    scale = 0.5 ** level
    tex = _mip(image, level)
    Hl = Hm.copy()
    Hl[:2] *= scale
    mp = cv2.perspectiveTransform(q, Hl)
    # Pixels where the ground does not count -- rays going up (the homography mirrors
    # them) and, with stands, points beyond the boards -- are found on the coarse grid
    # first, then per pixel only in the rows of the coarse cells that may hold them.
    hc = coarse @ Hm[:, :2].T + Hm[:, 2]
    dz_c = hc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = hc[..., :2] / hc[..., 2:3]
    ok_c = dz_c < -1e-3
    if pitch is not None:
        bx, by = pitch.boards
        lo = (np.array([-bx, -by]) - origin) / res
        hi = (np.array([bx, by]) - origin) / res
        ok_c &= np.all((tc >= lo) & (tc <= hi), axis=-1)
    bad_rows = ~ok_c.all(axis=1)
    if not bad_rows.any():
        return _remap(tex, mp, sky)
    # rays going up need a per-pixel test only if their mirrored ground point can fall
    # inside the boards (a camera looking up and away from the pitch)
    mirrored = dz_c >= -1e-3
    need_dz = pitch is None or bool(np.any(mirrored & np.all((tc >= lo) & (tc <= hi), axis=-1)))
    stand_c = None
    if pitch is not None:
        stand_c = np.zeros(coarse.shape, np.float32)
        rows = np.flatnonzero(np.convolve(bad_rows, np.ones(5), mode="same") > 0)
        stand_c[rows] = _stand_fold_map(camera, coarse[rows], pitch, origin, res) * scale
        lo_l, hi_l = (lo * scale).astype(np.float32), (hi * scale).astype(np.float32)
    # runs of bad coarse rows -> pixel row bands (coarse row i sits on pixel row 8 (i - 1) + 3.5)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad_rows.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        r0 = max(int(step * (a - 2)), 0)
        r1 = min(int(step * b) + 1, H)
        if r1 <= r0:
            continue
        mb = mp[r0:r1]
        if need_dz:
            band = q[r0:r1]
            dz = band[..., 0] * np.float32(Hm[2, 0]) + band[..., 1] * np.float32(Hm[2, 1]) + np.float32(Hm[2, 2])
            up = dz > -1e-9
        if pitch is not None:
            replace = cv2.inRange(mb, lo_l, hi_l)
            cv2.bitwise_not(replace, dst=replace)
            if need_dz:
                replace[up] = 255
            stand = _upsample(stand_c, step, camera.size, rows=(r0, r1))
            cv2.copyTo(stand, replace, mb)
        else:
            mb[up] = -1e6
    return _remap(tex, mp, sky)


def clear_mip_cache() -> None:
    """Drop the kept pyramid levels (:func:`_mip`): a parent that warmed them for its
    renderers (:func:`warm_texture`) frees them when the renderers are done."""
    _MIP_CACHE.clear()


def warm_texture(pitch_texture, levels: int = 5) -> None:
    """Build the texture's pyramid levels 0 .. ``levels - 1`` (:func:`_mip`) now: a parent
    process calls it before forking renderers, which then share the levels (copy-on-write)
    instead of each building its own."""
    if hasattr(pitch_texture, "texture") and callable(pitch_texture.texture):
        pitch_texture = pitch_texture.texture()
    _mip(pitch_texture[0], levels - 1)


def _remap(tex: np.ndarray, mp: np.ndarray, sky) -> np.ndarray:
    """``cv2.remap`` (bilinear, ``sky`` outside) of a pyramid level from :func:`_mip`; RGB,
    uint8 (H, W, 3)."""
    import cv2

    border = tuple(int(c) for c in sky)
    if tex.ndim == 3 and tex.shape[2] == 4:
        out = cv2.remap(tex, mp, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=border + (255,))
        return cv2.cvtColor(out, cv2.COLOR_RGBA2RGB)
    return cv2.remap(tex, mp, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=border)


def _mip_level(camera: Camera, Hm: np.ndarray, shape) -> int:
    """Pyramid level from the median texels-per-pixel over the visible ground (coarse grid)."""
    W, H = camera.size
    g = 32
    u, v = np.meshgrid(np.linspace(0, W - 1, g), np.linspace(0, H - 1, g))
    uv = np.stack([u.ravel(), v.ravel()], 1)
    q = camera.undistort_pixels(uv).reshape(g, g, 2)
    h = q @ Hm[:, :2].T + Hm[:, 2]
    valid = h[..., 2] < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = h[..., :2] / h[..., 2:3]
    du = np.linalg.norm(np.diff(tx, axis=1), axis=2) / ((W - 1) / (g - 1))
    dv = np.linalg.norm(np.diff(tx, axis=0), axis=2) / ((H - 1) / (g - 1))
    fp = np.sqrt(du[:-1] * dv[:, :-1])
    ok = valid[:-1, :-1] & valid[1:, 1:] & valid[:-1, 1:] & valid[1:, :-1]
    t00 = tx[:-1, :-1]
    inside = (t00[..., 0] >= 0) & (t00[..., 0] < shape[1]) & (t00[..., 1] >= 0) & (t00[..., 1] < shape[0])
    sel = fp[ok & inside & np.isfinite(fp)]
    if len(sel) == 0:
        return 0
    return int(np.clip(np.floor(np.log2(max(np.median(sel), 1e-9))), 0, 4))
