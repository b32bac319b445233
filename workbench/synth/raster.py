"""Rasterisation: exact silhouette polygons of posed bodies and a scan-line polygon filler.

* :func:`silhouette_polygons` -- the outline of each convex primitive of the bodies as a
  distorting camera sees it, built from its *contour generator* (the circle where the
  viewing cone touches a sphere; a capsule is the convex hull of its two end spheres, a box
  of its corners), hulled in undistorted normalised coordinates where central projection
  keeps convex sets convex, densified along long edges, then pushed through the lens
  distortion.
* :func:`rasterize_polygons` -- a vectorised scan-line rasteriser with the nonzero winding
  rule and the pixel-centre rule (a pixel is foreground when its centre lies inside),
  because ``cv2.fillPoly`` is even-odd for overlapping polygons and fills ~0.5 px fat on
  slanted edges.

:func:`~workbench.synth.render.render_matte` is the two together.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from workbench.capture.camera import Camera, distort_normalised
from workbench.library.body_mesh import body_primitives

__all__ = ["silhouette_polygons", "rasterize_polygons"]

NEAR_M = 0.05
"""Primitives closer to the camera plane than this (metres) are skipped."""


def rasterize_polygons(points: np.ndarray, starts: np.ndarray, size: tuple) -> np.ndarray:
    """Fill the union of polygons with the pixel-centre rule, vectorised.

    A pixel is set when its centre lies inside at least one polygon (nonzero winding
    number after orienting every polygon the same way, so overlaps never cancel). Rows
    use the half-open rule ``ceil(y_min) <= row < ceil(y_max)`` per edge, columns the first
    centre at or right of the crossing, so shared edges are filled exactly once.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Vertices (x, y) in pixels, polygon after polygon (the centre of the top-left
        pixel is (0, 0)); any size, clipped to the image.
    starts : ndarray of int, shape (P + 1,)
        Polygon ``p`` is ``points[starts[p]:starts[p + 1]]`` (implicitly closed).
    size : tuple of int
        Image (width, height).

    Returns
    -------
    ndarray of bool, shape (height, width)
    """
    W, H = int(size[0]), int(size[1])
    out = np.zeros((H, W), bool)
    box = _winding_box(points, starts, size)
    if box is not None:
        m, r0, c0 = box
        out[r0:r0 + m.shape[0], c0:c0 + m.shape[1]] = m
    return out


def _winding_box(points: np.ndarray, starts, size: tuple):
    """:func:`rasterize_polygons` on the polygons' bounding box only.

    Returns
    -------
    (mask, r0, c0) or None
        ``mask`` bool (h, w) holds image rows r0.. and columns c0..; None when nothing
        is filled.
    """
    W, H = int(size[0]), int(size[1])
    starts = np.asarray(starts, np.int64)
    pts = np.asarray(points, np.float64)
    N = len(pts)
    if N == 0:
        return None
    lengths = np.diff(starts)
    P = len(lengths)
    poly = np.repeat(np.arange(P), lengths)
    nxt = np.arange(1, N + 1)
    nonempty = lengths > 0
    nxt[starts[1:][nonempty] - 1] = starts[:-1][nonempty]
    x0, y0 = pts[:, 0], pts[:, 1]
    x1, y1 = x0[nxt], y0[nxt]
    area = np.bincount(poly, weights=x0 * y1 - x1 * y0, minlength=P)
    sgn = np.sign(area)[poly]
    lo = np.minimum(y0, y1)
    hi = np.maximum(y0, y1)
    with np.errstate(invalid="ignore"):
        jlo = np.clip(np.ceil(lo), 0, H)
        jhi = np.clip(np.ceil(hi), 0, H)
    bad = (sgn == 0) | ~np.isfinite(jlo) | ~np.isfinite(jhi)
    n = np.where(bad, 0, jhi - jlo).astype(np.int64)
    jlo = np.where(bad, 0, jlo).astype(np.int64)
    np.maximum(n, 0, out=n)
    M = int(n.sum())
    if M == 0:
        return None
    e = np.repeat(np.arange(N), n)
    j = jlo[e] + (np.arange(M) - np.repeat(np.cumsum(n) - n, n))
    dy = y1[e] - y0[e]
    x = x0[e] + (j - y0[e]) * (x1[e] - x0[e]) / dy
    c = np.clip(np.ceil(x), 0, W).astype(np.int64)
    w = np.where(dy > 0, 1.0, -1.0) * sgn[e]
    keep = c < W
    j, c, w = j[keep], c[keep], w[keep]
    if len(j) == 0:
        return None
    r0, r1 = int(j.min()), int(j.max()) + 1
    c0, c1 = int(c.min()), int(c.max()) + 1
    cw = c1 - c0
    acc = np.bincount((j - r0) * cw + (c - c0), weights=w, minlength=(r1 - r0) * cw).reshape(r1 - r0, cw)
    np.cumsum(acc, axis=1, out=acc)
    return np.abs(acc) > 0.5, r0, c0


_BOX_CACHE: OrderedDict[bytes, np.ndarray] = OrderedDict()


def _image_normalised_box(camera: Camera, margin_px: float = 4.0) -> np.ndarray:
    """Bounding box (xmin, ymin, xmax, ymax) of the image in undistorted normalised coordinates.

    Cached per (K, dist, size, margin): every renderer asks for it per camera and body set.
    """
    W, H = camera.size
    key = np.concatenate([np.ravel(camera.K), np.ravel(camera.dist), [W, H, margin_px]]).astype(np.float64).tobytes()
    hit = _BOX_CACHE.get(key)
    if hit is not None:
        _BOX_CACHE.move_to_end(key)
        return hit
    box = _normalised_box(camera, margin_px)
    box.setflags(write=False)
    _BOX_CACHE[key] = box
    while len(_BOX_CACHE) > 64:
        _BOX_CACHE.popitem(last=False)
    return box


def _normalised_box(camera: Camera, margin_px: float) -> np.ndarray:
    W, H = camera.size
    m = margin_px
    s = np.linspace(0.0, 1.0, 33)
    xs = -0.5 - m + s * (W + 2 * m)
    ys = -0.5 - m + s * (H + 2 * m)
    border = np.concatenate([np.stack([xs, np.full_like(xs, ys[0])], 1), np.stack([xs, np.full_like(xs, ys[-1])], 1),
                             np.stack([np.full_like(ys, xs[0]), ys], 1), np.stack([np.full_like(ys, xs[-1]), ys], 1)])
    q = camera.undistort_pixels(border)
    return np.array([q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max()])


def _to_pixels(camera: Camera, q: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates (N, 2) to pixels (N, 2) (distortion + K)."""
    if np.any(camera.dist):
        q = distort_normalised(q, camera.dist)
    return q @ camera.K[:2, :2].T + camera.K[:2, 2]


