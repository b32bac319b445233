"""Voxel bodies for tests of the hull's tracks: upright cylinders on the ground."""

import numpy as np

__all__ = ["cylinder"]


def cylinder(x: float, y: float, r: float = 0.25, h: float = 1.8, voxel: float = 0.05) -> np.ndarray:
    """The voxels of an upright cylinder standing on the ground plane.

    Parameters
    ----------
    x, y : float
        The axis on the ground, metres.
    r, h : float
        Radius and height, metres.
    voxel : float
        Voxel edge, metres.

    Returns
    -------
    ndarray, int, shape (K, 3)
        ``(i, j, k)`` grid indices of the voxels whose centres lie inside, ``k`` from 0 (the ground).
    """
    n = int(np.ceil(r / voxel)) + 1
    i0, j0 = int(np.floor(x / voxel)), int(np.floor(y / voxel))
    ii, jj = np.meshgrid(np.arange(i0 - n, i0 + n + 1), np.arange(j0 - n, j0 + n + 1), indexing="ij")
    inside = ((ii + 0.5) * voxel - x) ** 2 + ((jj + 0.5) * voxel - y) ** 2 <= r * r
    cols = np.stack([ii[inside], jj[inside]], 1)
    return np.concatenate([np.column_stack([cols, np.full(len(cols), k)]) for k in range(int(round(h / voxel)))])
