"""Voxel grids on a world-aligned lattice, and isosurfaces of sampled fields.

A :class:`VoxelGrid` is a dense block of cubes: voxel ``(i, j, k)`` has its centre at
``origin + (i + 0.5, j + 0.5, k + 0.5) * voxel``. Body voxelisations, the carved hull and
the histogram input all use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["VoxelGrid", "isosurface"]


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
        Empty when the level set is empty.
    """
    import trimesh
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
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    verts = numpy_support.vtk_to_numpy(poly.GetPoints().GetData()).astype(float)
    faces = numpy_support.vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    mesh = trimesh.Trimesh(verts, faces, process=True)
    # negative inside: VTK orients triangles toward increasing values, i.e. outward
    if mesh.volume < 0:
        mesh.invert()
    return mesh
