"""Which histogram measure survives reconstruction noise? Paper section 4.3, Figures 3 and 4.

The experiment (DESIGN.md section 4, "Evaluation of measures"):

1. **L**, the library: the shape histogram of every state of the matching library
   (:data:`~workbench.library.build.DEFAULT_CLIPS` and their mirrors at 25 Hz: 356 states).
2. **S**, a clean sub-sequence of L: every state of the library clips ``walk``, ``jog`` and
   ``run`` in order (78 frames at 25 Hz), i.e. the rows of L those clips hold.
3. **N**, its noisy twin, from the same source meshes (:func:`body_mesh` of the same frames):
   every vertex moved 10 cm along its vertex normal (the expansion of shape a conservative
   visual hull causes), the displaced surface voxelised at 2 cm, and shot noise on 40 % of
   the voxels of the voxelisation (poor matting and phantom volumes); see
   :func:`noisy_occupancy`. N goes through the same histogram pipeline as a reconstruction
   (:func:`~workbench.shape.histogram.sequence_histograms`: centroid-path heading).
4. **Psi** matrices ``Psi_{A,B,C}(i, j) = A(B_i, C_j)``: ``Psi_{X,S,N}`` of every measure X
   beside the ground truth ``Psi_{E,S,S}`` for Figure 3, and ``Psi_{X,N,L}`` for the ROC.
5. **Ground truth** ``G = C(Psi_{E,S,L}, 0.2 sigma)`` with ``C(Psi, tau)(i, j) =
   Psi(i, j) <= tau`` and sigma the standard deviation of all entries of ``Psi_{E,S,L}``
   (E the Euclidean distance, equation 4).
6. **ROC**: ``F_X^kappa = C(Psi_{X,N,L}, kappa)`` for kappa from ``min Psi_{X,N,L}`` to
   ``max Psi_{X,N,L}``, true- and false-positive rates against G (Figure 4), and the area
   under each curve by the trapezoid rule.

The Mahalanobis covariance (equation 6) is that of all library histograms; the noise is
seeded (one child :class:`numpy.random.SeedSequence` per frame), so a report is a pure
function of its parameters and seed.

What it finds on the bundled library (seed 0; seeds 1 and 2 agree to 0.003): chi-square 1
0.831, KLD 0.743, chi-square 2 0.722, intersection 0.712, quadratic 0.673, Euclidean
0.535, Mahalanobis 0.507. The paper ranks KLD first; here it is second to chi-square 1.
Both are driven by the same evidence, noisy mass in bins where a library histogram is empty
(60 % of the library's bins are): :mod:`~workbench.shape.distances` adds ``eps`` = 1e-6 to
every bin before either, so an empty bin costs ``n^2 / (2 eps)`` in chi-square 1 and
``n log(n / eps) / 2`` in KLD. A chi-square 1 that skips empty bins instead (the
paper does not say how it treats them) drops to 0.661, below KLD, which then ranks first
as in the paper. Mahalanobis is near chance even against a noiseless N (the pseudo-inverse
of a 356-sample covariance of 360 bins weights directions the library hardly varies in),
and regularising the covariance does not rescue it under this noise.

Examples
--------
>>> rep = measure_evaluation()                       # doctest: +SKIP
>>> print(auc_table(rep))                            # doctest: +SKIP
>>> write_figure3(rep, "fig3.png"); write_figure4(rep, "fig4.png")  # doctest: +SKIP
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from workbench.library.body import body_mesh
from workbench.library.build import LibraryParams, ShapeLibrary, build_library
from workbench.library.clips import load_clip
from workbench.library.mocap import Clip, mirror, resample
from workbench.shape.distances import MEASURES
from workbench.shape.evaluate import classify, roc_auc, roc_curve, similarity_matrix
from workbench.shape.histogram import sequence_histograms
from workbench.voxels import VoxelGrid

__all__ = [
    "MEASURE_NAMES",
    "MEASURE_STYLES",
    "SEQUENCE_CLIPS",
    "MeasureParams",
    "MeasureReport",
    "offset_mesh",
    "offset_occupancy",
    "shot_noise",
    "noisy_occupancy",
    "sequence_volumes",
    "measure_evaluation",
    "write_figure3",
    "roc_panel",
    "write_figure4",
    "auc_table",
    "run_measures",
]

MEASURE_NAMES = {
    "intersection": ("Histogram intersection", "I"),
    "euclidean": ("Euclidean", "E"),
    "quadratic": ("Quadratic form", "Q"),
    "mahalanobis": ("Mahalanobis", "M"),
    "chi2_1": (r"$\chi^2_1$", r"\chi^2_1"),
    "chi2_2": (r"$\chi^2_2$", r"\chi^2_2"),
    "kld": ("Kullback-Leibler", "K"),
}
"""Display name and the paper's symbol (equations 3-9) of every measure."""

