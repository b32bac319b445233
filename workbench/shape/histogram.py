"""The spherical volumetric shape histogram of paper section 4.1 (equations 1-2).

Occupied voxels are expressed in the canonical player frame (DESIGN.md section 3): origin at
the volume centroid, up = +Y (world +Z), forward = +Z (the horizontal direction of motion),
X = Y x Z; and scaled isotropically so the farthest occupied voxel is at radius 1 (the
paper's reading and the default; ``radial=`` offers a robust 95th percentile and a fixed
body scale, :func:`radial_scale`, and :func:`largest_part` drops stray parts first). Each
voxel then falls in one bin of a 5 x 6 x 12 grid over

- r in [0, 1], 5 bins,
- theta, the polar angle from +Y, in [0, pi], 6 bins,
- phi, the azimuth about +Y measured from +Z toward +X, in [-pi, pi), 12 bins,

and the histogram is normalised to sum 1. With theta measured from the up axis, a
left/right mirror is the azimuth permutation ``k -> 11 - k`` and a heading error a cyclic
shift along phi.

Examples
--------
>>> pts = np.random.default_rng(0).normal(size=(5000, 3))
>>> h = shape_histogram(pts, forward=[1.0, 0.0, 0.0])
>>> h.shape, float(h.sum())
((5, 6, 12), 1.0)
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BINS",
    "canonical_coordinates",
    "shape_histogram",
    "shape_histograms",
    "mirror_histogram",
    "heading_from_path",
    "mesh_occupancy",
    "sequence_histograms",
    "RADIAL_SCALES",
    "BODY_SCALE_M",
    "radial_scale",
    "largest_part",
]

BINS = (5, 6, 12)
"""(radial, polar, azimuthal) bin counts of the paper's histogram."""

_UP = np.array([0.0, 0.0, 1.0])

RADIAL_SCALES = ("max", "p95", "body")
"""Readings of the histogram's radial scale (:func:`radial_scale`): ``"max"``, the farthest
occupied voxel at radius 1 (the paper's, the default); ``"p95"``, the 95th percentile of the
radii (robust to a few stray voxels); ``"body"``, the fixed :data:`BODY_SCALE_M`. A float is
a fixed scale in metres."""

BODY_SCALE_M = 1.0
"""The fixed body scale of ``radial="body"``, metres: a standing 1.8 m body has its farthest
voxel 0.9-1.0 m from its centroid, so the outer bin ends near the head and feet."""


def radial_scale(r: np.ndarray, radial="max") -> float:
    """The radius that maps to 1 in the histogram, from the points' radii.

    Parameters
    ----------
    r : ndarray, shape (N,)
        Distances of the occupied voxels from their centroid, metres.
    radial : {"max", "p95", "body"} or float
        See :data:`RADIAL_SCALES`; ``"pNN"`` is any percentile, a float a fixed scale, metres.
        Points beyond the scale fall in the outermost radial bin.

    Returns
    -------
    float
        Metres (0 when every point is at the centroid).
    """
    if isinstance(radial, str):
        if radial == "max":
            return float(r.max()) if len(r) else 0.0
        if radial == "body":
            return BODY_SCALE_M
        if radial.startswith("p") and radial[1:].replace(".", "", 1).isdigit() and 0 < float(radial[1:]) <= 100:
            return float(np.percentile(r, float(radial[1:]))) if len(r) else 0.0
        raise ValueError(f"radial scale must be one of {', '.join(RADIAL_SCALES)}, 'pNN' or metres; got {radial!r}")
    v = float(radial)
    if not v > 0:
        raise ValueError(f"a fixed radial scale must be positive metres, got {radial!r}")
    return v


def largest_part(points: np.ndarray, voxel: float) -> np.ndarray:
    """The voxels of the largest 26-connected part of an occupied set.

    A reconstruction's component can carry stray voxels (a phantom blob, a piece of a
    neighbour) joined only through the component grouping; this keeps the body. Not for the
    library's clean bodies: their 2 cm voxelisation is several parts (walk frame 5: 7, the
    limbs apart from the torso), so the largest would drop limbs.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Occupied voxel centres on a lattice of edge ``voxel``, world metres.
    voxel : float
        Lattice edge, metres.

    Returns
    -------
    ndarray, shape (M, 3)
        The points of the largest part (all of them when there is one part), M <= N.
    """
    from scipy import ndimage

    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return p
    ind = np.rint((p - p.min(axis=0)) / voxel).astype(np.int64)   # the lattice, from any origin
    grid = np.zeros(tuple(ind.max(axis=0) + 1), dtype=bool)
    grid[tuple(ind.T)] = True
    lab, n = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))
    if n <= 1:
        return p
    of = lab[tuple(ind.T)]
    return p[of == np.argmax(np.bincount(of)[1:]) + 1]


