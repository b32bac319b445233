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

from workbench.library.body import humanoid_skeleton
from workbench.library.clips import load_clip
from workbench.library.joints import common_joints, yaw_of
from workbench.library.mocap import Clip, mirror, resample
from workbench.library.retarget import retarget_to_humanoid
from workbench.library.user import load_spec

__all__ = ["library_clips", "LibraryPoses", "library_poses"]


def library_clips(params) -> list[Clip]:
    """The library's clips in state order: each clip resampled to ``params.rate_hz``,
    followed by its mirror when ``params.mirrored``; the bundled clips, then the BVH ones.

    Parameters
    ----------
    params : LibraryParams
    """
    clips: list[Clip] = []
    loaded = [(name, load_clip(name)) for name in params.clips]
    loaded += [(spec.name, load_spec(spec)) for spec in getattr(params, "bvh", ())]
    for name, clip in loaded:
        c = resample(clip, params.rate_hz)
        clips.append(c)
        if params.mirrored and not name.endswith("~m"):
            clips.append(mirror(c))
    return clips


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
        The library body (BVH clips are retargeted onto it, :mod:`~workbench.library.retarget`).
    common : ndarray, shape (S, 13, 3), optional
        The common joints (:func:`~workbench.library.joints.common_joints`) of every state on the clip's own body
        (a BVH clip's own joints), metres: what the judge compares.
    clip_actions : list of str, optional
        The action each clip shows (a BVH clip's label), per clip.
    """

    labels: list
    clip_start: np.ndarray
    root: np.ndarray
    rotations: np.ndarray
    joints: np.ndarray
    facing: np.ndarray
    skeleton: object
    common: np.ndarray = None
    clip_actions: list = None

    @property
    def n_states(self) -> int:
        return len(self.root)

    def action(self, state) -> np.ndarray:
        """The action (clip name without the mirror mark) of each state, as str array."""
        names = np.array(self.clip_actions if self.clip_actions is not None
                         else [lab.removesuffix("~m") for lab in self.labels])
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
    roots, rots, joints, facing, common = [], [], [], [], []
    acts = params.actions() if hasattr(params, "actions") else {}
    for c0 in clips:
        common.append(common_joints(c0))
        c = retarget_to_humanoid(c0)
        fr = c.link_frames()
        roots.append(c.root_position)
        rots.append(c.rotations)
        joints.append(fr.positions)
        facing.append(yaw_of(fr.rotations[:, 0, :, 0]))
    counts = [c.n_frames for c in clips]
    return LibraryPoses(labels=[c.label for c in clips],
                        clip_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                        root=np.concatenate(roots), rotations=np.concatenate(rots), joints=np.concatenate(joints),
                        facing=np.concatenate(facing), skeleton=humanoid_skeleton(),
                        common=np.concatenate(common), clip_actions=[acts.get(c.name, c.name) for c in clips])
