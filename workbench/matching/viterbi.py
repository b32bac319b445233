"""Viterbi decoding of the library Markov model (paper section 5.2), exploiting its structure.

The max-plus step ``delta_t(j) = max_i [delta_{t-1}(i) + log T(i, j)] + log e(t, j)`` over a
dense T costs O(S^2) per frame. Equation 11's T is a band (each state has at most three
within-clip predecessors: itself, the state it follows, the one it skips) plus a sparse
cross-clip part (top-k neighbours per state, :class:`~workbench.matching.markov.MarkovModel`),
so :func:`viterbi` does each frame in O(S + S k) with vectorised numpy (a Python loop over
frames only):

- band: two gathers of S predecessor scores plus their log-weights (the repeat needs none);
- cross: the S k edges indexed by destination and grouped by in-degree into a few padded
  (width, n) blocks (:class:`~workbench.matching.markov.Pull`); per block one gather, one
  add and one max over axis 0 (elementwise across the rows, the fast direction);
- the elementwise maximum of the four candidates.

By default the forward pass keeps each frame's scores (8 T S bytes) and the back-tracking
recomputes the winning predecessor only for the T states on the path (ties to the smallest
source index, as ``np.argmax`` over a dense column does); ``store='backpointers'`` keeps an
int16 / int32 predecessor per state and frame instead (2-4 T S bytes, librosa's uint16
state limit does not apply), about 5x slower at S = 5000. Never a T x S x S array.

On the same log-probabilities it returns the same path and log-probability as the dense
reference :func:`viterbi_dense` on ``dense_log_transitions(model)`` (each candidate sum is
the same float64 addition; tests check paths equal and log-probs to 1e-9).

**The top-k approximation** (``top_k = 20``, ``per_clip = 3``) changes the model, not the
decoder. Its loss is measured as ``log P_dense(dense path) - log P_dense(top-k path)`` >= 0
under the dense model (every cross entry kept, ``top_k=None``), with the frames whose state
agrees. Scripts: the 356-state library (stand, walk, jog, run, mirrors; 25 Hz), tracks of
walk / jog / run / stand at 0.8x and 1.2x, clean and with histogram noise (log-normal bin
noise sigma 0.7 plus a 0.3 Dirichlet mix), 150-200 frames, tau 'auto' and 1.0, boost on:
32 cases.

- ``normalise='full'`` (kept entries equal the dense model's; pure truncation): 27 of 32
  paths identical to the dense path, median loss 0 (5e-13), worst 2.2 nats for a track
  (0.015 nats a frame); four of the other five are standing tracks, where stand and
  stand~m are nearly the same states and the paths differ at almost no cost.
- ``normalise='kept'`` (the default; the row normaliser changes with k, so this is a
  different model, not only a truncation): 7 of 32 identical, 78 % of frames agree, median
  loss 0.48 nats, worst 2.65 (0.015 a frame); the disagreements are mostly the mirrored
  clip half a cycle on (the same shape for a symmetric gait) and stand / stand~m. Against
  the known phase of time-warped noisy walk / jog / run tracks it is *more* often in phase
  than the dense model (99.4-99.9 % of frames within one frame against 98.2-99.8 %).
- A track that switches motion abruptly (walk 0.9x, jog 1.1x, run 1.0x concatenated, the
  bench's track) is the hard case: the dense model jumps straight into the new motion at
  the right phase, the top-k one only to a near neighbour and fixes the phase with one or
  two more jumps (4 clip switches against 2). 356 states, 6 cases: 58-98 % of frames
  agree, loss 10-14 nats, and 126 nats for the clean track with tau at its floor (0.05:
  every frame off in phase costs several nats); S = 5000, 63 clips, tau 'auto' and 1.0:
  91-96 % of frames agree (98 % in the same clip), 14-21 nats, 0.05-0.07 a frame
  (``bench/viterbi.py --topk-loss``); without the per-clip cap 64-93 % and 26-38 nats.

Examples
--------
>>> model = build_markov_model(lib)
>>> logE = log_emission(library_kld(H, lib), hits=hits, model=model)
>>> path, logp = viterbi(model, logE)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from workbench.matching.markov import MarkovModel, build_markov_model, library_kld, log_emission, uniform_log_start

__all__ = [
    "viterbi",
    "viterbi_dense",
    "path_log_prob",
    "shape_only_path",
    "smooth_path",
    "SmoothedPath",
    "backpointer_dtype",
    "METHODS",
    "Match",
    "match_sequence",
]


def backpointer_dtype(n_states: int) -> np.dtype:
    """int16 when every state index fits (S <= 32767), else int32."""
    return np.dtype(np.int16) if n_states <= np.iinfo(np.int16).max else np.dtype(np.int32)


def _check(log_E, S, log_start):
    log_E = np.asarray(log_E, dtype=np.float64)
    if log_E.ndim != 2 or log_E.shape[1] != S:
        raise ValueError(f"log_E must be (T, {S}), got {log_E.shape}")
    if len(log_E) == 0:
        raise ValueError("log_E has no frames")
    if np.isnan(log_E).any():
        raise ValueError("log_E contains NaN")
    log_start = uniform_log_start(S) if log_start is None else np.asarray(log_start, dtype=np.float64)
    if log_start.shape != (S,):
        raise ValueError(f"log_start must be ({S},), got {log_start.shape}")
    return log_E, log_start


def _backtrack(bp: np.ndarray, last: int) -> np.ndarray:
    T = len(bp) + 1
    path = np.empty(T, dtype=np.int64)
    path[-1] = last
    for t in range(T - 2, -1, -1):
        path[t] = bp[t, path[t + 1]]
    return path


def viterbi(model: MarkovModel, log_E, log_start=None, store: str = "scores") -> tuple[np.ndarray, float]:
    """Most likely state sequence under a banded + top-k Markov model, in log space.

    Parameters
    ----------
    model : MarkovModel
        Equation 11 (:func:`~workbench.matching.markov.build_markov_model`).
    log_E : array_like, shape (T, S)
        Log emissions (equations 12-13, :func:`~workbench.matching.markov.log_emission`).
    log_start : array_like, shape (S,), optional
        Log start probabilities; default uniform, ``-log S``.
    store : {'scores', 'backpointers'}
        What the forward pass keeps for the back-tracking. 'scores' (default, fastest):
        every frame's scores, float64, 8 T S bytes (12 MB for T = 300, S = 5000); the
        back-tracking recomputes the winning predecessor of the T states on the path only.
        'backpointers': a predecessor per state and frame, int16 (S <= 32767) or int32,
        2-4 T S bytes, at the cost of an argmax over the cross in-edges of every state a
        cross edge wins, each frame (about 2x slower). Same path either way.

    Returns
    -------
    path : ndarray of int64, shape (T,)
        State per frame.
    log_prob : float
        ``log_start[path[0]] + sum_t log_E[t, path[t]] + sum_t log T(path[t-1], path[t])``,
        nats.

    Notes
    -----
    O(T S (3 + k)) time. Ties go to the smallest predecessor index (as in
    :func:`viterbi_dense`).
    """
    if store not in ("scores", "backpointers"):
        raise ValueError("store is 'scores' or 'backpointers'")
    S = model.n_states
    log_E, log_start = _check(log_E, S, log_start)
    T = len(log_E)
    p = model.pull()
    (_, s_next, s_skip), (w_rep, w_next, w_skip) = p.band_src, p.band_log
    keep_scores = store == "scores"
    if keep_scores:
        scores = np.empty((T, S + 1))  # row t: frame t's scores, then the dummy source at -inf
        scores[:, S] = -np.inf
    else:
        bp = np.empty((max(T - 1, 0), S), dtype=backpointer_dtype(S))
        states = np.arange(S)
        src = np.empty(S, dtype=np.int64)
        tmp_i = np.empty(S, dtype=np.int64)
        scores = np.empty((2, S + 1))
        scores[:, S] = -np.inf
    dext = scores[0]
    np.add(log_start, log_E[0], out=dext[:S])
    c0, c1, c2, cross, best = (np.empty(S) for _ in range(5))
    for t in range(1, T):
        # band: repeat (j <- j), next (j <- j - 1), skip (j <- j - 2), wrapped per clip
        np.add(dext[:S], w_rep, out=c0)
        np.take(dext, s_next, out=c1)
        c1 += w_next
        np.take(dext, s_skip, out=c2)
        c2 += w_skip
        # cross: max over each destination's in-edges, bucket by bucket
        cross.fill(-np.inf)
        for bsrc, blog, bdst in p.buckets:
            v = dext[bsrc]
            v += blog
            cross[bdst] = v.max(axis=0)
        np.maximum(c0, c1, out=best)
        np.maximum(best, c2, out=best)
        np.maximum(best, cross, out=best)
        if not keep_scores:
            # the winner; ties go to the smallest source index (as a dense argmax would)
            src.fill(S)
            np.copyto(src, states, where=c0 == best)
            for cand, s_from in ((c1, s_next), (c2, s_skip)):
                tmp_i.fill(S)
                np.copyto(tmp_i, s_from, where=cand == best)
                np.minimum(src, tmp_i, out=src)
            won = np.flatnonzero(cross == best)
            if len(won):
                src[won] = np.minimum(src[won], _cross_argmax(p, dext, won))
            src[np.isneginf(best)] = 0  # unreachable: any predecessor (the dense reference says 0)
            bp[t - 1] = src
        dext = scores[t] if keep_scores else scores[t % 2]
        np.add(best, log_E[t], out=dext[:S])
    last = int(np.argmax(dext[:S]))
    logp = float(dext[last])
    if not keep_scores:
        return _backtrack(bp, last), logp
    path = np.empty(T, dtype=np.int64)
    path[-1] = last
    for t in range(T - 1, 0, -1):
        path[t - 1] = _predecessor(p, scores[t - 1], int(path[t]), S)
    return path, logp


def _cross_argmax(p, dext: np.ndarray, won: np.ndarray) -> np.ndarray:
    """For destinations ``won``, the first (smallest) source of their best cross in-edge."""
    v = dext[p.in_src[won]]
    v += p.in_log[won]
    return p.in_src[won, v.argmax(axis=1)]


def _predecessor(p, dext: np.ndarray, j: int, S: int) -> int:
    """The best predecessor of state j given the previous frame's scores (ties: smallest)."""
    srcs = np.r_[p.band_src[:, j], p.in_src[j]]
    vals = np.r_[dext[p.band_src[:, j]] + p.band_log[:, j], dext[p.in_src[j]] + p.in_log[j]]
    best = vals.max()
    if best == -np.inf:
        return 0
    return int(srcs[vals == best].min())


