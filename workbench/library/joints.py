"""The common joints poses are compared on, and their root and facing.

A pose of any body (the library humanoid or a mapped BVH skeleton) is reduced to its 13
common joints (:data:`~workbench.library.rigs.COMMON_JOINTS`), world metres, shape
(..., 13, 3). Root (mid-hips) and facing yaw come from those joints, and
:func:`aligned_common` takes the root and the heading out: what is left is the pose, what
the automatic judge compares.
"""

from __future__ import annotations

import numpy as np

from workbench.library.rigs import COMMON_JOINTS

__all__ = ["common_joints", "COMMON_MIRROR", "facing_of_common", "common_facing", "aligned_common", "yaw_of",
           "aligned_joints"]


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