def _canonical_axes(forward) -> np.ndarray:
    """Rows X, Y, Z of the canonical frame in world coordinates, shape (3, 3)."""
    f = np.asarray(forward, dtype=float).copy()
    f[2] = 0.0
    n = np.linalg.norm(f)
    if n < 1e-12:
        raise ValueError("forward direction has no horizontal component")
    z = f / n
    y = _UP
    x = np.cross(y, z)
    return np.stack([x, y, z])


def canonical_coordinates(points: np.ndarray, forward, weights=None) -> np.ndarray:
    """Points in the canonical frame, scaled into the unit sphere.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        World metres.
    forward : array-like, shape (3,)
        Direction of motion (its horizontal part is used).
    weights : ndarray, shape (N,), optional
        Occupancy weights for the centroid.

    Returns
    -------
    ndarray, shape (N, 3)
        Canonical X, Y, Z, dimensionless, max radius 1.
    """
    p = np.asarray(points, dtype=float)
    c = np.average(p, axis=0, weights=weights)
    q = (p - c) @ _canonical_axes(forward).T
    r = np.sqrt((q * q).sum(axis=1)).max()
    return q / r if r > 0 else q


def shape_histogram(points: np.ndarray, forward, weights=None, bins=BINS, radial="max") -> np.ndarray:
    """Shape histogram H (equations 1-2) of an occupied volume.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Centres of occupied voxels (or a uniform volume sampling of a mesh), world metres.
    forward : array-like, shape (3,)
        Horizontal direction of motion, world.
    weights : ndarray, shape (N,), optional
        Per-point occupancy V(x) (1 for binary voxels).
    bins : tuple of 3 ints
        (r, theta, phi) bins; the paper's 5 x 6 x 12 by default.
    radial : {"max", "p95", "body"} or float
        The radius mapped to 1 (:func:`radial_scale`); ``"max"``, the farthest voxel, is the
        paper's reading.

    Returns
    -------
    ndarray of float32, shape bins
        Sums to 1. All zeros when ``points`` is empty.
    """
    nr, nt, nphi = bins
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(bins, dtype=np.float32)
    # canonical coordinates, unscaled (the bins need only r / r_max and directions)
    c = np.average(p, axis=0, weights=weights)
    d = (p - c).astype(np.float32)
    A = _canonical_axes(forward).astype(np.float32)
    # three dot products, not a BLAS call: an (N, 3) x (3, 3) GEMM is slow under thread contention
    q = np.stack([d[:, 0] * A[k, 0] + d[:, 1] * A[k, 1] + d[:, 2] * A[k, 2] for k in range(3)], axis=1)
    r = np.sqrt(np.einsum("ij,ij->i", q, q))
    rmax = r.max() if radial == "max" else radial_scale(r, radial)
    ir = np.minimum((r * (nr / rmax if rmax > 0 else 0.0)).astype(np.intp), nr - 1)
    # theta = arccos(y / r) in nt equal bins: compare y / r with the bin edges' cosines
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_t = np.where(r > 0, q[:, 1] / np.where(r > 0, r, 1.0), 1.0)
    edges = np.cos(np.arange(1, nt) * np.pi / nt).astype(np.float32)  # decreasing
    it = np.searchsorted(-edges, -cos_t, side="right")
    phi = np.arctan2(q[:, 0], q[:, 2])
    ip = ((phi + np.pi) * (nphi / (2 * np.pi))).astype(np.intp) % nphi  # phi = pi is -pi: [-pi, pi)
    flat = (ir * nt + it) * nphi + ip
    w = None if weights is None else np.asarray(weights, dtype=float)
    h = np.bincount(flat, weights=w, minlength=nr * nt * nphi).astype(np.float64)
    s = h.sum()
    return (h / s if s > 0 else h).reshape(bins).astype(np.float32)


def shape_histograms(point_sets, forwards, bins=BINS, radial="max") -> np.ndarray:
    """Histograms of a sequence of volumes, shape (T, n_bins) float32 (flattened bins)."""
    return np.stack([shape_histogram(p, f, bins=bins, radial=radial).ravel() for p, f in zip(point_sets, forwards)])


def mirror_histogram(h: np.ndarray, bins=BINS) -> np.ndarray:
    """The histogram of the left/right mirrored shape: azimuth bin ``k -> n_phi - 1 - k``.

    Parameters
    ----------
    h : ndarray, shape (..., 5, 6, 12) or (..., 360)
        One histogram or a stack; flattened input stays flattened.
    """
    h = np.asarray(h)
    flat = h.shape[-1] == int(np.prod(bins)) and h.shape[-3:] != tuple(bins)
    g = h.reshape(h.shape[:-1] + tuple(bins)) if flat else h
    g = g[..., ::-1]
    return g.reshape(h.shape) if flat else g


