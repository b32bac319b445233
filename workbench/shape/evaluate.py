"""Similarity matrices of histogram sequences and their ROC analysis (paper section 4.3).

``Psi_{A,B,C}(i, j) = A(B_i, C_j)`` for a measure A and sequences B and C. A matrix becomes a
Boolean classification ``C(Psi, tau)(i, j) = Psi(i, j) <= tau`` (:func:`classify`); sweeping
tau and scoring each classification against a ground truth gives a receiver operating
characteristic (:func:`roc_curve`) and its area (:func:`roc_auc`).
"""

from __future__ import annotations

import numpy as np

from workbench.shape.distances import EPS, distance_matrix

__all__ = ["similarity_matrix", "self_similarity", "dominant_period", "classify", "roc_curve", "roc_auc"]


def similarity_matrix(measure: str, B: np.ndarray, C: np.ndarray, library: np.ndarray | None = None,
                      eps: float = EPS) -> np.ndarray:
    """Psi_{measure,B,C}: the distance of every frame of B to every frame of C.

    Parameters
    ----------
    measure : str
        One of :data:`workbench.shape.distances.MEASURES`.
    B, C : ndarray, shapes (n, n_bins) and (m, n_bins)
    library : ndarray, optional
        Histograms for the Mahalanobis covariance (defaults to C).
    eps : float
        Bin floor of chi-square 1 and KLD (:data:`~workbench.shape.distances.EPS`).

    Returns
    -------
    ndarray, shape (n, m) float32
    """
    return distance_matrix(measure, B, C, library=library, eps=eps)


def self_similarity(H: np.ndarray, measure: str = "kld") -> np.ndarray:
    """Psi_{measure,H,H}, shape (T, T) float32; zero on the diagonal."""
    S = similarity_matrix(measure, H, H)
    np.fill_diagonal(S, 0.0)
    return S


def dominant_period(S: np.ndarray, min_lag: int = 5) -> int:
    """The lag (frames) of the strongest off-diagonal minimum of a self-similarity matrix.

    The mean of ``S[i, i + lag]`` over i for every lag from ``min_lag`` to half the length;
    a cyclic motion has its lowest mean at its period.

    Parameters
    ----------
    S : ndarray, shape (T, T)
    min_lag : int
        Shortest lag considered (adjacent frames are always alike).

    Returns
    -------
    int
        The period in frames (-1 when the sequence is too short).
    """
    T = len(S)
    lags = np.arange(min_lag, T // 2 + 1)
    if len(lags) == 0:
        return -1
    means = np.array([np.diagonal(S, offset=k).mean() for k in lags])
    return int(lags[np.argmin(means)])


def classify(psi: np.ndarray, tau: float) -> np.ndarray:
    """The Boolean classification ``C(Psi, tau)(i, j) = Psi(i, j) <= tau`` (section 4.3).

    Parameters
    ----------
    psi : ndarray, shape (n, m)
        A similarity (distance) matrix.
    tau : float
        Threshold, in the units of ``psi``.

    Returns
    -------
    ndarray of bool, shape (n, m)
    """
    return np.asarray(psi) <= tau


def roc_curve(psi: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC of the classifications ``F_kappa = C(psi, kappa)`` against a ground truth.

    kappa is swept over every distinct value of ``psi`` from ``min(psi)`` to ``max(psi)``
    (section 4.3), which is the exact curve: any finer sweep adds only collinear points, a
    coarser one samples these. A point for kappa below the minimum (nothing matched) is
    put first, so the curve runs from (0, 0) to (1, 1), monotone in both coordinates.
    Entries that are not finite are treated as never matching (they join at the end).

    Parameters
    ----------
    psi : ndarray, shape (n, m)
        Distances; smaller means more alike.
    truth : ndarray of bool, shape (n, m)
        G: the pairs that should match.

    Returns
    -------
    fpr, tpr : ndarray, shape (K + 1,) float64
        False-positive rate ``|F & ~G| / |~G|`` and true-positive rate ``|F & G| / |G|``
        at each threshold (0 where the class is empty).
    kappa : ndarray, shape (K + 1,) float64
        The thresholds, ``-inf`` first, then the K distinct values of ``psi`` ascending.
    """
    v = np.asarray(psi, dtype=np.float64).ravel()
    g = np.asarray(truth, dtype=bool).ravel()
    if v.shape != g.shape:
        raise ValueError(f"psi has {v.size} entries, truth {g.size}")
    v = np.where(np.isfinite(v), v, np.inf)
    order = np.argsort(v, kind="stable")
    v, g = v[order], g[order]
    tp = np.cumsum(g)
    fp = np.cumsum(~g)
    last = np.r_[np.flatnonzero(np.diff(v) != 0), len(v) - 1] if len(v) else np.zeros(0, int)
    P, Nn = max(int(g.sum()), 1), max(int((~g).sum()), 1)
    tpr = np.r_[0.0, tp[last] / P]
    fpr = np.r_[0.0, fp[last] / Nn]
    kappa = np.r_[-np.inf, v[last]]
    return fpr, tpr, kappa


def roc_auc(fpr: np.ndarray, tpr: np.ndarray) -> float:
    """Area under a ROC curve by the trapezoid rule, in [0, 1] (0.5 = chance)."""
    return float(np.trapezoid(np.asarray(tpr, dtype=np.float64), np.asarray(fpr, dtype=np.float64)))