def viterbi_dense(log_T, log_E, log_start=None, block: int = 256) -> tuple[np.ndarray, float]:
    """Plain dense Viterbi in numpy: the reference.

    Parameters
    ----------
    log_T : array_like, shape (S, S)
        ``log T(i, j)`` (from state i to state j), -inf for impossible transitions.
    log_E : array_like, shape (T, S)
    log_start : array_like, shape (S,), optional
        Default uniform.
    block : int
        Destination states per max-plus block (bounds the (block, S) temporary).

    Returns
    -------
    path : ndarray of int64, shape (T,)
    log_prob : float
        Nats.

    Notes
    -----
    O(T S^2) time. ``log_T`` is transposed once (a copy of S^2 float64) so each block
    reduces along contiguous rows; ``np.argmax`` breaks ties to the smallest predecessor.
    """
    log_T = np.asarray(log_T, dtype=np.float64)
    S = log_T.shape[0]
    if log_T.shape != (S, S):
        raise ValueError(f"log_T must be square, got {log_T.shape}")
    log_E, log_start = _check(log_E, S, log_start)
    T = len(log_E)
    into = np.ascontiguousarray(log_T.T)  # into[j, i] = log T(i, j)
    bp = np.empty((max(T - 1, 0), S), dtype=backpointer_dtype(S))
    delta = log_start + log_E[0]
    new = np.empty(S)
    M = np.empty((min(block, S), S))
    for t in range(1, T):
        for r0 in range(0, S, block):
            r1 = min(S, r0 + block)
            m = M[:r1 - r0]
            np.add(into[r0:r1], delta[None, :], out=m)
            a = np.argmax(m, axis=1)
            bp[t - 1, r0:r1] = a
            new[r0:r1] = m[np.arange(r1 - r0), a]
        delta = new + log_E[t]
    last = int(np.argmax(delta))
    return _backtrack(bp, last), float(delta[last])


