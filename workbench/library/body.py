"""The body model: a skeleton of rigid links, forward kinematics and the body volume.

The library body is the DeepMimic humanoid of ``pybullet_data/humanoid/humanoid.urdf``,
parsed (not hard-coded) and scaled by 0.25 as pybullet loads it. A skeleton is a tree of
links; each link carries collision shapes (spheres, capsules, boxes) in its own frame, and
the body volume is the union of those shapes.

Conventions (DESIGN.md section 3): metres; a pose is a root position ``(F, 3)`` in world
coordinates and one local rotation per link ``(F, J, 4)`` as scipy quaternions
``(x, y, z, w)``. The root's rotation is its world orientation; every other link's rotation
is relative to its parent. Link frames keep the URDF's axes (Y along the limbs, +X
forward, +Z to the right at rest); the Y-up to Z-up change of the motion data lives in the
root's world rotation, once, at load time (:mod:`workbench.library.mocap`).

Examples
--------
>>> sk = humanoid_skeleton()
>>> frames = forward_kinematics(sk, np.zeros((1, 3)), rest_rotations(sk, 1))
>>> frames.positions.shape
(1, 15, 3)
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.errors import DataError
from workbench.library.bundle import data_path
from workbench.voxels import VoxelGrid

__all__ = [
    "Shape",
    "Skeleton",
    "LinkFrames",
    "BodyVariation",
    "parse_urdf",
    "humanoid_skeleton",
    "rest_rotations",
    "forward_kinematics",
    "body_signed_distance",
    "body_occupancy",
    "voxelize_body",
    "body_mesh",
    "body_volume",
]

URDF_SCALE = 0.25
"""pybullet's ``globalScaling`` for the DeepMimic humanoid."""


@dataclass(frozen=True)
class Shape:
    """One collision primitive attached to a link.

    Attributes
    ----------
    link : int
        Index of the link that carries the shape.
    kind : {'sphere', 'capsule', 'box'}
    centre : ndarray, shape (3,)
        Centre in the link frame, metres.
    rotation : ndarray, shape (3, 3)
        Shape frame to link frame. A capsule lies along the shape frame's Z axis (URDF).
    radius : float
        Sphere or capsule radius, metres (0 for a box).
    length : float
        Capsule: distance between the two cap centres, metres.
    half_extents : ndarray, shape (3,)
        Box half sizes along the shape frame's axes, metres.
    """

    link: int
    kind: str
    centre: np.ndarray
    rotation: np.ndarray
    radius: float = 0.0
    length: float = 0.0
    half_extents: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def bounding_radius(self) -> float:
        """Radius of a sphere about ``centre`` holding the whole shape, metres."""
        if self.kind == "sphere":
            return self.radius
        if self.kind == "capsule":
            return self.radius + 0.5 * self.length
        return float(np.linalg.norm(self.half_extents))


@dataclass(frozen=True)
class Skeleton:
    """A tree of rigid links with joints and collision shapes.

    Attributes
    ----------
    names : tuple of str, length J
        Link names; index 0 is the root. Parents come before children.
    parents : ndarray of int, shape (J,)
        Parent index per link, -1 for the root.
    offsets : ndarray, shape (J, 3)
        Joint origin in the parent's link frame, metres.
    joint_types : tuple of str, length J
        'root', 'spherical', 'revolute' or 'fixed'.
    axes : ndarray, shape (J, 3)
        Revolute axis in the link frame (zeros for other joints).
    shapes : tuple of Shape
        The body volume, as the union of these primitives.
    lateral_axis : int
        Link-frame axis that points to the body's right at rest (2 = +Z for the humanoid);
        mirroring reflects it.
    name : str
        Where the skeleton came from.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    joint_types: tuple
    axes: np.ndarray
    shapes: tuple
    lateral_axis: int = 2
    name: str = "skeleton"

    @property
    def n_links(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the link called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"skeleton {self.name!r} has no link {name!r}; links: {self.names}") from None

    def mirror_permutation(self) -> np.ndarray:
        """Link index permutation swapping left and right (``left_*`` <-> ``right_*``).

        Returns
        -------
        ndarray of int, shape (J,)
        """
        perm = np.arange(self.n_links)
        for i, n in enumerate(self.names):
            low = n.lower()
            for a, b in (("left", "right"), ("right", "left")):
                if low.startswith(a):
                    other = b + n[len(a):]
                    cands = [j for j, m in enumerate(self.names) if m.lower() == other.lower()]
                    if cands:
                        perm[i] = cands[0]
        return perm

    def varied(self, variation: BodyVariation) -> Skeleton:
        """A copy with limb lengths and girths scaled (synthetic players' bodies).

        Lengths scale the joint offsets of a link's children and the link's shapes along
        the limb; girth scales radii and the box's cross-section. The feet keep their length.
        """
        groups = _link_groups(self)
        length = np.array([variation.length_scale(g) for g in groups])
        offsets = self.offsets.copy()
        for j in range(1, self.n_links):
            offsets[j] = offsets[j] * length[self.parents[j]]
        shapes = []
        for s in self.shapes:
            ls = length[s.link]
            g = variation.girth
            if s.kind == "box":
                he = s.half_extents * np.array([1.0, g, g])
                shapes.append(dataclasses.replace(s, centre=s.centre * np.array([1.0, ls, 1.0]), half_extents=he))
            else:
                shapes.append(dataclasses.replace(
                    s, centre=s.centre * ls, radius=s.radius * g, length=s.length * ls))
        if variation.waist and {"root", "chest", "neck"} <= set(self.names):
            shapes += _trunk_fill(self, offsets, shapes, variation.girth)
        return dataclasses.replace(self, offsets=offsets, shapes=tuple(shapes),
                                   name=f"{self.name} varied {variation}")


def _capsule_between(link: int, a: np.ndarray, b: np.ndarray, radius: float) -> Shape:
    """A capsule on ``link`` with cap centres at a and b (link frame, metres)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    x = np.cross([1.0, 0.0, 0.0], z) if abs(z[0]) < 0.9 else np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z], axis=1)  # shape frame -> link frame, Z along the axis
    return Shape(link, "capsule", 0.5 * (a + b), rot, radius=radius, length=length)


