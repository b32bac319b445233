"""Synthetic broadcast views: exact mattes and simple RGB frames of bodies on a pitch.

Everything here is vectorised numpy/OpenCV: no Python loop over pixels or triangles (the
loops that remain run over bodies, or over capsules and boxes for one convex hull each).
The pieces sit in their own modules below this one: the kits
(:mod:`workbench.synth.kits`), the posed bodies (:mod:`workbench.synth.bodies`), the
silhouette polygons and their filler (:mod:`workbench.synth.raster`) and the pitch seen
through the camera (:mod:`workbench.synth.background`).

* :func:`render_matte` -- the exact silhouette of the union of the bodies' primitives as a
  distorting camera sees it: the outline of each convex primitive from its contour
  generator (:func:`~workbench.synth.raster.silhouette_polygons`), filled with the nonzero
  winding rule and the pixel-centre rule
  (:func:`~workbench.synth.raster.rasterize_polygons`).
* :func:`render_rgb` -- bodies drawn over the background
  (:func:`~workbench.synth.background.render_background`): per-primitive triangle meshes
  (:func:`~workbench.library.body_mesh.body_primitives`), back faces culled, front faces flat-shaded in a few Lambert
  levels, rasterised all at once (pixel-centre rule, like the matte) with a per-pixel
  z-buffer -- exact where primitives interpenetrate, which a painter's order by primitive
  depth is not, and faster than one ``cv2.fillPoly`` per primitive and level; sun
  shadows and contact blobs on the ground; edges softened with the exact matte.
* :func:`point_sampled_matte` -- an independent reference silhouette by splatting points
  sampled on and in the body.

Colour images are RGB, uint8, shape (H, W, 3).

Examples
--------
>>> from workbench.capture.camera import Camera
>>> from workbench.capture.pitch import Pitch
>>> from workbench.library.clips import load_clip
>>> from workbench.synth.background import render_background
>>> from workbench.synth.bodies import PosedBody
>>> from workbench.synth.kits import HOME_KIT
>>> clip = load_clip("walk")
>>> body = PosedBody.from_frames(clip.skeleton, clip.link_frames(), 0, kit=HOME_KIT)
>>> cam = Camera.look_at([0, -30, 10], [0, 0, 1], focal_px=1500, size=(640, 360))
>>> matte = render_matte(cam, [body])
>>> rgb = render_rgb(cam, [body], render_background(cam, Pitch().texture(0.05)))
>>> matte.shape, rgb.shape
((360, 640), (360, 640, 3))
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from workbench.capture.camera import Camera
from workbench.library.body import LinkFrames, Shape, Skeleton
from workbench.library.body_mesh import body_primitives
from workbench.synth.kits import face_colours
from workbench.synth.raster import (
    NEAR_M,
    _image_normalised_box,
    _to_pixels,
    _winding_box,
    rasterize_polygons,
    silhouette_polygons,
)

__all__ = ["render_matte", "render_rgb", "point_sampled_matte"]

# ---------------------------------------------------------------------------------------
# The exact matte


def render_matte(camera: Camera, bodies: list, samples: int = 48, max_edge_px: float = 6.0) -> np.ndarray:
    """The exact silhouette of the bodies as ``camera`` sees them, lens distortion included.

    The union of the primitives' silhouettes (the silhouette of a union is the union of
    the silhouettes), each outline from its contour generator (see
    :func:`~workbench.synth.raster.silhouette_polygons`), filled with the pixel-centre rule by
    :func:`~workbench.synth.raster.rasterize_polygons`. Primitives behind the camera (or within ``NEAR_M`` of
    its plane) and off the image are skipped. The outline error is
    ``+-radius_px * (1 - cos(pi / samples)) / 2`` (0.03 px for a 25 px head at 48 samples).

    Parameters
    ----------
    camera : Camera
    bodies : list of PosedBody
    samples : int
        Points per contour circle.
    max_edge_px : float
        Longest polygon edge before distortion is applied, pixels.

    Returns
    -------
    ndarray of bool, shape (height, width)
    """
    pts, starts, _ = silhouette_polygons(camera, bodies, samples, max_edge_px)
    return rasterize_polygons(pts, starts, camera.size)


# ---------------------------------------------------------------------------------------
# RGB


def _blur_u8(mask: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of a uint8 image (sigma in pixels; 0 returns it)."""
    import cv2

    return cv2.GaussianBlur(mask, (0, 0), sigma) if sigma > 0 else mask