def path_log_prob(model_or_log_T, path, log_E, log_start=None) -> float:
    """Log-probability of a given path: start + emissions + transitions, nats.

    ``model_or_log_T`` is a MarkovModel or a dense (S, S) log_T.
    """
    path = np.asarray(path, dtype=np.int64)
    log_E = np.asarray(log_E, dtype=np.float64)
    S = log_E.shape[1]
    log_start = uniform_log_start(S) if log_start is None else np.asarray(log_start, dtype=np.float64)
    if isinstance(model_or_log_T, MarkovModel):
        tr = model_or_log_T.log_transition(path[:-1], path[1:])
    else:
        tr = np.asarray(model_or_log_T)[path[:-1], path[1:]]
    return float(log_start[path[0]] + log_E[np.arange(len(path)), path].sum() + tr.sum())


def shape_only_path(log_E_or_K, distances: bool = True) -> np.ndarray:
    """The 'shape only' method: the nearest library state per frame, shape (T,).

    ``distances=True`` takes the argmin of a KLD matrix (T, S); False the argmax of log
    emissions.
    """
    X = np.asarray(log_E_or_K)
    return (X.argmin(axis=1) if distances else X.argmax(axis=1)).astype(np.int64)


@dataclass
class SmoothedPath:
    """A Viterbi path with its within-clip playback smoothed.

    Attributes
    ----------
    clip : ndarray of int, shape (T,)
        Library clip index per frame.
    frame : ndarray of float, shape (T,)
        Fractional frame in that clip (at the library rate); wraps modulo the clip length
        for cyclic clips.
    state : ndarray of int, shape (T,)
        The nearest library state to ``(clip, frame)``.
    """

    clip: np.ndarray
    frame: np.ndarray
    state: np.ndarray


