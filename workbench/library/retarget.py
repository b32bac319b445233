"""Retargeting: a mapped BVH pose on the library humanoid, so any clip is drawn alike.

Each humanoid link takes the world rotation of the BVH joint of the same body part, with
the difference of the two rest poses taken out: the humanoid stands arms down facing +X,
a BVH rig stands as it was built (often a T-pose, facing +Z of its file). Per link ``L``
with BVH joint ``B``::

    W_h(L, t) = W_b(B, t) W_b0^T M_L W_h0

``W_b0`` and ``W_h0`` are the rest world frames, ``M_L = A_L Y`` with ``Y`` the yaw from the
humanoid's facing to the rig's rest facing and ``A_L`` the smallest rotation taking the
humanoid's rest bone (link to child) onto the rig's. So every bone points where the
rig's bone points. Knees and elbows are hinges on the humanoid: their angle is that of the
child bone in the parent's sagittal plane. The root is placed at the rig's pelvis scaled by
the ratio of the leg lengths.

Examples
--------
>>> h = retarget_to_humanoid(load_spec(BvhSpec("walk.bvh")))   # doctest: +SKIP
>>> h.skeleton.name
'humanoid'
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.library.body import humanoid_skeleton
from workbench.library.joints import facing_of_common
from workbench.library.mocap import Y_UP_TO_Z_UP, Clip
from workbench.library.rigs import COMMON_JOINTS

__all__ = ["retarget_to_humanoid", "is_humanoid"]

# humanoid link -> (BVH body joint, child body joint whose direction the bone follows)
_PARTS = {
    "root": ("pelvis", "chest"), "chest": ("chest", "neck"), "neck": ("neck", "head"),
    "left_hip": ("left_hip", "left_knee"), "right_hip": ("right_hip", "right_knee"),
    "left_knee": ("left_knee", "left_ankle"), "right_knee": ("right_knee", "right_ankle"),
    "left_ankle": ("left_ankle", "left_toe"), "right_ankle": ("right_ankle", "right_toe"),
    "left_shoulder": ("left_shoulder", "left_elbow"), "right_shoulder": ("right_shoulder", "right_elbow"),
    "left_elbow": ("left_elbow", "left_wrist"), "right_elbow": ("right_elbow", "right_wrist"),
}
_HUMANOID_BONE = {"neck": np.array([0.0, 1.0, 0.0]), "left_ankle": np.array([0.1335, -0.05, 0.0]),
                  "right_ankle": np.array([0.1335, -0.05, 0.0])}


def is_humanoid(skeleton) -> bool:
    """Whether a skeleton has the library humanoid's links."""
    return tuple(skeleton.names) == tuple(humanoid_skeleton().names)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-9:
        if c > 0:
            return np.eye(3)
        ax = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return Rotation.from_rotvec(np.pi * ax / np.linalg.norm(ax)).as_matrix()
    return Rotation.from_rotvec(v / np.linalg.norm(v) * np.arctan2(np.linalg.norm(v), c)).as_matrix()


