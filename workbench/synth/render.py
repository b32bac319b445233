"""Synthetic broadcast views: exact mattes and simple RGB frames of bodies on a pitch.

Everything here is vectorised numpy/OpenCV: no Python loop over pixels or triangles (the
loops that remain run over bodies, or over capsules and boxes for one convex hull each).

* :func:`render_matte` -- the exact silhouette of the union of the bodies' primitives as a
  distorting camera sees it. The outline of each convex primitive is built from its
  *contour generator* (the circle where the viewing cone touches a sphere; a capsule is
  the convex hull of its two end spheres, a box of its corners), hulled in undistorted
  normalised coordinates where central projection keeps convex sets convex, densified
  along long edges, then pushed through the lens distortion. The polygons are filled by
  a vectorised scan-line rasteriser with the nonzero winding rule and the pixel-centre
  rule (a pixel is foreground when its centre lies inside), because ``cv2.fillPoly`` is
  even-odd for overlapping polygons and fills ~0.5 px fat on slanted edges.
* :func:`render_background` -- the pitch texture seen through the camera: the undistorted
  ray map on a coarse grid, upsampled, then an exact plane homography per pixel and one
  ``cv2.remap`` (from a mip level chosen by the ground footprint); raked stands beyond
  the boards, sky above.
* :func:`render_rgb` -- bodies drawn over the background: per-primitive triangle meshes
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
from dataclasses import dataclass

import numpy as np

from workbench.capture.camera import Camera, distort_normalised
from workbench.library.body import LinkFrames, Shape, Skeleton
from workbench.library.body_mesh import BodyPrimitives, body_primitives

__all__ = [
    "Kit",
    "HOME_KIT",
    "AWAY_KIT",
    "REFEREE_KIT",
    "BALL_KIT",
    "DEFAULT_KITS",
    "kit_colours",
    "ball_skeleton",
    "face_colours",
    "PosedBody",
    "silhouette_polygons",
    "rasterize_polygons",
    "render_matte",
    "ray_map",
    "exact_ray_map",
    "render_background",
    "render_rgb",
    "point_sampled_matte",
]

NEAR_M = 0.05
"""Primitives closer to the camera plane than this (metres) are skipped."""

# ---------------------------------------------------------------------------------------
# Kits


@dataclass(frozen=True)
class Kit:
    """The colours a body wears (RGB, 0-255).

    Attributes
    ----------
    shirt : tuple of int
        Chest, upper half of the root (pelvis) region, upper arms (short sleeves).
    shorts : tuple of int
        Lower half of the root region, upper thighs.
    socks : tuple of int
        Shins (below the knee).
    skin : tuple of int
        Head, neck, forearms, hands, knees, lower thighs.
    boots : tuple of int
        Feet.
    hair : tuple of int
        Top and back of the head.
    name : str
    """

    shirt: tuple = (200, 30, 40)
    shorts: tuple = (240, 240, 240)
    socks: tuple = (200, 30, 40)
    skin: tuple = (222, 170, 130)
    boots: tuple = (25, 25, 25)
    hair: tuple = (45, 30, 20)
    name: str = "home"


HOME_KIT = Kit()
AWAY_KIT = Kit(shirt=(235, 235, 240), shorts=(25, 35, 90), socks=(235, 235, 240), skin=(150, 100, 70),
               boots=(240, 240, 240), hair=(20, 15, 10), name="away")
REFEREE_KIT = Kit(shirt=(240, 205, 30), shorts=(20, 20, 20), socks=(20, 20, 20), skin=(230, 185, 150),
                  boots=(15, 15, 15), hair=(90, 70, 50), name="referee")
BALL_KIT = Kit(shirt=(245, 245, 245), shorts=(245, 245, 245), socks=(245, 245, 245), skin=(245, 245, 245),
               boots=(245, 245, 245), hair=(245, 245, 245), name="ball")
DEFAULT_KITS = {"home": HOME_KIT, "away": AWAY_KIT, "referee": REFEREE_KIT, "ball": BALL_KIT}

# where the second colour of a two-tone limb starts, on the axial coordinate u that runs
# from +1 at the parent joint end of the capsule to -1 at the child end
_SLEEVE_END = 0.05
_SHORTS_END = -0.1
_SOCKS_TOP = 0.55


def _role(name: str) -> str:
    """Body part of a link, from its name (DeepMimic and common BVH names)."""
    n = name.lower()
    if any(k in n for k in ("ankle", "foot", "toe")):
        return "foot"
    if "knee" in n or "shin" in n or (n.endswith("leg") and "up" not in n):
        return "shin"
    if any(k in n for k in ("hip", "thigh", "upleg")):
        return "thigh"
    if any(k in n for k in ("wrist", "hand", "finger")):
        return "hand"
    if "elbow" in n or "forearm" in n:
        return "forearm"
    if "shoulder" in n or "arm" in n:
        return "upper_arm"
    if "neck" in n or "head" in n:
        return "head"
    return "torso"


_ROLE_COLOUR = {"torso": "shirt", "upper_arm": "shirt", "forearm": "skin", "hand": "skin", "head": "skin",
                "thigh": "shorts", "shin": "socks", "foot": "boots"}


def kit_colours(skeleton: Skeleton, kit: Kit = HOME_KIT) -> np.ndarray:
    """The main colour of every shape of ``skeleton`` in ``kit``.

    Shirt: chest, root region, upper arms; shorts: hips/thighs; socks: shins; skin:
    neck/head, forearms, wrists; boots: feet (by link name, see ``_role``). Two-tone
    details (sleeves, the skin below the shorts and above the socks, hair) are added by
    :func:`render_rgb` on top of these.

    Returns
    -------
    ndarray of uint8, shape (S, 3)
        RGB per shape, in ``skeleton.shapes`` order.
    """
    return np.array([getattr(kit, _ROLE_COLOUR[_role(skeleton.names[s.link])]) for s in skeleton.shapes],
                    dtype=np.uint8).reshape(-1, 3)


def ball_skeleton(radius: float = 0.11) -> Skeleton:
    """A one-link skeleton holding one sphere (a size 5 ball: radius 0.11 m)."""
    shape = Shape(0, "sphere", np.zeros(3), np.eye(3), radius=float(radius))
    return Skeleton(("ball",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)), (shape,),
                    lateral_axis=2, name="ball")


# ---------------------------------------------------------------------------------------
# Kit colours of the body meshes


_FACE_COLOURS: OrderedDict[tuple, tuple] = OrderedDict()


def face_colours(prims: BodyPrimitives, kit: Kit | None = None, colours: np.ndarray | None = None) -> np.ndarray:
    """RGB per face (F, 3) uint8 of ``prims``: the kit's main colour per shape plus its two-tone details.

    ``colours`` (S, 3), when given, paints each shape in one flat colour instead. Cached
    per (primitives object, kit).
    """
    if colours is not None:
        return np.asarray(colours, np.uint8)[prims.face_shape]
    kit = kit or HOME_KIT
    key = (id(prims), kit)
    hit = _FACE_COLOURS.get(key)
    if hit is not None and hit[0] is prims:
        _FACE_COLOURS.move_to_end(key)
        return hit[1]
    base = kit_colours(prims.skeleton, kit)[prims.face_shape].copy()
    roles = np.array([_role(prims.skeleton.names[lk]) for lk in prims.shape_link])[prims.face_shape]
    u = prims.face_axial
    d = prims.face_direction
    skin = np.array(kit.skin, np.uint8)
    base[(roles == "upper_arm") & (u < _SLEEVE_END)] = skin
    base[(roles == "thigh") & (u < _SHORTS_END)] = skin
    base[(roles == "shin") & (u > _SOCKS_TOP)] = skin
    base[(roles == "torso") & (np.array([prims.skeleton.parents[lk] < 0 for lk in prims.shape_link])[
        prims.face_shape]) & (d[:, 1] < 0.1)] = np.array(kit.shorts, np.uint8)  # the root's lower half
    hair = (roles == "head") & ((d[:, 1] > 0.45) | ((d[:, 0] < -0.3) & (d[:, 1] > -0.2)))
    base[hair] = np.array(kit.hair, np.uint8)
    base.setflags(write=False)
    _FACE_COLOURS[key] = (prims, base)
    while len(_FACE_COLOURS) > 256:
        _FACE_COLOURS.popitem(last=False)
    return base


# ---------------------------------------------------------------------------------------
# Posed bodies


@dataclass
class PosedBody:
    """One body (player, referee or ball) at one instant.

    Attributes
    ----------
    skeleton : Skeleton
    positions : ndarray, shape (J, 3)
        Link origins, world metres.
    rotations : ndarray, shape (J, 3, 3)
        Link-to-world rotations.
    kit : Kit
    colours : ndarray of uint8, shape (S, 3), optional
        Flat colour per shape, overriding the kit.
    name : str
    """

    skeleton: Skeleton
    positions: np.ndarray
    rotations: np.ndarray
    kit: Kit = HOME_KIT
    colours: np.ndarray | None = None
    name: str = ""

    @classmethod
    def from_frames(cls, skeleton: Skeleton, frames: LinkFrames, t: int = 0, kit: Kit = HOME_KIT,
                    name: str = "") -> PosedBody:
        """The body at frame ``t`` of ``frames``."""
        return cls(skeleton, np.asarray(frames.positions[t], float), np.asarray(frames.rotations[t], float),
                   kit, None, name)

    @classmethod
    def ball(cls, position, radius: float = 0.11, kit: Kit = BALL_KIT) -> PosedBody:
        """A ball centred at ``position`` (3,), metres."""
        return cls(ball_skeleton(radius), np.asarray(position, float).reshape(1, 3), np.eye(3)[None], kit,
                   None, "ball")

    def primitives(self, segments: int = 16) -> BodyPrimitives:
        return body_primitives(self.skeleton, segments)

    def shape_poses(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World centres (S, 3) and shape-to-world rotations (S, 3, 3) of the shapes."""
        prims = prims or self.primitives()
        Rl = self.rotations[prims.shape_link]
        c = self.positions[prims.shape_link] + np.einsum("sij,sj->si", Rl, prims.shape_centre)
        return c, Rl @ prims.shape_rotation

    def mesh(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World vertices (V, 3) and outward face normals (F, 3) of the posed templates."""
        prims = prims or self.primitives()
        link_v = prims.shape_link[prims.vertex_shape]
        v = np.einsum("vij,vj->vi", self.rotations[link_v], prims.vertices) + self.positions[link_v]
        link_f = prims.shape_link[prims.face_shape]
        n = np.einsum("fij,fj->fi", self.rotations[link_f], prims.face_normals)
        return v, n


# ---------------------------------------------------------------------------------------
# Rasterisation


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


def _image_normalised_box(camera: Camera, margin_px: float = 4.0) -> np.ndarray:
    """Bounding box (xmin, ymin, xmax, ymax) of the image in undistorted normalised coordinates."""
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


def render_matte(camera: Camera, bodies: list, samples: int = 48, max_edge_px: float = 6.0) -> np.ndarray:
    """The exact silhouette of the bodies as ``camera`` sees them, lens distortion included.

    The union of the primitives' silhouettes (the silhouette of a union is the union of
    the silhouettes), each outline from its contour generator (see
    :func:`silhouette_polygons`), filled with the pixel-centre rule by
    :func:`rasterize_polygons`. Primitives behind the camera (or within ``NEAR_M`` of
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
# Background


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
    centred on texel ``i * 2**L`` of level 0 (cv2.pyrDown)."""
    import cv2

    key = id(image)
    hit = _MIP_CACHE.get(key)
    if hit is None or hit[0] is not image:
        hit = (image, [image])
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
        return cv2.remap(tex, mp, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=tuple(int(c) for c in sky))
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
    return cv2.remap(tex, mp, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=tuple(int(c) for c in sky))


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
        From :func:`render_background` (not modified).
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


def _draw_shadows(camera, img, bodies, L, strength, contact):
    """Darken ``img`` in place under the bodies: sun shadows and contact blobs."""
    import cv2

    W, H = camera.size
    f = float(camera.K[0, 0])
    tris, blobs, depth = [], [], []
    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for body in bodies:
        prims = body_primitives(body.skeleton, 8)
        v, n = body.mesh(prims)
        lit = prims.faces[(n @ L) > 0]
        G = v - (v[:, 2] / L[2])[:, None] * L
        G[:, 2] = 0.0
        tris.append(G[lit])  # (n, 3, 3)
        zmin = v[:, 2].min()
        if zmin < 0.3 and contact > 0:
            low = v[v[:, 2] < zmin + 0.2, :2]
            m = low.mean(axis=0)
            cov = np.cov(low.T) if len(low) > 2 else np.eye(2) * 1e-4
            ev, evec = np.linalg.eigh(np.atleast_2d(cov))
            ax = 2.0 * np.sqrt(np.maximum(ev, 0)) + 0.12
            ring = m + (np.cos(th)[:, None] * ax[0]) * evec[:, 0] + (np.sin(th)[:, None] * ax[1]) * evec[:, 1]
            blobs.append(np.concatenate([ring, np.zeros((len(th), 1))], 1))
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
