"""Memory the carving of a frame will take, estimated before any frame is carved.

The hull is carved coarse to fine, and every voxel a coarse level keeps becomes eight at
the next. Mattes that are wrong in a gross way (all foreground, inverted) keep the whole
carving region: at 2 cm a pitch is 10^9 voxels and the carving asks for many GiB a frame,
then dies. :func:`carve_memory_estimate` carves the coarsest levels of a few sample frames
(milliseconds each), scales what they keep to the finest voxel (8 children per level, an
upper bound: what the coarse level keeps contains what the finest keeps) and multiplies by
the bytes a voxel costs while carving. :func:`check_carve_memory` refuses, naming the
mattes and the estimate, when that exceeds the limit: half of the memory available now,
split over the workers, unless ``WORKBENCH_MAX_MEMORY_GB`` (``--max-memory``) says otherwise.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from workbench.reconstruct.sources import MATTE_SOURCES

__all__ = ["carve_memory_estimate", "check_carve_memory", "check_views", "memory_limit_bytes", "MEMORY_ENV", "BYTES_PER_VOXEL"]

MEMORY_ENV = "WORKBENCH_MAX_MEMORY_GB"

#: bytes per finest-level voxel while a level is carved: integer indices and their
#: children (2 x 12), voxel centres (24), per-camera projections and look-ups (~40),
#: seen / veto counts (4), masks (8); plus 1 byte per camera (the pending flags)
BYTES_PER_VOXEL = 112

#: levels carved for the estimate (the coarsest ones)
PROBE_LEVELS = 3


def available_bytes() -> int | None:
    """``MemAvailable`` of /proc/meminfo, bytes (None where it cannot be read)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def memory_limit_bytes(workers: int = 1) -> int:
    """The most one frame's carving may take, bytes.

    ``WORKBENCH_MAX_MEMORY_GB`` (GiB, for the whole command) when set, else half the
    memory available now; either split over ``workers`` frames carved at once.
    """
    from workbench.errors import DataError

    text = os.environ.get(MEMORY_ENV, "").strip()
    if text:
        try:
            gb = float(text)
        except ValueError:
            gb = float("nan")
        if not np.isfinite(gb) or gb <= 0:
            raise DataError(MEMORY_ENV, f"must be a number of GiB > 0, got {text!r}")
        total = gb * 2 ** 30
    else:
        avail = available_bytes()
        total = 0.5 * avail if avail else 8 * 2 ** 30
    return int(total / max(1, int(workers)))


def carve_memory_estimate(session, params, frames=None) -> dict:
    """Upper bound of the finest voxels and bytes one frame's carving takes.

    Parameters
    ----------
    session : Session
    params : ReconstructParams
    frames : sequence of int, optional
        Frames to sample (default: first, middle and last).

    Returns
    -------
    dict
        ``voxels`` (upper bound of finest-level voxels, the worst sampled frame),
        ``bytes``, ``frame`` (the worst one), ``frames`` (sampled).
    """
    from workbench.reconstruct.cvh import conservative_visual_hull, distance_to_foreground

    cvh = params.cvh
    levels = max(1, int(cvh.levels))
    probe_levels = min(PROBE_LEVELS, levels)
    scale = 2 ** (levels - probe_levels)             # finest voxels per probe voxel edge
    probe = dataclasses.replace(cvh, voxel=cvh.voxel * scale, levels=probe_levels, consensus=False,
                                exclude_cameras=False, skip_interior=False)
    T = session.n_frames
    if frames is None:
        frames = sorted({0, T // 2, T - 1})
    arr = session.array(MATTE_SOURCES[params.mattes])
    worst, worst_t = 0, frames[0]
    for t in frames:
        cams = [session.camera(c, t) for c in range(session.n_cameras)]
        mattes = [np.asarray(arr[t, c]) != 0 for c in range(session.n_cameras)]
        hull = conservative_visual_hull(cams, mattes, probe, distances=[distance_to_foreground(m) for m in mattes])
        n = len(hull) * scale ** 3
        if n > worst:
            worst, worst_t = n, t
    per_voxel = BYTES_PER_VOXEL + session.n_cameras
    return {"voxels": int(worst), "bytes": int(worst * per_voxel), "frame": int(worst_t), "frames": list(frames)}


def check_carve_memory(session, params, workers: int = 1) -> dict:
    """Refuse, before carving, a reconstruction whose frames would not fit in memory.

    Raises
    ------
    DataError
        Naming the mattes, the frame, the estimate and the limit, and how to raise it.
    """
    from workbench.errors import DataError

    est = carve_memory_estimate(session, params)
    limit = memory_limit_bytes(workers)
    est["limit_bytes"] = limit
    if est["bytes"] > limit:
        gib = 2 ** 30
        src = MATTE_SOURCES[params.mattes]
        raise DataError(session.path / "arrays.zarr" / src,
                        f"carving would take about {est['bytes'] / gib:.1f} GiB a frame (frame {est['frame']}: up to "
                        f"{est['voxels']:,} voxels of {params.cvh.voxel * 100:g} cm kept by the mattes '{src}'), above "
                        f"the limit of {limit / gib:.1f} GiB a frame{' per worker' if workers > 1 else ''}; "
                        f"check the mattes (mostly foreground?), use a coarser --voxel, fewer --workers, or raise "
                        f"the limit with --max-memory GB ({MEMORY_ENV})")
    return est


def check_views(session, params) -> None:
    """Refuse parameters the session's cameras cannot satisfy (before any carving).

    Raises
    ------
    ParameterError
        ``min_views`` above the number of cameras: every voxel would be carved away.
    """
    from workbench.errors import ParameterError

    if params.cvh.min_views > session.n_cameras:
        raise ParameterError(session.session_file, "cvh.min_views (--min-views)",
                             f"is {params.cvh.min_views} but the session has {session.n_cameras} cameras: "
                             "no voxel could be kept")
