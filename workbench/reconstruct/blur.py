"""Motion-blurred cameras: found from their mattes, kept with a wider tolerance.

A broadcast camera on a whip pan smears its image along the pan for a few frames. Its
matte, a threshold of the smeared image, still covers the bodies (wider along the smear),
but every structure narrower than about a third of the smear along its direction is gone:
a distant player's torso, an arm. A conservative hull that trusts the camera carves those
parts away; leaving it out loses what it does see. So it is kept and *down-weighted*: its
tolerance grows by about half the smear (:func:`widened_distances`), the matte's
dilation by that radius.

The sign of a smear is a floor on the matte's chords along one direction. Thresholding a
line-kernel blur of length ``L`` at a share ``s`` of it leaves, along that direction, no
run of foreground shorter than ``(1 - 2 s) L + w`` (``w`` the original run's width):
every chord along the smear is long. A sharp matte has short chords in every direction
(thin limbs, ragged boundaries, keying specks). :func:`chord_floor` measures, on a fixed
sample of foreground pixels, the chord through each along 16 directions, picks the
direction with the fewest short chords, and takes the 5th percentile of the chords
along it (the floor, pixels) and of the same chords in metres (divided by the pixels
per metre at the depth where the pixel's ray meets the players' mid-height plane). How
long a body's chords are in metres does not depend on the camera, so a camera is taken
to be blurred when its floor in metres is well above the other cameras' floors of the
same frame (:func:`blurred_cameras`): a crowd of smooth convex bodies has a high floor
in every camera, and none of them is singled out.

Examples
--------
>>> found = blurred_cameras(cameras, mattes, CVHParams())             # doctest: +SKIP
>>> distances = widened_distances(distances, found)                   # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from workbench.capture.camera import Camera

__all__ = ["chord_floor", "blurred_cameras", "widened_distances", "BODY_MID_HEIGHT_M"]

BODY_MID_HEIGHT_M = 0.9
"""Height (m) of the plane where a foreground pixel's ray is taken to meet its body."""

_DIRECTIONS = 16
_REACH_PX = 16
_SAMPLES = 1024
_SHORT_PX = 8


def chord_floor(matte: np.ndarray, camera: Camera | None = None, samples: int = _SAMPLES,
                reach_px: int = _REACH_PX, short_px: float = _SHORT_PX) -> dict | None:
    """The floor of a matte's chords along its least-broken direction.

    Parameters
    ----------
    matte : ndarray of bool, shape (H, W)
    camera : Camera, optional
        The frame's camera: gives the floor in metres too (pixels per metre ``f / depth``
        at the point where each sampled pixel's ray meets the plane
        ``Z = BODY_MID_HEIGHT_M``).
    samples : int
        Foreground pixels sampled (a fixed pseudo-random subset: the same matte gives
        the same answer).
    reach_px : int
        Steps walked each way along a direction; chords are at most ``2 reach_px + 1``
        pixels.
    short_px : float
        A chord shorter than this is short (8: a 12 px smear, the least that carves
        thin limbs, leaves no chord shorter than 8.4 px along it).

    Returns
    -------
    dict or None
        ``direction_rad`` (image angle of the direction, [0, pi), x right, y down),
        ``short_share`` (share of the sampled pixels whose chord along it is short),
        ``floor_px`` and ``floor_m`` (5th percentiles of the chords along it, pixels
        and metres; ``floor_m`` None without a camera or where no ray meets the plane),
        ``samples``. None when the matte has fewer than 200 foreground pixels.
    """
    m = np.asarray(matte) != 0
    H, W = m.shape
    flat = np.flatnonzero(m.reshape(-1))
    if len(flat) < 200:
        return None
    if len(flat) > samples:
        flat = np.sort(flat[np.random.default_rng(0).choice(len(flat), samples, replace=False)])
    ys, xs = np.divmod(flat, W)
    th = np.arange(_DIRECTIONS) * np.pi / _DIRECTIONS
    steps = np.arange(1, reach_px + 1)
    # the matte framed by reach_px of background: a walk off the image meets background
    # there, with no bounds tests (the same chords as testing the bounds)
    Wp = W + 2 * reach_px
    mp = np.pad(m, reach_px).reshape(-1)
    base = (ys + reach_px) * Wp + (xs + reach_px)                                       # (N,)
    chord = np.ones((_DIRECTIONS, len(flat)), np.int32)
    for sign in (1, -1):
        du = np.rint(sign * steps[None, :] * np.cos(th)[:, None]).astype(np.intp)     # (D, R)
        dv = np.rint(sign * steps[None, :] * np.sin(th)[:, None]).astype(np.intp)
        fg = mp[base[None, :, None] + (dv * Wp + du)[:, None, :]]                       # (D, N, R)
        # steps before the first background pixel: the first False, or reach_px if none
        first = fg.argmin(axis=2)
        chord += np.where(fg[:, :, 0] & (first == 0), reach_px, first).astype(np.int32)
    short = (chord < short_px).mean(axis=1)
    j = int(np.argmin(short))
    out = {"direction_rad": float(th[j]), "short_share": float(short[j]),
           "floor_px": float(np.percentile(chord[j], 5)), "floor_m": None, "samples": int(len(flat))}
    if camera is not None:
        g = camera.ground_points(np.stack([xs, ys], axis=1).astype(float), BODY_MID_HEIGHT_M)
        depth = (g @ np.asarray(camera.R).T + np.asarray(camera.t))[:, 2]
        ok = np.isfinite(depth) & (depth > 0)
        if ok.sum() >= 0.5 * len(flat):
            px_per_m = max(camera.K[0, 0], camera.K[1, 1]) / depth[ok]
            out["floor_m"] = float(np.percentile(chord[j][ok] / px_per_m, 5))
    return out