def _contour_circles(P: np.ndarray, r: np.ndarray, n: int) -> np.ndarray:
    """Points (M, n, 3) on the contour generators of spheres (camera coordinates).

    The cone from the optical centre tangent to a sphere with centre P and radius r
    touches it on a circle with centre ``P (1 - r^2/|P|^2)`` and radius
    ``r sqrt(1 - r^2/|P|^2)`` in the plane normal to P; its projection is the sphere's
    exact silhouette. The circle is scaled by ``2 / (1 + cos(pi/n))`` so the polygon
    through the samples straddles the true outline.
    """
    d2 = np.einsum("ij,ij->i", P, P)
    k = np.clip(r * r / d2, 0.0, 1.0)
    pc = P * (1.0 - k)[:, None]
    rho = r * np.sqrt(1.0 - k) * (2.0 / (1.0 + np.cos(np.pi / n)))
    u = P / np.sqrt(d2)[:, None]
    ref = np.where((np.abs(u[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(u, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    th = 2 * np.pi * np.arange(n) / n
    ring = np.cos(th)[None, :, None] * e1[:, None] + np.sin(th)[None, :, None] * e2[:, None]
    return pc[:, None] + rho[:, None, None] * ring


def silhouette_polygons(camera: Camera, bodies: list, samples: int = 48, max_edge_px: float = 6.0):
    """Outline polygons, in pixels, of every primitive of every body the camera sees.

    Parameters
    ----------
    camera : Camera
    bodies : list of PosedBody
    samples : int
        Points on each sphere's contour circle (capsules use two circles).
    max_edge_px : float
        With lens distortion, polygon edges longer than this are subdivided in
        undistorted coordinates before distorting, so straight 3D contour lines bend
        as the lens bends them.

    Returns
    -------
    points : ndarray, shape (N, 2)
        Pixels.
    starts : ndarray of int, shape (P + 1,)
        Polygon boundaries in ``points``.
    owner : ndarray of int, shape (P, 2)
        (body index, shape index) of each polygon.
    """
    import cv2

    R, t = camera.R, camera.t
    cen_all, rot_all, kind_all, rad_all, hl_all, he_all, own_all = [], [], [], [], [], [], []
    for bi, body in enumerate(bodies):
        prims = body_primitives(body.skeleton, 16)
        c, Q = body.shape_poses(prims)
        cen_all.append(c)
        rot_all.append(Q)
        kind_all.append(prims.shape_kind)
        rad_all.append(prims.shape_radius)
        hl_all.append(prims.shape_half_length)
        he_all.append(prims.shape_half_extents)
        own_all.append(np.stack([np.full(prims.n_shapes, bi), np.arange(prims.n_shapes)], 1))
    empty = (np.zeros((0, 2)), np.zeros(1, int), np.zeros((0, 2), int))
    if not cen_all:
        return empty
    Pc = np.concatenate(cen_all) @ R.T + t
    Qc = np.einsum("ij,sjk->sik", R, np.concatenate(rot_all))
    kind = np.concatenate(kind_all)
    rad = np.concatenate(rad_all)
    hl = np.concatenate(hl_all)
    he = np.concatenate(he_all)
    own = np.concatenate(own_all)
    bound = np.where(kind == 2, np.linalg.norm(he, axis=1), rad + hl)
    box = _image_normalised_box(camera)
    # cheap cull on bounding spheres: in front of the camera and near the image
    zc = Pc[:, 2]
    ok = zc - bound > NEAR_M
    with np.errstate(divide="ignore", invalid="ignore"):
        qc = Pc[:, :2] / zc[:, None]
        slack = bound / np.maximum(zc - bound, NEAR_M)
    ok &= (qc[:, 0] + slack >= box[0]) & (qc[:, 0] - slack <= box[2])
    ok &= (qc[:, 1] + slack >= box[1]) & (qc[:, 1] - slack <= box[3])

    polys, owners = [], []
    n = int(samples)
    # spheres: the contour polygon is already convex and ordered
    sph = np.flatnonzero(ok & (kind == 0))
    if len(sph):
        pts = _contour_circles(Pc[sph], rad[sph], n)
        q = pts[..., :2] / pts[..., 2:3]
        polys.extend(list(q))
        owners.extend(own[sph])
    # capsules: convex hull of the two end circles
    cap = np.flatnonzero(ok & (kind == 1))
    if len(cap):
        a = Qc[cap, :, 2]
        ends = np.concatenate([Pc[cap] + hl[cap, None] * a, Pc[cap] - hl[cap, None] * a])
        pts = _contour_circles(ends, np.concatenate([rad[cap], rad[cap]]), n)
        q = pts[..., :2] / pts[..., 2:3]
        m = len(cap)
        both = np.concatenate([q[:m], q[m:]], axis=1)  # (m, 2n, 2)
        for i in range(m):
            idx = cv2.convexHull(both[i].astype(np.float32), returnPoints=False).ravel()
            polys.append(both[i][idx])
            owners.append(own[cap[i]])
    # boxes: convex hull of the corners
    bx = np.flatnonzero(ok & (kind == 2))
    if len(bx):
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        corners = Pc[bx, None] + np.einsum("sij,skj->ski", Qc[bx], signs[None] * he[bx, None])
        q = corners[..., :2] / corners[..., 2:3]
        for i in range(len(bx)):
            idx = cv2.convexHull(q[i].astype(np.float32), returnPoints=False).ravel()
            polys.append(q[i][idx])
            owners.append(own[bx[i]])
    if not polys:
        return empty
    lengths = np.array([len(p) for p in polys])
    starts = np.concatenate([[0], np.cumsum(lengths)])
    q = np.concatenate(polys)
    if np.any(camera.dist) and max_edge_px > 0:
        q, starts = _subdivide(q, starts, max_edge_px / float(camera.K[0, 0]))
    return _to_pixels(camera, q), starts, np.array(owners, int).reshape(-1, 2)


def _subdivide(q: np.ndarray, starts: np.ndarray, max_len: float):
    """Insert points along polygon edges longer than ``max_len`` (same units as q)."""
    N = len(q)
    lengths = np.diff(starts)
    nxt = np.arange(1, N + 1)
    nxt[starts[1:] - 1] = starts[:-1]
    d = q[nxt] - q
    k = np.maximum(np.ceil(np.linalg.norm(d, axis=1) / max_len).astype(np.int64), 1)
    if np.all(k == 1):
        return q, starts
    e = np.repeat(np.arange(N), k)
    frac = (np.arange(len(e)) - np.repeat(np.cumsum(k) - k, k)) / k[e]
    out = q[e] + frac[:, None] * d[e]
    poly = np.repeat(np.arange(len(lengths)), lengths)
    new_len = np.bincount(poly, weights=k, minlength=len(lengths)).astype(np.int64)
    return out, np.concatenate([[0], np.cumsum(new_len)])
