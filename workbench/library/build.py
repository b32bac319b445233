"""The shape library: a histogram for every frame of a set of clips and their mirrors.

Every frame of every chosen clip (resampled to the scene's frame rate; one cycle of a
cyclic clip), and of its left/right mirror, is one library *state*. Each state gets the
shape histogram of the library body's voxelised volume, in the canonical frame, as the
reconstruction's volumes will (:func:`workbench.shape.histogram.sequence_histograms`).
The library also keeps the mean histogram m and the mean left and right scissor histograms
l and r of the key-pose detector (equation 10).

Builds are cached on disk keyed by their parameters, the bundled motion files' sizes and
times and the BVH files' sha256, so a second build with the same parameters loads in
milliseconds and an edited BVH file is built again.

BVH clips (:mod:`workbench.library.user`) get their body from their own bones
(:func:`~workbench.library.bvh.part_shapes`) and the same voxel size and histogram as the
humanoid's clips.

Examples
--------
>>> lib = build_library(LibraryParams(clips=("walk", "run"), rate_hz=25.0))
>>> lib.histograms.shape      # (states, 360)
(88, 360)
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.errors import DataError
from workbench.library.body import voxelize_body
from workbench.library.mocap import Clip, library_scissors
from workbench.shape.histogram import BINS, sequence_histograms

__all__ = ["LibraryParams", "ShapeLibrary", "build_library", "clip_histograms", "cache_dir",
           "DEFAULT_CLIPS", "SIDE_NONE", "SIDE_LEFT", "SIDE_RIGHT"]

DEFAULT_CLIPS = ("stand", "walk", "jog", "run")
"""The matching library of the paper's sequences: standing, walking, jogging, running."""

SIDE_NONE, SIDE_LEFT, SIDE_RIGHT = 0, 1, 2
_FORMAT = 3  # bump when the cached content changes meaning (3: BVH clips face by their hips)


@dataclass(frozen=True)
class LibraryParams:
    """What a library is built from.

    Attributes
    ----------
    clips : tuple of str
        Clip names (see :func:`workbench.library.clips.load_clip`).
    rate_hz : float
        Frame rate the clips are resampled to, Hz (the scene's rate).
    voxel : float
        Voxel edge for the body volume, metres (2 cm: MOCAP.md).
    mirrored : bool
        Add every clip's left/right mirror as states too.
    window_s, min_speed : float
        Heading window (s) and the speed (m/s) below which the facing is held.
    bins : tuple of int
        Histogram bins (r, theta, phi).
    bvh : tuple of BvhSpec
        BVH clips (:class:`~workbench.library.user.BvhSpec`; strings ``FILE[:A:B[:LABEL]]``
        and dicts are converted). Default: the clips added to the user's library
        (``workbench library add``). A name in ``clips`` that is one of the user's BVH
        clips moves here; a BVH clip named like one of ``clips`` (or another BVH clip) is
        renamed ``<name>_bvh`` (its label stays).
    """

    clips: tuple = DEFAULT_CLIPS
    rate_hz: float = 25.0
    voxel: float = 0.02
    mirrored: bool = True
    window_s: float = 0.3
    min_speed: float = 0.3
    bins: tuple = BINS
    bvh: tuple = field(default_factory=lambda: _user_specs())

    def __post_init__(self):
        from workbench.library.mocap import DEEPMIMIC_CLIPS
        from workbench.library.user import BvhSpec

        clips = tuple(self.clips)
        specs = [BvhSpec.coerce(b) for b in self.bvh]
        bundled = set(DEEPMIMIC_CLIPS) | {"stand", "jog"}
        moved = [c for c in clips if c.removesuffix("~m") not in bundled]
        if moved:
            user = {s.name: s for s in _user_specs()}
            for c in moved:
                if c in user and all(s.name != c for s in specs):
                    specs.append(user[c])
                elif c not in user and all(s.name != c for s in specs):
                    raise KeyError(f"no clip {c!r} in the library: bundled clips {', '.join(sorted(bundled))}; "
                                   f"the user's BVH clips: {', '.join(sorted(user)) or 'none'}")
            clips = tuple(c for c in clips if c not in moved)
        # a BVH clip named like a bundled clip of this library is renamed (labels stay)
        taken = {c.removesuffix("~m") for c in clips}
        for i, sp in enumerate(specs):
            if sp.name in taken:
                n, k = f"{sp.name}_bvh", 2
                while n in taken:
                    n, k = f"{sp.name}_bvh{k}", k + 1
                specs[i] = dataclasses.replace(sp, name=n)
            taken.add(specs[i].name)
        object.__setattr__(self, "clips", clips)
        object.__setattr__(self, "bvh", tuple(specs))
        object.__setattr__(self, "bins", tuple(self.bins))

    def actions(self) -> dict:
        """Clip name -> the action it shows (a BVH clip's label; a bundled clip's name)."""
        out = {c.removesuffix("~m"): c.removesuffix("~m") for c in self.clips}
        out.update({s.name: s.label for s in self.bvh})
        return out

    def key(self) -> str:
        """Cache key: a hash of the parameters, the format and the source files."""
        from workbench.library.bundle import data_path
        from workbench.library.mocap import DEEPMIMIC_CLIPS

        src = []
        for c in sorted({c.removesuffix("~m") for c in self.clips} | {"walk", "run"}):
            if c in DEEPMIMIC_CLIPS:
                st = (data_path() / "data" / "motions" / f"humanoid3d_{c}.txt").stat()
                src.append((c, st.st_size, int(st.st_mtime)))
        from workbench.library.user import file_sha256

        src += [(b.name, file_sha256(b.path)) for b in self.bvh]  # BVH clips: by content
        from workbench.keys import params_key

        return params_key({"params": dataclasses.asdict(self), "format": _FORMAT, "src": src})


