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
from workbench.library.mocap import Clip, load_clip, mirror, resample

__all__ = ["library_clips", "LibraryPoses", "library_poses", "yaw_of", "aligned_joints", "common_joints",
           "facing_of_common", "common_facing", "aligned_common", "COMMON_MIRROR"]


def library_clips(params) -> list[Clip]:
    """The library's clips in state order: each clip resampled to ``params.rate_hz``,
    followed by its mirror when ``params.mirrored``; the bundled clips, then the BVH ones.

    Parameters
    ----------
    params : LibraryParams
    """
    from workbench.library.user import load_spec

    clips: list[Clip] = []
    loaded = [(name, load_clip(name)) for name in params.clips]
    loaded += [(spec.name, load_spec(spec)) for spec in getattr(params, "bvh", ())]
    for name, clip in loaded:
        c = resample(clip, params.rate_hz)
        clips.append(c)
        if params.mirrored and not name.endswith("~m"):
            clips.append(mirror(c))
    return clips


def common_joints(clip_or_skeleton, frames=None) -> np.ndarray:
    """The body joints poses are compared on (:data:`~workbench.library.rigs.COMMON_JOINTS`).

    Hips, knees, ankles, shoulders, elbows and wrists are the links of those names (the
    humanoid's and a mapped BVH skeleton's share them); the head is the centre of the head
    sphere (on the ``head`` link of a BVH body, the ``neck`` link of the humanoid).

    Parameters
    ----------
    clip_or_skeleton : Clip or Skeleton
    frames : LinkFrames, optional
        Needed with a Skeleton; a Clip's own frames otherwise.

    Returns
    -------
    ndarray, shape (F, 13, 3)
        World metres.
    """
    from workbench.library.rigs import COMMON_JOINTS

    if frames is None:
        sk, frames = clip_or_skeleton.skeleton, clip_or_skeleton.link_frames()
    else:
        sk = clip_or_skeleton
    out = np.empty((len(frames), len(COMMON_JOINTS), 3))
    for k, j in enumerate(COMMON_JOINTS):
        if j != "head":
            out[:, k] = frames.positions[:, sk.index(j)]
            continue
        link = sk.index("head") if "head" in sk.names else sk.index("neck")
        spheres = [s for s in sk.shapes if s.link == link and s.kind == "sphere"]
        c = max(spheres, key=lambda s: s.radius).centre if spheres else np.zeros(3)
        out[:, k] = frames.positions[:, link] + frames.rotations[:, link] @ c
    return out


def _mirror_permutation_common() -> np.ndarray:
    from workbench.library.rigs import COMMON_JOINTS

    names = list(COMMON_JOINTS)
    swap = {"left": "right", "right": "left"}
    return np.array([names.index(swap[n.split("_")[0]] + n[n.index("_"):]) if "_" in n else i
                     for i, n in enumerate(names)])


COMMON_MIRROR = _mirror_permutation_common()
"""Permutation of the common joints that swaps left and right."""


def facing_of_common(common: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root (mid-hips) and facing yaw of common-joint poses.

    The body's right is the sum of the hip and shoulder vectors (left to right); facing
    is up x right, in the ground plane.

    Parameters
    ----------
    common : ndarray, shape (..., 13, 3)

    Returns
    -------
    root : ndarray, shape (..., 3)
    yaw : ndarray, shape (...)
        Radians about +Z from +X.
    """
    from workbench.library.rigs import COMMON_JOINTS

    ix = {n: i for i, n in enumerate(COMMON_JOINTS)}
    c = np.asarray(common, float)
    right = (c[..., ix["right_hip"], :] - c[..., ix["left_hip"], :]
             + c[..., ix["right_shoulder"], :] - c[..., ix["left_shoulder"], :])
    root = 0.5 * (c[..., ix["right_hip"], :] + c[..., ix["left_hip"], :])
    return root, np.arctan2(right[..., 0], -right[..., 1])


def common_facing(clip) -> np.ndarray:
    """Facing yaw per frame of a clip from its common joints, radians, shape (F,)."""
    return facing_of_common(common_joints(clip))[1]


def aligned_common(clip_or_common) -> np.ndarray:
    """Common joints relative to the mid-hips, turned so the facing is +X, shape (F, 13, 3)."""
    c = clip_or_common if isinstance(clip_or_common, np.ndarray) else common_joints(clip_or_common)
    root, yaw = facing_of_common(c)
    return aligned_joints(c, root, yaw)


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
        The library body (BVH clips are retargeted onto it, :mod:`~workbench.library.retarget`).
    common : ndarray, shape (S, 13, 3), optional
        The common joints (:func:`common_joints`) of every state on the clip's own body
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
    from workbench.library.retarget import retarget_to_humanoid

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
