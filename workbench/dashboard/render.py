"""Pixels of the dashboard's image panels: the camera view composite and the 3-D renders.

Drawing only: what to draw comes from :class:`~workbench.dashboard.model.DashboardModel`.
The 3-D views are off-screen PyVista renders (deterministic pixels, no WebGL needed in the
browser) on one persistent plotter per image size, reused frame after frame (creating a
plotter costs more than rendering a frame).
"""

from __future__ import annotations

import os
import threading

import numpy as np

from workbench.dashboard.scene import SELECTED, overview_camera, side_camera
from workbench.render.style import text_colour

__all__ = ["camera_base", "compose_camera_image", "encode_jpeg", "encode_png", "Renderer3D", "renderer", "placeholder"]

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

MATTE_TINT = (255, 0, 255)


def encode_jpeg(img: np.ndarray, quality: int = 85) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def placeholder(size, text: str, bg=(38, 42, 48)) -> np.ndarray:
    """A dark image with a centred line of text (for 'no data' states)."""
    import cv2

    w, h = size
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = bg
    for k, line in enumerate(text.split("\n")):
        (tw, th), _ = cv2.getTextSize(line, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        cv2.putText(img, line, ((w - tw) // 2, h // 2 + k * (th + 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (210, 210, 210), 1, cv2.LINE_AA)
    return img


def camera_base(frame: np.ndarray | None, matte: np.ndarray | None, size, width: int = 800,
                matte_alpha: float = 0.4) -> np.ndarray:
    """The camera view's picture before the overlay: the frame scaled to ``width`` (aspect
    kept, never enlarged) with the matte tinted in :data:`MATTE_TINT`.

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3), or None
        None: a grey picture (no footage).
    matte : ndarray of bool, shape (H, W), or None
        None: no tint. Any size (it is scaled to the picture's).
    size : tuple of int
        The camera's (W, H), pixels.

    Returns
    -------
    ndarray of uint8, shape (H', W', 3)
        A new array (safe to draw on).
    """
    import cv2

    W, H = size
    sc = min(1.0, width / W)
    w, h = int(round(W * sc)), int(round(H * sc))
    if frame is not None:
        img = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != (W, H) else frame.copy()
    else:
        img = np.full((h, w, 3), 60, np.uint8)
    if matte is not None:
        m = matte
        if m.shape[:2] != (h, w):         # (a frame decoded smaller than the camera's size: its matte is full size)
            m = cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        tint = np.array(MATTE_TINT, np.float32)
        img[m] = (img[m] * (1 - matte_alpha) + tint * matte_alpha).astype(np.uint8)
    return img


def compose_camera_image(ov: dict, width: int = 800, matte: bool = True, labels: bool = True,
                         proxies: bool = True, matte_alpha: float = 0.4, base: np.ndarray | None = None) -> np.ndarray:
    """The camera view: frame, matte tint, projected proxies and track labels.

    Parameters
    ----------
    ov : dict
        :meth:`DashboardModel.camera_overlay`.
    width : int
        Output width (the frame is scaled, aspect kept).
    base : ndarray of uint8, shape (H', W', 3), optional
        The picture under the overlay, made already (:func:`camera_base` at this width,
        e.g. cached ahead): drawn on in place; ``ov``'s frame and matte are not read.

    Returns
    -------
    ndarray of uint8, shape (H', width, 3)
    """
    import cv2

    W, H = ov["size"]
    sc = min(1.0, width / W)
    w = int(round(W * sc))
    img = base if base is not None else camera_base(ov["frame"], ov["matte"] if matte else None, ov["size"], width,
                                                    matte_alpha)
    if proxies:
        for sk in sorted(ov["skeletons"], key=lambda d: d["selected"]):
            uv = np.asarray(sk["uv"]) * sc
            vis = np.asarray(sk["visible"])
            col = SELECTED if sk["selected"] else sk["colour"]
            th = 3 if sk["selected"] else 1
            for j, p in sk["bones"]:
                if vis[j] and vis[p]:
                    cv2.line(img, tuple(np.rint(uv[j]).astype(int)), tuple(np.rint(uv[p]).astype(int)),
                             (0, 0, 0), th + 2, cv2.LINE_AA)
                    cv2.line(img, tuple(np.rint(uv[j]).astype(int)), tuple(np.rint(uv[p]).astype(int)),
                             col, th, cv2.LINE_AA)
    if labels:
        font, fs = cv2.FONT_HERSHEY_SIMPLEX, 0.45 if w < 700 else 0.55
        placed = []                     # label boxes drawn so far: a label that would cover one moves up
        for lab in sorted(ov["labels"], key=lambda d: (not d["selected"], d["id"])):
            if not lab["visible"]:
                continue
            x, y = (np.asarray(lab["uv"]) * sc).astype(int)
            text = f"{lab['id']}" + ("" if lab["observed"] else "?")
            (tw, th), _ = cv2.getTextSize(text, font, fs, 1)
            pad = 3
            for _ in range(6):
                x0, y0 = x - tw // 2 - pad, y - th - 2 * pad
                box = (x0 - 2, y0 - 2, x0 + tw + 2 * pad + 2, y + 2)
                if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in placed):
                    break
                y -= th + 2 * pad + 4
            placed.append(box)
            col = lab["colour"] if lab.get("player", True) else (150, 150, 150)   # clutter: grey, dimmed
            if lab["observed"] and lab.get("player", True):
                cv2.rectangle(img, (x0, y0), (x0 + tw + 2 * pad, y), col, -1)
                tc = text_colour(col)
            else:
                cv2.rectangle(img, (x0, y0), (x0 + tw + 2 * pad, y), (30, 30, 30), -1)
                cv2.rectangle(img, (x0, y0), (x0 + tw + 2 * pad, y), col, 1)
                tc = col
            if lab["selected"]:
                cv2.rectangle(img, (x0 - 4, y0 - 4), (x0 + tw + 2 * pad + 4, y + 4), (0, 0, 0), 1)
                cv2.rectangle(img, (x0 - 2, y0 - 2), (x0 + tw + 2 * pad + 2, y + 2), SELECTED, 2)
            cv2.putText(img, text, (x0 + pad, y - pad), font, fs, tc, 1, cv2.LINE_AA)
    return img


class Renderer3D:
    """A persistent off-screen PyVista plotter of one image size."""

    def __init__(self, size=(640, 400)):
        from workbench.render.offscreen import check_offscreen

        check_offscreen()
        import pyvista as pv

        from workbench.render.offscreen import mark_gl_used

        self.size = tuple(int(v) for v in size)
        self.pv = pv
        mark_gl_used()          # a child forked from here must not render (Mesa's state does not survive)
        self.pl = pv.Plotter(off_screen=True, window_size=self.size, lighting="light kit")
        self.pl.set_background((0.97, 0.97, 0.96))
        self.lock = threading.Lock()

    def _lines(self, joints, bones_):
        pv = self.pv
        J = np.asarray(joints, float)
        B = np.asarray(bones_, int)
        if len(B) == 0:
            return None
        cells = np.hstack([np.full((len(B), 1), 2), B]).ravel()
        return pv.PolyData(J, lines=cells)

    def _add(self, points, faces, colour, opacity=1.0):
        pv = self.pv
        mesh = pv.PolyData.from_regular_faces(np.asarray(points, float), np.asarray(faces, np.int64))
        self.pl.add_mesh(mesh, color=tuple(c / 255 for c in colour), opacity=opacity, smooth_shading=False,
                         show_edges=False, render=False)

    def render(self, meshes, proxies, camera, ground=None, mesh_opacity=1.0) -> np.ndarray:
        """Render hull meshes (``points``, ``faces``, ``colour``, ``selected``) and proxy sticks
        (``joints``, ``bones``, ``colour``, ``selected``) from ``camera`` (position, focal, up)."""
        with self.lock:
            pl = self.pl
            for name in list(pl.renderer.actors):
                pl.remove_actor(name, render=False)
            if ground is not None:
                (x0, y0), (x1, y1) = ground
                plane = self.pv.Plane(center=((x0 + x1) / 2, (y0 + y1) / 2, 0.0), direction=(0, 0, 1),
                                      i_size=x1 - x0, j_size=y1 - y0, i_resolution=1, j_resolution=1)
                pl.add_mesh(plane, color=(0.55, 0.72, 0.5), lighting=False, render=False)
            for m in meshes:
                # the selected player in its own colour, the others pale
                col = m["colour"] if m["selected"] else tuple(int(0.35 * c + 0.65 * 205) for c in m["colour"])
                self._add(m["points"], m["faces"], col, 1.0 if m["selected"] else mesh_opacity)
            for p in proxies:
                lines = self._lines(p["joints"], p["bones"])
                if lines is None:
                    continue
                col = (0.1, 0.1, 0.1) if p["selected"] else tuple(c / 255 for c in p["colour"])
                pl.add_mesh(lines, color=col, line_width=5 if p["selected"] else 3, render_lines_as_tubes=True,
                            render=False)
                pl.add_mesh(self.pv.PolyData(np.asarray(p["joints"], float)), color=col,
                            point_size=7 if p["selected"] else 5, render_points_as_spheres=True, render=False)
            pl.camera_position = [tuple(map(float, camera[0])), tuple(map(float, camera[1])),
                                  tuple(map(float, camera[2]))]
            pl.camera.view_angle = 30.0
            pl.reset_camera_clipping_range()
            # actors were added with render=False: without a render, screenshot() returns the
            # previous frame's image (RECIPES.md)
            pl.render()
            img = pl.screenshot(return_img=True)
            return np.ascontiguousarray(img[..., :3])


_RENDERERS: dict = {}
_RLOCK = threading.Lock()


def renderer(size) -> Renderer3D:
    """The process's :class:`Renderer3D` of an image size."""
    key = tuple(int(v) for v in size)
    with _RLOCK:
        r = _RENDERERS.get(key)
        if r is None:
            r = _RENDERERS[key] = Renderer3D(key)
        return r


def render_overview(items: dict, size=(640, 400), follow=None) -> np.ndarray:
    """The 3-D view of :meth:`DashboardModel.scene_items`: fixed over the sequence, or
    following the position ``follow`` (x, y, z) when given."""
    pos = items.get("positions")
    if pos is None or not (items["meshes"] or items["proxies"]):
        return placeholder(size, f"frame {items.get('t', 0)}: nothing reconstructed")
    P = np.asarray(pos, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    lo, hi = P.min(0)[:2] - 1.5, P.max(0)[:2] + 1.5
    if follow is not None:
        f = np.asarray(follow, float)
        cam = overview_camera(np.array([f - [3, 3, 0], f + [3, 3, 0]]), aspect=size[0] / size[1])
    else:
        cam = overview_camera(P, aspect=size[0] / size[1])
    return renderer(size).render(items["meshes"], items["proxies"], cam, ground=(tuple(lo), tuple(hi)),
                                 mesh_opacity=0.9)


def render_pose(items: dict | None, size=(360, 300)) -> np.ndarray:
    """The matched pose beside the hull (:meth:`DashboardModel.pose_items`), seen from the side."""
    if items is None:
        return placeholder(size, "no player selected")
    meshes, proxies = [], []
    if items["hull"] is not None:
        pts, faces = items["hull"]
        meshes.append({"points": pts, "faces": faces, "colour": (170, 175, 185), "selected": False})
    if items["joints"] is not None:
        proxies.append({"joints": items["joints"], "bones": items["bones"], "colour": (20, 20, 20), "selected": True})
    if not meshes and not proxies:
        return placeholder(size, f"track {items['track_id']}, frame {items['t']}:\nno hull, no matched pose")
    yaw = items["yaw"]
    ahead = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    centre = 0.55 * ahead + [0, 0, 0.9]
    cam = side_camera(centre, yaw, distance=5.2, height=0.9)
    return renderer(size).render(meshes, proxies, cam, ground=None, mesh_opacity=1.0)