@dataclass
class ShapeLibrary:
    """Histograms of every library state.

    Attributes
    ----------
    params : LibraryParams
    histograms : ndarray, shape (S, n_bins) float32
        One flattened histogram per state, each summing to 1.
    clip_labels : list of str, length C
        ``name`` or ``name~m`` (mirrored) per library clip.
    clip_start : ndarray of int, shape (C + 1,)
        States of clip c are ``clip_start[c]:clip_start[c + 1]``.
    clip_loop : list of str, length C
        'wrap' (the last state is followed by the first) or 'none'.
    state_clip, state_frame : ndarray of int, shape (S,)
        Clip index and frame (at ``params.rate_hz``) of every state.
    state_side : ndarray of int8, shape (S,)
        ``SIDE_LEFT`` / ``SIDE_RIGHT`` at scissor frames, else ``SIDE_NONE``.
    mean, left, right : ndarray, shape (n_bins,) float32
        m, l and r of equation 10: the mean of all states, of the left and of the right
        scissor states.
    """

    params: LibraryParams
    histograms: np.ndarray
    clip_labels: list
    clip_start: np.ndarray
    clip_loop: list
    state_clip: np.ndarray
    state_frame: np.ndarray
    state_side: np.ndarray
    mean: np.ndarray = field(default=None)
    left: np.ndarray = field(default=None)
    right: np.ndarray = field(default=None)

    def __post_init__(self):
        H = self.histograms
        if self.mean is None:
            self.mean = H.mean(0).astype(np.float32)
        if self.left is None:
            self.left = _mean_or_nan(H[self.state_side == SIDE_LEFT])
        if self.right is None:
            self.right = _mean_or_nan(H[self.state_side == SIDE_RIGHT])

    @property
    def n_states(self) -> int:
        return len(self.histograms)

    def state_label(self, s: int) -> str:
        """``clip:frame`` of state s, e.g. ``walk~m:12``."""
        return f"{self.clip_labels[self.state_clip[s]]}:{self.state_frame[s]}"

    def clip_states(self, label: str) -> slice:
        c = self.clip_labels.index(label)
        return slice(int(self.clip_start[c]), int(self.clip_start[c + 1]))

    def save(self, path: str | Path) -> None:
        """Write as one ``.npz`` atomically (temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"params": dataclasses.asdict(self.params), "clip_labels": self.clip_labels,
                "clip_loop": self.clip_loop, "format": _FORMAT}
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, meta=json.dumps(meta), histograms=self.histograms, clip_start=self.clip_start,
                         state_clip=self.state_clip, state_frame=self.state_frame, state_side=self.state_side,
                         mean=self.mean, left=self.left, right=self.right)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | Path) -> ShapeLibrary:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrs = {k: z[k] for k in z.files if k != "meta"}
        except (OSError, ValueError, KeyError) as e:
            raise DataError(path, f"not a readable shape library: {e}") from None
        if meta.get("format") != _FORMAT:
            raise DataError(path, f"field 'format': {meta.get('format')} is not {_FORMAT}")
        p = meta["params"]
        params = LibraryParams(**{**p, "clips": tuple(p["clips"]), "bins": tuple(p["bins"]),
                                  "bvh": tuple(p.get("bvh", ()))})
        return cls(params=params, clip_labels=meta["clip_labels"], clip_loop=meta["clip_loop"], **arrs)


def _user_specs() -> tuple:
    from workbench.library.user import user_specs

    return user_specs()


def _mean_or_nan(H: np.ndarray) -> np.ndarray:
    if len(H) == 0:
        return np.full(H.shape[1], np.nan, dtype=np.float32)
    return H.mean(0).astype(np.float32)


def cache_dir() -> Path:
    """Where built libraries are cached: ``$WORKBENCH_CACHE`` or ``~/.cache/workbench``."""
    return Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "workbench"))


def _facing(clip: Clip) -> np.ndarray:
    """The body's forward in the world, per frame, shape (F, 3).

    The humanoid's root faces +X of its link frame; a BVH rig's root frame is its file's,
    whatever way the rig faces, so its forward comes from its hips and shoulders
    (:func:`~workbench.library.joints.common_facing`).
    """
    from workbench.library.retarget import is_humanoid

    if is_humanoid(clip.skeleton):
        return clip.link_frames().rotations[:, 0, :, 0]
    from workbench.library.joints import common_facing

    yaw = common_facing(clip)
    return np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)


def clip_histograms(clip: Clip, voxel: float = 0.02, window_s: float = 0.3, min_speed: float = 0.3,
                    bins=BINS) -> np.ndarray:
    """Shape histograms of every frame of a clip's body volume, shape (F, n_bins) float32.

    The heading comes from the volume centroid's path, as for reconstructed players; where
    the body barely moves (below ``min_speed``) the root's facing is used, since a library
    clip's facing is known (a reconstruction holds its last heading instead).
    """
    fr = clip.link_frames()
    pts = [voxelize_body(clip.skeleton, fr, voxel, t).points() for t in range(clip.n_frames)]
    disp = clip.cycle_displacement if clip.loop == "wrap" else None
    H, _, _ = sequence_histograms(pts, clip.rate_hz if clip.n_frames > 1 else 25.0, window_s, min_speed,
                                  fallback=_facing(clip), cycle_displacement=disp, bins=bins)
    return H


def build_library(params: LibraryParams = LibraryParams(), cache: bool = True, progress=None) -> ShapeLibrary:
    """Build (or load from the cache) the shape library for ``params``.

    Parameters
    ----------
    params : LibraryParams
    cache : bool
        Read and write the on-disk cache (:func:`cache_dir`).
    progress : callable, optional
        Called as ``progress(done, total, label)`` after each clip.
    """
    path = cache_dir() / "library" / f"{params.key()}.npz"
    if cache and path.exists():
        try:
            return ShapeLibrary.load(path)
        except DataError:
            path.unlink(missing_ok=True)  # a stale or damaged cache entry: rebuild it
    from workbench.library.poses import library_clips

    clips = library_clips(params)
    Hs, labels, loops, sclip, sframe, sside = [], [], [], [], [], []
    for ci, c in enumerate(clips):
        H = clip_histograms(c, params.voxel, params.window_s, params.min_speed, params.bins)
        side = np.zeros(c.n_frames, dtype=np.int8)
        for s in library_scissors(c):
            side[s.frame] = SIDE_LEFT if s.side == "left" else SIDE_RIGHT
        Hs.append(H)
        labels.append(c.label)
        loops.append(c.loop)
        sclip.append(np.full(c.n_frames, ci))
        sframe.append(np.arange(c.n_frames))
        sside.append(side)
        if progress:
            progress(ci + 1, len(clips), c.label)
    counts = [len(h) for h in Hs]
    lib = ShapeLibrary(params=params, histograms=np.concatenate(Hs).astype(np.float32), clip_labels=labels,
                       clip_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), clip_loop=loops,
                       state_clip=np.concatenate(sclip).astype(np.int64),
                       state_frame=np.concatenate(sframe).astype(np.int64), state_side=np.concatenate(sside))
    if cache:
        lib.save(path)
    return lib
