"""Bodies for tests of the hull: upright cylinders' voxels, and upright capsules (a body to
render, and its voxels)."""

import numpy as np

__all__ = ["cylinder", "capsule", "capsule_voxels"]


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


def capsule(centre, radius: float = 0.2, height: float = 1.8):
    """An upright capsule standing at ``centre`` (metres), as a one-shape body to render.

    Returns
    -------
    workbench.synth.bodies.PosedBody
    """
    from workbench.library.body import Shape, Skeleton
    from workbench.synth.bodies import PosedBody

    length = height - 2 * radius
    shape = Shape(0, "capsule", np.array([0.0, 0.0, radius + length / 2]), np.eye(3), radius=radius, length=length)
    sk = Skeleton(("body",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)), (shape,), name="capsule")
    return PosedBody(sk, np.asarray(centre, float)[None], np.eye(3)[None])


def capsule_voxels(centre, voxel: float, radius: float = 0.2, height: float = 1.8) -> np.ndarray:
    """The grid indices (K, 3) of the voxels (edge ``voxel``) whose centres lie inside :func:`capsule`."""
    lo = np.floor((np.asarray(centre) - [radius, radius, 0]) / voxel).astype(int)
    hi = np.ceil((np.asarray(centre) + [radius, radius, height]) / voxel).astype(int)
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    p = (g + 0.5) * voxel - centre
    z = np.clip(p[:, 2], radius, height - radius)
    return g[np.linalg.norm(np.stack([p[:, 0], p[:, 1], p[:, 2] - z], 1), axis=1) <= radius]
