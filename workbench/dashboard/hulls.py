"""The stored tracks of a shared session and their hulls as the 3-D views draw them.

A :class:`TrackHulls` belongs to one :class:`~workbench.dashboard.shared.SharedSession`.
It reads the stored tracks and their voxels through the tracks document's owner
(:func:`workbench.reconstruct.tracks.track_voxels`: parsed and indexed once per stored
version), keeps the components' lattice voxels and their surface meshes at two levels of
detail (:class:`~workbench.dashboard.lru.LRU` caches keyed by the tracks version), and has
a :class:`~workbench.dashboard.prefetch.Prefetcher` that makes meshes ahead of the tab.
"""

from __future__ import annotations

import numpy as np

from workbench.dashboard.lru import LRU
from workbench.dashboard.prefetch import Prefetcher
from workbench.reconstruct.tracks import TrackVoxels, track_voxels

__all__ = ["TrackHulls"]


class TrackHulls:
    """Tracks, component voxels and meshes of one shared session, cached.

    Parameters
    ----------
    shared : SharedSession
        Whose :attr:`~SharedSession.session` is read (reopened when another process
        changed it) and whose lock guards the re-read of the tracks.
    """

    #: entries of the mesh cache (every component of every frame of a short session, at
    #: both levels)
    mesh_cache_size = 4096
    #: entries of the voxel cache (components; a frame's are read together)
    voxel_cache_size = 256
    #: lattice steps of the mesh levels, for components up to / above LARGE voxels (a hull
    #: of several players merged, or a phantom, needs no 2 cm surface): ``overview`` for the
    #: 3-D view of the whole pitch (a player is 25-40 px tall in it: an 8 cm step is under
    #: 2 px), ``pose`` for the one hull of the pose view (4 cm), ``detail`` for the 3-D view's
    #: "fine" level (the lattice's own voxels). Software WebGL (Chromium without a GPU) draws
    #: about a million triangles a second on the 2-core box: the overview of 9 players is
    #: 14 000 triangles at step 4 (25 000 at 3), the pose view's hull 6 000 at step 2 (24 000
    #: at 1), which is what lets the page play at the session's rate
    LEVELS = {"overview": (4, 6), "pose": (2, 3), "detail": (1, 2)}
    LARGE = 120_000

    def __init__(self, shared):
        self.shared = shared
        self._voxels = LRU(self.voxel_cache_size)   # {(version, t, label): (n, 3) int32}
        self._meshes = LRU(self.mesh_cache_size)    # {(version, t, label, level): (points, faces)}
        self._prefetch = Prefetcher(self.mesh, name="meshes")

    def stored(self) -> TrackVoxels | None:
        """The stored tracks with their voxel index
        (:func:`~workbench.reconstruct.tracks.track_voxels`, read once per version), or
        None when there are no tracks."""
        s = self.shared.session
        if not s.has("tracks"):
            return None
        with self.shared.lock:
            return track_voxels(s)

    def tracks(self):
        """The current :class:`~workbench.reconstruct.tracks.Tracks` (shared: not to be
        modified), or None."""
        acc = self.stored()
        return None if acc is None else acc.tracks

    @property
    def voxel(self) -> float:
        """Edge of the stored lattice voxels, metres (0.02 when none are stored)."""
        acc = self.stored()
        return float(acc.voxel) if acc is not None and acc.voxel else 0.02

    def component_voxels(self, t: int, label: int) -> np.ndarray:
        """Lattice voxels (n, 3) of component ``label`` of frame ``t`` (empty if not stored).

        The first request of a frame reads all its components in one go
        (:meth:`TrackVoxels.frame`) and keeps them for the meshes that follow.
        """
        acc = self.stored()
        if acc is None or not acc.has_voxels or label < 0:
            return np.zeros((0, 3), np.int32)
        hit = self._voxels.get((acc.version, int(t), int(label)))
        if hit is not None:
            return hit
        if (int(t), int(label)) not in acc.index:
            return np.zeros((0, 3), np.int32)
        parts = acc.frame(int(t))
        for lab, vox in parts.items():
            self._voxels.put((acc.version, int(t), int(lab)), vox)
        return parts[int(label)]

    def mesh(self, t: int, label: int, level: str = "overview"):
        """(points, faces) of a component's surface at a level of detail, cached
        (:func:`~workbench.dashboard.scene.voxel_mesh`; ``overview``: 4 or 6 voxels a
        step, ``pose``: 2 or 3, ``detail``: 1 or 2, the coarser for components over
        :attr:`LARGE` voxels: :attr:`LEVELS`)."""
        from workbench.dashboard.scene import voxel_mesh

        acc = self.stored()
        key = (acc.version if acc is not None else 0, int(t), int(label), level)

        def make():
            vox = self.component_voxels(t, label)
            small, large = self.LEVELS[level]
            pts, faces = voxel_mesh(vox, self.voxel, small if len(vox) <= self.LARGE else large)
            return pts, faces.astype(np.int32)

        return self._meshes.get_or_compute(key, make)

    def prefetch(self, tasks) -> None:
        """Make meshes ahead in a background thread: ``tasks`` is a list of (frame, label,
        level), replacing any not yet done."""
        self._prefetch.want([(int(t), int(lab), str(lev)) for t, lab, lev in tasks])