def _spheres_in_view(camera: Camera, centres: np.ndarray, radii: np.ndarray, margin_px: float = 8.0) -> np.ndarray:
    """Whether bounding spheres (B, 3), (B,) may appear in the image; bool (B,)."""
    if len(centres) == 0:
        return np.zeros(0, bool)
    box = _image_normalised_box(camera, margin_px)
    P = np.asarray(centres, float) @ camera.R.T + camera.t
    z = P[:, 2]
    front = z + radii > NEAR_M
    zz = np.maximum(z - radii, NEAR_M)
    q = P[:, :2] / np.maximum(z, NEAR_M)[:, None]
    slack = radii / zz
    near = z - radii <= NEAR_M  # straddles the camera plane: keep (primitives are culled later)
    inside = (q[:, 0] + slack >= box[0]) & (q[:, 0] - slack <= box[2]) & (q[:, 1] + slack >= box[1]) \
        & (q[:, 1] - slack <= box[3])
    return front & (inside | near)


def render_rgb(camera: Camera, bodies: list, background: np.ndarray, *, matte: np.ndarray | None = None,
               sun=(-0.45, -0.35, 0.82), levels: int = 6, segments: int = 16, shadows: bool = True,
               shadow_strength: float = 0.42, contact_strength: float = 0.35, soft_edges: float = 0.6,
               blur_sigma: float = 0.0, noise_sigma: float = 0.0, rng=None) -> np.ndarray:
    """The bodies drawn over ``background`` with simple shading, shadows and soft edges.

    Each primitive's front faces (back faces culled; primitives are convex) are flat
    shaded, Lambert (sun) plus sky light quantised to ``levels``, and rasterised all at
    once with the pixel-centre rule and a per-pixel z-buffer (1/z interpolated over each
    triangle), so the nearest surface wins even where primitives interpenetrate.
    Shadows: every body's sun-facing faces projected onto the ground along ``sun`` (a
    hard shadow, softened a little) plus a soft contact blob under the lowest points of
    bodies on the ground. Edges: the drawing is composited with the exact matte blurred
    by ``soft_edges`` pixels (antialiasing), so the players' pixels are where
    :func:`render_matte` says (the few matte pixels the meshes miss take a neighbour's
    colour). Bodies whose bounding sphere (or its shadow) is off-image are skipped.

    Parameters
    ----------
    camera : Camera
    bodies : list of PosedBody
    background : ndarray of uint8, shape (height, width, 3)
        From :func:`~workbench.synth.background.render_background` (not modified).
    matte : ndarray of bool, shape (height, width), optional
        :func:`render_matte` of the same bodies, if already computed.
    sun : array-like, shape (3,)
        Direction towards the sun (world; normalised here).
    levels : int
        Lambert shading levels.
    segments : int
        Mesh template resolution (:func:`~workbench.library.body_mesh.body_primitives`).
    shadows : bool
    shadow_strength, contact_strength : float
        Darkening in the sun shadow / the contact blob (0 none, 1 black).
    soft_edges : float
        Gaussian sigma of the matte used as alpha, pixels (0: hard edges from the matte).
    blur_sigma : float
        Optional optical blur of the whole frame, pixels.
    noise_sigma : float
        Optional Gaussian sensor noise, grey levels (a random shift of a cached noise
        field per call, see ``_noise_fields``).
    rng : int, sequence of int or numpy.random.Generator, optional
        Seed of the noise (``numpy.random.default_rng``).

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        RGB.
    """
    import cv2

    W, H = camera.size
    if background.shape[:2] != (H, W):
        raise ValueError(f"background is {background.shape[1]}x{background.shape[0]}, camera {W}x{H}")
    img = np.array(background, np.uint8, copy=True)
    L = np.asarray(sun, float)
    L = L / np.linalg.norm(L)
    C = camera.centre

    # bounding spheres: who is in view, whose shadow may be
    if bodies:
        centres = np.array([b.positions.mean(axis=0) for b in bodies])
        radii = np.array([np.linalg.norm(b.positions - c, axis=1).max() for b, c in zip(bodies, centres)]) + 0.4
        seen = _spheres_in_view(camera, centres, radii)
        ground = centres - (centres[:, 2] / L[2])[:, None] * L
        shadow_seen = _spheres_in_view(camera, ground, radii / L[2] + 0.5)
    else:
        seen = shadow_seen = np.zeros(0, bool)
    if shadows and (shadow_strength > 0 or contact_strength > 0) and shadow_seen.any():
        _draw_shadows(camera, img, [b for b, k in zip(bodies, shadow_seen) if k], L, shadow_strength,
                      contact_strength)
    drawn = [b for b, k in zip(bodies, seen) if k]
    if drawn:
        if matte is None:
            matte = render_matte(camera, drawn)
        layer = img.copy()
        painted = _paint_bodies(camera, layer, drawn, L, C, levels, segments)
        _fill_holes(layer, matte, painted)
        _composite(img, layer, matte, soft_edges)
    out = img
    if blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma)
    if noise_sigma > 0:
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        pos, neg = _noise_fields(out.shape, float(noise_sigma))
        dy, dx = rng.integers(0, _NOISE_PAD + 1, size=2)
        H, W = out.shape[:2]
        out = cv2.subtract(cv2.add(out, pos[dy:dy + H, dx:dx + W]), neg[dy:dy + H, dx:dx + W])
    return out