def _trunk_fill(sk: Skeleton, offsets: np.ndarray, shapes: list, girth: float) -> list[Shape]:
    """An abdomen and a neck, which the URDF's collision shapes lack.

    The humanoid's pelvis and chest spheres leave a gap of about 8 cm at the waist, and
    the chest and head spheres one of about 6 cm at the neck. The abdomen is a capsule on
    the root from the pelvis sphere's centre to the chest joint; the neck a capsule on
    the neck link from its joint to the head sphere's centre.
    """
    root, neck = sk.index("root"), sk.index("neck")
    pelvis = next(s for s in shapes if s.link == root)
    head = next(s for s in shapes if s.link == neck)
    return [_capsule_between(root, pelvis.centre, offsets[sk.index("chest")], 0.085 * girth),
            _capsule_between(neck, np.zeros(3), head.centre, 0.05 * girth)]


def _link_groups(sk: Skeleton) -> list[str]:
    """Body segment of every link: 'leg', 'arm' or 'torso' (from link names)."""
    out = []
    for n in sk.names:
        low = n.lower()
        if any(k in low for k in ("hip", "knee", "ankle", "leg", "thigh", "foot", "toe", "shin")):
            out.append("leg")
        elif any(k in low for k in ("shoulder", "elbow", "wrist", "arm", "hand")):
            out.append("arm")
        else:
            out.append("torso")
    return out


@dataclass(frozen=True)
class BodyVariation:
    """Scale factors that make a synthetic player's body differ from the library body.

    Attributes
    ----------
    legs, arms, torso : float
        Length scale of each segment group (typical range 0.9-1.1).
    girth : float
        Scale of limb radii and cross-sections (typical range 1.0-1.3: broadcast
        players wear kit and are reconstructed a little fat).
    waist : bool
        Add an abdomen and a neck (capsules) that the URDF's collision shapes lack; the
        library body keeps the URDF's shapes only.
    """

    legs: float = 1.0
    arms: float = 1.0
    torso: float = 1.0
    girth: float = 1.0
    waist: bool = True

    def length_scale(self, group: str) -> float:
        return {"leg": self.legs, "arm": self.arms, "torso": self.torso}[group]

    @classmethod
    def random(cls, rng: np.random.Generator, length=(0.9, 1.1), girth=(1.0, 1.3)) -> BodyVariation:
        """Draw a variation: one overall length factor with small per-segment jitter."""
        base = rng.uniform(*length)
        jitter = rng.normal(0.0, 0.02, size=3)
        lo, hi = length
        parts = np.clip(base + jitter, lo, hi)
        return cls(legs=float(parts[0]), arms=float(parts[1]), torso=float(parts[2]),
                   girth=float(rng.uniform(*girth)))

    def __str__(self) -> str:
        return f"(legs {self.legs:.3f}, arms {self.arms:.3f}, torso {self.torso:.3f}, girth {self.girth:.3f})"


