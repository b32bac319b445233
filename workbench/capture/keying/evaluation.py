"""Evaluation of mattes against the synthetic truth: IoU, boundary error, precision and recall.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.errors import DataError

__all__ = ["matte_iou", "boundary_error_px", "steward_mask", "evaluate_keying", "unusable_frames"]


def matte_iou(pred: np.ndarray, truth: np.ndarray, ignore: np.ndarray | None = None) -> float:
    """Intersection over union of two mattes (any matching shapes); 1.0 when both are empty.

    Parameters
    ----------
    pred, truth : ndarray of bool, shape (..., H, W)
    ignore : ndarray of bool, optional
        Pixels left out of both.

    Returns
    -------
    float
    """
    p, g = np.asarray(pred, bool), np.asarray(truth, bool)
    if p.shape != g.shape:
        raise DataError("matte_iou", f"prediction {p.shape} and truth {g.shape} differ in shape")
    if ignore is not None:
        keep = ~np.broadcast_to(np.asarray(ignore, bool), p.shape)
        p, g = p & keep, g & keep
    union = np.count_nonzero(p | g)
    return 1.0 if union == 0 else np.count_nonzero(p & g) / union


def _boundary(m: np.ndarray) -> np.ndarray:
    """Inner boundary: foreground pixels with a 4-neighbour in the background (or the image edge)."""
    import cv2

    m8 = m.astype(np.uint8)
    er = cv2.erode(m8, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), borderType=cv2.BORDER_CONSTANT,
                   borderValue=0)
    return (m8 > 0) & (er == 0)


def _boundary_distances(pred: np.ndarray, truth: np.ndarray, ignore=None):
    """Distances (px) from each boundary pixel of one matte to the other's boundary, both ways."""
    import cv2

    bp, bt = _boundary(pred), _boundary(truth)
    if ignore is not None:
        bp &= ~ignore
        bt &= ~ignore
    if not bp.any() or not bt.any():
        return None, None, int(bp.sum()), int(bt.sum())
    dt_t = cv2.distanceTransform((~bt).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    dt_p = cv2.distanceTransform((~bp).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dt_t[bp], dt_p[bt], int(bp.sum()), int(bt.sum())


def boundary_error_px(pred: np.ndarray, truth: np.ndarray, ignore: np.ndarray | None = None) -> float:
    """Mean symmetric distance between the boundaries of two mattes, pixels.

    The boundary of a matte is its foreground pixels with a background 4-neighbour; each
    boundary pixel of either matte contributes its distance to the nearest boundary pixel
    of the other (``cv2.distanceTransform``, exact Euclidean), and the result is the mean
    over both sets. A clutter blob far from any player adds its distance, so this also
    measures clutter; :func:`evaluate_keying` reports the median as well.

    Parameters
    ----------
    pred, truth : ndarray of bool, shape (H, W)
    ignore : ndarray of bool, shape (H, W), optional
        Boundary pixels here are left out.

    Returns
    -------
    float
        Pixels; 0.0 when both mattes are empty, ``inf`` when only one is.
    """
    p, g = np.asarray(pred, bool), np.asarray(truth, bool)
    if p.shape != g.shape or p.ndim != 2:
        raise DataError("boundary_error_px", f"prediction {p.shape} and truth {g.shape} must be the same (H, W)")
    a, b, na, nb = _boundary_distances(p, g, ignore)
    if a is None:
        return 0.0 if na == 0 and nb == 0 else float("inf")
    return float((a.sum() + b.sum()) / (len(a) + len(b)))


def steward_mask(session, t: int, c: int, radius_m: float = 0.7, height_m: float = 2.2, pad_px: int = 3
                 ) -> np.ndarray | None:
    """Pixels that may show a pitch-side steward (synthetic sessions), or None if there are none.

    Stewards (``meta["phantoms"]`` of kind ``steward``) are real people in the footage,
    so they key as foreground, but they are not in the truth mattes. The mask is the
    bounding box of a cylinder of ``radius_m`` x ``height_m`` at each steward's position
    (interpolated between its start and end), seen by the true camera, padded.
    """
    phs = [p for p in session.meta.get("phantoms", []) if p.get("kind") == "steward"]
    if not phs:
        return None
    cams = session.cameras_true or session.cameras
    cam = cams[c].at(t)
    W, H = cam.size
    out = np.zeros((H, W), bool)
    T = max(session.n_frames - 1, 1)
    th = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1) * radius_m
    for p in phs:
        a, b = np.asarray(p["start"], float), np.asarray(p["end"], float)
        pos = a + (b - a) * (t / T)
        X = np.concatenate([np.c_[pos[:2] + ring, np.zeros(len(ring))], np.c_[pos[:2] + ring, np.full(len(ring), height_m)]])
        uv, z = cam.project(X)
        if (z <= 0).any():
            continue
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - pad_px
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + pad_px
        if x1 < 0 or y1 < 0 or x0 >= W or y0 >= H:
            continue
        out[max(y0, 0):min(y1 + 1, H), max(x0, 0):min(x1 + 1, W)] = True
    return out


class _Acc:
    """Pooled counts of one camera (or a group) over frames."""

    BINS = np.arange(0, 2001) * 0.25  # distance histogram, 0.25 px bins up to 500 px

    def __init__(self):
        self.tp = self.fp = self.fn = 0
        self.dsum = 0.0
        self.dn = 0
        self.hist = np.zeros(len(self.BINS), np.int64)
        self.frames = 0
        self.empty_side = 0

    def add(self, p, g, ignore=None):
        if ignore is not None:
            p, g = p & ~ignore, g & ~ignore
        self.tp += int(np.count_nonzero(p & g))
        self.fp += int(np.count_nonzero(p & ~g))
        self.fn += int(np.count_nonzero(~p & g))
        a, b, na, nb = _boundary_distances(p, g, ignore)
        self.frames += 1
        if a is None:
            self.empty_side += int((na == 0) != (nb == 0))
            return
        d = np.concatenate([a, b])
        self.dsum += float(d.sum())
        self.dn += len(d)
        self.hist += np.bincount(np.minimum((d / 0.25).astype(np.int64), len(self.BINS) - 1),
                                 minlength=len(self.BINS))

    def merge(self, o: _Acc):
        for k in ("tp", "fp", "fn", "dsum", "dn", "frames", "empty_side"):
            setattr(self, k, getattr(self, k) + getattr(o, k))
        self.hist += o.hist

    def result(self) -> dict:
        if self.frames == 0:
            nan = float("nan")
            return {"iou": nan, "precision": nan, "recall": nan, "boundary_px": nan, "boundary_median_px": nan,
                    "frames": 0, "frames_one_side_empty": 0}
        union = self.tp + self.fp + self.fn
        med = float("nan")
        if self.dn:
            k = int(np.searchsorted(np.cumsum(self.hist), 0.5 * self.dn))
            med = float(self.BINS[min(k, len(self.BINS) - 1)] + 0.125)
        return {"iou": self.tp / union if union else 1.0,
                "precision": self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0,
                "recall": self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0,
                "boundary_px": self.dsum / self.dn if self.dn else float("nan"),
                "boundary_median_px": med,
                "frames": self.frames, "frames_one_side_empty": self.empty_side}


def unusable_frames(session, c: int, kinds=("motion_blur",)) -> set:
    """Frames of camera ``c`` inside the session's unusable windows of the given kinds (synthetic sessions).

    ``meta["unusable"]`` lists windows ``{"camera", "start", "stop", "kind"}``; a
    motion-blurred camera smears its footage (its exact matte is sharp), a wrong framing
    is a calibration error only.
    """
    out = set()
    for w in session.meta.get("unusable", []) or []:
        if int(w.get("camera", -1)) == c and w.get("kind") in kinds:
            out.update(range(int(w["start"]), int(w["stop"])))
    return out


def evaluate_keying(session, keyed, frames=None, cameras=None, stewards: bool = True,
                    skip_unusable: bool = True) -> dict:
    """Mattes against the exact truth: IoU, boundary error, precision, recall per camera.

    Parameters
    ----------
    session : workbench.session.model.Session
        A synthetic session (``mattes_true``).
    keyed : ndarray of bool, shape (T', C', H, W), or str
        Mattes aligned with ``frames`` x ``cameras`` (e.g. from :func:`key_session` with
        the same arguments), or the name of a session array (``"mattes"``: the degraded
        truth), read at those frames and cameras.
    frames : sequence of int, optional
        Default all.
    cameras : sequence of int or str, optional
        Default all.
    stewards : bool
        Also report every figure with the stewards' pixels left out (``no_stewards``):
        stewards are foreground in the footage and in the degraded mattes, not in the truth.
    skip_unusable : bool
        Leave out the frames of a camera's motion-blur windows (:func:`unusable_frames`:
        flagged unusable in the session; their footage is smeared, their truth sharp).
        The number left out is reported as ``frames_skipped``.

    Returns
    -------
    dict
        ``{"cameras": {name: {"kind", "iou", "precision", "recall", "boundary_px",
        "boundary_median_px", "frames", ..., "no_stewards": {...}}}, "summary": {"static":
        {...}, "operator": {...}, "all": {...}}}``; IoU, precision and recall pool the
        pixels over frames; ``boundary_px`` is the mean symmetric boundary distance over
        all boundary pixels of all frames (pixels), ``boundary_median_px`` its median.
    """
    T = session.n_frames
    cams = [session.camera_index(c) for c in (cameras if cameras is not None else range(session.n_cameras))]
    sel = sorted(set(int(t) for t in (frames if frames is not None else range(T))))
    if session.mattes_true is None:
        raise DataError(session.path, "no 'mattes_true' array: evaluation needs a synthetic session")
    if isinstance(keyed, str):
        arr = session.array(keyed)
        get = lambda i, t, j, c: np.asarray(arr[t, c]).astype(bool)  # noqa: E731
    else:
        keyed = np.asarray(keyed)
        if keyed.shape[:2] != (len(sel), len(cams)):
            raise DataError("evaluate_keying", f"keyed mattes have shape {keyed.shape}, expected "
                                               f"({len(sel)}, {len(cams)}, H, W) for the frames and cameras asked")
        get = lambda i, t, j, c: keyed[i, j].astype(bool, copy=False)  # noqa: E731
    per, per_ns, skipped = {}, {}, {}
    for j, c in enumerate(cams):
        acc, acc_ns = _Acc(), _Acc()
        bad = unusable_frames(session, c) if skip_unusable else set()
        skipped[c] = 0
        for i, t in enumerate(sel):
            if t in bad:
                skipped[c] += 1
                continue
            p = get(i, t, j, c)
            g = np.asarray(session.matte(t, c, true=True)).astype(bool)
            if p.shape != g.shape:
                raise DataError("evaluate_keying", f"camera {c} frame {t}: matte {p.shape}, truth {g.shape}")
            acc.add(p, g)
            if stewards:
                acc_ns.add(p, g, steward_mask(session, t, c))
        per[c], per_ns[c] = acc, acc_ns
    out = {"cameras": {}, "summary": {}}
    for c in cams:
        name = session.camera_names[c]
        r = {"kind": session.cameras[c].kind, **per[c].result(), "frames_skipped": skipped[c]}
        if stewards:
            r["no_stewards"] = per_ns[c].result()
        out["cameras"][name] = r
    groups = {"static": [c for c in cams if session.cameras[c].kind == "static"],
              "operator": [c for c in cams if session.cameras[c].kind != "static"], "all": cams}
    for g, members in groups.items():
        if not members:
            continue
        a, b = _Acc(), _Acc()
        for c in members:
            a.merge(per[c])
            b.merge(per_ns[c])
        r = {"cameras": len(members), **a.result()}
        if stewards:
            r["no_stewards"] = b.result()
        # the mean of the per-camera IoUs as well as the pooled one
        ious = [per[c].result()["iou"] for c in members if per[c].frames]
        r["iou_mean_of_cameras"] = float(np.mean(ious)) if ious else float("nan")
        out["summary"][g] = r
    return out