_NOISE_PAD = 48
_NOISE_CACHE: OrderedDict[tuple, tuple] = OrderedDict()


def _noise_fields(shape: tuple, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """A cached field of rounded Gaussian noise, larger than the image by ``_NOISE_PAD``, split
    into its positive and negative parts (uint8, so saturating cv2.add/subtract apply it).

    Each frame takes a random shift of it: per-pixel i.i.d. in space and different at a
    pixel from frame to frame (2401 shifts), at ~3 ms instead of ~40 ms for fresh noise.
    """
    key = (tuple(shape), round(sigma, 6))
    hit = _NOISE_CACHE.get(key)
    if hit is None:
        H, W = shape[:2]
        rng = np.random.default_rng(12345)
        n = np.round(rng.normal(0.0, sigma, size=(H + _NOISE_PAD, W + _NOISE_PAD) + tuple(shape[2:])))
        n = np.clip(n, -255, 255)
        hit = (np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8))
        _NOISE_CACHE[key] = hit
        while len(_NOISE_CACHE) > 2:
            _NOISE_CACHE.popitem(last=False)
    return hit


def _raster_triangles(uv: np.ndarray, size: tuple):
    """The pixels whose centres lie in each triangle (pixel-centre rule), vectorised.

    Rows ``ceil(y_min) <= j < ceil(y_max)``, columns ``ceil(x_left) <= c < ceil(x_right)``,
    so triangles sharing an edge share no pixel and leave no gap.

    Parameters
    ----------
    uv : ndarray, shape (T, 3, 2)
        Triangle vertices, pixels.
    size : tuple of int
        (width, height).

    Returns
    -------
    tri : ndarray of int, shape (P,)
        Triangle of each covered pixel.
    row, col : ndarray of int, shape (P,)
    """
    W, H = int(size[0]), int(size[1])
    empty = (np.zeros(0, np.int64),) * 3
    if len(uv) == 0:
        return empty
    o = np.argsort(uv[..., 1], axis=1)
    p = np.take_along_axis(uv, o[..., None], axis=1)
    x0, y0, x1, y1, x2, y2 = p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1], p[:, 2, 0], p[:, 2, 1]
    j0 = np.clip(np.ceil(y0), 0, H).astype(np.int64)
    j2 = np.clip(np.ceil(y2), 0, H).astype(np.int64)
    nr = np.maximum(j2 - j0, 0)
    R = int(nr.sum())
    if R == 0:
        return empty
    t = np.repeat(np.arange(len(uv)), nr)
    j = j0[t] + (np.arange(R) - np.repeat(np.cumsum(nr) - nr, nr))
    jf = j.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        xl = x0[t] + (jf - y0[t]) * ((x2 - x0) / (y2 - y0))[t]
        upper = jf < y1[t]
        xs = np.where(upper, x0[t] + (jf - y0[t]) * ((x1 - x0) / (y1 - y0))[t],
                      x1[t] + (jf - y1[t]) * ((x2 - x1) / (y2 - y1))[t])
    a = np.minimum(xl, xs)
    b = np.maximum(xl, xs)
    c0 = np.clip(np.ceil(a), 0, W)
    c1 = np.clip(np.ceil(b), 0, W)
    n = np.where(np.isfinite(c0) & np.isfinite(c1), c1 - c0, 0).astype(np.int64)
    np.maximum(n, 0, out=n)
    P = int(n.sum())
    if P == 0:
        return empty
    s = np.repeat(np.arange(R), n)
    col = c0.astype(np.int64)[s] + (np.arange(P) - np.repeat(np.cumsum(n) - n, n))
    return t[s], j[s], col