@dataclass
class LinkFrames:
    """World frames of every link for F frames.

    Attributes
    ----------
    positions : ndarray, shape (F, J, 3)
        Link origins (the joints), metres, world coordinates.
    rotations : ndarray, shape (F, J, 3, 3)
        Link frame to world rotation matrices.
    """

    positions: np.ndarray
    rotations: np.ndarray

    def __len__(self) -> int:
        return self.positions.shape[0]

    def frame(self, t: int) -> LinkFrames:
        """The single frame ``t`` as a LinkFrames of length 1."""
        return LinkFrames(self.positions[t:t + 1], self.rotations[t:t + 1])


# ---------------------------------------------------------------------------------------
# URDF parsing


def _floats(text: str | None, n: int, where: str) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        vals = np.array([float(v) for v in text.split()])
    except ValueError:
        raise DataError(where, f"expected {n} numbers, got {text!r}") from None
    if vals.shape != (n,):
        raise DataError(where, f"expected {n} numbers, got {text!r}")
    return vals


def _origin(elem, where: str) -> tuple[np.ndarray, np.ndarray]:
    o = elem.find("origin") if elem is not None else None
    if o is None:
        return np.zeros(3), np.eye(3)
    xyz = _floats(o.get("xyz"), 3, where + ".origin.xyz")
    rpy = _floats(o.get("rpy"), 3, where + ".origin.rpy")
    # URDF rpy: fixed-axis roll about X, then pitch about Y, then yaw about Z.
    return xyz, Rotation.from_euler("xyz", rpy).as_matrix()


