"""The stored tracks of a shared session and their hulls as the 3-D views draw them.

A :class:`TrackHulls` belongs to one :class:`~workbench.dashboard.shared.SharedSession`.
It keeps the current :class:`~workbench.reconstruct.tracking.Tracks` and its voxel index
(re-read when the tracks' version changes), the components' lattice voxels and their
surface meshes at two levels of detail (:class:`~workbench.dashboard.lru.LRU` caches keyed
by the tracks version), and a :class:`~workbench.dashboard.prefetch.Prefetcher` that makes
meshes ahead of the tab.
"""

from __future__ import annotations

import numpy as np

from workbench.dashboard.lru import LRU
from workbench.dashboard.prefetch import Prefetcher

__all__ = ["TrackHulls", "TracksEntry"]

#: (version, Tracks, voxel info of the tracks document or None, {(t, label): (start, stop)},
#: {t: [(label, start, stop), ...]})
TracksEntry = tuple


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
    #: lattice steps of the two mesh levels, for components up to / above LARGE voxels
    #: (a hull of several players merged, or a phantom, needs no 2 cm surface)
    LEVELS = {"overview": (3, 4), "detail": (1, 2)}
    LARGE = 120_000

    def __init__(self, shared):
        self.shared = shared
        self._entry = LRU(1)                        # {tracks version: TracksEntry}
        self._voxels = LRU(self.voxel_cache_size)   # {(version, t, label): (n, 3) int32}
        self._meshes = LRU(self.mesh_cache_size)    # {(version, t, label, level): (points, faces)}
        self._prefetch = Prefetcher(self.mesh, name="meshes")

    def entry(self) -> TracksEntry | None:
        """(version, Tracks, voxel info, {(t, label): (start, stop)}, {t: rows}) or None
        when there are no tracks."""
        from workbench.reconstruct.tracking import Tracks

        s = self.shared.session
        if not s.has("tracks"):
            return None
        v = s.version("tracks")
        with self.shared.lock:
            hit = self._entry.get(v)
            if hit is not None:
                return hit
            doc = s.json("tracks")
            tr = Tracks.from_json(doc)
            vox = doc.get("voxels")
            index = {(int(t), int(lab)): (int(a), int(b)) for t, lab, a, b in vox["index"]} if vox else {}
            by_t: dict = {}
            for (t, lab), (a, b) in index.items():
                by_t.setdefault(t, []).append((lab, a, b))
            e = (v, tr, vox, index, by_t)
            self._entry.put(v, e)
            return e

    def tracks(self):
        """The current :class:`~workbench.reconstruct.tracking.Tracks`, or None."""
        e = self.entry()
        return None if e is None else e[1]

    @property
    def voxel(self) -> float:
        """Edge of the stored lattice voxels, metres (0.02 when none are stored)."""
        e = self.entry()
        return float(e[2]["voxel"]) if e is not None and e[2] else 0.02

    def component_voxels(self, t: int, label: int) -> np.ndarray:
        """Lattice voxels (n, 3) of component ``label`` of frame ``t`` (empty if not stored).

        The first request of a frame reads all its components in one go (they are stored
        one after the other) and keeps them for the meshes that follow.
        """
        e = self.entry()
        if e is None or e[2] is None or label < 0:
            return np.zeros((0, 3), np.int32)
        hit = self._voxels.get((e[0], int(t), int(label)))
        if hit is not None:
            return hit
        if (int(t), int(label)) not in e[3]:
            return np.zeros((0, 3), np.int32)
        rows = sorted(e[4].get(int(t), []), key=lambda r: r[1])
        lo, hi = rows[0][1], rows[-1][2]
        arr = self.shared.session.array(e[2]["array"])
        if hi - lo == sum(b - a for _, a, b in rows):        # contiguous: one read
            block = np.asarray(arr[lo:hi], np.int32)
            parts = {lab: block[a - lo:b - lo] for lab, a, b in rows}
        else:
            a, b = e[3][(int(t), int(label))]
            parts = {int(label): np.asarray(arr[a:b], np.int32)}
        for lab, vox in parts.items():
            self._voxels.put((e[0], int(t), int(lab)), vox)
        return parts[int(label)]

    def mesh(self, t: int, label: int, level: str = "overview"):
        """(points, faces) of a component's surface at a level of detail, cached
        (:func:`~workbench.dashboard.scene.voxel_mesh`; ``overview``: 3 or 4 voxels a
        step, ``detail``: 1 or 2, the coarser for components over :attr:`LARGE` voxels)."""
        from workbench.dashboard.scene import voxel_mesh

        e = self.entry()
        key = (e[0] if e else 0, int(t), int(label), level)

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