def _paint_bodies(camera, layer, bodies, L, C, levels, segments):
    """Draw the bodies' front faces into ``layer`` with a z-buffer; Lambert levels per face."""
    V, N, F, FC, FP, VS = [], [], [], [], [], []
    voff = poff = 0
    for body in bodies:
        prims = body_primitives(body.skeleton, segments)
        v, n = body.mesh(prims)
        V.append(v)
        N.append(n)
        F.append(prims.faces + voff)
        FC.append(face_colours(prims, body.kit, body.colours))
        FP.append(prims.face_shape + poff)
        VS.append(prims.vertex_start[:-1] + voff)
        voff += len(v)
        poff += prims.n_shapes
    V = np.concatenate(V)
    N = np.concatenate(N)
    F = np.concatenate(F)
    FC = np.concatenate(FC)
    FP = np.concatenate(FP)
    vstart = np.concatenate(VS)
    Xc = V @ camera.R.T + camera.t
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        qn = Xc[:, :2] / z[:, None]
    # primitives in front of the camera plane and near the image
    box = _image_normalised_box(camera, margin_px=8.0)
    zmin = np.minimum.reduceat(z, vstart)
    qmin = np.minimum.reduceat(qn, vstart, axis=0)
    qmax = np.maximum.reduceat(qn, vstart, axis=0)
    prim_ok = (zmin > NEAR_M) & (qmax[:, 0] >= box[0]) & (qmin[:, 0] <= box[2]) \
        & (qmax[:, 1] >= box[1]) & (qmin[:, 1] <= box[3])
    uv = _to_pixels(camera, np.where(np.isfinite(qn), qn, 0.0))
    # front faces of visible primitives (the primitives are convex)
    cen = (V[F[:, 0]] + V[F[:, 1]] + V[F[:, 2]]) / 3.0
    sel = np.flatnonzero((np.einsum("ij,ij->i", N, cen - C) < 0) & prim_ok[FP])
    if len(sel) == 0:
        return np.zeros(0, np.int64)
    Ff = F[sel]
    tri_uv = uv[Ff]
    t, row, col = _raster_triangles(tri_uv, camera.size)
    if len(t) == 0:
        return np.zeros(0, np.int64)
    # depth test: 1/z is affine in the (undistorted) image plane; interpolate it per pixel
    # from the triangle's vertices (barycentric in pixels: exact up to lens distortion)
    iz = 1.0 / z[Ff]
    u0, v0 = tri_uv[:, 0, 0], tri_uv[:, 0, 1]
    du1, dv1 = tri_uv[:, 1, 0] - u0, tri_uv[:, 1, 1] - v0
    du2, dv2 = tri_uv[:, 2, 0] - u0, tri_uv[:, 2, 1] - v0
    det = du1 * dv2 - du2 * dv1
    with np.errstate(divide="ignore", invalid="ignore"):
        gu = ((iz[:, 1] - iz[:, 0]) * dv2 - (iz[:, 2] - iz[:, 0]) * dv1) / det
        gv = ((iz[:, 2] - iz[:, 0]) * du1 - (iz[:, 1] - iz[:, 0]) * du2) / det
    gu = np.where(np.isfinite(gu), gu, 0.0)
    gv = np.where(np.isfinite(gv), gv, 0.0)
    w = iz[t, 0] + (col - u0[t]) * gu[t] + (row - v0[t]) * gv[t]
    # nearest wins: sort by (pixel, depth) and keep the first of every pixel
    Wd = camera.size[0]
    flat = row * Wd + col
    order = np.lexsort((-w, flat))
    flat_o = flat[order]
    first = np.ones(len(order), bool)
    first[1:] = flat_o[1:] != flat_o[:-1]
    win = order[first]
    # Lambert levels per face
    Nf = N[sel]
    lam = np.clip(Nf @ L, 0.0, 1.0)
    inten = 0.38 + 0.47 * lam + 0.15 * (0.5 + 0.5 * Nf[:, 2])
    lvl = np.clip(np.floor(inten * levels), 0, levels - 1)
    shade = 0.3 + 0.85 * (lvl + 0.5) / levels
    col_f = np.clip(FC[sel] * shade[:, None] + 0.5, 0, 255).astype(np.uint8)
    layer.reshape(-1, 3)[flat[win]] = col_f[t[win]]
    return flat[win]