MEASURE_STYLES = {"intersection": ("tab:blue", "-"), "euclidean": ("tab:orange", "--"),
                  "quadratic": ("tab:green", "-."), "mahalanobis": ("tab:purple", ":"),
                  "chi2_1": ("tab:brown", "-"), "chi2_2": ("tab:pink", "--"), "kld": ("black", "-")}
"""Matplotlib colour and line style of every measure, the same in every figure."""

SEQUENCE_CLIPS = ("walk", "jog", "run")
"""The library clips whose states, in order, form S by default."""


# ---------------------------------------------------------------------------------------
# The noise model


def offset_mesh(mesh, offset_m: float):
    """The mesh with every vertex moved ``offset_m`` along its vertex normal (section 4.3).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward normals, world metres.
    offset_m : float
        Displacement, metres; positive is outward (the expansion a conservative hull causes).

    Returns
    -------
    trimesh.Trimesh
        Same faces, displaced vertices. In concave places (crotch, armpits, between limbs
        closer than ``2 offset_m``) the displaced surface folds over and crosses itself, so
        it is no longer the boundary of a solid: see :func:`offset_occupancy`.
    """
    import trimesh

    v = np.asarray(mesh.vertices, dtype=np.float64)
    if offset_m:
        v = v + offset_m * np.asarray(mesh.vertex_normals, dtype=np.float64)
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def _grid_of(bounds: np.ndarray, voxel: float) -> tuple[np.ndarray, tuple]:
    """Lattice indices ``lo`` (3,) and shape of the block covering ``bounds`` plus one voxel."""
    lo = np.floor(bounds[0] / voxel).astype(int) - 1
    hi = np.ceil(bounds[1] / voxel).astype(int) + 1
    return lo, tuple(int(n) for n in hi - lo)


