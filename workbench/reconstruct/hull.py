"""The carved volume of one frame: occupied voxels on the world lattice, stored sparsely.

A pitch is 105 x 68 m and players fill a tiny part of it, so a frame's hull is a list of
occupied voxel indices, not a dense grid: voxel ``(i, j, k)`` is the cube of edge ``voxel``
centred at ``((i, j, k) + 0.5) * voxel`` (the lattice of :class:`~workbench.voxels.VoxelGrid`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.voxels import VoxelGrid

__all__ = ["Hull"]


@dataclass
class Hull:
    """Occupied voxels of one frame.

    Attributes
    ----------
    voxel : float
        Edge length, metres.
    indices : ndarray of int32, shape (N, 3)
        Lattice indices of the occupied voxels (unique, in no particular order).
    """

    voxel: float
    indices: np.ndarray

    def __post_init__(self):
        self.indices = np.asarray(self.indices, dtype=np.int32).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.indices)

    def points(self) -> np.ndarray:
        """Voxel centres, shape (N, 3), world metres."""
        return (self.indices + 0.5) * self.voxel

    def volume(self) -> float:
        """Occupied volume, cubic metres."""
        return len(self.indices) * self.voxel ** 3

    def dense(self, pad: int = 1) -> VoxelGrid:
        """The hull as a dense block around its bounding box (empty hull: a 1-voxel block)."""
        if len(self.indices) == 0:
            return VoxelGrid(np.zeros(3), self.voxel, np.zeros((1, 1, 1), bool))
        lo = self.indices.min(0) - pad
        hi = self.indices.max(0) + pad + 1
        occ = np.zeros(tuple(hi - lo), bool)
        i = self.indices - lo
        occ[i[:, 0], i[:, 1], i[:, 2]] = True
        return VoxelGrid(lo * self.voxel, self.voxel, occ)

    @classmethod
    def from_grid(cls, grid: VoxelGrid) -> Hull:
        """The occupied voxels of a lattice-aligned dense grid."""
        base = np.round(grid.origin / grid.voxel).astype(np.int64)
        return cls(grid.voxel, np.argwhere(grid.occupied) + base)