def _fill_holes(layer, matte, painted):
    """Matte pixels the meshes missed (their outline is within +-0.5 % of a radius of the
    exact one) take the colour of a painted 8-neighbour."""
    import cv2

    H, W = matte.shape
    done = np.zeros(H * W, bool)
    done[painted] = True
    done = done.reshape(H, W)
    bx, by, bw, bh = cv2.boundingRect(matte.view(np.uint8))  # look for misses inside the matte's box only
    if bw == 0:
        return
    ys, xs = np.nonzero(matte[by:by + bh, bx:bx + bw] & ~done[by:by + bh, bx:bx + bw])
    if len(ys) == 0:
        return
    ys += by
    xs += bx
    pending = np.ones(len(ys), bool)
    for dy, dx in ((0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)):
        y2 = np.clip(ys + dy, 0, H - 1)
        x2 = np.clip(xs + dx, 0, W - 1)
        take = pending & done[y2, x2]
        layer[ys[take], xs[take]] = layer[y2[take], x2[take]]
        pending &= ~take


def _composite(img, layer, matte, soft_edges):
    """img <- layer inside the matte, blended over a band of ``soft_edges`` sigma at its edge."""
    import cv2

    m8 = matte.astype(np.uint8) * 255
    x, y, w, h = cv2.boundingRect(m8)
    if w == 0:
        return
    pad = int(np.ceil(3 * soft_edges)) + 1
    H, W = matte.shape
    sl = (slice(max(y - pad, 0), min(y + h + pad, H)), slice(max(x - pad, 0), min(x + w + pad, W)))
    if soft_edges <= 0:
        cv2.copyTo(layer[sl], m8[sl], img[sl])
        return
    a8 = _blur_u8(np.ascontiguousarray(m8[sl]), soft_edges)
    sub_img, sub_layer = img[sl], layer[sl]
    full = a8 == 255
    sub_img[full] = sub_layer[full]
    ys, xs = np.nonzero((a8 > 0) & ~full)
    a = a8[ys, xs].astype(np.float32)[:, None] * np.float32(1 / 255)
    lo = sub_img[ys, xs].astype(np.float32)
    sub_img[ys, xs] = (lo + a * (sub_layer[ys, xs].astype(np.float32) - lo) + 0.5).astype(np.uint8)


def _shadow_geometry(body, prims, L, contact: bool, th):
    """A body's shadow on the ground, the same for every camera: the sun-facing triangles
    projected along ``L`` onto z = 0 (n, 3, 3), and the contact blob's ring (len(th), 3)
    or None (not on the ground, or no contact blobs)."""
    v, n = body.mesh(prims)
    lit = prims.faces[(n @ L) > 0]
    G = v - (v[:, 2] / L[2])[:, None] * L
    G[:, 2] = 0.0
    tri = G[lit]  # (n, 3, 3)
    blob = None
    zmin = v[:, 2].min()
    if zmin < 0.3 and contact:
        low = v[v[:, 2] < zmin + 0.2, :2]
        m = low.mean(axis=0)
        cov = np.cov(low.T) if len(low) > 2 else np.eye(2) * 1e-4
        ev, evec = np.linalg.eigh(np.atleast_2d(cov))
        ax = 2.0 * np.sqrt(np.maximum(ev, 0)) + 0.12
        ring = m + (np.cos(th)[:, None] * ax[0]) * evec[:, 0] + (np.sin(th)[:, None] * ax[1]) * evec[:, 1]
        blob = np.concatenate([ring, np.zeros((len(th), 1))], 1)
    return tri, blob


