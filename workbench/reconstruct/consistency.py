"""Silhouette consistency: which camera's vetoes leave the other cameras' silhouettes unexplained.

The visual hull of cameras whose silhouettes and calibrations agree projects onto each of
their silhouettes (Laurentini's consistency of a visual hull): every foreground pixel of
every camera lies on the image of some voxel of the hull. A camera whose calibration no
longer follows its image (a reframe, a pan the calibration lags) cuts the bodies apart
where its shifted silhouettes miss them: the hull with it loses voxels whose images the
*other* cameras' silhouettes need. A sound camera's vetoes only trim excess, voxels whose
images the other silhouettes hold anyway: leaving it out uncovers nothing.

So a camera's *harm* is how much of the other cameras' silhouettes its vetoes uncover:
the largest, over the others, of the share of their foreground pixels near the probe
(the hull with one veto forgiven) that the hull covers without it and does not cover
with it. It is a difference of two coverages of the same pixels, so what no hull of
these cameras explains (a steward outside the volume, a keying speck, a ghost seen by
one camera) cancels, and it needs no bound on how much a
camera may carve: a zoomed camera rightly carves most of a wide one's excess, and with
few cameras the excess is large (the veto-share test left sound cameras of a 6-camera rig
out for it). Measured at the probe's voxel (8 cm) on the keyed mattes of an exported
6-camera recording at 960 x 540 (2 cameras framed 1.6 and 1.9 degrees off all through,
20 frames): sound cameras median 0.014, 95th percentile 0.06, at most 0.12 (single
frames, which the temporal filter passes); the wrongly framed ones 0.10-1.0 (median
0.57; the 1.9-degree one, mostly a roll of a wide camera, the least). On tiny images the
noise of a matte's boundary is a large share of a silhouette: on a 4-camera, 320 x 180
scene of 2 players a sound camera harmed 0.127 in a frame. A key that missed part of a
player in one camera harms too: that camera is left out of the frame, where the region
consensus would have given back that region alone (the tests' keyed 4-camera scene).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["SilhouetteCoverage", "camera_harm", "MIN_PIXELS"]

MIN_PIXELS = 20
"""Fewest foreground pixels near the probe a camera needs for its coverage to be measured."""


class SilhouetteCoverage:
    """Each camera's foreground pixels near a probe, and which of them a voxel subset covers.

    A voxel covers the pixels of a camera within the camera's footprint radius of its
    centre's image. The radius is one number per camera and frame: the median projected
    half diagonal of the probe voxels the camera sees, rounded up; so every subset is
    drawn with the same disc and their coverages compare. No tolerance is added: a pixel
    on a body's image looks along a ray through the body, which crosses a voxel of any
    hull that keeps the body, and that voxel's centre projects within its half diagonal
    of the pixel (with the carving's 3 px added, a camera rolled 4 degrees about its axis
    among 8 went unseen in the tests' two-ball scene; without it, it is found).

    Parameters
    ----------
    cameras : list of Camera
    distances : list of ndarray, each (H, W) float32
        :func:`~workbench.reconstruct.cvh.distance_to_foreground` per camera, pixels (0 on
        the foreground; a blurred camera's widened map widens its silhouettes too).
    centres : ndarray, shape (M, 3)
        The probe's voxel centres, metres.
    voxel : float
        The probe's voxel edge, metres.
    seen : ndarray of bool, shape (C, M)
        Which cameras see which voxels (:func:`~workbench.reconstruct.cvh._camera_vetoes`).
    """

    def __init__(self, cameras, distances, centres: np.ndarray, voxel: float, seen: np.ndarray):
        self.seen = np.asarray(seen, bool)
        self.shapes = [tuple(np.asarray(D).shape) for D in distances]
        self.pixels, self.radius, self.disc, self.foreground = [], [], [], []
        X = np.asarray(centres, np.float64)
        for c, (cam, D) in enumerate(zip(cameras, distances)):
            sn = self.seen[c]
            uv = np.zeros((len(X), 2), np.intp)
            r = 0
            if sn.any():
                p, z = cam.project(X[sn])
                H, W = self.shapes[c]
                uv[sn] = np.clip(np.rint(p), 0, [W - 1, H - 1]).astype(np.intp)
                foot = max(cam.K[0, 0], cam.K[1, 1]) * voxel / 2 * np.sqrt(3) / np.maximum(z, 1e-9)
                r = int(np.ceil(float(np.median(foot))))
            self.pixels.append(uv)
            self.radius.append(r)
            self.disc.append(cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            self.foreground.append(self.draw(c, sn) & (np.asarray(D) == 0))
        self.total = [int(f.sum()) for f in self.foreground]

    def draw(self, c: int, voxels: np.ndarray) -> np.ndarray:
        """The pixels of camera ``c`` that the ``voxels`` it sees cover.

        Parameters
        ----------
        c : int
        voxels : ndarray of bool, shape (M,)

        Returns
        -------
        ndarray of bool, shape (H, W)
            A splat of the voxels' rounded images dilated by the camera's disc, drawn in
            their bounding box.
        """
        shape = self.shapes[c]
        out = np.zeros(shape, bool)
        m = np.asarray(voxels, bool) & self.seen[c]
        if not m.any():
            return out
        u, v = self.pixels[c][m, 0], self.pixels[c][m, 1]
        r = self.radius[c]
        x0, x1 = max(0, int(u.min()) - r), min(shape[1], int(u.max()) + r + 1)
        y0, y1 = max(0, int(v.min()) - r), min(shape[0], int(v.max()) + r + 1)
        sub = np.zeros((y1 - y0, x1 - x0), np.uint8)
        sub[v - y0, u - x0] = 1
        out[y0:y1, x0:x1] = cv2.dilate(sub, self.disc[c]).view(bool)
        return out

    def coverage(self, c: int, drawn: np.ndarray) -> float:
        """The share of camera ``c``'s foreground pixels near the probe inside ``drawn``.

        Parameters
        ----------
        c : int
        drawn : ndarray of bool, shape (H, W)
            :meth:`draw` of a voxel subset.

        Returns
        -------
        float
            In [0, 1]; NaN when fewer than :data:`MIN_PIXELS` pixels are near the probe.
        """
        if self.total[c] < MIN_PIXELS:
            return float("nan")
        return float(np.count_nonzero(drawn & self.foreground[c])) / self.total[c]

    def gained(self, c: int, drawn: np.ndarray, voxels: np.ndarray, left: np.ndarray | None = None) -> float:
        """The share of camera ``c``'s foreground pixels near the probe that ``voxels`` cover and ``drawn`` does not.

        The pixels left uncovered by ``drawn`` are looked up in a k-d tree of the voxels'
        images (within the disc's radius): a sound camera's sole vetoes, added back,
        cover few of them, so no image is drawn for them.

        Parameters
        ----------
        c : int
        drawn : ndarray of bool, shape (H, W)
            :meth:`draw` of the hull.
        voxels : ndarray of bool, shape (M,)
            The voxels added.
        left : ndarray of int, shape (P, 2), optional
            ``np.argwhere`` of the foreground near the probe outside ``drawn`` (rows,
            columns), when known: the same for every set of voxels added to one hull.

        Returns
        -------
        float
            As :meth:`coverage`.
        """
        if self.total[c] < MIN_PIXELS:
            return float("nan")
        m = np.asarray(voxels, bool) & self.seen[c]
        if left is None:
            left = np.argwhere(self.foreground[c] & ~drawn)
        if not m.any() or len(left) == 0:
            return 0.0
        W = self.shapes[c][1]
        flat = np.unique(self.pixels[c][m, 1] * W + self.pixels[c][m, 0])   # each pixel once
        pts = np.stack([flat // W, flat % W], axis=1)                         # (row, col)
        d, _ = cKDTree(pts).query(left, distance_upper_bound=self.radius[c] + 0.5)
        return float(np.count_nonzero(np.isfinite(d))) / self.total[c]


def camera_harm(cover: SilhouetteCoverage, veto_in_use: np.ndarray, seen_in_use: np.ndarray, use: list[int],
                veto_all: np.ndarray, min_views: int) -> tuple[np.ndarray, np.ndarray]:
    """Each camera's harm to the silhouettes of the cameras in use: the largest, and the second largest.

    Parameters
    ----------
    cover : SilhouetteCoverage
        Of the probe of the cameras in use.
    veto_in_use, seen_in_use : ndarray of bool, shape (len(use), M)
        The probe's verdicts of the cameras in use (in ``use``'s order).
    use : list of int
        The cameras in use.
    veto_all : ndarray of bool, shape (C, M)
        Every camera's vetoes of the probe's voxels (those not in use too).
    min_views : int
        Cameras that must see a voxel of the hull.

    Returns
    -------
    harm : ndarray of float, shape (C,)
        For a camera in use: the largest share of another camera's foreground pixels
        near the probe that the hull without it covers and the hull does not (its sole
        vetoes given back, where enough others see them; exact: a voxel no other camera
        in use vetoes has at most its veto, so is in the probe). For a camera not in
        use: the largest share that the hull covers and the hull cut by its vetoes does
        not. NaN where no camera in use has :data:`MIN_PIXELS` pixels near the probe.
    second : ndarray of float, shape (C,)
        The same share for the camera it harms second most (0 with one other camera).
        A sound camera facing a wrongly framed one harms that one alone (giving back
        its vetoes covers some of the wrong camera's shifted silhouettes: the two see
        the same cut, from either side), the wrong one harms the others as well.
    """
    C = len(veto_all)
    n_veto = veto_in_use.sum(axis=0)
    n_seen = seen_in_use.sum(axis=0)
    hull = n_veto == 0
    drawn = {c: cover.draw(c, hull) for c in use}
    base = {c: cover.coverage(c, drawn[c]) for c in use}
    left = {c: np.argwhere(cover.foreground[c] & ~drawn[c]) for c in use}
    harm = np.full(C, np.nan)
    second = np.full(C, np.nan)
    for x in range(C):
        if x in use:
            j = use.index(x)
            add = (n_veto == 1) & veto_in_use[j] & (n_seen - seen_in_use[j] >= min_views)
            d = [cover.gained(c, drawn[c], add, left[c]) for c in use if c != x]
        else:
            cut = hull & ~veto_all[x]
            d = [base[c] - cover.coverage(c, cover.draw(c, cut)) for c in use]
        d = np.sort(np.asarray(d, float)[np.isfinite(d)])[::-1]
        if len(d):
            harm[x] = float(d[0])
            second[x] = float(d[1]) if len(d) > 1 else 0.0
    return harm, second
