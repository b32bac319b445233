"""Closed triangle meshes of a skeleton's shapes: the body primitives, in the link frames.

Each shape of a :class:`~workbench.library.body.Skeleton` (sphere, capsule, box) becomes a
closed, outward-oriented triangle mesh in its link's frame; :func:`body_primitives` builds
them once per skeleton and every pose reuses them. The synthetic renderer
(:mod:`workbench.synth.render`, :mod:`workbench.synth.raster`) rasterises them and the proxies
(:mod:`workbench.render.proxies`) pose them into meshes.

Examples
--------
>>> from workbench.library.body import humanoid_skeleton
>>> prims = body_primitives(humanoid_skeleton(), 16)
>>> prims.n_shapes == len(humanoid_skeleton().shapes), prims.faces.shape[1]
(True, 3)
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from workbench.library.body import Skeleton

__all__ = ["BodyPrimitives", "body_primitives"]


def _rings_mesh(r: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A UV capsule (sphere when h = 0) along Z: cap centres at +-h, radius r."""
    m = max(2, n // 4)  # latitude steps per hemisphere
    s = 2.0 / (1.0 + np.cos(np.pi / n))  # balance the inscribed polygon's error in and out
    rr = r * s
    rings = []
    for k in range(1, m):
        phi = -0.5 * np.pi + k * np.pi / (2 * m)
        rings.append((-h + rr * np.sin(phi), rr * np.cos(phi)))
    rings.append((-h, rr))
    if h > 0:
        rings.append((h, rr))
    for k in range(1, m):
        phi = k * np.pi / (2 * m)
        rings.append((h + rr * np.sin(phi), rr * np.cos(phi)))
    th = 2 * np.pi * np.arange(n) / n
    ring_xyz = [np.stack([rho * np.cos(th), rho * np.sin(th), np.full(n, z)], axis=1) for z, rho in rings]
    verts = np.concatenate([[[0.0, 0.0, -h - rr]]] + ring_xyz + [[[0.0, 0.0, h + rr]]])
    nr = len(rings)
    top = len(verts) - 1
    i = np.arange(n)
    j = (i + 1) % n
    faces = [np.stack([np.zeros(n, int), 1 + j, 1 + i], axis=1)]
    for k in range(nr - 1):
        a, b = 1 + k * n, 1 + (k + 1) * n
        faces.append(np.stack([a + i, a + j, b + j], axis=1))
        faces.append(np.stack([a + i, b + j, b + i], axis=1))
    last = 1 + (nr - 1) * n
    faces.append(np.stack([np.full(n, top), last + i, last + j], axis=1))
    return verts, np.concatenate(faces)


def _box_mesh(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * e
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return c, faces


def _orient_outward(verts, faces, h):
    """Flip faces whose normal points towards the axis segment (convex shapes)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    nrm = np.cross(b - a, c - a)
    cen = (a + b + c) / 3
    axis_pt = np.zeros_like(cen)
    axis_pt[:, 2] = np.clip(cen[:, 2], -h, h)
    flip = np.einsum("ij,ij->i", nrm, cen - axis_pt) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


@dataclass
class BodyPrimitives:
    """Closed triangle meshes of a skeleton's shapes, in their link frames.

    Built once per skeleton by :func:`body_primitives` and reused for every pose. Vertex
    and face arrays are concatenated over the shapes, shape by shape.

    Attributes
    ----------
    skeleton : Skeleton
    segments : int
        Vertices around each sphere/capsule ring.
    vertices : ndarray, shape (V, 3)
        Link-frame positions, metres.
    vertex_shape : ndarray of int, shape (V,)
    faces : ndarray of int, shape (F, 3)
        Indices into ``vertices``, counter-clockwise seen from outside.
    face_shape : ndarray of int, shape (F,)
    face_normals : ndarray, shape (F, 3)
        Outward unit normals in the link frame.
    face_axial : ndarray, shape (F,)
        Face centre along the shape's axis, from +1 at the end nearer the link origin
        (the parent joint) to -1 at the far end (capsules; spheres use the shape Z).
    face_direction : ndarray, shape (F, 3)
        Unit direction from the shape centre to the face centre, link frame.
    shape_link : ndarray of int, shape (S,)
    shape_centre : ndarray, shape (S, 3)
        Link frame, metres.
    shape_rotation : ndarray, shape (S, 3, 3)
        Shape frame to link frame.
    shape_kind : ndarray of int, shape (S,)
        0 sphere, 1 capsule, 2 box.
    shape_radius, shape_half_length : ndarray, shape (S,)
        Metres (capsule half length between cap centres).
    shape_half_extents : ndarray, shape (S, 3)
        Box half sizes, metres.
    vertex_start, face_start : ndarray of int, shape (S + 1,)
        Where each shape's vertices / faces begin.
    """

    skeleton: Skeleton
    segments: int
    vertices: np.ndarray
    vertex_shape: np.ndarray
    faces: np.ndarray
    face_shape: np.ndarray
    face_normals: np.ndarray
    face_axial: np.ndarray
    face_direction: np.ndarray
    shape_link: np.ndarray
    shape_centre: np.ndarray
    shape_rotation: np.ndarray
    shape_kind: np.ndarray
    shape_radius: np.ndarray
    shape_half_length: np.ndarray
    shape_half_extents: np.ndarray
    vertex_start: np.ndarray
    face_start: np.ndarray

    @property
    def n_shapes(self) -> int:
        return len(self.shape_link)


_PRIMS_CACHE: OrderedDict[tuple, tuple] = OrderedDict()


def body_primitives(skeleton: Skeleton, segments: int = 16) -> BodyPrimitives:
    """Triangle mesh templates of every shape of ``skeleton``, in the link frames.

    Spheres and capsules are UV meshes with ``segments`` vertices per ring and
    ``segments // 4`` latitude steps per hemisphere, their radii scaled by
    ``2 / (1 + cos(pi / segments))`` so the polygon error is balanced in and out
    (+-0.5 % of the radius at 16 segments); boxes have 12 triangles. Cached per
    (skeleton object, segments).

    Parameters
    ----------
    skeleton : Skeleton
    segments : int

    Returns
    -------
    BodyPrimitives
    """
    key = (id(skeleton), int(segments))
    hit = _PRIMS_CACHE.get(key)
    if hit is not None and hit[0] is skeleton:
        _PRIMS_CACHE.move_to_end(key)
        return hit[1]
    verts, vshape, faces, fshape, fnorm, faxial, fdir = [], [], [], [], [], [], []
    kinds, radii, halfl, halfe = [], [], [], []
    vstart, fstart = [0], [0]
    for si, s in enumerate(skeleton.shapes):
        if s.kind == "box":
            v, f = _box_mesh(np.asarray(s.half_extents, float))
            h = 0.0
            kinds.append(2)
        else:
            h = 0.5 * s.length if s.kind == "capsule" else 0.0
            v, f = _rings_mesh(s.radius, h, int(segments))
            kinds.append(1 if s.kind == "capsule" else 0)
        f = _orient_outward(v, f, h)
        radii.append(s.radius)
        halfl.append(0.5 * s.length if s.kind == "capsule" else 0.0)
        halfe.append(np.asarray(s.half_extents, float))
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        cen = (a + b + c) / 3
        # axial coordinate, +1 towards the link origin (the parent joint)
        origin_in_shape = s.rotation.T @ (-np.asarray(s.centre, float))
        sign = 1.0 if origin_in_shape[2] >= 0 else -1.0
        ext = h + (s.radius if s.kind != "box" else s.half_extents[2])
        faxial.append(sign * cen[:, 2] / max(ext, 1e-9))
        dl = cen @ s.rotation.T
        fdir.append(dl / np.maximum(np.linalg.norm(dl, axis=1, keepdims=True), 1e-12))
        fnorm.append(n @ s.rotation.T)
        verts.append(v @ s.rotation.T + s.centre)
        faces.append(f + vstart[-1])
        vshape.append(np.full(len(v), si))
        fshape.append(np.full(len(f), si))
        vstart.append(vstart[-1] + len(v))
        fstart.append(fstart[-1] + len(f))
    S = len(skeleton.shapes)
    prims = BodyPrimitives(
        skeleton=skeleton, segments=int(segments),
        vertices=np.concatenate(verts), vertex_shape=np.concatenate(vshape),
        faces=np.concatenate(faces), face_shape=np.concatenate(fshape),
        face_normals=np.concatenate(fnorm), face_axial=np.concatenate(faxial),
        face_direction=np.concatenate(fdir),
        shape_link=np.array([s.link for s in skeleton.shapes], int),
        shape_centre=np.array([s.centre for s in skeleton.shapes], float).reshape(S, 3),
        shape_rotation=np.array([s.rotation for s in skeleton.shapes], float).reshape(S, 3, 3),
        shape_kind=np.array(kinds, int), shape_radius=np.array(radii, float),
        shape_half_length=np.array(halfl, float), shape_half_extents=np.array(halfe, float).reshape(S, 3),
        vertex_start=np.array(vstart), face_start=np.array(fstart))
    _PRIMS_CACHE[key] = (skeleton, prims)
    while len(_PRIMS_CACHE) > 64:
        _PRIMS_CACHE.popitem(last=False)
    return prims
