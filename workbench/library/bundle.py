"""Where the bundled motion data lives: the installed ``pybullet_data`` package.

It ships the DeepMimic humanoid (``humanoid/humanoid.urdf``, read by
:func:`~workbench.library.body.humanoid_skeleton`) and its 15 motion clips
(``data/motions/humanoid3d_*.txt``, read by :func:`~workbench.library.mocap.load_deepmimic`
through :func:`~workbench.library.clips.load_clip`). Nothing is copied out of it.
"""

from __future__ import annotations

from pathlib import Path

from workbench.errors import DataError

__all__ = ["data_path"]


def data_path() -> Path:
    """The folder of the installed ``pybullet_data`` package.

    Raises
    ------
    DataError
        When pybullet (which ships pybullet_data) is not installed.
    """
    try:
        import pybullet_data
    except ImportError:
        raise DataError("pybullet_data", "the motion library is not installed: `pip install pybullet` "
                        "(it ships the DeepMimic clips and the humanoid as pybullet_data)") from None
    return Path(pybullet_data.getDataPath())
