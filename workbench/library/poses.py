"""The pose of every library state: root, link rotations, joints and facing.

A library state (:class:`~workbench.library.build.ShapeLibrary`) is one frame of one
resampled (and possibly mirrored) clip. What the histograms leave out, the body's pose, is
what a proxy is drawn from and what the automatic judge compares against the truth; this
module rebuilds the same clips, in the same state order, and keeps their poses.

Examples
--------
>>> from workbench.library.build import LibraryParams
>>> poses = library_poses(LibraryParams(clips=("walk",)))
>>> poses.joints.shape            # (states, links, 3)
(64, 15, 3)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workbench.library.mocap import Clip, load_clip, mirror, resample

__all__ = ["library_clips", "LibraryPoses", "library_poses", "yaw_of", "aligned_joints"]


def library_clips(params) -> list[Clip]:
    """The library's clips in state order: each clip resampled to ``params.rate_hz``,
    followed by its mirror when ``params.mirrored``.

    Parameters
    ----------
    params : LibraryParams
    """
    clips: list[Clip] = []
    for name in params.clips:
        c = resample(load_clip(name), params.rate_hz)
        clips.append(c)
        if params.mirrored and not name.endswith("~m"):
            clips.append(mirror(c))
    return clips


def yaw_of(forward: np.ndarray) -> np.ndarray:
    """Yaw (radians about +Z from +X) of forward vectors, shape (..., 3) -> (...)."""
    f = np.asarray(forward, dtype=float)
    return np.arctan2(f[..., 1], f[..., 0])


@dataclass(frozen=True)
class LibraryPoses:
    """Poses of every library state, on the library body.

    Attributes
    ----------
    labels : list of str
        Clip label per library clip (``name`` or ``name~m``).
    clip_start : ndarray of int, shape (C + 1,)
    root : ndarray, shape (S, 3)
        Root link position, metres, in the clip's own world (Z up).
    rotations : ndarray, shape (S, J, 4)
        The clip's link rotations (scipy quaternions; the root's in the clip's world).
    joints : ndarray, shape (S, J, 3)
        Link origins, metres, in the clip's world.
    facing : ndarray, shape (S,)
        Yaw of the root's forward (+X of its link frame), radians.
    skeleton : Skeleton
        The library body.
    """

    labels: list
    clip_start: np.ndarray
    root: np.ndarray
    rotations: np.ndarray
    joints: np.ndarray
    facing: np.ndarray
    skeleton: object

    @property
    def n_states(self) -> int:
        return len(self.root)

    def action(self, state) -> np.ndarray:
        """The action (clip name without the mirror mark) of each state, as str array."""
        names = np.array([lab.removesuffix("~m") for lab in self.labels])
        clip = np.searchsorted(self.clip_start, np.asarray(state), side="right") - 1
        return names[clip]

    def mirrored(self, state) -> np.ndarray:
        """True for states of mirrored clips."""
        m = np.array([lab.endswith("~m") for lab in self.labels])
        clip = np.searchsorted(self.clip_start, np.asarray(state), side="right") - 1
        return m[clip]


@lru_cache(maxsize=4)
def library_poses(params) -> LibraryPoses:
    """Poses of the states of the library built from ``params`` (cached per process).

    Parameters
    ----------
    params : LibraryParams
    """
    clips = library_clips(params)
    roots, rots, joints, facing = [], [], [], []
    for c in clips:
        fr = c.link_frames()
        roots.append(c.root_position)
        rots.append(c.rotations)
        joints.append(fr.positions)
        facing.append(yaw_of(fr.rotations[:, 0, :, 0]))
    counts = [c.n_frames for c in clips]
    return LibraryPoses(labels=[c.label for c in clips],
                        clip_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                        root=np.concatenate(roots), rotations=np.concatenate(rots), joints=np.concatenate(joints),
                        facing=np.concatenate(facing), skeleton=clips[0].skeleton)


def aligned_joints(joints: np.ndarray, root: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """Joints relative to the root, turned so that the facing points along +X.

    Root and heading alignment of the automatic judge: what is left is the pose.

    Parameters
    ----------
    joints : ndarray, shape (..., J, 3)
        Metres.
    root : ndarray, shape (..., 3)
        Metres.
    facing : ndarray, shape (...)
        Yaw, radians.

    Returns
    -------
    ndarray, shape (..., J, 3)
    """
    rel = np.asarray(joints, float) - np.asarray(root, float)[..., None, :]
    c, s = np.cos(-np.asarray(facing))[..., None], np.sin(-np.asarray(facing))[..., None]
    out = rel.copy()
    out[..., 0] = c * rel[..., 0] - s * rel[..., 1]
    out[..., 1] = s * rel[..., 0] + c * rel[..., 1]
    return out