def _smooth_ramp(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing that keeps a steady ramp a ramp: the ends are extended linearly
    (slope of the nearest ``4 sigma`` frames) before filtering, not held flat."""
    pad = int(np.ceil(4 * sigma))
    m = min(len(x) - 1, 2 * pad)
    k = np.arange(1, pad + 1)
    left = x[0] - k[::-1] * (x[m] - x[0]) / m
    right = x[-1] + k * (x[-1] - x[-1 - m]) / m
    y = gaussian_filter1d(np.r_[left, x, right], sigma, mode="nearest")
    return y[pad:pad + len(x)]


def smooth_path(path, model: MarkovModel, sigma: float = 2.0) -> SmoothedPath:
    """Smooth the uneven repeats and skips of a path (the paper's suggested post-processing).

    Within every run of frames that stay in one clip, the clip frame is unwrapped (a
    cyclic clip's wrap counts as continuing forwards), smoothed with a Gaussian of
    ``sigma`` frames (the run's ends extended linearly, so steady playback stays exact),
    and wrapped back (or clipped to the clip for a 'none' clip); runs are smoothed independently, so
    clip switches stay where the Viterbi put them.

    Parameters
    ----------
    path : array_like of int, shape (T,)
    model : MarkovModel
    sigma : float
        Gaussian sigma, frames; 0 leaves the path as is.

    Returns
    -------
    SmoothedPath
    """
    path = np.asarray(path, dtype=np.int64)
    clip = model.state_clip[path]
    start = model.clip_start[clip]
    n = np.diff(model.clip_start)[clip]
    local = (path - start).astype(np.float64)
    out = local.copy()
    bounds = np.flatnonzero(np.r_[True, clip[1:] != clip[:-1], True])
    for a, b in zip(bounds[:-1], bounds[1:]):
        c = clip[a]
        x = local[a:b].copy()
        if model.clip_wrap[c]:
            d = np.diff(x)
            d[d < -n[a] / 2] += n[a]  # wrapped forwards
            x = np.r_[x[0], x[0] + np.cumsum(d)]
        if sigma > 0 and b - a > 1:
            x = _smooth_ramp(x, sigma)
        if model.clip_wrap[c]:
            x = np.mod(x, n[a])
        else:
            x = np.clip(x, 0, n[a] - 1)
        out[a:b] = x
    near = np.rint(out).astype(np.int64)
    near = np.where(model.clip_wrap[clip], near % n, np.clip(near, 0, n - 1))
    return SmoothedPath(clip=clip, frame=out, state=start + near)


METHODS = ("shape", "action", "action+pose", "action+pose+smooth")
"""The matching methods side by side (DESIGN.md section 4): per-frame nearest state; the
Markov model; the Markov model with the key-pose boost; that path post-smoothed."""


@dataclass
class Match:
    """The matched library animation of one track.

    Attributes
    ----------
    method : str
        One of :data:`METHODS`.
    state : ndarray of int, shape (T,)
        Library state per frame.
    clip : ndarray of int, shape (T,)
        Library clip per frame.
    frame : ndarray of float, shape (T,)
        Clip frame per track frame (fractional after smoothing).
    log_prob : float
        Viterbi log-probability, nats (NaN for 'shape').
    hits : list of Hit
        Detector hits used (empty unless the method has '+pose').
    tau : float
        Emission temperature used, nats (NaN for 'shape').
    """

    method: str
    state: np.ndarray
    clip: np.ndarray
    frame: np.ndarray
    log_prob: float
    hits: list
    tau: float


def match_sequence(H, library, method: str = "action+pose", model: MarkovModel | None = None, K_data=None,
                   tau="auto", log_start=None, keypose: dict | None = None, emission: dict | None = None,
                   smooth_sigma: float = 2.0) -> Match:
    """Match a track's histograms to the library by one of :data:`METHODS`.

    Parameters
    ----------
    H : array_like, shape (T, n_bins)
        The track's shape histograms.
    library : ShapeLibrary
    method : str
        'shape', 'action', 'action+pose' or 'action+pose+smooth'.
    model : MarkovModel, optional
        Built with defaults from the library when not given (build it once per library).
    K_data : array_like, shape (T, S), optional
        Symmetric KLD of the track to the library, if already computed.
    tau : float or 'auto'
        Emission temperature (:func:`~workbench.matching.markov.log_emission`).
    log_start : array_like, shape (S,), optional
    keypose : dict, optional
        Keyword arguments of :func:`~workbench.matching.keypose.detect_keyposes`.
    emission : dict, optional
        Further keyword arguments of :func:`~workbench.matching.markov.log_emission`
        (``boost``, ``hit_window``, ``state_window``, ``tau_floor``).
    smooth_sigma : float
        Path smoothing for 'action+pose+smooth', frames.

    Returns
    -------
    Match
    """
    from workbench.matching.keypose import detect_keyposes
    from workbench.matching.markov import auto_tau

    if method not in METHODS:
        raise ValueError(f"method is one of {METHODS}, got {method!r}")
    K = library_kld(H, library) if K_data is None else np.asarray(K_data)
    if method == "shape":
        st = shape_only_path(K)
        clip = library.state_clip[st]
        return Match(method, st, clip, library.state_frame[st].astype(float), float("nan"), [], float("nan"))
    model = build_markov_model(library) if model is None else model
    hits = detect_keyposes(H, library, **(keypose or {}))[0] if "+pose" in method else []
    emission = dict(emission or {})
    t = auto_tau(K, emission.get("tau_floor", 0.05)) if tau == "auto" else float(tau)
    logE = log_emission(K, tau=t, hits=hits or None, model=model, **emission)
    st, logp = viterbi(model, logE, log_start)
    if method.endswith("+smooth"):
        sm = smooth_path(st, model, smooth_sigma)
        return Match(method, sm.state, sm.clip, sm.frame, logp, hits, t)
    clip = model.state_clip[st]
    return Match(method, st, clip, (st - model.clip_start[clip]).astype(float), logp, hits, t)
