"""Connected components of a frame's carved volume, and their meshes (paper section 3.3).

The conservative visual hull of a frame is one sparse set of occupied voxels
(:class:`~workbench.reconstruct.hull.Hull`). This module splits it into connected
components, one per player, referee, ball or piece of clutter, drops the clutter by a volume
floor, and turns a component into a watertight triangle mesh.

Labelling is sparse. A pitch-wide dense 2 cm grid would be 10^9 voxels, so the voxels are
never put on a dense grid: they are sorted by ``(i, j, k)``, cut into vertical *runs*
(maximal stretches of consecutive ``k`` in one ``(i, j)`` column), and runs of neighbouring
columns whose ``k`` ranges touch are joined (for 26-connectivity: the 8 neighbouring columns,
``k`` ranges overlapping or one apart; 18: the diagonal columns must overlap; 6: the 4 face
columns must overlap). The run graph (some 2 000 runs per player, instead of some 20 000
voxels) goes to :func:`scipy.sparse.csgraph.connected_components`. The result is exact: the
same partition as :func:`scipy.ndimage.label` with the full 3x3x3 structure on the dense
grid (the tests check this), at a cost dominated by one sort of the voxel keys: about 40 ms
of CPU for 740 000 voxels (30 fat players at 2 cm), where labelling each player's dense
block with ``ndimage.label`` took 120 ms.

Meshes come from marching cubes on the component's padded dense block, with VTK's flying
edges (:func:`workbench.voxels.isosurface`): the fastest implementation on this machine
(RECIPES.md: about 25 ms for a 200^3 field, against 29 ms for Open3D's
``create_isosurfaces`` and 150 ms for scikit-image, which the project does not otherwise
need), already a dependency through PyVista, and its case table closes the surface: a
padded binary field gives a watertight mesh.

Volume floor and ball (the rule of :func:`connected_components`)
----------------------------------------------------------------
A component is *ball-like* when its volume lies in ``ball_volume`` (default 0.003-0.04 m^3:
a 22 cm ball is 0.0056 m^3; its conservative hull, a few cm fatter, 0.01-0.03 m^3), none of
its bounding-box edges exceeds ``ball_extent`` (0.5 m), and it fills at least ``ball_fill``
(0.25) of its bounding box (a sphere fills 0.52, a thin sliver of clutter much less). Its
height does not matter: a ball is on the ground or in the air. Then:

1. a ball-like component is kept (flagged ``ball=True``) when ``keep_ball``, whatever the
   floor; without ``keep_ball`` it obeys the rules below like any other;
2. any other component below ``min_volume`` (default 0.01 m^3; a person's hull is 0.06-0.3
   m^3) is clutter and dropped;
3. a component whose lowest voxel is above ``max_base`` (default 1.0 m) is dropped: people
   stand on the pitch (a jump lifts the feet half a metre), a blob floating higher is a
   phantom of the silhouette cones;
4. with ``max_height`` set, a (non-ball) component whose top is above it is dropped (a tall
   column of phantom volume where few cameras see); off by default, since a true player
   joined to an artefact would be lost with it.

Rules 2-4 apply to kept balls too when ``keep_ball`` is off.

Examples
--------
>>> import numpy as np
>>> from workbench.reconstruct.hull import Hull
>>> a = np.argwhere(np.ones((20, 20, 80), bool))          # a 0.4 x 0.4 x 1.6 m block
>>> hull = Hull(0.02, np.concatenate([a, a + [100, 0, 0]]))  # and another 2 m away
>>> comps = connected_components(hull)
>>> len(comps), round(comps[0].volume, 4), comps[1].centroid.round(2).tolist()
(2, 0.256, [2.2, 0.2, 0.8])
>>> component_mesh(comps[0]).is_watertight
True
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from workbench.reconstruct.hull import Hull
from workbench.voxels import VoxelGrid, isosurface, lattice_block

__all__ = ["Component", "connected_components", "grow_components", "label_voxels", "component_mesh",
           "hull_from_scene", "BALL_RADIUS"]

BALL_RADIUS = 0.11
"""Radius of a football, metres (a size-5 ball is 22 cm across)."""


@dataclass
class Component:
    """One connected component of a frame's hull.

    Attributes
    ----------
    frame : int
        Frame index.
    label : int
        Index of the component in its frame's list (0, 1, ... in the order of
        :func:`connected_components`, which is deterministic for a given hull and
        parameters: ascending lowest ``(i, j, k)`` voxel).
    runs : ndarray of int32, shape (m, 4)
        The voxels, run-length encoded: rows ``(i, j, k0, length)``, each a vertical run of
        voxels ``(i, j, k0) .. (i, j, k0 + length - 1)``, sorted by ``(i, j, k0)``. A
        player's 25 000 voxels are some 1 500 runs: this is what a frame keeps in memory.
        :attr:`indices` expands them (on each access).
    voxel : float
        Voxel edge, metres.
    centroid : ndarray, shape (3,)
        Volume centroid (mean of the voxel centres), world metres.
    volume : float
        Cubic metres (voxel count times voxel volume).
    bbox : ndarray, shape (2, 3)
        Lower and upper corners of the voxels' bounding box, world metres.
    height : float
        Top of the component above the pitch (``bbox[1, 2]``), metres.
    n_voxels : int
    ball : bool
        Ball-like (see the module's rule); kept below the volume floor when asked.
    """

    frame: int
    label: int
    runs: np.ndarray = field(repr=False)
    voxel: float
    centroid: np.ndarray
    volume: float
    bbox: np.ndarray
    height: float
    n_voxels: int
    ball: bool = False
    _footprint: np.ndarray | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_indices(cls, indices, voxel: float, frame: int = 0, label: int = 0, ball: bool = False) -> Component:
        """A component made of the given voxels (lattice indices, any order)."""
        ind = np.asarray(indices).reshape(-1, 3)
        if len(ind) == 0:
            raise ValueError("a component needs at least one voxel")
        r = _runs(ind, 26)
        runs = np.stack([r.i, r.j, r.k0, r.length], 1).astype(np.int32)
        n = int(r.length.sum())
        v = float(voxel)
        cen = (np.array([(r.length * r.i).sum(), (r.length * r.j).sum(), (0.5 * r.length * (r.k0 + r.k1)).sum()])
               / n + 0.5) * v
        bbox = np.array([[r.i.min(), r.j.min(), r.k0.min()], [r.i.max() + 1, r.j.max() + 1, r.k1.max() + 1]]) * v
        return cls(int(frame), int(label), runs, v, cen, n * v ** 3, bbox.astype(float), float(bbox[1, 2]), n,
                   bool(ball))

    @property
    def indices(self) -> np.ndarray:
        """Lattice indices of the voxels, int32 (n, 3), sorted by ``(i, j, k)``; voxel
        ``(i, j, k)`` is centred at ``((i, j, k) + 0.5) * voxel``."""
        return _expand_runs(self.runs)

    @property
    def base(self) -> float:
        """Lowest point of the component above the pitch, metres."""
        return float(self.bbox[0, 2])

    @property
    def extent(self) -> np.ndarray:
        """Bounding-box edge lengths, metres, shape (3,)."""
        return self.bbox[1] - self.bbox[0]

    def points(self) -> np.ndarray:
        """Voxel centres, shape (n, 3), world metres."""
        return (self.indices + 0.5) * self.voxel

    def footprint(self) -> np.ndarray:
        """Centres of the occupied ``(i, j)`` columns projected on the pitch, shape (m, 2), metres."""
        if self._footprint is None:
            ij = self.runs[:, :2].astype(np.int64)
            keep = np.r_[True, np.any(ij[1:] != ij[:-1], axis=1)]   # runs are sorted by column
            self._footprint = (ij[keep] + 0.5) * self.voxel
        return self._footprint

    def horizontal_distance(self, xy) -> float:
        """Horizontal distance from a point to the nearest occupied column, metres (0 inside)."""
        gap = np.maximum(np.abs(self.footprint() - np.asarray(xy, float)[:2]) - 0.5 * self.voxel, 0.0)
        return float(np.sqrt((gap ** 2).sum(1)).min())

    def grid(self, pad: int = 1) -> VoxelGrid:
        """The component as a dense block around its bounding box."""
        return Hull(self.voxel, self.indices).dense(pad)

    def mesh(self, smooth: float = 0.0):
        """:func:`component_mesh` of this component."""
        return component_mesh(self, smooth=smooth)

    def as_dict(self) -> dict:
        """Summary without the voxels (JSON-ready)."""
        return {"frame": int(self.frame), "label": int(self.label), "centroid": self.centroid.tolist(),
                "volume": float(self.volume), "bbox": self.bbox.tolist(), "height": float(self.height),
                "n_voxels": int(self.n_voxels), "ball": bool(self.ball)}


# ---------------------------------------------------------------------------------------
# Sparse labelling

_FORWARD_COLUMNS = {  # (di, dj, k slack) of the forward neighbouring columns
    6: ((1, 0, 0), (0, 1, 0)),
    18: ((1, 0, 1), (0, 1, 1), (1, 1, 0), (1, -1, 0)),
    26: ((1, 0, 1), (0, 1, 1), (1, 1, 1), (1, -1, 1)),
}


@dataclass
class _Runs:
    """Vertical runs of a sorted voxel set and their component labels."""

    key: np.ndarray      # sorted voxel keys (N,)
    start: np.ndarray    # run start positions into key (R,)
    length: np.ndarray   # (R,)
    i: np.ndarray        # lattice i, j of the run's column, k of its first / last voxel (R,)
    j: np.ndarray
    k0: np.ndarray
    k1: np.ndarray
    label: np.ndarray    # component of each run (R,)
    n: int               # number of components
    decode: tuple        # (i0, j0, k0, nj, nk, dtype) of the keys


def _keys(ind: np.ndarray, decode: tuple) -> np.ndarray:
    """Lattice indices -> keys ``((i - i0) nj + (j - j0)) nk + (k - k0)`` (int32 when they fit)."""
    i0, j0, k0, nj, nk, dt = decode
    c = ind.T
    key = (c[0] - i0).astype(dt, copy=False)
    key *= dt(nj)
    key += c[1].astype(dt, copy=False)
    key -= dt(j0)
    key *= dt(nk)
    key += c[2].astype(dt, copy=False)
    key -= dt(k0)
    return key


def _runs(indices: np.ndarray, connectivity: int) -> _Runs:
    if connectivity not in _FORWARD_COLUMNS:
        raise ValueError(f"connectivity must be 6, 18 or 26, not {connectivity!r}")
    ind = np.asarray(indices)
    if ind.dtype != np.int32:
        ind = ind.astype(np.int64)
    c = ind.T                           # column views: reductions along them are fast
    lo = [int(x.min()) for x in c]
    hi = [int(x.max()) for x in c]
    i0, j0, k0 = lo[0], lo[1] - 1, lo[2]
    nj = hi[1] - j0 + 2                 # j - j0 in [1, nj - 2]: j +- 1 never wraps to the next i
    nk = hi[2] - k0 + 3                 # k - k0 in [0, nk - 3]: columns never touch in key space
    size = (hi[0] - i0 + 2) * nj * nk
    if size >= 2 ** 62:
        raise ValueError("hull too large to label")
    dt = np.int32 if size < 2 ** 31 else np.int64
    decode = (i0, j0, k0, nj, nk, dt)
    key = _keys(ind, decode)
    key.sort()
    d = np.diff(key)
    if len(d) and not d.all():          # duplicate voxels: keep one
        key = key[np.r_[True, d != 0]]
        d = np.diff(key)
    start = np.flatnonzero(np.r_[True, d != 1])
    length = np.diff(np.r_[start, len(key)])
    first = key[start].astype(np.int64)
    last = first + length - 1
    col = first // nk
    rk0 = first - col * nk
    rk1 = rk0 + length - 1
    src, dst = [], []
    R = len(start)
    for di, dj, slack in _FORWARD_COLUMNS[connectivity]:
        # runs of column (i + di, j + dj) whose k range touches [k0 - slack, k1 + slack]: from
        # the first whose top reaches k0 - slack, while their bottom is at most k1 + slack
        # (the bounds never reach a neighbouring column: nk leaves two empty k slots)
        base = (col + di * nj + dj) * nk
        idx = np.searchsorted(last, base + rk0 - slack, "left")
        top = base + rk1 + slack
        act = np.arange(R)
        while len(act):
            ok = idx < R
            ok[ok] = first[idx[ok]] <= top[act[ok]]
            act, idx = act[ok], idx[ok]
            src.append(act)
            dst.append(idx)
            idx = idx + 1
    if src:
        src, dst = np.concatenate(src), np.concatenate(dst)
    else:
        src = dst = np.zeros(0, np.int64)
    g = sparse.csr_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(R, R))
    n, label = csgraph.connected_components(g, directed=False)
    # number the components by their first run (= lowest (i, j, k) voxel), whatever csgraph did
    first_run = np.full(n, R, np.int64)
    np.minimum.at(first_run, label, np.arange(R))
    rank = np.empty(n, np.int64)
    rank[np.argsort(first_run)] = np.arange(n)
    label = rank[label]
    ci = col // nj
    return _Runs(key, start, length, ci + i0, col - ci * nj + j0, rk0 + k0, rk1 + k0, label, int(n), decode)


def _expand_runs(runs: np.ndarray) -> np.ndarray:
    """Run-length encoded voxels (m, 4) ``(i, j, k0, length)`` -> lattice indices int32 (n, 3)."""
    ln = runs[:, 3].astype(np.int64)
    tot = int(ln.sum())
    out = np.empty((tot, 3), np.int32)
    out[:, 0] = np.repeat(runs[:, 0], ln)
    out[:, 1] = np.repeat(runs[:, 1], ln)
    within = np.arange(tot, dtype=np.int32) - np.repeat((np.cumsum(ln) - ln).astype(np.int32), ln)
    out[:, 2] = np.repeat(runs[:, 2], ln) + within
    return out


def label_voxels(indices: np.ndarray, connectivity: int = 26) -> tuple[np.ndarray, int]:
    """Component label of every voxel of a sparse set.

    Parameters
    ----------
    indices : ndarray of int, shape (N, 3)
        Unique lattice indices.
    connectivity : {6, 18, 26}

    Returns
    -------
    labels : ndarray of int64, shape (N,)
        Labels 0 .. n-1 for the voxels in the order given, numbered by ascending lowest
        ``(i, j, k)`` voxel.
    n : int
    """
    ind = np.asarray(indices)
    if len(ind) == 0:
        return np.zeros(0, np.int64), 0
    runs = _runs(ind, connectivity)
    key = _keys(ind if ind.dtype == np.int32 else ind.astype(np.int64), runs.decode)
    r = np.searchsorted(runs.start, np.searchsorted(runs.key, key), "right") - 1
    return runs.label[r], runs.n


def connected_components(hull: Hull, connectivity: int = 26, min_volume: float = 0.01, keep_ball: bool = True,
                         ball_volume: tuple = (0.003, 0.04), ball_extent: float = 0.5, ball_fill: float = 0.25,
                         max_base: float = 1.0, max_height: float | None = None,
                         frame: int = 0) -> list[Component]:
    """Connected components of a frame's hull, clutter dropped (see the module's rule).

    Parameters
    ----------
    hull : Hull
    connectivity : {6, 18, 26}
        Voxel adjacency: faces, faces and edges, faces, edges and corners.
    min_volume : float
        Volume floor, cubic metres, below which a component that is not a kept ball is
        clutter.
    keep_ball : bool
        Keep ball-like components below the floor (flagged ``ball``).
    ball_volume : (float, float)
        Volume range of a ball-like component, cubic metres.
    ball_extent : float
        Longest bounding-box edge of a ball-like component, metres.
    ball_fill : float
        Smallest fraction of its bounding box a ball-like component fills.
    max_base : float or None
        Drop (non-ball) components whose lowest point is higher, metres.
    max_height : float or None
        Drop (non-ball) components whose top is higher, metres.
    frame : int
        Frame index stored in the components.

    Returns
    -------
    list of Component
        Labelled 0 .. n-1 in ascending order of their lowest ``(i, j, k)`` voxel.

    Notes
    -----
    Cost: one sort of the voxel keys plus work linear in the number of vertical runs;
    about 40 ms of CPU for 30 players' fat hulls at 2 cm (740 000 voxels, 40 000 runs) on
    this machine. Components keep their voxels run-length encoded (:attr:`Component.runs`).
    """
    v = float(hull.voxel)
    if len(hull.indices) == 0:
        return []
    runs = _runs(hull.indices, connectivity)
    lab, n, ln = runs.label, runs.n, runs.length
    cnt = np.bincount(lab, ln, n)
    sx = np.bincount(lab, ln * runs.i, n)
    sy = np.bincount(lab, ln * runs.j, n)
    sz = np.bincount(lab, 0.5 * ln * (runs.k0 + runs.k1), n)
    order = np.argsort(lab, kind="stable")
    cuts = np.searchsorted(lab[order], np.arange(n))
    lo = np.stack([np.minimum.reduceat(a[order], cuts) for a in (runs.i, runs.j, runs.k0)], 1)
    hi = np.stack([np.maximum.reduceat(a[order], cuts) for a in (runs.i, runs.j, runs.k1)], 1) + 1
    volume = cnt * v ** 3
    extent = (hi - lo) * v
    fill = cnt / np.prod(hi - lo, axis=1)
    ball = ((volume >= ball_volume[0]) & (volume <= ball_volume[1]) & (extent.max(1) <= ball_extent)
            & (fill >= ball_fill))
    keep = volume >= min_volume
    if max_base is not None:
        keep &= lo[:, 2] * v <= max_base
    if max_height is not None:
        keep &= hi[:, 2] * v <= max_height
    if keep_ball:
        keep |= ball
    kept = np.flatnonzero(keep)
    if len(kept) == 0:
        return []
    # the kept components' runs, grouped (in key order within a component)
    sel = order[np.isin(lab[order], kept)]
    rle = np.stack([runs.i[sel], runs.j[sel], runs.k0[sel], ln[sel]], 1).astype(np.int32)
    nr = np.bincount(lab, minlength=n)[kept]
    ends = np.cumsum(nr)
    out = []
    for m, (c, e) in enumerate(zip(kept, ends)):
        centroid = (np.array([sx[c], sy[c], sz[c]]) / cnt[c] + 0.5) * v
        bbox = np.stack([lo[c], hi[c]]) * v
        out.append(Component(frame=int(frame), label=m, runs=rle[e - nr[m]:e], voxel=v, centroid=centroid,
                             volume=float(volume[c]), bbox=bbox.astype(float), height=float(hi[c, 2] * v),
                             n_voxels=int(cnt[c]), ball=bool(ball[c])))
    return out


def grow_components(components: list[Component], accept, reach: int) -> list[np.ndarray]:
    """The voxels each component grows by through the voxels ``accept`` admits, within ``reach`` steps.

    Breadth first from each component at once: in a step, the voxels 26-adjacent to the
    component or to what it grew by in the step before, and not tested for it yet, are
    tested by ``accept`` (one call for all the components' voxels of the step); those
    admitted are grown through in the next step. A voxel is reached from a component in
    at most ``reach`` steps, so it lies within ``reach`` voxels of it. A voxel two
    components reach goes to the one that reaches it in fewer steps (the lower label on a
    tie). Voxels admitted but connected to no component through admitted voxels are
    never reached, so what is grown never makes a component, and components are never
    merged: each keeps its label, and only touches another where both grew.

    Parameters
    ----------
    components : list of Component
        One frame's, on one lattice.
    accept : callable
        ``accept(indices)``, indices int32 (M, 3) lattice indices -> bool (M,): whether a
        voxel may be grown into (it must say False for the components' own voxels; it
        is never asked about a component's own voxels, but may be about another's).
    reach : int
        Most steps, voxels (0: nothing is grown).

    Returns
    -------
    list of ndarray of int32, each (n_c, 3)
        The voxels grown by, per component, in the order of ``components``; no voxel in
        two of them nor in the component it is grown from.
    """
    empty = np.zeros((0, 3), np.int32)
    if reach < 1 or not components:
        return [empty for _ in components]
    pad = int(reach) + 1        # a voxel reached in reach steps is inside the block, off its faces
    blocks = []
    for c in components:
        ind = c.indices
        lo = ind.min(0).astype(np.int64) - pad
        state = np.zeros(tuple(ind.max(0).astype(np.int64) - lo + pad + 1), np.int8)  # 0: not tested
        state[tuple((ind - lo).T)] = 1                                                   # 1: the component
        first = np.flatnonzero(_grow(state == 1, full=True) & (state == 0))
        ny, nz = state.shape[1:]
        steps = np.array([(a * ny + b) * nz + d for a in (-1, 0, 1) for b in (-1, 0, 1) for d in (-1, 0, 1)
                          if (a, b, d) != (0, 0, 0)], np.int64)
        blocks.append((lo, state.reshape(-1), state.shape, steps, first))
    grown = [[] for _ in components]
    for step in range(1, int(reach) + 1):
        tests = [np.stack(np.unravel_index(b[4], b[2]), 1) + b[0] for b in blocks]
        sizes = [len(x) for x in tests]
        if not sum(sizes):
            break
        ok = np.asarray(accept(np.concatenate(tests).astype(np.int32)), bool)
        cuts = np.cumsum(sizes)[:-1]
        for n, (b, ind, yes) in enumerate(zip(blocks, tests, np.split(ok, cuts))):
            lo, state, shape, steps, cand = b
            state[cand] = 3                          # 3: tested, refused
            took = cand[yes]
            state[took] = 2                          # 2: grown into
            grown[n].append((ind[yes], step))
            nxt = (took[:, None] + steps[None, :]).reshape(-1) if step < reach else took[:0]
            nxt = np.sort(nxt[state[nxt] == 0])
            nxt = nxt[np.r_[True, nxt[1:] != nxt[:-1]]] if len(nxt) else nxt
            blocks[n] = (lo, state, shape, steps, nxt)
    rows = [(g, n, s) for n, gs in enumerate(grown) for g, s in gs if len(g)]
    if not rows:
        return [empty for _ in components]
    ind = np.concatenate([g for g, _, _ in rows]).astype(np.int32)
    owner = np.concatenate([np.full(len(g), n) for g, n, _ in rows])
    when = np.concatenate([np.full(len(g), s) for g, _, s in rows])
    # one owner per voxel: the fewest steps, then the lowest label
    order = np.lexsort((owner, when, ind[:, 2], ind[:, 1], ind[:, 0]))
    si = ind[order]
    keep = order[np.r_[True, np.any(si[1:] != si[:-1], axis=1)]]
    return [ind[keep[owner[keep] == n]] for n in range(len(components))]


# ---------------------------------------------------------------------------------------
# Meshes


def component_mesh(component: Component, voxel: float | None = None, smooth: float = 0.0):
    """Watertight triangle mesh of a component: marching cubes on its padded dense block.

    VTK flying edges (:func:`workbench.voxels.isosurface`), the fastest marching cubes here
    (RECIPES.md: ~25 ms at 200^3, Open3D ~29 ms, scikit-image ~150 ms); a player's block
    (~50 x 50 x 100 at 2 cm) takes a few milliseconds.

    Parameters
    ----------
    component : Component
    voxel : float, optional
        Voxel edge, metres (default: the component's).
    smooth : float
        Standard deviation, in voxels, of a Gaussian blur of the occupancy before the
        level-0.5 isosurface (0: the plain voxel surface, whose volume is within a few per
        cent of the voxel volume). Smoothing rounds the staircase and keeps the surface
        closed (the block is padded by 3 sigma); thin parts may thin further.

    Returns
    -------
    trimesh.Trimesh
        World metres, outward normals. Closed; where the component holds together only
        through a corner contact (26- but not 18-connected), the mesh has one closed shell
        on each side of it.

    Notes
    -----
    About 30-40 ms for a player at 2 cm, three quarters of it in trimesh's processing of
    the result inside :func:`~workbench.voxels.isosurface` (vertex merging and the volume
    check), the rest VTK.
    """
    v = float(component.voxel if voxel is None else voxel)
    pad = 2 + int(np.ceil(3 * smooth))
    ind = component.indices
    occ, lo = lattice_block(ind, pad=pad)
    if smooth > 0:
        occ = ndimage.gaussian_filter(occ, smooth, mode="constant")
    return isosurface(0.5 - occ, origin=(lo + 0.5) * v, spacing=v, level=0.0)


# ---------------------------------------------------------------------------------------
# Test data: a conservative-hull stand-in built from the true bodies


def _ball_indices(centre, radius: float, voxel: float) -> np.ndarray:
    c = np.asarray(centre, float)
    lo = np.floor((c - radius) / voxel).astype(int)
    hi = np.ceil((c + radius) / voxel).astype(int)
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    inside = (((g + 0.5) * voxel - c) ** 2).sum(1) <= radius ** 2
    return g[inside]


def _dilate(idx: np.ndarray, r_vox: float) -> np.ndarray:
    if r_vox <= 0 or len(idx) == 0:
        return idx
    p = int(np.ceil(r_vox)) + 1
    lo = np.array([c.min() for c in idx.T]) - p
    occ = np.zeros(tuple(np.array([c.max() for c in idx.T]) - lo + p + 1), bool)
    s = idx - lo
    occ[s[:, 0], s[:, 1], s[:, 2]] = True
    # alternate face (6) and full (26) neighbourhoods: an octagonal approximation of a ball
    # of radius round(r_vox), several times faster than a distance transform
    for n in range(int(round(r_vox))):
        occ = _grow(occ, full=bool(n % 2))
    return np.argwhere(occ) + lo


def _grow(occ: np.ndarray, full: bool) -> np.ndarray:
    """One step of binary dilation by shifted ORs: 26-neighbourhood (separable) or 6."""
    out = occ.copy()
    for ax in range(3):
        src = out.copy() if full else occ
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[ax], b[ax] = slice(1, None), slice(None, -1)
        out[tuple(a)] |= src[tuple(b)]
        out[tuple(b)] |= src[tuple(a)]
    return out


def hull_from_scene(scene, t: int, voxel: float = 0.02, dilate: float = 0.04, actors=None, ball: bool = True,
                    clutter: int = 0, clutter_size: tuple = (0.02, 0.12), rng=None,
                    drop: tuple = (), above_pitch: bool = True) -> Hull:
    """A stand-in for a frame's conservative hull, from the true bodies of a synthetic scene.

    Each actor's body (:func:`~workbench.library.body.voxelize_body`) and the ball are
    voxelised on the world lattice and dilated by ``dilate`` metres (the conservative hull
    is fatter than the body); ``clutter`` small random boxes are scattered near the actors.

    Parameters
    ----------
    scene : workbench.synth.scene.Scene
    t : int
    voxel, dilate : float
        Metres.
    actors : sequence of int, optional
        Which actors (default all).
    ball : bool
        Include the ball.
    clutter : int
        Number of clutter boxes, edges drawn from ``clutter_size`` (metres), placed within
        10 m of the actors, resting on the pitch or floating up to 2 m.
    rng : numpy Generator, optional
    drop : sequence of int
        Actors left out of this frame (a missed detection).
    above_pitch : bool
        Keep only voxels above the pitch (``k >= 0``), as the carving does.

    Returns
    -------
    Hull
    """
    from workbench.library.body import voxelize_body

    rng = np.random.default_rng(rng)
    actors = range(len(scene.actors)) if actors is None else actors
    parts = []
    r = dilate / voxel
    for a in actors:
        if a in drop:
            continue
        g = voxelize_body(scene.actors[a].skeleton, scene.link_frames(t, a), voxel, pad=1)
        idx = np.argwhere(g.occupied) + np.round(g.origin / voxel).astype(np.int64)
        parts.append(_dilate(idx, r))
    if ball:
        parts.append(_ball_indices(scene.truth.ball[t], BALL_RADIUS + dilate, voxel))
    if clutter:
        root = scene.truth.root[t, list(actors)]
        for _ in range(clutter):
            c = root[rng.integers(len(root))] + [*rng.uniform(-10, 10, 2), 0.0]
            e = rng.uniform(*clutter_size, 3)
            c[2] = rng.choice([0.0, rng.uniform(0.5, 2.0)])
            lo = np.floor(np.array([c[0] - e[0] / 2, c[1] - e[1] / 2, c[2]]) / voxel).astype(int)
            n = np.maximum(np.round(e / voxel).astype(int), 1)
            parts.append(np.argwhere(np.ones(tuple(n), bool)) + lo)
    parts = [q[q[:, 2] >= 0] for q in parts] if above_pitch else parts
    parts = [q for q in parts if len(q)]
    if not parts:
        return Hull(voxel, np.zeros((0, 3), np.int32))
    return Hull(voxel, _unique_rows(np.concatenate(parts)))


def _unique_rows(idx: np.ndarray) -> np.ndarray:
    """Unique lattice indices, sorted by (i, j, k) (1-D keys: much faster than ``np.unique(axis=0)``)."""
    idx = np.asarray(idx, np.int64)
    cols = idx.T                        # reductions along column views are fast, along axis 0 not
    lo = np.array([c.min() for c in cols])
    n = np.array([c.max() for c in cols]) - lo + 1
    key = ((cols[0] - lo[0]) * n[1] + (cols[1] - lo[1])) * n[2] + (cols[2] - lo[2])
    key.sort()
    key = key[np.r_[True, np.diff(key) != 0]]
    k = key % n[2]
    c = key // n[2]
    return np.stack([c // n[1], c % n[1], k], 1) + lo
