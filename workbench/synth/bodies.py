"""Posed bodies: :class:`PosedBody`, one body (player, referee or ball) at one instant.

What every synthetic renderer draws (:func:`~workbench.synth.render.render_matte`,
:func:`~workbench.synth.render.render_rgb`): a skeleton, its links' world poses and a kit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.library.body import LinkFrames, Skeleton
from workbench.library.body_mesh import BodyPrimitives, body_primitives
from workbench.synth.kits import BALL_KIT, HOME_KIT, Kit, ball_skeleton

__all__ = ["PosedBody"]

@dataclass
class PosedBody:
    """One body (player, referee or ball) at one instant.

    Attributes
    ----------
    skeleton : Skeleton
    positions : ndarray, shape (J, 3)
        Link origins, world metres.
    rotations : ndarray, shape (J, 3, 3)
        Link-to-world rotations.
    kit : Kit
    colours : ndarray of uint8, shape (S, 3), optional
        Flat colour per shape, overriding the kit.
    name : str

    Notes
    -----
    A body is drawn by every camera of its frame, so what does not depend on the camera
    (:meth:`mesh`, :meth:`shape_poses`, a renderer's own per-body geometry through
    :meth:`memo`) is computed once per body and kept on it, keyed by the primitives and by
    the bytes of ``positions`` and ``rotations`` (a body moved in place is recomputed).
    """

    skeleton: Skeleton
    positions: np.ndarray
    rotations: np.ndarray
    kit: Kit = HOME_KIT
    colours: np.ndarray | None = None
    name: str = ""
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def from_frames(cls, skeleton: Skeleton, frames: LinkFrames, t: int = 0, kit: Kit = HOME_KIT,
                    name: str = "") -> PosedBody:
        """The body at frame ``t`` of ``frames``."""
        return cls(skeleton, np.asarray(frames.positions[t], float), np.asarray(frames.rotations[t], float),
                   kit, None, name)

    @classmethod
    def ball(cls, position, radius: float = 0.11, kit: Kit = BALL_KIT) -> PosedBody:
        """A ball centred at ``position`` (3,), metres."""
        return cls(ball_skeleton(radius), np.asarray(position, float).reshape(1, 3), np.eye(3)[None], kit,
                   None, "ball")

    def primitives(self, segments: int = 16) -> BodyPrimitives:
        return body_primitives(self.skeleton, segments)

    def memo(self, key, make, *refs):
        """``make()``, computed once per ``key`` and pose of this body (see the class notes).

        Parameters
        ----------
        key : hashable
            What is computed (with its parameters).
        make : callable
            Computes it; its result is shared by every later call, so callers must not
            modify it.
        *refs : object
            Objects the result depends on by identity (primitives, say): kept with it, so
            their ids are not reused while it lives.
        """
        pose = (np.asarray(self.positions).tobytes(), np.asarray(self.rotations).tobytes())
        hit = self._memo.get(key)
        if hit is not None and hit[0] == pose and all(a is b for a, b in zip(hit[1], refs)):
            return hit[2]
        out = make()
        self._memo[key] = (pose, refs, out)
        return out

    def shape_poses(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World centres (S, 3) and shape-to-world rotations (S, 3, 3) of the shapes.

        The arrays are shared by later calls on the same pose (read-only)."""
        prims = prims or self.primitives()

        def make():
            Rl = self.rotations[prims.shape_link]
            c = self.positions[prims.shape_link] + np.einsum("sij,sj->si", Rl, prims.shape_centre)
            return _frozen(c, Rl @ prims.shape_rotation)

        return self.memo(("shape_poses", id(prims)), make, prims)

    def mesh(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World vertices (V, 3) and outward face normals (F, 3) of the posed templates.

        The arrays are shared by later calls on the same pose (read-only)."""
        prims = prims or self.primitives()

        def make():
            link_v = prims.shape_link[prims.vertex_shape]
            v = np.einsum("vij,vj->vi", self.rotations[link_v], prims.vertices) + self.positions[link_v]
            link_f = prims.shape_link[prims.face_shape]
            n = np.einsum("fij,fj->fi", self.rotations[link_f], prims.face_normals)
            return _frozen(v, n)

        return self.memo(("mesh", id(prims)), make, prims)


def _frozen(*arrays: np.ndarray) -> tuple:
    for a in arrays:
        a.setflags(write=False)
    return arrays