def parse_urdf(path: str | Path, scale: float = URDF_SCALE) -> Skeleton:
    """Parse a URDF into a :class:`Skeleton`, scaling every length by ``scale``.

    The link whose parent is the URDF's base link (through a fixed joint) becomes the root.
    A stray NUL byte at the end of the file (pybullet's humanoid has one) is stripped.

    Parameters
    ----------
    path : path-like
        The URDF file.
    scale : float
        pybullet's ``globalScaling``; 0.25 for the DeepMimic humanoid.

    Raises
    ------
    DataError
        Naming the file and the element when the XML or a value in it is malformed.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DataError(path, f"cannot read URDF: {e.strerror}") from None
    text = raw.replace(b"\x00", b"").decode("utf-8", errors="replace")
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as e:
        raise DataError(path, f"not valid URDF XML: {e}") from None

    links = {ln.get("name"): ln for ln in robot.findall("link")}
    joints = robot.findall("joint")
    child_of = {}
    for j in joints:
        parent = j.find("parent").get("link")
        child = j.find("child").get("link")
        child_of[child] = (parent, j)
    roots = [n for n in links if n not in child_of]
    if len(roots) != 1:
        raise DataError(path, f"expected one base link, found {roots}")
    base = roots[0]
    # The skeleton's root: the base itself if it has shapes, else its single fixed child.
    kids = [c for c, (p, j) in child_of.items() if p == base]
    if links[base].find("collision") is None and len(kids) == 1 and child_of[kids[0]][1].get("type") == "fixed":
        root = kids[0]
    else:
        root = base

    order = [root]
    frontier = [root]
    while frontier:
        p = frontier.pop(0)
        # keep the file's order of joints among siblings
        for j in joints:
            if j.find("parent").get("link") == p:
                c = j.find("child").get("link")
                order.append(c)
                frontier.append(c)

    index = {n: i for i, n in enumerate(order)}
    J = len(order)
    parents = np.full(J, -1, dtype=int)
    offsets = np.zeros((J, 3))
    types = ["root"] * J
    axes = np.zeros((J, 3))
    shapes = []
    for i, name in enumerate(order):
        where = f"{path.name}: link {name!r}"
        if i > 0:
            pname, jelem = child_of[name]
            parents[i] = index[pname]
            xyz, rot = _origin(jelem, f"{path.name}: joint {jelem.get('name')!r}")
            if not np.allclose(rot, np.eye(3)):
                raise DataError(path, f"joint {jelem.get('name')!r}: rotated joint origins are not supported")
            offsets[i] = xyz * scale
            jt = jelem.get("type")
            if jt in ("revolute", "continuous"):
                types[i] = "revolute"
                ax = jelem.find("axis")
                axes[i] = _floats(ax.get("xyz") if ax is not None else "1 0 0", 3, where + ".axis")
            elif jt in ("spherical", "fixed"):
                types[i] = jt
            else:
                raise DataError(path, f"joint {jelem.get('name')!r}: unsupported type {jt!r}")
        for col in links[name].findall("collision"):
            xyz, rot = _origin(col, where + ".collision")
            geo = col.find("geometry")
            if geo is None or len(geo) == 0:
                raise DataError(path, f"{where}: collision without geometry")
            g = geo[0]
            try:
                if g.tag == "sphere":
                    shapes.append(Shape(i, "sphere", xyz * scale, rot, radius=float(g.get("radius")) * scale))
                elif g.tag == "capsule":
                    shapes.append(Shape(i, "capsule", xyz * scale, rot, radius=float(g.get("radius")) * scale,
                                        length=float(g.get("length")) * scale))
                elif g.tag == "box":
                    size = _floats(g.get("size"), 3, where + ".box.size")
                    shapes.append(Shape(i, "box", xyz * scale, rot, half_extents=0.5 * size * scale))
                else:
                    raise DataError(path, f"{where}: unsupported geometry {g.tag!r}")
            except TypeError:
                raise DataError(path, f"{where}: {g.tag} is missing a size attribute") from None
    return Skeleton(tuple(order), parents, offsets, tuple(types), axes, tuple(shapes),
                    lateral_axis=2, name=path.stem)


@lru_cache(maxsize=1)
def humanoid_skeleton() -> Skeleton:
    """The DeepMimic humanoid of the installed ``pybullet_data`` (scale 0.25)."""
    return parse_urdf(data_path() / "humanoid" / "humanoid.urdf")


def rest_rotations(sk: Skeleton, n_frames: int) -> np.ndarray:
    """Identity local rotations, shape (n_frames, J, 4), scipy (x, y, z, w) order."""
    q = np.zeros((n_frames, sk.n_links, 4))
    q[..., 3] = 1.0
    return q


# ---------------------------------------------------------------------------------------
# Forward kinematics


def forward_kinematics(sk: Skeleton, root_position: np.ndarray, rotations: np.ndarray) -> LinkFrames:
    """World frames of every link.

    ``R_j = R_parent(j) r_j`` and ``p_j = p_parent(j) + R_parent(j) o_j`` with ``r_j`` the
    local rotation and ``o_j`` the joint offset; the root takes ``root_position`` and its
    rotation as its world frame.

    Parameters
    ----------
    sk : Skeleton
    root_position : ndarray, shape (F, 3)
        Root link origin in world coordinates, metres.
    rotations : ndarray, shape (F, J, 4)
        Local rotations, scipy (x, y, z, w); need not be unit length.

    Returns
    -------
    LinkFrames
        positions (F, J, 3) and rotations (F, J, 3, 3).
    """
    root_position = np.asarray(root_position, dtype=float)
    rotations = np.asarray(rotations, dtype=float)
    F, J = rotations.shape[:2]
    if J != sk.n_links:
        raise ValueError(f"rotations hold {J} links, skeleton {sk.name!r} has {sk.n_links}")
    local = Rotation.from_quat(rotations.reshape(-1, 4)).as_matrix().reshape(F, J, 3, 3)
    Rw = np.empty((F, J, 3, 3))
    pw = np.empty((F, J, 3))
    Rw[:, 0] = local[:, 0]
    pw[:, 0] = root_position
    for j in range(1, J):
        p = sk.parents[j]
        Rw[:, j] = Rw[:, p] @ local[:, j]
        pw[:, j] = pw[:, p] + Rw[:, p] @ sk.offsets[j]
    return LinkFrames(pw, Rw)


# ---------------------------------------------------------------------------------------
# The body volume


def _shape_world(sk: Skeleton, frames: LinkFrames, t: int):
    """World centre (3,) and shape-to-world rotation (3, 3) of every shape at frame t."""
    for s in sk.shapes:
        R = frames.rotations[t, s.link]
        yield s, frames.positions[t, s.link] + R @ s.centre, R @ s.rotation


def _shape_sdf(s: Shape, centre: np.ndarray, rot: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Signed distance (metres, negative inside) from points (N, 3) to one world-posed shape."""
    local = (pts - centre) @ rot  # into the shape frame
    if s.kind == "sphere":
        return np.linalg.norm(local, axis=1) - s.radius
    if s.kind == "capsule":
        z = np.clip(local[:, 2], -0.5 * s.length, 0.5 * s.length)
        d = local.copy()
        d[:, 2] -= z
        return np.linalg.norm(d, axis=1) - s.radius
    q = np.abs(local) - s.half_extents
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def body_signed_distance(sk: Skeleton, frames: LinkFrames, points: np.ndarray, t: int = 0) -> np.ndarray:
    """Signed distance of points to the body (union of its shapes) at frame ``t``.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        World coordinates, metres.

    Returns
    -------
    ndarray, shape (N,)
        Metres; negative inside the body.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    d = np.full(len(pts), np.inf)
    for s, c, R in _shape_world(sk, frames, t):
        np.minimum(d, _shape_sdf(s, c, R, pts), out=d)
    return d


def body_occupancy(sk: Skeleton, frames: LinkFrames, points: np.ndarray, t: int = 0) -> np.ndarray:
    """Inside test of points (N, 3) against the body at frame ``t``; bool (N,)."""
    return body_signed_distance(sk, frames, points, t) <= 0.0


def _shape_aabb(s: Shape, c: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if s.kind == "sphere":
        e = np.full(3, s.radius)
    elif s.kind == "capsule":
        e = np.abs(R[:, 2]) * 0.5 * s.length + s.radius
    else:
        e = np.abs(R) @ s.half_extents
    return c - e, c + e


def voxelize_body(sk: Skeleton, frames: LinkFrames, voxel: float, t: int = 0, pad: int = 1) -> VoxelGrid:
    """Occupancy of the body at frame ``t`` on a world-aligned lattice of cubes.

    A voxel is occupied when its centre lies inside a shape. Voxel centres sit at
    ``(n + 0.5) * voxel`` on every axis, so grids of different frames and of the
    reconstruction share one lattice. Each shape only tests the voxels of its own
    bounding box, so the cost follows the body's volume, not its bounding box.

    Parameters
    ----------
    voxel : float
        Edge length, metres (2 cm or finer for histograms, see MOCAP.md).

    Returns
    -------
    VoxelGrid
    """
    posed = list(_shape_world(sk, frames, t))
    boxes = [_shape_aabb(s, c, R) for s, c, R in posed]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    i0 = np.floor(lo / voxel).astype(int) - pad
    i1 = np.ceil(hi / voxel).astype(int) + pad
    shape = tuple(i1 - i0)
    occ = np.zeros(shape, dtype=bool)
    for (s, c, R), (blo, bhi) in zip(posed, boxes):
        a = np.floor(blo / voxel).astype(int) - i0
        b = np.ceil(bhi / voxel).astype(int) - i0
        axes = [(np.arange(a[k], b[k]) + i0[k] + 0.5) * voxel for k in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        inside = (_shape_sdf(s, c, R, g) <= 0.0).reshape(b - a)
        occ[a[0]:b[0], a[1]:b[1], a[2]:b[2]] |= inside
    return VoxelGrid(origin=i0 * voxel, voxel=voxel, occupied=occ)


def body_volume(sk: Skeleton, frames: LinkFrames, t: int = 0, voxel: float = 0.005) -> float:
    """Volume of the union of the body's shapes at frame ``t``, cubic metres (voxel count)."""
    return voxelize_body(sk, frames, voxel, t).volume()


