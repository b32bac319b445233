"""The Markov model over library frames of paper section 5.2 (equations 11-13).

**States.** Every frame of every library clip, mirrored copies included, is a state: the
states of a :class:`workbench.library.build.ShapeLibrary`, in its order (clip ``c`` owns
``clip_start[c]:clip_start[c + 1]``).

**Transitions (equation 11).**

    T(i, j) = eta(i, j) rho(i, j) + alpha (1 - eta(i, j)) s(i, j),    rows normalised

- ``eta(i, j) = 1`` when i and j belong to the same clip (a mirror is another clip).
- ``rho`` is banded: ``rho(i, i) = rho_repeat``, ``rho(i, i+1) = rho_next``,
  ``rho(i, i+2) = rho_skip``, 0 otherwise; defaults ``(0.25, 0.5, 0.25)`` (the paper gives
  no numbers: a speed prior with mean one library frame per frame, maximal at ``i + 1``). A
  cyclic ('wrap') clip wraps: its last state is followed by its first. A 'none' clip has no
  successor after its end: the last state can only repeat (hold the final pose) or leave by
  the cross term, the one before it only repeat or step; those rows are normalised over
  what is left, so holding the last pose gets the band's mass. Clips of 1 or 2 states
  merge coinciding targets (their probabilities add).
- The cross term (the paper writes the distance K; we use a similarity, DESIGN.md):
  ``s(i, j) = exp(-K(L_i, L_j) / sigma)`` with sigma the median symmetric KLD over all
  library pairs, ``alpha = 0.1``. Only the ``top_k`` (default 20) most similar states of
  *other* clips are kept per row (the rest are set to 0), at most ``per_clip`` (default 3)
  from any one clip. The cap matters in libraries with near-duplicate clips (the same
  motion at several rates or speeds, mirrors of symmetric gaits): plain top-20 then fills
  a walk state's list with walk variants, no jog state is one jump away, and the path
  wanders through unrelated clips to get there (the S = 5000 bench library: 8 clip
  switches where the dense model makes 2; with the cap 4, and half the log-prob loss).
- Normalisation (``normalise``): ``'kept'`` (default) divides each row by the sum of what
  is kept, ``sum rho + alpha sum_{top-k} s(i, j)``, so stored rows sum to 1. ``'full'``
  divides by the *untruncated* sum over every state of other clips, so each kept entry
  equals the dense model's entry and the top-k model is the dense one with its smallest
  cross entries zeroed (their mass per row is ``dropped_mass``). Why 'kept': under 'full'
  the normaliser grows with the library (median 15 for the 356 states of stand, walk,
  jog, run and mirrors; 196 at 5000 states), the chance of the next frame falls to 3 %
  (0.3 %), and ``log Z_i``, a per-frame penalty for being in state i, spreads by up to
  1.1 nats between states with many and few look-alikes in the library (0.7 nats from the
  5th to the 95th percentile), a prior that has nothing to do with the data; under 'kept'
  ``Z_i <= sum rho + alpha k`` (3 for k = 20; spread at most 0.2 nats at 356 states, 0.4
  at 5000). On
  time-warped noisy walk / jog / run tracks (25 Hz, 0.85-1.15x) 'kept' with k = 20 was
  also the most often in phase (99.4-99.9 % of frames within one frame of the truth,
  against 98.2-99.8 % for 'full' and for the dense model). The top-k loss against the dense
  model is given in :mod:`workbench.matching.viterbi`.

**Emissions (equations 12-13).**

    e(t, j) = b(t, j) exp(-K(D_t, L_j) / tau),    rows normalised over j

with ``b = boost`` (1.2) when frame t is within ``hit_window`` (1) frame of a detector hit
and state j within ``state_window`` (1) frame, in its own clip, of a library scissor state
of the same side; else 1. The paper's ``E = -b K`` (garbled) is read as DESIGN.md does.

``tau`` (nats) sets how sharply the shape decides against the dynamics. Default
``'auto'``: the median over frames of the best match's KLD, ``median_t min_j K(D_t, L_j)``,
floored at :data:`TAU_FLOOR` = 0.05 nats. It is the data's own fit residual: a clean track
(residual ~0.04) gets a sharp emission (one frame of walking phase, about 0.16 nats of KLD,
is then ~3 nats of log-likelihood, more than a repeat or skip costs, ``log 2``); a noisy
CVH track (residual ~0.5-1.5) a flat one, so the dynamics and the key-pose boost weigh
more, the behaviour the paper describes. ``tau = 1`` is the paper's literal ``E = -K``.

Everything is kept in natural-log space (nats).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.shape.distances import EPS, KLDIndex, kld_matrix

__all__ = [
    "ALPHA", "RHO", "TOP_K", "PER_CLIP", "BOOST", "TAU_FLOOR",
    "MarkovModel",
    "Pull",
    "build_markov_model",
    "markov_model_from_kld",
    "dense_log_transitions",
    "library_kld",
    "auto_tau",
    "near_scissor_states",
    "scissor_boost_mask",
    "log_emission",
    "uniform_log_start",
]

ALPHA = 0.1
"""Weight of the cross-clip term of equation 11 (the paper's value)."""
RHO = (0.25, 0.5, 0.25)
"""rho for repeat (j = i), next (j = i + 1), skip (j = i + 2)."""
TOP_K = 20
"""Cross-clip neighbours kept per state."""
PER_CLIP = 3
"""At most this many of the kept neighbours from any one clip."""
BOOST = 1.2
"""b of equation 13 (the paper's value)."""
TAU_FLOOR = 0.05
"""Lower bound of the automatic emission temperature, nats."""

REPEAT, NEXT, SKIP = 0, 1, 2


@dataclass
class MarkovModel:
    """Equation 11's transition matrix in its banded + sparse-cross form.

    Attributes
    ----------
    log_band : ndarray, shape (S, 3) float64
        ``log T(i, band_target[i, m])`` for m = repeat, next, skip; -inf where absent.
    band_target : ndarray, shape (S, 3) int64
        Targets ``i``, ``succ(i)``, ``succ(succ(i))`` within the clip (wrapping for cyclic
        clips); -1 where absent (past the end of a 'none' clip, or merged into another slot
        in clips of 1-2 states).
    cross_index : ndarray, shape (S, k) int64
        The kept cross-clip targets of each state, most similar first; -1 padding.
    cross_log : ndarray, shape (S, k) float64
        ``log T(i, cross_index[i, n])``; -inf padding.
    clip_start : ndarray of int, shape (C + 1,)
    clip_wrap : ndarray of bool, shape (C,)
    state_clip : ndarray of int, shape (S,)
    state_side : ndarray of int8, shape (S,)
        0 none, 1 left, 2 right scissor (library labels), for the boost of equation 13.
    dropped_mass : ndarray, shape (S,) float64
        Transition probability of each row not stored (cross entries beyond top-k under
        ``normalise='full'``; 0 under ``'kept'``).
    params : dict
        alpha, rho, sigma (nats), top_k, normalise.
    """

    log_band: np.ndarray
    band_target: np.ndarray
    cross_index: np.ndarray
    cross_log: np.ndarray
    clip_start: np.ndarray
    clip_wrap: np.ndarray
    state_clip: np.ndarray
    state_side: np.ndarray
    dropped_mass: np.ndarray
    params: dict = field(default_factory=dict)
    _pull: object = field(default=None, repr=False, compare=False)

    @property
    def n_states(self) -> int:
        return len(self.log_band)

    @property
    def top_k(self) -> int:
        return self.cross_index.shape[1]

    @property
    def n_cross_edges(self) -> int:
        return int(np.count_nonzero(self.cross_index >= 0))

    def log_transition(self, i, j) -> np.ndarray:
        """``log T(i, j)`` for arrays of state pairs (broadcast), -inf where not a transition."""
        i, j = np.broadcast_arrays(np.asarray(i, np.int64), np.asarray(j, np.int64))
        out = np.full(i.shape, -np.inf)
        bt, bl = self.band_target[i], self.log_band[i]
        for m in range(3):
            hit = bt[..., m] == j
            out = np.where(hit, bl[..., m], out)
        if self.top_k:
            ct, cl = self.cross_index[i], self.cross_log[i]
            hit = ct == j[..., None]
            v = np.where(hit, cl, -np.inf).max(-1)
            out = np.where(hit.any(-1), v, out)
        return out

    def pull(self):
        """The transitions indexed by destination, as the Viterbi step needs them (cached).

        Returns
        -------
        Pull
            See :class:`Pull`.
        """
        if self._pull is None:
            self._pull = _build_pull(self)
        return self._pull


@dataclass
class Pull:
    """Equation 11's transitions by destination state (what a max-plus step gathers).

    Source index ``S`` is a dummy whose score is -inf (padding).

    Attributes
    ----------
    band_src : ndarray of int64, shape (3, S)
        For destination j: j itself (repeat), the state whose next is j, the state whose
        skip is j; ``S`` where absent.
    band_log : ndarray, shape (3, S)
        Their log-probabilities; -inf where absent.
    buckets : list of (src (w, n) int64, log (w, n) float64, dst (n,) int64)
        The cross edges of destinations grouped by in-degree (padded to the group's largest
        ``w``, groups chosen by :func:`_bucket_bounds`): column c holds the in-edges of
        ``dst[c]``, sources ascending, then padding.
    in_src, in_log : ndarray, shape (S, d_max)
        Every destination's cross in-edges, sources ascending, padded with ``S`` / -inf
        (for the back-pointers of the few destinations a cross edge wins).
    n_edges : int
    """

    band_src: np.ndarray
    band_log: np.ndarray
    buckets: list
    in_src: np.ndarray
    in_log: np.ndarray
    n_edges: int


def _build_pull(model: MarkovModel) -> Pull:
    S = model.n_states
    band_src = np.full((3, S), S, dtype=np.int64)
    band_log = np.full((3, S), -np.inf)
    for m in range(3):
        t = model.band_target[:, m]
        ok = t >= 0
        src = np.nonzero(ok)[0]
        if len(np.unique(t[ok])) != len(src):
            raise ValueError(f"band slot {m} maps two states to one target")
        band_src[m, t[ok]] = src
        band_log[m, t[ok]] = model.log_band[src, m]
    ok = model.cross_index >= 0
    src = np.nonzero(ok)[0]
    dst = model.cross_index[ok]
    w = model.cross_log[ok]
    order = np.lexsort((src, dst))
    src, dst, w = src[order], dst[order], w[order]
    deg = np.bincount(dst, minlength=S)
    first = np.r_[0, np.cumsum(deg)[:-1]]
    rank = np.arange(len(dst)) - first[dst]  # position of each edge among its destination's
    d_max = int(deg.max()) if len(dst) else 0
    in_src = np.full((S, d_max), S, dtype=np.int64)
    in_log = np.full((S, d_max), -np.inf)
    in_src[dst, rank] = src
    in_log[dst, rank] = w
    buckets = []
    for lo, hi in _bucket_bounds(deg):
        cols = np.nonzero((deg > lo) & (deg <= hi))[0]
        buckets.append((np.ascontiguousarray(in_src[cols, :hi].T), np.ascontiguousarray(in_log[cols, :hi].T),
                        cols.astype(np.int64)))
    return Pull(band_src=band_src, band_log=band_log, buckets=buckets, in_src=in_src, in_log=in_log,
                n_edges=int(len(dst)))


def _bucket_bounds(deg: np.ndarray, overhead: int = 2000) -> list[tuple[int, int]]:
    """Group in-degrees into ranges ``(lo, hi]`` padded to ``hi``: fewest gathered slots.

    A dynamic programme over the distinct in-degrees minimises the padded slot count plus
    ``overhead`` slots per bucket (the fixed cost of one more round of numpy calls).
    """
    d, c = np.unique(deg[deg > 0], return_counts=True)
    if len(d) == 0:
        return []
    n = len(d)
    cum = np.r_[0, np.cumsum(c)]
    cost = np.full(n + 1, np.inf)
    cost[0] = 0.0
    arg = np.zeros(n + 1, dtype=np.int64)
    for i in range(1, n + 1):  # bucket of distinct degrees j..i-1, padded to d[i-1]
        j = np.arange(i)
        v = cost[j] + d[i - 1] * (cum[i] - cum[j]) + overhead
        arg[i] = int(np.argmin(v))
        cost[i] = v[arg[i]]
    out, i = [], n
    while i > 0:
        j = arg[i]
        out.append((int(d[j - 1]) if j > 0 else 0, int(d[i - 1])))
        i = j
    return out[::-1]


def _cap_per_clip(Kb: np.ndarray, clip_start: np.ndarray, cap: int) -> np.ndarray:
    """Kb with all but the ``cap`` smallest entries of every clip's columns set to +inf."""
    if cap < 1:
        raise ValueError("per_clip must be at least 1")
    out = np.full_like(Kb, np.inf)
    rows = np.arange(len(Kb))[:, None]
    for c in range(len(clip_start) - 1):
        a, b = int(clip_start[c]), int(clip_start[c + 1])
        if b - a <= cap:
            out[:, a:b] = Kb[:, a:b]
        else:
            part = a + np.argpartition(Kb[:, a:b], cap - 1, axis=1)[:, :cap]
            out[rows, part] = Kb[rows, part]
    return out


def _band_targets(clip_start: np.ndarray, clip_wrap) -> np.ndarray:
    """(S, 3) targets i, succ(i), succ2(i) per state; -1 where absent or merged."""
    S = int(clip_start[-1])
    tgt = np.full((S, 3), -1, dtype=np.int64)
    for c in range(len(clip_start) - 1):
        a, b = int(clip_start[c]), int(clip_start[c + 1])
        n = b - a
        idx = np.arange(a, b)
        tgt[a:b, REPEAT] = idx
        if clip_wrap[c]:
            for m, step in ((NEXT, 1), (SKIP, 2)):
                tgt[a:b, m] = a + (np.arange(n) + step) % n
        else:
            tgt[idx[:-1], NEXT] = idx[1:]
            tgt[idx[:-2], SKIP] = idx[2:]
    return tgt


def markov_model_from_kld(K_library, clip_start, clip_loop, state_side=None, alpha: float = ALPHA,
                          rho=RHO, top_k: int | None = TOP_K, per_clip: int | None = PER_CLIP,
                          sigma: float | None = None, normalise: str = "kept", block: int = 1024) -> MarkovModel:
    """Equation 11 from a library's KLD matrix and clip layout.

    Parameters
    ----------
    K_library : array_like, shape (S, S)
        Symmetric KLD between library states, nats.
    clip_start : array_like of int, shape (C + 1,)
    clip_loop : sequence of str, length C
        'wrap' or 'none' per clip.
    state_side : array_like of int, shape (S,), optional
        Scissor labels (0 / 1 left / 2 right).
    alpha : float
        Cross-clip weight (0.1).
    rho : (float, float, float)
        Repeat, next, skip weights.
    top_k : int or None
        Cross neighbours kept per state; None keeps every state of other clips (dense).
    per_clip : int or None
        At most this many of them from any one clip (3), so that every state can jump to
        several clips; None: no cap (plain top-k). Ignored when ``top_k`` is None.
    sigma : float, optional
        Similarity scale, nats; default the median KLD over all pairs i < j.
    normalise : {'full', 'kept'}
        Divide rows by the untruncated row sum or by the sum of what is kept.
    block : int
        Rows processed at a time (memory).

    Returns
    -------
    MarkovModel
    """
    K = np.asarray(K_library)
    S = K.shape[0]
    clip_start = np.asarray(clip_start, dtype=np.int64)
    if K.shape != (S, S) or clip_start[0] != 0 or clip_start[-1] != S:
        raise ValueError(f"K_library {K.shape} does not match clip_start ending at {clip_start[-1]}")
    if normalise not in ("full", "kept"):
        raise ValueError("normalise is 'full' or 'kept'")
    rho = np.asarray(rho, dtype=np.float64)
    if rho.shape != (3,) or np.any(rho < 0) or rho.sum() <= 0:
        raise ValueError("rho is three non-negative weights (repeat, next, skip)")
    C = len(clip_start) - 1
    wrap = np.array([str(x) == "wrap" for x in clip_loop], dtype=bool)
    if len(wrap) != C:
        raise ValueError("clip_loop needs one entry per clip")
    state_clip = np.repeat(np.arange(C), np.diff(clip_start))
    side = np.zeros(S, np.int8) if state_side is None else np.asarray(state_side, np.int8)
    if sigma is None:
        iu = np.triu_indices(S, 1)
        sigma = float(np.median(K[iu])) if len(iu[0]) else 1.0
    sigma = float(sigma)
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")

    # banded part: rho per slot, merged where targets coincide (clips of 1-2 states)
    tgt = _band_targets(clip_start, wrap)
    band = np.where(tgt >= 0, rho[None, :], 0.0)
    for c in range(C):
        a, b = int(clip_start[c]), int(clip_start[c + 1])
        n = b - a
        if wrap[c] and n == 1:
            band[a:b] = [rho.sum(), 0.0, 0.0]
            tgt[a:b, 1:] = -1
        elif wrap[c] and n == 2:
            band[a:b, REPEAT] += band[a:b, SKIP]
            band[a:b, SKIP] = 0.0
            tgt[a:b, SKIP] = -1

    # cross part: top-k most similar states of other clips
    n_other = S - np.diff(clip_start)[state_clip]
    k = int(n_other.max()) if S else 0
    if top_k is not None:
        k = min(int(top_k), k)
    cross_index = np.full((S, k), -1, dtype=np.int64)
    cross_s = np.zeros((S, k))
    full_sum = np.zeros(S)
    for r0 in range(0, S, block):
        r1 = min(S, r0 + block)
        Kb = np.array(K[r0:r1], dtype=np.float64)
        same = state_clip[r0:r1, None] == state_clip[None, :]
        Kb[same] = np.inf
        sb = np.exp(-Kb / sigma)  # exp(-inf) = 0 for the same clip
        full_sum[r0:r1] = sb.sum(1)
        if k and top_k is not None and per_clip is not None:
            Kb = _cap_per_clip(Kb, clip_start, int(per_clip))
        if k:
            if k < S:
                part = np.argpartition(Kb, k - 1, axis=1)[:, :k]
            else:
                part = np.broadcast_to(np.arange(S), (r1 - r0, S)).copy()
            kv = np.take_along_axis(Kb, part, 1)
            order = np.lexsort((part, kv), axis=1)  # most similar first, ties by index
            part = np.take_along_axis(part, order, 1)
            kv = np.take_along_axis(kv, order, 1)
            valid = np.isfinite(kv)
            cross_index[r0:r1] = np.where(valid, part, -1)
            cross_s[r0:r1] = np.where(valid, np.exp(-kv / sigma), 0.0)
    kept_sum = cross_s.sum(1)
    band_sum = band.sum(1)
    Z = band_sum + alpha * (full_sum if normalise == "full" else kept_sum)
    with np.errstate(divide="ignore"):
        log_band = np.log(band) - np.log(Z)[:, None]
        cross_log = np.where(cross_index >= 0, np.log(alpha * cross_s) - np.log(Z)[:, None], -np.inf)
    log_band[tgt < 0] = -np.inf
    dropped = alpha * (full_sum - kept_sum) / Z if normalise == "full" else np.zeros(S)
    return MarkovModel(log_band=log_band, band_target=tgt, cross_index=cross_index, cross_log=cross_log,
                       clip_start=clip_start, clip_wrap=wrap, state_clip=state_clip, state_side=side,
                       dropped_mass=np.maximum(dropped, 0.0),
                       params={"alpha": float(alpha), "rho": tuple(float(x) for x in rho), "sigma": sigma,
                               "top_k": top_k, "per_clip": per_clip if top_k is not None else None,
                               "normalise": normalise})


def build_markov_model(library, alpha: float = ALPHA, rho=RHO, top_k: int | None = TOP_K,
                       per_clip: int | None = PER_CLIP, sigma: float | None = None, normalise: str = "kept",
                       K_library=None) -> MarkovModel:
    """Equation 11 for a :class:`~workbench.library.build.ShapeLibrary`.

    Parameters
    ----------
    library : ShapeLibrary
        States, clip layout (``clip_start``, ``clip_loop``) and scissor labels.
    alpha, rho, top_k, per_clip, sigma, normalise
        See :func:`markov_model_from_kld`.
    K_library : array_like, shape (S, S), optional
        The library's symmetric KLD matrix if already computed (else computed here, float32
        fused GEMM: about 4e-6 relative error, immaterial for a model parameter).

    Returns
    -------
    MarkovModel

    Examples
    --------
    >>> model = build_markov_model(lib)                   # lib: build_library(...)
    >>> model.log_band.shape, model.cross_index.shape
    ((356, 3), (356, 20))
    """
    if K_library is None:
        K_library = kld_matrix(library.histograms, library.histograms)
    return markov_model_from_kld(K_library, library.clip_start, library.clip_loop, library.state_side,
                                 alpha=alpha, rho=rho, top_k=top_k, per_clip=per_clip, sigma=sigma,
                                 normalise=normalise)


def dense_log_transitions(model: MarkovModel) -> np.ndarray:
    """The model's transition matrix as a dense array, for references and small S only.

    Returns
    -------
    ndarray, shape (S, S) float64
        ``log T(i, j)``, -inf where T is 0. Exactly the stored log-values (no
        re-normalisation), so a dense Viterbi on it is comparable bit for bit.
    """
    S = model.n_states
    L = np.full((S, S), -np.inf)
    rows = np.arange(S)
    for m in range(3):
        ok = model.band_target[:, m] >= 0
        L[rows[ok], model.band_target[ok, m]] = model.log_band[ok, m]
    ok = model.cross_index >= 0
    r = np.nonzero(ok)[0]
    L[r, model.cross_index[ok]] = model.cross_log[ok]
    return L


def uniform_log_start(n_states: int) -> np.ndarray:
    """The default start distribution: uniform over all states, ``-log S`` each, shape (S,)."""
    return np.full(n_states, -np.log(n_states))


# ---------------------------------------------------------------------------------------
# Emissions (equations 12-13)


def library_kld(H, library, eps: float = EPS, dtype=np.float64) -> np.ndarray:
    """Symmetric KLD from every track frame to every library state.

    Parameters
    ----------
    H : array_like, shape (T, n_bins)
        Track histograms.
    library : ShapeLibrary, KLDIndex or array (S, n_bins)
    dtype : numpy dtype
        float64 by default (about 25 ms for 300 x 5000, RECIPES.md).

    Returns
    -------
    ndarray, shape (T, S), nats
    """
    if isinstance(library, KLDIndex):
        return library.query(H, eps)
    B = library.histograms if hasattr(library, "histograms") else library
    return kld_matrix(H, B, eps=eps, dtype=dtype)


def auto_tau(K_data, floor: float = TAU_FLOOR) -> float:
    """The automatic emission temperature: ``max(floor, median_t min_j K(D_t, L_j))``, nats."""
    K = np.asarray(K_data)
    if K.size == 0:
        return float(floor)
    return float(max(floor, np.median(K.min(axis=1))))


def _predecessor(model: MarkovModel) -> np.ndarray:
    """(S,) the state whose next is j, or -1."""
    pred = np.full(model.n_states, -1, dtype=np.int64)
    t = model.band_target[:, NEXT]
    ok = t >= 0
    pred[t[ok]] = np.nonzero(ok)[0]
    return pred


def near_scissor_states(model: MarkovModel, side: int, window: int = 1) -> np.ndarray:
    """States within ``window`` frames (same clip, wrapping) of a scissor state of ``side``.

    Returns
    -------
    ndarray of bool, shape (S,)
    """
    near = np.asarray(model.state_side) == side
    succ = model.band_target[:, NEXT]
    pred = _predecessor(model)
    for _ in range(int(window)):
        grow = near.copy()
        ok = succ >= 0
        grow[ok] |= near[succ[ok]]
        ok = pred >= 0
        grow[ok] |= near[pred[ok]]
        near = grow
    return near


def scissor_boost_mask(hits, n_frames: int, model: MarkovModel, hit_window: int = 1,
                       state_window: int = 1) -> np.ndarray:
    """Where equation 13's ``b`` applies.

    Parameters
    ----------
    hits : iterable of Hit (``frame``, ``side``) or (frame, side) pairs
        Detector hits; side 'left' / 'right' or 1 / 2.
    n_frames : int
        T.
    model : MarkovModel
        For the states' scissor labels and clip neighbourhoods.
    hit_window, state_window : int
        Frames either side of a hit and of a library scissor state (1 and 1: the paper's
        ``i +- 1``, ``j +- 1``).

    Returns
    -------
    ndarray of bool, shape (T, S)
    """
    S = model.n_states
    mask = np.zeros((n_frames, S), dtype=bool)
    frames = {1: np.zeros(n_frames, bool), 2: np.zeros(n_frames, bool)}
    for h in hits:
        f, s = (h.frame, h.side) if hasattr(h, "frame") else h
        code = {"left": 1, "right": 2}.get(s, s)
        lo, hi = max(0, int(f) - hit_window), min(n_frames, int(f) + hit_window + 1)
        frames[int(code)][lo:hi] = True
    for code, fr in frames.items():
        if fr.any():
            mask[np.ix_(fr, near_scissor_states(model, code, state_window))] = True
    return mask


def log_emission(K_data, tau="auto", hits=None, model: MarkovModel | None = None, boost: float = BOOST,
                 hit_window: int = 1, state_window: int = 1, tau_floor: float = TAU_FLOOR,
                 normalise: bool = True) -> np.ndarray:
    """Log emission matrix of equations 12-13.

    ``log e(t, j) = log b(t, j) - K(D_t, L_j) / tau``, each row then normalised
    (``logsumexp_j = 0``).

    Parameters
    ----------
    K_data : array_like, shape (T, S)
        Symmetric KLD of track frames to library states, nats (:func:`library_kld`).
    tau : float or 'auto'
        Temperature, nats; 'auto' = :func:`auto_tau` (see the module notes).
    hits : list of Hit, optional
        Detector hits; with ``model`` they switch on the boost. None: no boost (the
        'action' method); the boost is the 'action + pose' method.
    model : MarkovModel, optional
        Needed with ``hits``.
    boost : float
        b of equation 13 (1.2).
    hit_window, state_window : int
        See :func:`scissor_boost_mask`.
    normalise : bool
        Normalise rows (the paper does; it shifts each frame's scores by a constant, so the
        Viterbi path does not change).

    Returns
    -------
    ndarray, shape (T, S) float64
    """
    K = np.asarray(K_data, dtype=np.float64)
    if tau == "auto":
        tau = auto_tau(K, tau_floor)
    tau = float(tau)
    if not tau > 0:
        raise ValueError(f"tau must be positive, got {tau}")
    logE = -K / tau
    if hits is not None and len(hits):
        if model is None:
            raise ValueError("hits need the model (its scissor states)")
        logE[scissor_boost_mask(hits, len(K), model, hit_window, state_window)] += np.log(boost)
    if normalise:
        mx = logE.max(axis=1, keepdims=True)
        logE -= mx + np.log(np.exp(logE - mx).sum(axis=1, keepdims=True))
    return logE
