"""Off-screen rendering with PyVista (VTK on EGL / OSMesa): no display, no GPU needed.

VTK picks ``vtkEGLRenderWindow`` on Mesa llvmpipe when no X server is around (RECIPES.md).
When an EGL or GL library is missing the Python process *segfaults* instead of raising,
so :func:`check_offscreen` first renders a triangle in a subprocess and turns a crash into
a clear :class:`OffscreenUnavailable` error naming what to install.

PyVista is used for mesh renders (hulls, proxies, virtual views): it is VTK, already a
dependency for marching cubes, renders a frame in tens of milliseconds once warm, and
takes a camera as position / focal point / view-up or as a full view matrix.
"""

from __future__ import annotations

import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["OffscreenUnavailable", "check_offscreen", "render_meshes", "gl_used", "mark_gl_used"]

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

_PROBE = """
import os
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
import pyvista as pv
pl = pv.Plotter(off_screen=True, window_size=(32, 24))
pl.add_mesh(pv.Triangle())
img = pl.screenshot(return_img=True)
assert img.shape[:2] == (24, 32)
print("ok")
"""


_GL_USED: list = []


def mark_gl_used() -> None:
    """Note that this process has created GL contexts (see :func:`gl_used`)."""
    _GL_USED[:] = [os.getpid()]


def gl_used() -> bool:
    """Whether this process has rendered: a child forked from it must not (Mesa hangs),
    so :class:`~workbench.executor.ProcessExecutor` spawns its workers instead."""
    return bool(_GL_USED) and _GL_USED[0] == os.getpid()


class OffscreenUnavailable(RuntimeError):
    """Off-screen rendering cannot work on this machine (a missing GL/EGL library)."""


@lru_cache(maxsize=1)
def check_offscreen() -> None:
    """Render once in a subprocess; raise :class:`OffscreenUnavailable` with the reason if it fails."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        raise OffscreenUnavailable("off-screen rendering probe timed out after 120 s") from None
    if r.returncode != 0 or "ok" not in r.stdout:
        how = f"killed by signal {-r.returncode}" if r.returncode < 0 else f"exit {r.returncode}"
        tail = (r.stderr or "").strip().splitlines()[-3:]
        raise OffscreenUnavailable(
            f"off-screen rendering failed ({how}): {' | '.join(tail) or 'no message'}. Install the system "
            "libraries: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 (scripts/setup.sh does)")


def render_meshes(items, size=(800, 600), camera=None, background="white", path: str | Path | None = None,
                  lighting: str = "light kit", parallel: bool = False) -> np.ndarray:
    """Render meshes off screen.

    Parameters
    ----------
    items : list of dict
        Each ``{"mesh": trimesh.Trimesh, "color": (r, g, b) floats 0-1 or a name, "opacity": float,
        "style": "surface" | "wireframe"}``.
    size : (int, int)
        Width, height in pixels.
    camera : tuple, optional
        (position, focal_point, view_up), world metres; default: PyVista's fit.
    background : str or tuple
    path : path-like, optional
        Also write a PNG.
    parallel : bool
        Orthographic projection.

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
    """
    check_offscreen()
    import pyvista as pv

    mark_gl_used()
    pl = pv.Plotter(off_screen=True, window_size=tuple(int(v) for v in size), lighting=lighting)
    pl.set_background(background)
    for it in items:
        m = it["mesh"]
        if len(m.faces) == 0:
            continue
        pm = pv.wrap(m) if not isinstance(m, pv.DataSet) else m
        pl.add_mesh(pm, color=it.get("color", "lightgrey"), opacity=it.get("opacity", 1.0),
                    style=it.get("style", "surface"), smooth_shading=it.get("smooth", True),
                    line_width=it.get("line_width", 1.0), show_edges=False)
    if parallel:
        pl.enable_parallel_projection()
    if camera is not None:
        pl.camera_position = [tuple(map(float, camera[0])), tuple(map(float, camera[1])), tuple(map(float, camera[2]))]
    else:
        pl.reset_camera()
    img = pl.screenshot(return_img=True)
    pl.close()
    if path is not None:
        import cv2

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return img