def blurred_cameras(cameras: list[Camera], mattes, params, floors: list | None = None) -> dict[int, dict]:
    """The cameras of a frame whose mattes look motion blurred, and how much to widen them.

    A camera is blurred when its chord floor (:func:`chord_floor`) is at least
    ``params.blur_min_px`` pixels and, in metres, at least ``params.blur_ratio`` times
    the median floor of the other cameras (at least two of them measured): the same
    bodies look much thicker along one direction in it than in the others.

    Parameters
    ----------
    cameras : list of Camera
    mattes : sequence of ndarray, each (H, W) bool
    params : CVHParams
        ``blur_min_px``, ``blur_ratio``, ``blur_widen`` (pixels of tolerance per pixel
        of floor) and ``blur_max_widen_px``.
    floors : list of dict or None, optional
        :func:`chord_floor` of each camera's matte, already measured (default: measured here).

    Returns
    -------
    dict
        camera index -> ``{"widen_px", "floor_px", "floor_m", "others_floor_m",
        "direction_rad", "short_share", "left_out"}`` for each blurred camera;
        ``left_out``: its floor is at least ``params.blur_drop_m`` metres (a smear about
        as long as a player is wide: the hull leaves it out for the frame instead of
        widening it).
    """
    if floors is None:
        floors = [chord_floor(m, cam) for cam, m in zip(cameras, mattes)]
    metric = np.array([np.nan if (f is None or f["floor_m"] is None) else f["floor_m"] for f in floors])
    out = {}
    for c, f in enumerate(floors):
        if f is None or not np.isfinite(metric[c]) or f["floor_px"] < params.blur_min_px:
            continue
        others = np.delete(metric, c)
        others = others[np.isfinite(others)]
        if len(others) < 2:
            continue
        ref = float(np.median(others))
        if metric[c] >= params.blur_ratio * ref:
            out[c] = {"widen_px": round(min(params.blur_widen * f["floor_px"], params.blur_max_widen_px), 2),
                      "floor_px": f["floor_px"], "floor_m": round(float(metric[c]), 4),
                      "others_floor_m": round(ref, 4), "direction_rad": round(f["direction_rad"], 3),
                      "short_share": round(f["short_share"], 4),
                      "left_out": bool(params.blur_drop_m > 0 and metric[c] >= params.blur_drop_m)}
    return out


def widened_distances(distances: list[np.ndarray], blurred: dict[int, dict]) -> list[np.ndarray]:
    """Distance maps with each blurred camera's tolerance widened: ``max(D - widen, 0)``.

    The distance to the matte dilated by ``widen_px`` (exactly, for a Euclidean
    distance; within the chamfer's error for :func:`distance_to_foreground`'s), so the
    carving, its bounds and the camera check all see the widened camera.

    Parameters
    ----------
    distances : list of ndarray, each (H, W) float32
    blurred : dict
        :func:`blurred_cameras`.

    Returns
    -------
    list of ndarray
        A new list; the maps of cameras not blurred are the same objects.
    """
    out = list(distances)
    for c, b in blurred.items():
        out[c] = np.maximum(out[c] - np.float32(b["widen_px"]), np.float32(0))
    return out
