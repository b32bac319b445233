"""The seven shape-histogram measures of paper section 4.2 (equations 3-9).

Every measure is a distance (0 on identical inputs, larger for less alike shapes) and
symmetric: the asymmetric ones (chi-square 1, KLD) are symmetrised
``X_sym(a, b) = 0.5 (X(a, b) + X(b, a))`` as the paper does; histogram intersection, a
similarity, becomes the distance ``1 - sum min``. Each has a pair form ``name(h, e)`` on
two histograms (any shape, flattened) and a matrix form ``name_matrix(A, B)`` on two stacks
``(n, d)`` and ``(m, d)`` giving ``(n, m)``.

=============  ======================================================  ==========
name           distance                                                equation
=============  ======================================================  ==========
intersection   1 - sum_i min(h_i, e_i)                                 (3)
euclidean      sqrt((h - e)(h - e)^T)                                  (4)
quadratic      sqrt((h - e) Q (h - e)^T), Q_ij = 1 - d_ij / d_max       (5)
mahalanobis    sqrt((h - e) M^+ (h - e)^T), M the library covariance   (6)
chi2_1         0.5 sum_i (h_i - e_i)^2 (1/e_i + 1/h_i)                  (7), sym.
chi2_2         sum_i (h_i - e_i)^2 / (h_i + e_i)                         (8)
kld            0.5 sum_i (h_i - e_i) (log h_i - log e_i)                (9), sym.
=============  ======================================================  ==========

The quadratic and Mahalanobis forms are taken under a square root so they are distances in
the histogram's units (the paper's garbled equations leave it open; a monotone change
leaves ROC curves unchanged). Chi-square 1 and KLD add ``eps`` (1e-6) to every bin and
renormalise first, so empty bins stay finite.

The symmetric KLD of two stacks is two matrix products (DESIGN.md section 4):
``0.5 (H_a - A log(B)^T + H_b - B log(A)^T)`` with ``H = sum h log h``; here both products
are fused into one GEMM, ``[A, log A] [-log B, -B]^T``, so the library side can be
prepared once (:class:`KLDIndex`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.shape.histogram import BINS

__all__ = [
    "EPS",
    "MEASURES",
    "intersection", "euclidean", "quadratic", "mahalanobis", "chi2_1", "chi2_2", "kld",
    "intersection_matrix", "euclidean_matrix", "quadratic_matrix", "mahalanobis_matrix",
    "chi2_1_matrix", "chi2_2_matrix", "kld_matrix", "kld_matrix_naive",
    "KLDIndex",
    "bin_centres",
    "quadratic_form_matrix",
    "mahalanobis_form_matrix",
    "distance_matrix",
]

EPS = 1e-6
"""Added to every bin before the logarithms and divisions of KLD and chi-square 1."""


def _flat(h) -> np.ndarray:
    return np.asarray(h, dtype=np.float64).ravel()


def _stack(A) -> np.ndarray:
    A = np.asarray(A)
    return A.reshape(A.shape[0], -1) if A.ndim > 2 else np.atleast_2d(A)


def _smooth(h: np.ndarray, eps: float) -> np.ndarray:
    """Add eps to every bin and renormalise along the last axis."""
    h = h + eps
    return h / h.sum(axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------------
# Bin geometry for the quadratic form


def bin_centres(bins=BINS) -> np.ndarray:
    """Cartesian centres of the spherical bins in the unit ball, shape (n_bins, 3).

    Bin (i, j, k) has its centre at r = (i + 0.5) / n_r, theta = (j + 0.5) pi / n_theta,
    phi = -pi + (k + 0.5) 2 pi / n_phi, in the canonical frame (Y up, azimuth from +Z).
    """
    nr, nt, nphi = bins
    r = (np.arange(nr) + 0.5) / nr
    t = (np.arange(nt) + 0.5) * np.pi / nt
    p = -np.pi + (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    R, Tt, P = np.meshgrid(r, t, p, indexing="ij")
    xyz = np.stack([R * np.sin(Tt) * np.sin(P), R * np.cos(Tt), R * np.sin(Tt) * np.cos(P)], axis=-1)
    return xyz.reshape(-1, 3)


def quadratic_form_matrix(bins=BINS) -> np.ndarray:
    """Q of equation 5: ``Q_ij = 1 - d_ij / d_max`` with d the distance between bin centres.

    Returns
    -------
    ndarray, shape (n_bins, n_bins), float64
    """
    c = bin_centres(bins)
    d = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(-1))
    return 1.0 - d / d.max()


def mahalanobis_form_matrix(library: np.ndarray) -> np.ndarray:
    """M^+ of equation 6: pseudo-inverse of the covariance of all library histograms.

    Parameters
    ----------
    library : ndarray, shape (n, n_bins)

    Returns
    -------
    ndarray, shape (n_bins, n_bins), float64
    """
    L = _stack(library).astype(np.float64)
    return np.linalg.pinv(np.cov(L, rowvar=False), rcond=1e-10, hermitian=True)


# ---------------------------------------------------------------------------------------
# Pair forms


def intersection(h, e) -> float:
    """Histogram intersection as a distance, ``1 - sum min(h, e)`` (equation 3)."""
    return float(1.0 - np.minimum(_flat(h), _flat(e)).sum())


def euclidean(h, e) -> float:
    """Euclidean distance (equation 4)."""
    d = _flat(h) - _flat(e)
    return float(np.sqrt(d @ d))


def quadratic(h, e, Q: np.ndarray | None = None) -> float:
    """Quadratic-form distance (equation 5); ``Q`` defaults to :func:`quadratic_form_matrix`."""
    Q = quadratic_form_matrix() if Q is None else Q
    d = _flat(h) - _flat(e)
    return float(np.sqrt(max(d @ Q @ d, 0.0)))


def mahalanobis(h, e, M_inv: np.ndarray) -> float:
    """Mahalanobis distance (equation 6) with ``M_inv`` from :func:`mahalanobis_form_matrix`."""
    d = _flat(h) - _flat(e)
    return float(np.sqrt(max(d @ M_inv @ d, 0.0)))


def chi2_1(h, e, eps: float = EPS) -> float:
    """Symmetrised chi-square 1 (equation 7): ``0.5 sum (h - e)^2 (1/e + 1/h)``."""
    a, b = _smooth(_flat(h), eps), _smooth(_flat(e), eps)
    return float(0.5 * ((a - b) ** 2 * (1.0 / a + 1.0 / b)).sum())


def chi2_2(h, e) -> float:
    """Chi-square 2 (equation 8): ``sum (h - e)^2 / (h + e)`` over bins where ``h + e > 0``."""
    a, b = _flat(h), _flat(e)
    s = a + b
    m = s > 0
    return float(((a[m] - b[m]) ** 2 / s[m]).sum())


def kld(h, e, eps: float = EPS) -> float:
    """Symmetric Kullback-Leibler divergence (equation 9, symmetrised), nats."""
    a, b = _smooth(_flat(h), eps), _smooth(_flat(e), eps)
    return float(0.5 * ((a - b) * (np.log(a) - np.log(b))).sum())


# ---------------------------------------------------------------------------------------
# Matrix forms


def _blocks(n: int, size: int):
    for i in range(0, n, size):
        yield slice(i, min(n, i + size))


def intersection_matrix(A, B, block: int = 64) -> np.ndarray:
    """``1 - sum min`` for every pair, shape (n, m) float32 (chunked over rows of A)."""
    A, B = _stack(A).astype(np.float32), _stack(B).astype(np.float32)
    out = np.empty((len(A), len(B)), dtype=np.float32)
    for s in _blocks(len(A), block):
        out[s] = 1.0 - np.minimum(A[s, None, :], B[None, :, :]).sum(-1)
    return out


def _quadratic_form_matrix_of(A, B, W: np.ndarray | None) -> np.ndarray:
    """sqrt of (a - b) W (a - b)^T for all pairs via ``aWa + bWb - 2 aWb`` (float64)."""
    A, B = _stack(A).astype(np.float64), _stack(B).astype(np.float64)
    AW = A if W is None else A @ W
    BW = B if W is None else B @ W
    d2 = (AW * A).sum(1)[:, None] + (BW * B).sum(1)[None, :] - 2.0 * AW @ B.T
    return np.sqrt(np.maximum(d2, 0.0)).astype(np.float32)


def euclidean_matrix(A, B) -> np.ndarray:
    """Euclidean distance for every pair, shape (n, m) float32."""
    return _quadratic_form_matrix_of(A, B, None)


def quadratic_matrix(A, B, Q: np.ndarray | None = None) -> np.ndarray:
    """Quadratic-form distance for every pair, shape (n, m) float32."""
    return _quadratic_form_matrix_of(A, B, quadratic_form_matrix() if Q is None else Q)


def mahalanobis_matrix(A, B, M_inv: np.ndarray) -> np.ndarray:
    """Mahalanobis distance for every pair, shape (n, m) float32."""
    return _quadratic_form_matrix_of(A, B, M_inv)


def chi2_1_matrix(A, B, eps: float = EPS) -> np.ndarray:
    """Symmetrised chi-square 1 for every pair, as matrix products, shape (n, m) float32.

    ``0.5 sum (a - b)^2 (1/a + 1/b) = 0.5 (sum a^2/b - 2 a + b + a - 2 b + b^2/a)``
    ``= 0.5 (A^2 (1/B)^T + (1/A) (B^2)^T) - 1`` for normalised a, b.
    """
    A = _smooth(_stack(A).astype(np.float64), eps)
    B = _smooth(_stack(B).astype(np.float64), eps)
    return np.maximum(0.5 * ((A * A) @ (1.0 / B).T + (1.0 / A) @ (B * B).T) - 1.0, 0.0).astype(np.float32)


def chi2_2_matrix(A, B, block: int = 64) -> np.ndarray:
    """Chi-square 2 for every pair, shape (n, m) float32 (chunked over rows of A)."""
    A, B = _stack(A).astype(np.float32), _stack(B).astype(np.float32)
    out = np.empty((len(A), len(B)), dtype=np.float32)
    for s in _blocks(len(A), block):
        d = A[s, None, :] - B[None, :, :]
        t = A[s, None, :] + B[None, :, :]
        with np.errstate(invalid="ignore", divide="ignore"):
            q = np.where(t > 0, d * d / t, 0.0)
        out[s] = q.sum(-1)
    return out


@dataclass
class KLDIndex:
    """One side of the symmetric-KLD matrix, prepared once (the library side).

    The whole of ``0.5 (H_a - A log(B)^T + H_b - B log(A)^T)`` is one GEMM,
    ``[A, log A, H_a, 1] . 0.5 [-log B, -B, 1, H_b]^T``, with inner dimension ``2 d + 2``;
    only the query side's logarithms are computed per call.

    Attributes
    ----------
    right : ndarray, shape (m, 2 d + 2)
        ``0.5 [-log B, -B, 1, H_b]`` with ``H_b = sum b log b``.
    dtype : numpy dtype
        float32 (default, about 4e-6 relative error against float64) or float64.
    """

    right: np.ndarray
    dtype: np.dtype

    @classmethod
    def build(cls, B, eps: float = EPS, dtype=np.float32) -> KLDIndex:
        B = _smooth(_stack(B).astype(np.float64), eps)
        m, d = B.shape
        logB = np.log(B)
        right = np.empty((m, 2 * d + 2), dtype=dtype)  # filled in place: no large temporaries
        np.multiply(logB, -0.5, out=right[:, :d], casting="same_kind")
        np.multiply(B, -0.5, out=right[:, d:2 * d], casting="same_kind")
        right[:, 2 * d] = 0.5
        right[:, 2 * d + 1] = 0.5 * np.einsum("ij,ij->i", B, logB)
        return cls(right=right, dtype=np.dtype(dtype))

    def __len__(self) -> int:
        return len(self.right)

    def query(self, A, eps: float = EPS, clamp: bool = True) -> np.ndarray:
        """Symmetric KLD from every row of A to every prepared row, shape (n, m).

        float32 unless the index was built in float64. Rounding can dip a value of a near
        identical pair just below 0; ``clamp`` sets those to 0 (callers that only rank,
        such as ROC sweeps or nearest states, can skip the pass over the output).
        """
        A = _smooth(_stack(A).astype(np.float64), eps)
        n, d = A.shape
        logA = np.log(A)
        left = np.empty((n, 2 * d + 2), dtype=self.dtype)
        left[:, :d] = A
        left[:, d:2 * d] = logA
        left[:, 2 * d] = np.einsum("ij,ij->i", A, logA)
        left[:, 2 * d + 1] = 1.0
        out = left @ self.right.T
        if clamp:
            np.maximum(out, 0.0, out=out)
        return out


def kld_matrix(A, B, eps: float = EPS, dtype=np.float32) -> np.ndarray:
    """Symmetric KLD for every pair as one fused matrix product, shape (n, m).

    ``0.5 (H_a - A log(B)^T + H_b - B log(A)^T)`` (DESIGN.md section 4). For repeated
    queries against one library build a :class:`KLDIndex` once.
    """
    return KLDIndex.build(B, eps, dtype).query(A, eps)


def kld_matrix_naive(A, B, eps: float = EPS, block: int = 16) -> np.ndarray:
    """Reference: the symmetric KLD summed bin by bin (chunked broadcasting), float64."""
    A = _smooth(_stack(A).astype(np.float64), eps)
    B = _smooth(_stack(B).astype(np.float64), eps)
    lA, lB = np.log(A), np.log(B)
    out = np.empty((len(A), len(B)))
    for s in _blocks(len(A), block):
        out[s] = 0.5 * ((A[s, None, :] - B[None]) * (lA[s, None, :] - lB[None])).sum(-1)
    return out


MEASURES = ("intersection", "euclidean", "quadratic", "mahalanobis", "chi2_1", "chi2_2", "kld")
"""The seven measures, in the paper's order."""


def distance_matrix(measure: str, A, B, library=None, eps: float = EPS) -> np.ndarray:
    """Matrix form of any of :data:`MEASURES` by name, shape (n, m) float32.

    ``library`` (n_lib, n_bins) gives the Mahalanobis covariance (defaults to B); ``eps``
    is the bin floor of chi-square 1 and KLD (:data:`EPS`).
    """
    if measure == "intersection":
        return intersection_matrix(A, B)
    if measure == "euclidean":
        return euclidean_matrix(A, B)
    if measure == "quadratic":
        return quadratic_matrix(A, B)
    if measure == "mahalanobis":
        return mahalanobis_matrix(A, B, mahalanobis_form_matrix(B if library is None else library))
    if measure == "chi2_1":
        return chi2_1_matrix(A, B, eps)
    if measure == "chi2_2":
        return chi2_2_matrix(A, B)
    if measure == "kld":
        return kld_matrix(A, B, eps)
    raise KeyError(f"unknown measure {measure!r}; one of {', '.join(MEASURES)}")