def retarget_to_humanoid(clip: Clip, rest_up: str = "y") -> Clip:
    """The motion of a mapped BVH clip on the library humanoid (module notes).

    Parameters
    ----------
    clip : Clip
        On a skeleton with body joint names (:func:`~workbench.library.bvh.load_bvh` with
        ``body='parts'``), world Z up. A clip already on the humanoid is returned as is.
    rest_up : {'y', 'z'}
        Unused axis hint kept for files whose rest frame is the world's (the rig's rest
        frames are read off the clip's root: see below).

    Returns
    -------
    Clip
        Same times, loop, period and (scaled) cycle displacement; ``source`` says it was
        retargeted.
    """
    if is_humanoid(clip.skeleton):
        return clip
    H = humanoid_skeleton()
    B = clip.skeleton
    fr = clip.link_frames()
    F = clip.n_frames
    # the rig's rest world frames: its file frame taken to Z up (the root's rotation at
    # zero angles); load_bvh pre-multiplies Y_UP_TO_Z_UP for Y-up files
    up_src = clip.source  # not needed: recover C from the data instead
    del up_src
    rest_b = np.zeros((B.n_links, 3))
    for j in range(1, B.n_links):
        rest_b[j] = rest_b[B.parents[j]] + B.offsets[j]
    # which up: the axis along which the rest head is above the ankles
    d = rest_b[B.index("head")] - rest_b[B.index("left_ankle")]
    Cb = Y_UP_TO_Z_UP if abs(d[1]) >= abs(d[2]) else np.eye(3)
    Ch = Y_UP_TO_Z_UP
    rest_common = np.stack([rest_b[B.index(j)] if j != "head" else rest_b[B.index("head")] for j in COMMON_JOINTS])
    _, yaw_b = facing_of_common((rest_common @ Cb.T)[None])
    Yw = Rotation.from_euler("z", float(yaw_b[0])).as_matrix()
    rest_h = np.zeros((H.n_links, 3))
    for j in range(1, H.n_links):
        rest_h[j] = rest_h[H.parents[j]] + H.offsets[j]

    world = np.empty((F, H.n_links, 3, 3))
    for li, link in enumerate(H.names):
        part = _PARTS.get(link)
        if part is None:  # wrists: the forearm's frame
            world[:, li] = world[:, H.parents[li]]
            continue
        bj, child = part
        bi = B.index(bj if bj in B.names else "pelvis")
        kids = [k for k in range(H.n_links) if H.parents[k] == li]
        hb = _HUMANOID_BONE.get(link, H.offsets[kids[0]] if kids else np.array([0.0, -1.0, 0.0]))
        if child in B.names:
            db = Cb @ (rest_b[B.index(child)] - rest_b[bi])
        else:
            db = Yw @ Ch @ hb
        if np.linalg.norm(db) < 1e-9:
            db = Yw @ Ch @ hb
        M = _min_rotation(Yw @ Ch @ hb, db) @ Yw
        world[:, li] = fr.rotations[:, bi] @ Cb.T @ M @ Ch
    local = np.empty_like(world)
    local[:, 0] = world[:, 0]
    for li in range(1, H.n_links):
        p = H.parents[li]
        local[:, li] = np.swapaxes(world[:, p], 1, 2) @ world[:, li]
        if H.joint_types[li] == "revolute":
            # a hinge about the link's Z: the angle of the child bone in the parent's XY plane
            v = local[:, li] @ np.array([0.0, -1.0, 0.0])
            theta = np.arctan2(v[:, 0], -v[:, 1])
            local[:, li] = Rotation.from_rotvec(theta[:, None] * np.array([0.0, 0.0, 1.0])).as_matrix()
            world[:, li] = world[:, p] @ local[:, li]
            for k in range(li + 1, H.n_links):  # children recompute from the new frame
                if H.parents[k] == li:
                    pass
        elif H.joint_types[li] == "fixed":
            local[:, li] = np.eye(3)
            world[:, li] = world[:, p]
    # children of hinges: their local rotations relative to the hinge's new frame
    for li in range(1, H.n_links):
        p = H.parents[li]
        if H.joint_types[p] == "revolute" and H.joint_types[li] != "fixed":
            local[:, li] = np.swapaxes(world[:, p], 1, 2) @ world[:, li]
    leg_b = np.mean([np.linalg.norm(rest_b[B.index(f"{s}_knee")] - rest_b[B.index(f"{s}_hip")]) +
                     np.linalg.norm(rest_b[B.index(f"{s}_ankle")] - rest_b[B.index(f"{s}_knee")])
                     for s in ("left", "right")])
    leg_h = np.linalg.norm(H.offsets[H.index("left_knee")]) + np.linalg.norm(H.offsets[H.index("left_ankle")])
    s = leg_h / leg_b
    rot = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_quat().reshape(F, H.n_links, 4)
    root = fr.positions[:, B.index("pelvis")] * s
    return dataclasses.replace(clip, skeleton=H, root_position=root, rotations=rot,
                               cycle_displacement=np.asarray(clip.cycle_displacement) * s, _frames=None,
                               source=clip.source + " (retargeted onto the humanoid)")
