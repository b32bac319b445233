"""The scissor key-pose detector of paper section 5.1 (equation 10).

Every frame's shape histogram ``D_t`` is compared, by symmetric KLD (equation 9), with three
library summaries: the mean histogram ``m`` of all library states and the mean histograms
``l`` and ``r`` of the library's left and right scissor states
(:class:`workbench.library.build.ShapeLibrary` keeps them as ``mean``, ``left``,
``right``). The score

    lambda(t) = 2 K(D_t, m) - K(D_t, l) - K(D_t, r)                              (10)

is large where the shape is far from the average pose yet near both scissor poses (the
``m`` term corrects for changes that are not the pose: CVH volume, a truncated limb). The
signal is smoothed with a Gaussian (sigma 2 frames by default) and its local maxima above a
prominence are the detector hits Gamma; a hit is 'left' when ``K(D_t, l) < K(D_t, r)``
(the paper names the test ``K(D_t, l) > K(D_t, r)`` without saying which outcome is which;
a hit takes the side of the scissor mean it is nearer to, DESIGN.md).

Defaults and why:

- ``sigma = 2.0`` frames (DESIGN.md: 1-2). On clean walk, jog and run tracks at 0.8x-1.2x
  speed and 25 Hz, the raw lambda peaks 1-2 frames *after* the foot-separation maximum
  (the feet barely move through the double-support phase, and the distance to ``m`` keeps
  growing as the trailing foot lifts); smoothing with sigma 2 puts every hit within one
  frame of the scissor, sigma 1-1.5 leaves some 2 frames late.
- ``prominence = 0.3`` nats: clean gait peaks (sigma 2) have a prominence of 0.55-2.7 nats
  (run at 1.2x lowest, walk highest); 0.3 keeps them and drops the ripples of the
  standing clip's sway (at most 0.07). Non-gait motions with the legs apart (jump, kick,
  punch, dance) do give hits: the detector is the paper's; the boost of equation 13 then
  only favours the gait clips' scissor states.
- ``min_separation = 4`` frames: the fastest gait in the library (run at 1.2x) has scissors
  8-9 frames apart at 25 Hz, so two hits closer than 4 frames are one hit.

Examples
--------
>>> lam = keypose_score(H, library)                     # (T,) nats
>>> hits = scissor_hits(smooth(lam), *side_distances(H, library))
>>> [(h.frame, h.side) for h in hits][:2]
[(15, 'left'), (31, 'right')]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from workbench.shape.distances import EPS, kld_matrix

__all__ = [
    "Hit",
    "SIGMA",
    "PROMINENCE",
    "MIN_SEPARATION",
    "keypose_distances",
    "keypose_score",
    "keypose_score_from_distances",
    "side_distances",
    "smooth",
    "scissor_hits",
    "detect_keyposes",
]

SIGMA = 2.0
"""Gaussian smoothing of lambda, frames."""
PROMINENCE = 0.3
"""Minimum prominence of a lambda peak, nats."""
MIN_SEPARATION = 4
"""Minimum distance between two hits, frames."""

SIDE_CODES = {"left": 1, "right": 2}  # = workbench.library.build.SIDE_LEFT / SIDE_RIGHT


@dataclass(frozen=True)
class Hit:
    """A detector hit: a frame of the track found to be a scissor pose.

    Attributes
    ----------
    frame : int
        Track frame index.
    side : {'left', 'right'}
        Which scissor: 'left' when ``K(D_t, l) < K(D_t, r)``.
    score : float
        The (smoothed) lambda at the hit, nats.
    prominence : float
        Its peak prominence, nats.
    """

    frame: int
    side: str
    score: float
    prominence: float = float("nan")

    @property
    def side_code(self) -> int:
        """``SIDE_LEFT`` (1) or ``SIDE_RIGHT`` (2) of :mod:`workbench.library.build`."""
        return SIDE_CODES[self.side]

    def as_dict(self) -> dict:
        return {"frame": int(self.frame), "side": self.side, "score": round(float(self.score), 4),
                "prominence": round(float(self.prominence), 4)}


def _summaries(library) -> np.ndarray:
    """m, l, r stacked, shape (3, n_bins); ``library`` is a ShapeLibrary or an (m, l, r) triple."""
    if hasattr(library, "mean"):
        m, l, r = library.mean, library.left, library.right
    else:
        m, l, r = library
    return np.stack([np.asarray(x, dtype=np.float64).ravel() for x in (m, l, r)])


def keypose_distances(H, library, eps: float = EPS) -> np.ndarray:
    """Symmetric KLD of every frame to m, l and r (equation 10's three terms).

    Parameters
    ----------
    H : array_like, shape (T, n_bins) or (T, 5, 6, 12)
        Shape histograms of the track, each summing to 1.
    library : ShapeLibrary or tuple of 3 arrays (n_bins,)
        Source of m (mean), l (left scissor mean), r (right scissor mean).
    eps : float
        KLD smoothing (equation 9).

    Returns
    -------
    ndarray, shape (T, 3) float64
        Columns ``K(D_t, m)``, ``K(D_t, l)``, ``K(D_t, r)``, nats. NaN columns where the
        library has no left / right scissor states (l or r is NaN).
    """
    H = np.asarray(H)
    H = H.reshape(len(H), -1)
    S = _summaries(library)
    out = np.full((len(H), 3), np.nan)
    ok = np.all(np.isfinite(S), axis=1)
    if ok.any():
        out[:, ok] = kld_matrix(H, S[ok], eps=eps, dtype=np.float64)
    return out


def keypose_score_from_distances(k_mean, k_left, k_right) -> np.ndarray:
    """lambda(t) = 2 K(D_t, m) - K(D_t, l) - K(D_t, r) (equation 10), shape (T,), nats."""
    return 2.0 * np.asarray(k_mean, float) - np.asarray(k_left, float) - np.asarray(k_right, float)


def keypose_score(H, library, eps: float = EPS) -> np.ndarray:
    """The key-pose matching score lambda of equation 10, unsmoothed.

    Parameters
    ----------
    H : array_like, shape (T, n_bins)
        Track histograms.
    library : ShapeLibrary or (m, l, r)

    Returns
    -------
    ndarray, shape (T,) float64
        lambda(t), nats; higher = more scissor-like. NaN if the library has no scissors.
    """
    K = keypose_distances(H, library, eps)
    return keypose_score_from_distances(K[:, 0], K[:, 1], K[:, 2])


def side_distances(H, library, eps: float = EPS) -> tuple[np.ndarray, np.ndarray]:
    """``(K(D_t, l), K(D_t, r))``, each shape (T,) nats: the side test's inputs."""
    K = keypose_distances(H, library, eps)
    return K[:, 1], K[:, 2]


def smooth(x, sigma: float = SIGMA) -> np.ndarray:
    """Gaussian smoothing along frames (edges held: ``mode='nearest'``).

    Parameters
    ----------
    x : array_like, shape (T,)
    sigma : float
        Standard deviation, frames; 0 returns a float copy.

    Returns
    -------
    ndarray, shape (T,) float64
    """
    x = np.asarray(x, dtype=np.float64)
    if sigma <= 0 or len(x) < 2:
        return x.copy()
    return gaussian_filter1d(x, sigma, mode="nearest")


def scissor_hits(lam, k_left, k_right, prominence: float = PROMINENCE,
                 min_separation: int = MIN_SEPARATION, height: float | None = None,
                 side_sigma: float = SIGMA) -> list[Hit]:
    """Detector hits Gamma: local maxima of a (smoothed) lambda, each with its side.

    Parameters
    ----------
    lam : array_like, shape (T,)
        lambda(t), nats, usually already :func:`smooth`-ed (the paper smooths first).
    k_left, k_right : array_like, shape (T,)
        ``K(D_t, l)`` and ``K(D_t, r)``, nats (:func:`side_distances`).
    prominence : float
        Minimum peak prominence, nats (:data:`PROMINENCE`).
    min_separation : int
        Minimum frames between hits (:data:`MIN_SEPARATION`); the higher peak wins.
    height : float, optional
        Minimum lambda at a hit, nats (none by default: lambda's level depends on the
        library's mean pose, its prominence does not).
    side_sigma : float
        Gaussian sigma (frames) applied to ``K(D_t, r) - K(D_t, l)`` before the side test
        at the hit frame; 0 tests the raw values.

    Returns
    -------
    list of Hit, sorted by frame
        Side 'left' where ``K(D_t, l) < K(D_t, r)``. Empty when lambda is NaN (a library
        without scissor states) or shorter than 3 frames.
    """
    lam = np.asarray(lam, dtype=np.float64)
    if len(lam) < 3 or not np.all(np.isfinite(lam)):
        return []
    margin = smooth(np.asarray(k_right, float) - np.asarray(k_left, float), side_sigma)
    # prominence first, then the separation (scipy's ``distance`` acts before prominence and
    # can keep a low edge ripple over a real peak)
    peaks, props = find_peaks(lam, height=height, prominence=prominence)
    keep = _suppress(peaks, lam[peaks], int(min_separation))
    return [Hit(int(p), "left" if margin[p] > 0 else "right", float(lam[p]), float(q))
            for p, q in zip(peaks[keep], props["prominences"][keep])]


def _suppress(peaks: np.ndarray, values: np.ndarray, distance: int) -> np.ndarray:
    """Indices into ``peaks`` kept when, highest first, each removes peaks closer than ``distance``."""
    keep = np.ones(len(peaks), dtype=bool)
    if distance <= 1:
        return keep
    for i in np.argsort(-values, kind="stable"):
        if keep[i]:
            close = np.abs(peaks - peaks[i]) < distance
            close[i] = False
            keep &= ~close
    return keep


def detect_keyposes(H, library, sigma: float = SIGMA, prominence: float = PROMINENCE,
                    min_separation: int = MIN_SEPARATION, eps: float = EPS) -> tuple[list[Hit], np.ndarray]:
    """Equation 10 end to end: score, smooth, find the hits and their sides.

    Parameters
    ----------
    H : array_like, shape (T, n_bins)
        Track histograms.
    library : ShapeLibrary or (m, l, r)
    sigma, prominence, min_separation
        See :func:`smooth` and :func:`scissor_hits`.

    Returns
    -------
    hits : list of Hit
    lam : ndarray, shape (T,)
        The smoothed lambda the hits were taken from, nats.
    """
    K = keypose_distances(H, library, eps)
    lam = smooth(keypose_score_from_distances(K[:, 0], K[:, 1], K[:, 2]), sigma)
    return scissor_hits(lam, K[:, 1], K[:, 2], prominence, min_separation, side_sigma=sigma), lam