def _surface_voxels(vertices: np.ndarray, faces: np.ndarray, voxel: float, lo: np.ndarray,
                    shape: tuple) -> np.ndarray:
    """Voxels that the triangles pass through, as a 6-connected barrier; bool ``shape``.

    Each triangle is sampled on a barycentric grid whose sub-triangles have edges of at
    most 0.8 voxel, so every point of it lies within ``0.8 / sqrt(3) < 0.47`` voxel of a
    sample (a triangle's points are within ``longest edge / sqrt(3)`` of a corner). A
    6-connected path of voxel centres from one side of the surface to the other crosses it
    on a segment between two face-adjacent centres; the sample within 0.47 voxel of that
    crossing lies in one of those two voxels (their side faces are 0.5 voxel from the
    segment), so no such path avoids the marked voxels. The block must hold the triangles.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)] / voxel        # (F, 3, 3) voxels
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    nsub = np.maximum(np.ceil(edge / 0.8).astype(int), 1)
    out = np.zeros(shape, dtype=bool)
    flat = out.reshape(-1)
    stride = np.array([shape[1] * shape[2], shape[2], 1])
    for n in np.unique(nsub):
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        w = np.stack([n - i[keep] - j[keep], i[keep], j[keep]], axis=1) / n      # (k, 3)
        pts = np.matmul(w, tri[nsub == n])                                         # (F_n, k, 3)
        idx = np.floor(pts).astype(np.int64) - lo
        flat[idx @ stride] = True
    return out


def offset_occupancy(mesh, voxel: float, offset_m: float = 0.10, peel: int = 2) -> VoxelGrid:
    """Voxelise ``mesh`` after moving its vertices ``offset_m`` along their normals.

    The displaced surface crosses itself where the body is concave (a 10 cm offset of a
    humanoid folds in the crotch, the armpits and wherever two limbs are closer than
    20 cm), and there ray parity (:func:`~workbench.shape.histogram.mesh_occupancy`) counts
    the doubly covered regions as outside: a quarter of the expanded volume is lost as
    holes that open to the outside. Instead the volume the displaced surface *encloses* is
    taken, as a silhouette-based reconstruction would see it:

    1. the voxels the surface passes through (a barrier no 6-connected path crosses);
    2. everything the barrier encloses (:func:`scipy.ndimage.binary_fill_holes`);
    3. then at most ``peel`` layers of barrier voxels that touch the outside and whose
       centres ray parity puts outside are given back to the outside, so the volume ends
       at the displaced surface rather than half a voxel beyond it.

    For offset 0 this is the mesh's own occupancy (centres inside); for a 10 cm offset it
    is within about 4 % of the exact dilation ``{x : d(x, body) <= 10 cm}``, smaller where
    vertex normals under-fill concave creases.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward normals, world metres.
    voxel : float
        Voxel edge, metres.
    offset_m : float
        Normal displacement of the vertices, metres (section 4.3: 0.10).
    peel : int
        Layers of the barrier that may be given back to the outside.

    Returns
    -------
    VoxelGrid
        On the world lattice (centres at ``(n + 0.5) * voxel``), over the displaced mesh's
        bounding box plus one voxel each side.
    """
    import open3d as o3d

    m = offset_mesh(mesh, offset_m)
    lo, shape = _grid_of(np.asarray(m.bounds), voxel)
    barrier = _surface_voxels(m.vertices, m.faces, voxel, lo, shape)
    outside = ~ndimage.binary_fill_holes(barrier)
    if peel > 0:
        # ray parity only where a peel can reach: barrier voxels within `peel` steps of outside
        near = barrier & ndimage.binary_dilation(outside, iterations=peel)
        idx = np.argwhere(near)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(m.vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)))
        centres = ((lo + idx + 0.5) * voxel).astype(np.float32)
        inside = scene.compute_occupancy(o3d.core.Tensor(centres)).numpy().astype(bool)
        peelable = np.zeros(shape, dtype=bool)
        peelable[tuple(idx[~inside].T)] = True               # barrier voxels, centre outside
        for _ in range(peel):
            front = peelable & ~outside & ndimage.binary_dilation(outside)
            if not front.any():
                break
            outside |= front
    return VoxelGrid(origin=lo * voxel, voxel=voxel, occupied=~outside)


def shot_noise(occupied: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Impulse ("salt and pepper") noise on ``fraction`` of the voxels of a block.

    Each voxel is hit independently with probability ``fraction``; a hit voxel takes a
    random state, occupied or empty with equal odds, whatever it was. Half the hits land
    on the body and carve holes (poor matting), half land anywhere in the block and add
    stray voxels (phantom volumes). This is the usual definition of impulse noise of
    density d (e.g. MATLAB's ``imnoise(I, 'salt & pepper', d)``), applied to a volume.

    Parameters
    ----------
    occupied : ndarray of bool, shape (nx, ny, nz)
    fraction : float
        Noise density in [0, 1] (section 4.3: 0.4).
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of bool, same shape (a new array)
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"shot-noise fraction must be in [0, 1], got {fraction}")
    u = rng.random(occupied.shape)
    out = occupied.copy()
    out[u < 0.5 * fraction] = False
    out[(u >= 0.5 * fraction) & (u < fraction)] = True
    return out


def noisy_occupancy(mesh, voxel: float, offset_m: float = 0.10, shot_fraction: float = 0.4,
                    rng: np.random.Generator | int | None = None) -> VoxelGrid:
    """A reconstruction-like voxelisation of a clean mesh (paper section 4.3).

    "Noise was added by translating all vertices along the vertex normals by 10cm and
    adding shot noise to 40% of the voxels during voxelisation": the vertices are moved
    ``offset_m`` along their normals and the enclosed volume voxelised
    (:func:`offset_occupancy`), then impulse noise hits ``shot_fraction`` of the voxels of
    the voxelisation block (:func:`shot_noise`).

    How the shot-noise step is read: "the voxels during voxelisation" are the voxels the
    voxeliser decides, the block over the expanded shape's bounding box (plus one voxel);
    "shot noise" on a fraction d of them is impulse noise of density d, each hit voxel
    forced to a random state. So ``0.2`` of the block is forced empty and ``0.2`` forced
    occupied. Both effects the paper names are there: holes in the body (poor matting)
    and disconnected stray volume around it (phantom volumes). The stray voxels outnumber
    the body's where the pose is spread: a 10 cm expanded body fills 13-31 % of its block
    (running to standing; 20 % for a walking pose), so after the noise a third to two
    thirds of the occupied voxels are body. The other readings considered were
    flipping 40 % of the block, which is the same noise at density 0.8 and leaves hardly
    any shape, and turning on a random neighbour of 40 % of the occupied voxels, which
    only roughens the surface of an already expanded body and hardly changes a 5 x 6 x 12
    histogram. Neither fits "adding shot noise to 40 % of the voxels" as well.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward normals, world metres.
    voxel : float
        Voxel edge, metres.
    offset_m : float
        Vertex displacement along the normals, metres (0.10).
    shot_fraction : float
        Impulse-noise density, the fraction of voxels hit (0.4).
    rng : numpy.random.Generator or int, optional
        Source of the noise (an int seeds one); the same generator state gives the same
        volume.

    Returns
    -------
    VoxelGrid
    """
    grid = offset_occupancy(mesh, voxel, offset_m)
    if shot_fraction > 0:
        grid.occupied = shot_noise(grid.occupied, shot_fraction, np.random.default_rng(rng))
    return grid


# ---------------------------------------------------------------------------------------
# The experiment


@dataclass(frozen=True)
class MeasureParams:
    """What a section 4.3 evaluation is made of.

    Attributes
    ----------
    library : LibraryParams
        L (default: stand, walk, jog, run and mirrors at 25 Hz, 2 cm voxels).
    sequence : tuple of str
        Library clip labels whose states, in order, are S (``"walk~m"`` for a mirror).
    offset_m : float
        Vertex displacement along the normals for N, metres.
    shot_fraction : float
        Impulse-noise density for N (see :func:`noisy_occupancy`).
    mesh_resolution : float
        Sampling of the body's distance field for the source meshes, metres.
    gt_factor : float
        The ground-truth threshold in standard deviations of ``Psi_{E,S,L}`` (0.2).
    """

    library: LibraryParams = LibraryParams()
    sequence: tuple = SEQUENCE_CLIPS
    offset_m: float = 0.10
    shot_fraction: float = 0.4
    mesh_resolution: float = 0.015
    gt_factor: float = 0.2


@dataclass
class MeasureReport:
    """The outcome of :func:`measure_evaluation`.

    Attributes
    ----------
    params : MeasureParams
    seed : int
    measures : tuple of str
        :data:`~workbench.shape.distances.MEASURES`, the paper's order.
    library : ndarray, shape (m, 360) float32
        L.
    sequence_states : ndarray of int, shape (n,)
        Rows of L that are S.
    sequence_labels : list of str, length n
        ``clip:frame`` of every frame of S.
    clean, noisy : ndarray, shape (n, 360) float32
        S (``library[sequence_states]``) and N.
    psi_ss : ndarray, shape (n, n)
        ``Psi_{E,S,S}``, the ground truth panel of Figure 3.
    psi_sl : ndarray, shape (n, m)
        ``Psi_{E,S,L}``.
    sigma, tau : float
        Standard deviation of ``Psi_{E,S,L}`` and the ground-truth threshold ``0.2 sigma``.
    truth : ndarray of bool, shape (n, m)
        ``G = C(Psi_{E,S,L}, tau)``.
    psi_sn, psi_nl : dict of str to ndarray, shapes (n, n) and (n, m)
        ``Psi_{X,S,N}`` (Figure 3) and ``Psi_{X,N,L}`` (the ROC) of every measure X.
    roc : dict of str to (fpr, tpr, kappa)
        Each ndarray of shape (K + 1,), from (0, 0) to (1, 1) (:func:`roc_curve`).
    auc : dict of str to float
        Area under each ROC curve.
    seconds : float
        Wall time of the evaluation.
    """

    params: MeasureParams
    seed: int
    measures: tuple
    library: np.ndarray
    sequence_states: np.ndarray
    sequence_labels: list
    clean: np.ndarray
    noisy: np.ndarray
    psi_ss: np.ndarray
    psi_sl: np.ndarray
    sigma: float
    tau: float
    truth: np.ndarray
    psi_sn: dict
    psi_nl: dict
    roc: dict
    auc: dict
    seconds: float = 0.0
    clip_bounds: list = field(default_factory=list)

    @property
    def best(self) -> str:
        """The measure with the largest AUC."""
        return max(self.auc, key=self.auc.get)


def _library_clip(label: str, rate_hz: float) -> Clip:
    """A library clip exactly as :func:`build_library` makes it (resampled, then mirrored)."""
    name = label.removesuffix("~m")
    c = resample(load_clip(name), rate_hz)
    return mirror(c) if label.endswith("~m") else c


def sequence_volumes(clip: Clip, voxel: float, offset_m: float, shot_fraction: float, seeds,
                     mesh_resolution: float = 0.015, frames=None) -> list[np.ndarray]:
    """Occupied voxel centres of frames of a clip through :func:`noisy_occupancy`.

    Parameters
    ----------
    clip : Clip
    voxel, offset_m, shot_fraction : float
        See :func:`noisy_occupancy`.
    seeds : sequence of numpy.random.SeedSequence, length ``clip.n_frames``
        One per frame of the clip (frame t draws from ``seeds[t]``).
    mesh_resolution : float
        :func:`body_mesh` sampling, metres.
    frames : iterable of int, optional
        Which frames (default: all, in order).

    Returns
    -------
    list of ndarray, each shape (N_t, 3)
        World metres.
    """
    fr = clip.link_frames()
    out = []
    for t in (range(clip.n_frames) if frames is None else frames):
        mesh = body_mesh(clip.skeleton, fr, t, mesh_resolution)
        rng = np.random.default_rng(seeds[t])
        out.append(noisy_occupancy(mesh, voxel, offset_m, shot_fraction, rng).points())
    return out


def _noisy_points(task) -> np.ndarray:
    """One noisy frame of N (runs in a worker): ``(label, rate_hz, t, seed, voxel, offset_m,
    shot_fraction, mesh_resolution)`` -> voxel centres."""
    label, rate, t, seed, voxel, offset, shot, res = task
    clip = _library_clip(label, rate)
    return sequence_volumes(clip, voxel, offset, shot, {t: seed}, res, frames=[t])[0]


def measure_evaluation(params: MeasureParams = MeasureParams(), seed: int = 0,
                       library: ShapeLibrary | None = None, progress=None, executor=None) -> MeasureReport:
    """Run the evaluation of paper section 4.3 (Figures 3 and 4).

    Parameters
    ----------
    params : MeasureParams
    seed : int
        Seeds the shot noise; frame k of N draws from child k of ``SeedSequence(seed)``.
    library : ShapeLibrary, optional
        A built library for ``params.library`` (built, or loaded from its cache, if not
        given).
    progress : callable, optional
        ``progress(done, total, label)`` after each clip of S.
    executor : workbench.executor.Executor, optional
        Maps the noisy frames (each a mesh, an offset surface and a voxelisation, about
        0.6 s); default serial.

    Returns
    -------
    MeasureReport
    """
    t0 = time.perf_counter()
    lp = params.library
    lib = library if library is not None else build_library(lp)
    L = lib.histograms
    states, labels, bounds = [], [], []
    for label in params.sequence:
        sl = lib.clip_states(label)
        bounds.append((label, len(states), len(states) + sl.stop - sl.start))
        states.extend(range(sl.start, sl.stop))
        labels.extend(lib.state_label(s) for s in range(sl.start, sl.stop))
    states = np.asarray(states, dtype=np.int64)
    S = L[states]

    from workbench.executor import SerialExecutor

    children = np.random.SeedSequence(seed).spawn(len(states))
    tasks = []
    for label, a, b in bounds:
        clip = _library_clip(label, lp.rate_hz)
        if clip.n_frames != b - a:
            raise RuntimeError(f"clip {label!r} has {clip.n_frames} frames, the library {b - a}")
        tasks += [(label, lp.rate_hz, t, children[a + t], lp.voxel, params.offset_m, params.shot_fraction,
                   params.mesh_resolution) for t in range(b - a)]
    ex = executor or SerialExecutor()
    all_pts = list(ex.map(_noisy_points, tasks, desc="noisy frames", unit="frame", progress=False))
    noisy = []
    for k, (label, a, b) in enumerate(bounds):
        clip = _library_clip(label, lp.rate_hz)
        pts = all_pts[a:b]
        facing = clip.link_frames().rotations[:, 0, :, 0]   # the root's forward, as build.py
        disp = clip.cycle_displacement if clip.loop == "wrap" else None
        H, _, _ = sequence_histograms(pts, lp.rate_hz, lp.window_s, lp.min_speed, fallback=facing,
                                      cycle_displacement=disp, bins=lp.bins)
        noisy.append(H)
        if progress:
            progress(k + 1, len(bounds), label)
    N = np.concatenate(noisy).astype(np.float32)

    psi_ss = similarity_matrix("euclidean", S, S)
    psi_sl = similarity_matrix("euclidean", S, L)
    sigma = float(np.std(psi_sl.astype(np.float64)))
    tau = params.gt_factor * sigma
    G = classify(psi_sl, tau)
    psi_sn, psi_nl, roc, auc = {}, {}, {}, {}
    for X in MEASURES:
        psi_sn[X] = similarity_matrix(X, S, N, library=L)
        psi_nl[X] = similarity_matrix(X, N, L, library=L)
        roc[X] = roc_curve(psi_nl[X], G)
        auc[X] = roc_auc(roc[X][0], roc[X][1])
    return MeasureReport(params=params, seed=seed, measures=MEASURES, library=L, sequence_states=states,
                         sequence_labels=labels, clean=S, noisy=N, psi_ss=psi_ss, psi_sl=psi_sl,
                         sigma=sigma, tau=tau, truth=G, psi_sn=psi_sn, psi_nl=psi_nl, roc=roc, auc=auc,
                         seconds=time.perf_counter() - t0, clip_bounds=bounds)


# ---------------------------------------------------------------------------------------
# Figures and the table


def _symbol(X: str) -> str:
    return MEASURE_NAMES[X][1]


def _matrix_panel(fig, ax, M: np.ndarray, title: str, bounds, xlabel: str, ylabel: str):
    im = ax.imshow(M, cmap="gray", origin="upper", interpolation="nearest",
                   vmin=float(np.min(M)), vmax=float(np.percentile(M, 99)))
    from matplotlib.ticker import FuncFormatter

    big = float(np.max(np.abs(M))) >= 100
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03,
                      format=FuncFormatter(lambda v, _: f"{v:.0f}" if big else f"{v:.3g}"))
    cb.ax.tick_params(labelsize=6)
    ticks = [0.5 * (a + b) - 0.5 for _, a, b in bounds]
    names = [lab for lab, _, _ in bounds]
    for _, a, _b in bounds[1:]:
        ax.axhline(a - 0.5, color="tab:red", lw=0.6, alpha=0.7)
        ax.axvline(a - 0.5, color="tab:red", lw=0.6, alpha=0.7)
    ax.set_xticks(ticks, names, fontsize=7)
    ax.set_yticks(ticks, names, fontsize=7, rotation=90, va="center")
    ax.tick_params(length=0)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel, fontsize=7)
    ax.set_ylabel(ylabel, fontsize=7)


def write_figure3(report: MeasureReport, path) -> Path:
    """Figure 3: ``Psi_{E,S,S}`` (ground truth) beside ``Psi_{X,S,N}`` of each measure.

    One PNG, 2 x 4 panels: the ground truth first, then the seven measures in the paper's
    order. Rows are frames of the clean S, columns frames of the noisy N (for the ground
    truth, S again); dark is alike. Each panel has its own grey scale, from its minimum to
    its 99th percentile (chi-square 1 has a long tail), with a colour bar; red lines part
    the clips of S. A measure that survives the noise keeps the dark main diagonal and the
    ground truth's pattern.

    Parameters
    ----------
    report : MeasureReport
    path : path-like
        PNG to write (folders are made).

    Returns
    -------
    Path
    """
    from workbench.plots import figure, save_figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = figure(figsize=(13.0, 7.0), dpi=120)
    axes = fig.subplots(2, 4)
    b = report.clip_bounds
    _matrix_panel(fig, axes[0, 0], report.psi_ss, "Ground truth  $\\Psi_{E,S,S}$", b, "S frame", "S frame")
    for ax, X in zip(axes.ravel()[1:], report.measures):
        name, sym = MEASURE_NAMES[X]
        _matrix_panel(fig, ax, report.psi_sn[X], f"{name}  $\\Psi_{{{sym},S,N}}$", b, "N frame", "S frame")
    p = report.params
    fig.suptitle(f"Similarity matrices, clean S against noisy N ({len(report.clean)} frames; N: vertices "
                 f"{100 * p.offset_m:g} cm along normals, shot noise on {100 * p.shot_fraction:g} % of voxels, "
                 f"seed {report.seed})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    save_figure(fig, path)
    return path


def roc_panel(ax, roc: dict, auc: dict, title: str, fontsize: float = 9) -> None:
    """Draw ROC curves, best AUC first, on one matplotlib axes (Figure 4's panel).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    roc : dict
        Measure name -> ``(fpr, tpr, thresholds)``, 1-D arrays of equal length (rates in [0, 1]).
    auc : dict
        Measure name -> area under that curve, for the legend and the order.
    title : str
    fontsize : float
        The title's size; the legend's is one point less.
    """
    for X in sorted(roc, key=lambda x: -auc[x]):
        fpr, tpr = roc[X][0], roc[X][1]
        colour, ls = MEASURE_STYLES.get(X, (None, "-"))
        ax.plot(fpr, tpr, ls, color=colour, lw=2.0 if X == "kld" else 1.4,
                label=f"{MEASURE_NAMES[X][0]}  (AUC {auc[X]:.3f})")
    ax.plot([0, 1], [0, 1], color="0.6", ls="--", lw=0.8, label="chance")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_title(title, fontsize=fontsize)
    ax.legend(loc="lower right", fontsize=fontsize - 1, framealpha=0.9)


def write_figure4(report: MeasureReport, path) -> Path:
    """Figure 4: ROC curves of the seven measures, ``Psi_{X,N,L}`` against G.

    True-positive rate against false-positive rate as kappa sweeps ``Psi_{X,N,L}``, the
    chance diagonal dashed, the legend giving each measure's AUC (best first).

    Parameters
    ----------
    report : MeasureReport
    path : path-like

    Returns
    -------
    Path
    """
    from workbench.plots import figure, save_figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = figure(figsize=(6.0, 6.0), dpi=120)
    n, m = report.truth.shape
    roc_panel(fig.add_subplot(111), report.roc, report.auc,
              f"ROC, noisy N against library L ({n} x {m} pairs, {int(report.truth.sum())} true matches)")
    fig.tight_layout()
    save_figure(fig, path)
    return path


def auc_table(report) -> str:
    """The area under each ROC curve as a text table, in the paper's order, best marked.

    Parameters
    ----------
    report : MeasureReport or dict
        A report, or the dict of :func:`run_measures` (its ``"auc"``).

    Returns
    -------
    str
    """
    auc = report["auc"] if isinstance(report, dict) else report.auc
    best = max(auc, key=auc.get)
    lines = [f"{'measure':<14}{'AUC':>7}", "-" * 21]
    for X, a in auc.items():
        lines.append(f"{X:<14}{a:7.3f}" + ("  best" if X == best else ""))
    return "\n".join(lines)


def run_measures(out_dir=None, params: MeasureParams = MeasureParams(), seed: int = 0,
                 progress=None, executor=None) -> dict:
    """The section 4.3 evaluation on the bundled library, for ``workbench measures``.

    Parameters
    ----------
    out_dir : path-like, optional
        When given, ``figure3_psi.png`` and ``figure4_roc.png`` are written there.
    params : MeasureParams
    seed : int
    progress : callable, optional
        See :func:`measure_evaluation`.

    Returns
    -------
    dict
        JSON-ready: ``auc`` (measure -> area, the paper's order), ``best``, ``library_states``
        (m), ``sequence_frames`` (n), ``sequence`` (clips of S), ``truth_matches`` (true
        entries of G), ``sigma`` and ``tau`` (of ``Psi_{E,S,L}``), ``noise`` (offset_m,
        shot_fraction, seed), ``seconds``, and ``figure3`` / ``figure4`` (paths) with
        ``out_dir``. Print :func:`auc_table` of it for people.
    """
    rep = measure_evaluation(params, seed=seed, progress=progress, executor=executor)
    out = {
        "auc": {X: round(float(rep.auc[X]), 4) for X in rep.measures},
        "best": rep.best,
        "library_states": int(len(rep.library)),
        "sequence_frames": int(len(rep.clean)),
        "sequence": list(params.sequence),
        "truth_matches": int(rep.truth.sum()),
        "sigma": round(rep.sigma, 6),
        "tau": round(rep.tau, 6),
        "noise": {"offset_m": params.offset_m, "shot_fraction": params.shot_fraction, "seed": seed},
        "library": asdict(params.library),
        "seconds": round(rep.seconds, 2),
    }
    if out_dir is not None:
        out_dir = Path(out_dir)
        out["figure3"] = str(write_figure3(rep, out_dir / "figure3_psi.png"))
        out["figure4"] = str(write_figure4(rep, out_dir / "figure4_roc.png"))
    return out
