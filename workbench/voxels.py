"""Voxel grids on a world-aligned lattice, and isosurfaces of sampled fields.

A :class:`VoxelGrid` is a dense block of cubes: voxel ``(i, j, k)`` has its centre at
``origin + (i + 0.5, j + 0.5, k + 0.5) * voxel``. Body voxelisations, the carved hull and
the histogram input all use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["VoxelGrid", "isosurface", "isosurface_arrays", "lattice_block", "lattice_surface"]


@dataclass
class VoxelGrid:
    """Occupancy on a block of cubic voxels.

    Attributes
    ----------
    origin : ndarray, shape (3,)
        World position of the block's lower corner, metres.
    voxel : float
        Edge length, metres.
    occupied : ndarray of bool, shape (nx, ny, nz)
    """

    origin: np.ndarray
    voxel: float
    occupied: np.ndarray

    def points(self) -> np.ndarray:
        """Centres of the occupied voxels, shape (N, 3), world metres."""
        idx = np.argwhere(self.occupied)
        return self.origin + (idx + 0.5) * self.voxel

    def count(self) -> int:
        return int(self.occupied.sum())

    def volume(self) -> float:
        """Occupied volume, cubic metres."""
        return self.count() * self.voxel ** 3

    def mesh(self):
        """Watertight surface of the occupied voxels (marching cubes at level 0.5).

        Returns
        -------
        trimesh.Trimesh
        """
        occ = np.pad(self.occupied, 1).astype(np.float32)
        # sample points are voxel centres; the pad moves the origin one voxel down
        origin = self.origin + 0.5 * self.voxel - self.voxel
        return isosurface(0.5 - occ, origin=origin, spacing=self.voxel, level=0.0)


def lattice_block(indices: np.ndarray, pad: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Dense occupancy block of a set of lattice voxels.

    Parameters
    ----------
    indices : ndarray of int, shape (N, 3)
        Lattice indices; voxel ``i`` has its centre at ``(i + 0.5) * voxel``. N >= 1.
    pad : int
        Empty voxels added on every side (an isosurface of the block is then closed).

    Returns
    -------
    occupancy : ndarray of float32, shape (nx, ny, nz)
        1 in the given voxels, 0 elsewhere.
    lo : ndarray of int64, shape (3,)
        Lattice index of the block's sample ``(0, 0, 0)``.
    """
    ind = np.asarray(indices, np.int64).reshape(-1, 3)
    lo = ind.min(0) - int(pad)
    occ = np.zeros(tuple(int(v) for v in ind.max(0) - lo + int(pad) + 1), np.float32)
    s = ind - lo
    occ[s[:, 0], s[:, 1], s[:, 2]] = 1.0
    return occ, lo


def lattice_surface(indices: np.ndarray, voxel: float, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Surface of a set of lattice voxels (level 0.5 of their occupancy), as plain arrays.

    The unprocessed output of :func:`isosurface_arrays` (no vertex merging or orientation
    check): what a viewer draws, a few times cheaper than :func:`isosurface`'s trimesh.

    Parameters
    ----------
    indices : ndarray of int, shape (N, 3)
        Lattice indices (centres at ``(i + 0.5) * voxel``).
    voxel : float
        Lattice edge, metres.
    step : int
        Merge ``step``^3 blocks first (a coarser, lighter surface).

    Returns
    -------
    points : ndarray of float32, shape (V, 3)
        World metres.
    faces : ndarray of int64, shape (F, 3)
    """
    ind = np.asarray(indices, np.int64).reshape(-1, 3)
    if len(ind) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    step = max(1, int(step))
    if step > 1:
        ind = ind // step
    occ, lo = lattice_block(ind, pad=1)
    e = float(voxel) * step
    points, faces = isosurface_arrays(occ, origin=(lo + 0.5) * e, spacing=e, level=0.5)
    return points.astype(np.float32), faces


def isosurface_arrays(field: np.ndarray, origin, spacing: float, level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the ``level`` set of a sampled scalar field (VTK flying edges).

    Parameters
    ----------
    field : ndarray, shape (nx, ny, nz)
        Samples on a regular grid.
    origin : array-like, shape (3,)
        World position of sample ``(0, 0, 0)``, metres.
    spacing : float
        Sample spacing, metres.
    level : float

    Returns
    -------
    vertices : ndarray of float64, shape (V, 3)
        World metres, in VTK's order (not merged).
    faces : ndarray of int64, shape (F, 3)
        Oriented toward increasing field values. Both empty when the level set is.
    """
    from vtkmodules.util import numpy_support
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D

    field = np.asarray(field, dtype=np.float32)
    img = vtkImageData()
    img.SetDimensions(*field.shape)
    img.SetOrigin(*[float(o) for o in origin])
    img.SetSpacing(spacing, spacing, spacing)
    arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(field.ravel(order="F")), deep=True)
    img.GetPointData().SetScalars(arr)
    fe = vtkFlyingEdges3D()
    fe.SetInputData(img)
    fe.SetValue(0, level)
    fe.ComputeNormalsOff()
    fe.Update()
    poly = fe.GetOutput()
    if poly.GetNumberOfPoints() == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    verts = numpy_support.vtk_to_numpy(poly.GetPoints().GetData()).astype(float)
    faces = numpy_support.vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3).astype(np.int64)
    return verts, faces


def isosurface(field: np.ndarray, origin, spacing: float, level: float = 0.0):
    """Triangle mesh of the ``level`` set of a sampled scalar field (VTK flying edges).

    Parameters
    ----------
    field : ndarray, shape (nx, ny, nz)
        Samples on a regular grid, negative inside.
    origin : array-like, shape (3,)
        World position of sample ``(0, 0, 0)``, metres.
    spacing : float
        Sample spacing, metres.

    Returns
    -------
    trimesh.Trimesh
        Empty when the level set is empty; outward normals (:func:`isosurface_arrays`,
        merged and checked by trimesh).
    """
    import trimesh

    verts, faces = isosurface_arrays(field, origin, spacing, level)
    if len(verts) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    mesh = trimesh.Trimesh(verts, faces, process=True)
    # negative inside: VTK orients triangles toward increasing values, i.e. outward
    if mesh.volume < 0:
        mesh.invert()
    return mesh