def heading_from_path(centroids: np.ndarray, rate_hz: float, window_s: float = 0.3,
                      min_speed: float = 0.3, fallback=None) -> np.ndarray:
    """Horizontal direction of motion per frame from a centroid path.

    The velocity at frame t is the centred difference over ``+-window_s`` seconds (clipped at
    the ends of the sequence). Where the horizontal speed is below ``min_speed`` m/s the
    last forward direction is held (before the first moving frame, the first moving
    frame's direction; ``fallback`` per frame where given, e.g. a library clip's facing;
    +X if nothing moves).

    Parameters
    ----------
    centroids : ndarray, shape (T, 3)
        World metres.
    rate_hz : float
        Frame rate, Hz.
    fallback : ndarray, shape (T, 3), optional
        Directions to use instead of holding where the body barely moves.

    Returns
    -------
    ndarray, shape (T, 3)
        Unit horizontal vectors.
    """
    c = np.asarray(centroids, dtype=float)
    T = len(c)
    w = max(1, int(round(window_s * rate_hz)))
    idx = np.arange(T)
    a = np.clip(idx - w, 0, T - 1)
    b = np.clip(idx + w, 0, T - 1)
    dt = np.maximum(b - a, 1) / rate_hz
    v = (c[b] - c[a]) / dt[:, None]
    v[:, 2] = 0.0
    speed = np.linalg.norm(v, axis=1)
    moving = speed >= min_speed
    out = np.zeros((T, 3))
    out[moving] = v[moving] / speed[moving, None]
    if fallback is not None:
        fb = np.asarray(fallback, dtype=float).copy()
        fb[:, 2] = 0.0
        n = np.linalg.norm(fb, axis=1, keepdims=True)
        fb = np.where(n > 1e-9, fb / np.maximum(n, 1e-12), [1.0, 0.0, 0.0])
        out[~moving] = fb[~moving]
        return out
    if not moving.any():
        out[:] = [1.0, 0.0, 0.0]
        return out
    first = int(np.argmax(moving))
    out[:first] = out[first]
    for t in range(first + 1, T):
        if not moving[t]:
            out[t] = out[t - 1]
    return out


def mesh_occupancy(mesh, voxel: float):
    """Voxelise a closed triangle mesh: occupancy on the world lattice.

    A voxel is occupied when its centre is inside the mesh, by Open3D's
    ``RaycastingScene.compute_occupancy`` (ray parity in C++; trimesh's pure-Python
    ``contains`` is two orders slower without embree).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight, world metres.
    voxel : float
        Edge length, metres.

    Returns
    -------
    VoxelGrid
        Lattice of :class:`~workbench.voxels.VoxelGrid` (centres at ``(n + 0.5) * voxel``).
    """
    import open3d as o3d

    from workbench.voxels import VoxelGrid

    lo = np.floor(mesh.bounds[0] / voxel).astype(int) - 1
    hi = np.ceil(mesh.bounds[1] / voxel).astype(int) + 1
    axes = [(np.arange(lo[k], hi[k]) + 0.5) * voxel for k in range(3)]
    shape = tuple(hi - lo)
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
    inside = scene.compute_occupancy(o3d.core.Tensor(g)).numpy().astype(bool).reshape(shape)
    return VoxelGrid(origin=lo * voxel, voxel=voxel, occupied=inside)


def sequence_histograms(point_sets, rate_hz: float, window_s: float = 0.3, min_speed: float = 0.3,
                        fallback=None, cycle_displacement=None, bins=BINS, radial="max"):
    """Histograms of a sequence of volumes, each in its own canonical frame.

    The centroid path gives the heading (:func:`heading_from_path`); a cyclic sequence
    (``cycle_displacement`` given, metres per cycle) is extended by one cycle each side
    first, so the first and last frames get a centred window too.

    Parameters
    ----------
    point_sets : sequence of ndarray, each shape (N_t, 3)
        Occupied voxel centres per frame, world metres.
    rate_hz : float
    fallback : ndarray, shape (T, 3), optional
        Facing per frame where the body barely moves (library clips: the root's forward).
    cycle_displacement : ndarray, shape (3,), optional
    radial : {"max", "p95", "body"} or float
        The histogram's radial scale (:func:`radial_scale`).

    Returns
    -------
    histograms : ndarray, shape (T, n_bins) float32
    forwards : ndarray, shape (T, 3)
    centroids : ndarray, shape (T, 3)
    """
    T = len(point_sets)
    cents = np.array([p.mean(axis=0) if len(p) else np.full(3, np.nan) for p in point_sets])
    if np.isnan(cents).any():
        good = ~np.isnan(cents).any(axis=1)
        for k in range(3):
            cents[:, k] = np.interp(np.arange(T), np.flatnonzero(good), cents[good, k]) if good.any() else 0.0
    if cycle_displacement is not None:
        D = np.asarray(cycle_displacement, dtype=float)
        ext = np.concatenate([cents - D, cents, cents + D])
        fb = None if fallback is None else np.concatenate([fallback] * 3)
        fwd = heading_from_path(ext, rate_hz, window_s, min_speed, fallback=fb)[T:2 * T]
    else:
        fwd = heading_from_path(cents, rate_hz, window_s, min_speed, fallback=fallback)
    H = np.stack([shape_histogram(p, f, bins=bins, radial=radial).ravel() for p, f in zip(point_sets, fwd)])
    return H, fwd, cents