def _draw_shadows(camera, img, bodies, L, strength, contact):
    """Darken ``img`` in place under the bodies: sun shadows and contact blobs."""
    import cv2

    W, H = camera.size
    f = float(camera.K[0, 0])
    tris, blobs, depth = [], [], []
    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for body in bodies:
        prims = body_primitives(body.skeleton, 8)
        tri, blob = body.memo(("shadow", L.tobytes(), contact > 0, id(prims)),
                              lambda b=body, p=prims: _shadow_geometry(b, p, L, contact > 0, th), prims)
        tris.append(tri)
        if blob is not None:
            blobs.append(blob)
        depth.append(float((body.positions[0] @ camera.R.T + camera.t)[2]))
    d = max(float(np.median(depth)), 1.0)
    masks = []
    layers = ((np.concatenate(tris).reshape(-1, 3) if tris else np.zeros((0, 3)), 3, strength,
               max(0.8, 0.03 * f / d)),
              (np.concatenate(blobs) if blobs else np.zeros((0, 3)), len(th), contact, max(1.5, 0.12 * f / d)))
    for pts3, per, amount, sigma in layers:
        if amount <= 0 or len(pts3) == 0:
            continue
        uv, z = camera.project(pts3)
        k = len(uv) // per
        good = (z.reshape(k, per) > NEAR_M).all(axis=1)
        pts = uv.reshape(k, per, 2)[good].reshape(-1, 2)
        box = _winding_box(pts, np.arange(0, len(pts) + 1, per), camera.size)
        if box is not None:
            masks.append((box, amount, sigma))
    if not masks:
        return
    # one region holding every mask and its blur
    r0 = min(b[1] - int(3 * s) - 2 for (b, a, s) in masks)
    c0 = min(b[2] - int(3 * s) - 2 for (b, a, s) in masks)
    r1 = max(b[1] + b[0].shape[0] + int(3 * s) + 2 for (b, a, s) in masks)
    c1 = max(b[2] + b[0].shape[1] + int(3 * s) + 2 for (b, a, s) in masks)
    r0, c0, r1, c1 = max(r0, 0), max(c0, 0), min(r1, H), min(c1, W)
    if r1 <= r0 or c1 <= c0:
        return
    dark = np.zeros((r1 - r0, c1 - c0), np.uint8)
    for (m, mr, mc), amount, sigma in masks:
        canvas = np.zeros_like(dark)
        rr0, cc0 = mr - r0, mc - c0
        a0, b0 = max(rr0, 0), max(cc0, 0)
        a1, b1 = min(rr0 + m.shape[0], dark.shape[0]), min(cc0 + m.shape[1], dark.shape[1])
        if a1 <= a0 or b1 <= b0:
            continue
        canvas[a0:a1, b0:b1] = m[a0 - rr0:a1 - rr0, b0 - cc0:b1 - cc0] * np.uint8(round(255 * amount))
        cv2.add(dark, _blur_u8(canvas, sigma), dst=dark)
    factor = cv2.cvtColor(255 - dark, cv2.COLOR_GRAY2RGB)
    sub = img[r0:r1, c0:c1]
    cv2.multiply(sub, factor, dst=sub, scale=1.0 / 255.0)


# ---------------------------------------------------------------------------------------
# The reference silhouette


