"""The bundled clips by name: the DeepMimic files of ``pybullet_data`` and the derived ones.

:func:`load_clip` is the one loader of named clips: a DeepMimic clip is read from the
installed ``pybullet_data`` (:func:`~workbench.library.mocap.load_deepmimic`), a derived
one (``stand``, ``jog``) is made from them (:mod:`workbench.library.derived`), a ``~m``
suffix mirrors either; each is loaded once per process. :func:`catalog` is what
``workbench library`` lists.

Examples
--------
>>> walk = load_clip("walk")
>>> walk.n_frames, walk.loop, round(walk.period, 3)
(38, 'wrap', 1.267)
"""

from __future__ import annotations

import dataclasses
from functools import cache

from workbench.library import derived
from workbench.library.bundle import data_path
from workbench.library.mocap import DEEPMIMIC_CLIPS, Clip, is_gait, library_scissors, load_deepmimic, mirror

__all__ = ["BUNDLED_CLIPS", "load_clip", "catalog"]

BUNDLED_CLIPS = DEEPMIMIC_CLIPS + ("stand", "jog")
"""Every clip :func:`load_clip` knows by name (without the ``~m`` mirror suffix)."""


@cache
def _load_cached(name: str) -> Clip:
    if name in DEEPMIMIC_CLIPS:
        return load_deepmimic(data_path() / "data" / "motions" / f"humanoid3d_{name}.txt", name=name)
    if name == "stand":
        return derived.stand(load_clip("walk"))
    if name == "jog":
        return derived.jog(load_clip("walk"), load_clip("run"))
    raise KeyError(f"no clip {name!r}; bundled clips: {', '.join(BUNDLED_CLIPS)}")


def load_clip(name: str) -> Clip:
    """A bundled clip by name (DeepMimic or derived), loaded once per process.

    A mirrored clip is named with a ``~m`` suffix (``"kick~m"``).
    """
    if name.endswith("~m"):
        return mirror(load_clip(name[:-2]))
    c = _load_cached(name)
    return dataclasses.replace(c, _frames=c._frames)


def catalog(names=None) -> list[dict]:
    """One summary per bundled clip: what ``workbench library`` lists.

    Returns
    -------
    list of dict
        ``name``, ``frames`` (unique frames: a wrap clip's duplicate last frame dropped),
        ``rate_hz``, ``seconds``, ``loop``, ``derived``, ``speed_mps``, ``gait``,
        ``scissors`` (list of ``{frame, side, separation_m}``) and ``source``.
    """
    out = []
    for n in names or BUNDLED_CLIPS:
        c = load_clip(n)
        out.append({
            "name": c.name, "frames": c.n_frames, "rate_hz": round(c.rate_hz, 3),
            "seconds": round(c.duration, 3), "loop": c.loop, "derived": c.derived,
            "speed_mps": round(c.mean_speed(), 3), "gait": bool(is_gait(c)),
            "scissors": [s.as_dict() for s in library_scissors(c)], "source": c.source,
        })
    return out
