"""The ground truth of a synthetic session, as stored in it and read back.

:func:`~workbench.synth.generate.synthesize_session` writes the truth of its scene as
``truth_*`` arrays (:data:`TRUTH_PREFIX`; :class:`~workbench.synth.scene.SceneTruth`) and
``meta["truth"]`` (actors with their body variation, actions, clips). :class:`SessionTruth`
reads them back for what evaluates against the truth (reconstruction coverage, the judge,
figures) without importing the generator.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from workbench.library.body import BodyVariation, forward_kinematics, humanoid_skeleton, voxelize_body

__all__ = ["TRUTH_PREFIX", "SessionTruth"]

TRUTH_PREFIX = "truth_"
"""Name prefix of the truth arrays of a synthetic session (``truth_root``, ``truth_rotations``, ...)."""


class SessionTruth:
    """The ground truth of a synthetic session, read back from its arrays.

    Duck-types the parts of :class:`~workbench.synth.scene.Scene` that evaluation needs:
    ``actors`` (with their varied skeletons), ``truth.root`` / ``truth.rotations`` / ... as
    lazily loaded arrays, and :meth:`link_frames`.
    """

    def __init__(self, session):
        if not session.has(TRUTH_PREFIX + "root"):
            raise KeyError(f"session {session.name!r} has no ground truth (not a synthetic session)")
        self.session = session
        meta = session.meta["truth"]
        base = humanoid_skeleton()
        self.actors = [SimpleNamespace(index=a["index"], role=a["role"], team=a["team"],
                                       skeleton=base.varied(BodyVariation(**a["body"])))
                       for a in meta["actors"]]
        self.actions = meta["actions"]
        self.clip_names = meta["clips"]
        self._cache: dict = {}
        self.truth = SimpleNamespace()
        for name in ("root", "rotations", "joints", "action", "clip", "phase", "mirrored", "in_library", "facing",
                     "heading", "ball", "blend", "common"):
            if session.has(TRUTH_PREFIX + name):
                setattr(self.truth, name, session.array(TRUTH_PREFIX + name)[:])

    @property
    def n_frames(self) -> int:
        return self.session.n_frames

    def link_frames(self, t: int, a: int):
        """World frames of actor a's links at frame t (length-1 LinkFrames)."""
        tr = self.truth
        return forward_kinematics(self.actors[a].skeleton, tr.root[t:t + 1, a], tr.rotations[t:t + 1, a])

    def body_voxels(self, t: int, a: int, voxel: float) -> np.ndarray:
        """Lattice indices (n, 3) of actor a's true body at frame t."""
        g = voxelize_body(self.actors[a].skeleton, self.link_frames(t, a), voxel)
        return np.argwhere(g.occupied) + np.round(g.origin / voxel).astype(np.int64)