def _surface_samples(s: Shape, centre: np.ndarray, rot: np.ndarray, spacing: float, rng) -> np.ndarray:
    """Uniform random points on one world-posed shape's surface, about one per spacing^2."""
    if s.kind == "sphere":
        n = int(np.ceil(4 * np.pi * s.radius ** 2 / spacing ** 2))
        d = rng.normal(size=(n, 3))
        local = s.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
    elif s.kind == "capsule":
        h = 0.5 * s.length
        a_cyl = 2 * np.pi * s.radius * s.length
        a_sph = 4 * np.pi * s.radius ** 2
        n = int(np.ceil((a_cyl + a_sph) / spacing ** 2))
        n_cyl = int(round(n * a_cyl / (a_cyl + a_sph)))
        th = rng.uniform(0, 2 * np.pi, n_cyl)
        cyl = np.stack([s.radius * np.cos(th), s.radius * np.sin(th), rng.uniform(-h, h, n_cyl)], 1)
        d = rng.normal(size=(n - n_cyl, 3))
        d = s.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
        d[:, 2] += np.where(d[:, 2] >= 0, h, -h)
        local = np.concatenate([cyl, d])
    else:
        e = np.asarray(s.half_extents, float)
        areas = 4 * np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
        n = int(np.ceil(2 * areas.sum() / spacing ** 2))
        axis = rng.choice(3, size=n, p=areas / areas.sum())
        local = rng.uniform(-1, 1, size=(n, 3)) * e
        local[np.arange(n), axis] = np.where(rng.random(n) < 0.5, -1.0, 1.0) * e[axis]
    return local @ rot.T + centre


def point_sampled_matte(camera: Camera, skeleton: Skeleton, frames: LinkFrames, t: int = 0,
                        spacing: float | None = None, supersample: int = 6, seed: int = 0) -> np.ndarray:
    """A reference silhouette of the body at frame ``t`` by splatting sampled points.

    Independent of :func:`render_matte` (no meshes, contour generators or polygon fill):
    random points on every shape's surface (a convex shape's surface projects onto all of
    its silhouette, densest at the outline) and the centres of the occupied voxels of
    :func:`~workbench.library.body.voxelize_body` are projected with ``camera.project``
    and splatted into a grid ``supersample`` (k) times finer than the pixels. A pixel is
    foreground when the fraction of its sub-cells holding a point reaches
    ``0.5 + (2 / pi) / k``: a half for the pixel-centre rule (for a straight outline,
    any line through a square's centre halves it), plus the expected dilation of
    splatting, which marks every sub-cell the outline cuts (half a sub-cell along the
    outline, ``(|cos| + |sin|) / (2 k)`` px^2 per pixel of outline, 2 / (pi k) on
    average over directions). Against a ray-marched signed-distance reference this
    estimate agrees to IoU ~0.998 at the defaults.

    Parameters
    ----------
    camera : Camera
    skeleton : Skeleton
    frames : LinkFrames
    t : int
        Frame index.
    spacing : float, optional
        Mean distance between surface samples, metres; default 0.15 of a pixel's
        footprint at the root's depth (coarser leaves holes in face-on surfaces).
    supersample : int
        Sub-cells per pixel along each axis.
    seed : int

    Returns
    -------
    ndarray of bool, shape (height, width)
    """
    from workbench.library.body import voxelize_body

    W, H = camera.size
    rng = np.random.default_rng(seed)
    k = int(supersample)
    root = frames.positions[t, 0]
    depth = float(camera.to_camera(root[None])[0, 2])
    if spacing is None:
        spacing = 0.15 * depth / float(camera.K[0, 0])
    chunks = []
    for s in skeleton.shapes:
        Rl = frames.rotations[t, s.link]
        chunks.append(_surface_samples(s, frames.positions[t, s.link] + Rl @ s.centre, Rl @ s.rotation, spacing, rng))
    chunks.append(voxelize_body(skeleton, frames, max(6 * spacing, 0.01), t).points())
    cells = []
    for pts in chunks:
        uv, z = camera.project(pts)
        ok = camera.in_image(uv, z)
        cu = np.floor((uv[ok] + 0.5) * k).astype(np.int64)
        cells.append(cu)
    cu = np.concatenate(cells)
    out = np.zeros((H, W), bool)
    if len(cu) == 0:
        return out
    lo = (cu.min(axis=0) // k) * k
    hi = (cu.max(axis=0) // k + 1) * k
    gw, gh = hi - lo
    grid = np.zeros((gh, gw), bool)
    grid[cu[:, 1] - lo[1], cu[:, 0] - lo[0]] = True
    cover = grid.reshape(gh // k, k, gw // k, k).mean(axis=(1, 3))
    px0, py0 = lo // k
    out[py0:py0 + gh // k, px0:px0 + gw // k] = cover >= 0.5 + 2.0 / (np.pi * k)
    return out
