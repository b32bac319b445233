"""Similarity matrices of histogram sequences (paper section 4.3).

``Psi_{A,B,C}(i, j) = A(B_i, C_j)`` for a measure A and sequences B and C.
"""

from __future__ import annotations

import numpy as np

from workbench.shape.distances import distance_matrix

__all__ = ["similarity_matrix", "self_similarity", "dominant_period"]


def similarity_matrix(measure: str, B: np.ndarray, C: np.ndarray, library: np.ndarray | None = None) -> np.ndarray:
    """Psi_{measure,B,C}: the distance of every frame of B to every frame of C.

    Parameters
    ----------
    measure : str
        One of :data:`workbench.shape.distances.MEASURES`.
    B, C : ndarray, shapes (n, n_bins) and (m, n_bins)
    library : ndarray, optional
        Histograms for the Mahalanobis covariance (defaults to C).

    Returns
    -------
    ndarray, shape (n, m) float32
    """
    return distance_matrix(measure, B, C, library=library)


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