def body_mesh(sk: Skeleton, frames: LinkFrames, t: int = 0, resolution: float = 0.01):
    """A watertight triangle mesh of the body surface at frame ``t``.

    The zero level set of the union's signed distance field, sampled at ``resolution`` and
    extracted with VTK's flying edges (the fastest marching cubes here, see RECIPES.md);
    the field is padded so the surface closes.

    Returns
    -------
    trimesh.Trimesh
        Vertices in world metres, outward normals.
    """
    from workbench.voxels import isosurface

    posed = list(_shape_world(sk, frames, t))
    boxes = [_shape_aabb(s, c, R) for s, c, R in posed]
    pad = 2 * resolution
    lo = np.min([b[0] for b in boxes], axis=0) - pad
    hi = np.max([b[1] for b in boxes], axis=0) + pad
    n = np.ceil((hi - lo) / resolution).astype(int) + 1
    # the union's distance, evaluated per shape only near it; far samples keep `pad`
    sdf = np.full(tuple(n), pad, dtype=np.float32)
    for (s, c, R), (blo, bhi) in zip(posed, boxes):
        a = np.maximum(np.floor((blo - pad - lo) / resolution).astype(int), 0)
        b = np.minimum(np.ceil((bhi + pad - lo) / resolution).astype(int) + 1, n)
        axes = [lo[k] + np.arange(a[k], b[k]) * resolution for k in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        d = _shape_sdf(s, c, R, g).reshape(b - a)
        block = sdf[a[0]:b[0], a[1]:b[1], a[2]:b[2]]
        np.minimum(block, d, out=block)
    return isosurface(sdf, origin=lo, spacing=resolution, level=0.0)
