"""Posed bodies: :class:`PosedBody`, one body (player, referee or ball) at one instant.

What every synthetic renderer draws (:func:`~workbench.synth.render.render_matte`,
:func:`~workbench.synth.render.render_rgb`): a skeleton, its links' world poses and a kit.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    skeleton: Skeleton
    positions: np.ndarray
    rotations: np.ndarray
    kit: Kit = HOME_KIT
    colours: np.ndarray | None = None
    name: str = ""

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

    def shape_poses(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World centres (S, 3) and shape-to-world rotations (S, 3, 3) of the shapes."""
        prims = prims or self.primitives()
        Rl = self.rotations[prims.shape_link]
        c = self.positions[prims.shape_link] + np.einsum("sij,sj->si", Rl, prims.shape_centre)
        return c, Rl @ prims.shape_rotation

    def mesh(self, prims: BodyPrimitives | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World vertices (V, 3) and outward face normals (F, 3) of the posed templates."""
        prims = prims or self.primitives()
        link_v = prims.shape_link[prims.vertex_shape]
        v = np.einsum("vij,vj->vi", self.rotations[link_v], prims.vertices) + self.positions[link_v]
        link_f = prims.shape_link[prims.face_shape]
        n = np.einsum("fij,fj->fi", self.rotations[link_f], prims.face_normals)
        return v, n
