"""Off-screen renders in a session camera's exact view, to the pixel.

The renderer is PyVista / VTK on EGL (:mod:`workbench.render.offscreen`). A camera's
intrinsics go to VTK as an explicit OpenGL projection matrix built from ``K``
(:func:`opengl_projection`: focal lengths, skew, principal point, and the pixel-centre
convention of :meth:`Camera.project`, the centre of the top-left pixel at (0, 0)), its
extrinsics as position / focal point / view-up (``R``, ``t``). Without anti-aliasing a
rendered silhouette equals the pixel-centre rasterisation of the projected geometry
exactly (tested against :func:`workbench.synth.raster.rasterize_polygons`).

Why PyVista / VTK (and not Open3D) for every render here
    It takes a full 4 x 4 projection matrix (so skew, off-centre principal points and
    crops are exact), renders on EGL + llvmpipe with no Vulkan, and once its shaders are
    compiled a 960 x 540 frame of a dozen proxies takes ~0.1-0.2 s; the plotter is kept
    per process (:func:`_plotter`) because creating one and compiling its shaders costs
    0.3-3 s. Open3D's Filament renderer needs Vulkan (lavapipe) and took seconds a
    frame here with anti-aliasing on (RECIPES.md); its legacy visualiser ~2 s a capture.

Lens distortion
    OpenGL draws straight lines straight, so a distorted view is drawn in two steps: the
    scene is rendered through the *undistorted* pinhole ``K`` onto a canvas grown by the
    margin the distortion needs (:func:`pinhole_canvas`), then warped into the distorted
    image with ``cv2.remap`` through :func:`cv2.initInverseRectificationMap`, which gives
    for every pixel of the distorted image where its ray meets the canvas. Colours are
    resampled bilinearly, label images by nearest neighbour from a canvas twice as fine. The frames stay as the camera
    recorded them, so a render overlays its frame.

Examples
--------
>>> import trimesh
>>> cam = Camera.look_at([0, -20, 5], [0, 0, 1], focal_px=800, size=(320, 180))
>>> box = trimesh.creation.box(extents=[0.5, 0.5, 2.0]).apply_translation([0, 0, 1])
>>> labels = render_labels([box], cam)   # doctest: +SKIP
>>> labels.shape, int(labels.max())      # doctest: +SKIP
((180, 320), 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from workbench.capture.camera import Camera, look_at_rotation
from workbench.errors import DataError

__all__ = ["opengl_projection", "check_camera", "scaled_camera", "Canvas", "pinhole_canvas", "render_in_camera",
           "render_labels", "orbit_camera", "fit_orbit_camera", "clip_range"]


def check_camera(camera, where: str = "camera") -> Camera:
    """Raise :class:`DataError` naming the camera and the field if it cannot be rendered.

    Parameters
    ----------
    camera : Camera
    where : str
        What the camera is (e.g. ``"session small camera 'cam03' frame 12"``), for the message.

    Returns
    -------
    Camera
        The same camera.
    """
    if not isinstance(camera, Camera):
        raise DataError(where, f"expected a Camera, got {type(camera).__name__}")
    name = getattr(camera, "name", "camera")
    for fname in ("K", "dist", "R", "t"):
        v = np.asarray(getattr(camera, fname), dtype=float)
        if not np.all(np.isfinite(v)):
            bad = np.argwhere(~np.isfinite(v))[0].tolist()
            raise DataError(where, f"camera {name!r}: field '{fname}' holds a NaN or infinite value at index {bad}; "
                                   "cannot render in this view")
    try:
        camera.validate(where)
    except DataError as e:
        raise DataError(where, f"camera {name!r}: {e.problem}") from None
    if abs(float(camera.K[1, 0])) > 1e-9 or abs(float(camera.K[2, 0])) + abs(float(camera.K[2, 1])) > 1e-9 \
            or abs(float(camera.K[2, 2]) - 1) > 1e-9:
        raise DataError(where, f"camera {name!r}: field 'K' must be upper triangular with K[2, 2] = 1")
    return camera


def scaled_camera(camera: Camera, size) -> Camera:
    """The same camera with its image resampled to ``size`` (width, height), pixels.

    Pixel edges scale, so ``u' + 0.5 = s (u + 0.5)``: ``K' = S K`` with the principal point
    moved by ``(s - 1) / 2``. Distortion acts on normalised coordinates and is unchanged.
    """
    W, H = camera.size
    w, h = int(size[0]), int(size[1])
    if (w, h) == (W, H):
        return camera
    sx, sy = w / W, h / H
    K = np.array(camera.K, float).copy()
    K[0, 0] *= sx
    K[0, 1] *= sx
    K[1, 1] *= sy
    K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
    K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
    return replace(camera, K=K, size=(w, h))


def opengl_projection(K: np.ndarray, size, near: float, far: float) -> np.ndarray:
    """The OpenGL projection of the pinhole ``K`` for VTK's view coordinates.

    VTK's view frame is OpenCV's camera frame with Y and Z negated (``x_v = (x, -y, -z)``).
    Normalised device x spans the pixel *edges* ``-0.5 .. W - 0.5``, so a point at pixel
    ``(u, v)`` of :meth:`Camera.project` lands at ``x_ndc = 2 (u + 0.5) / W - 1``,
    ``y_ndc = 1 - 2 (v + 0.5) / H``.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Intrinsics, pixels (upper triangular; skew allowed).
    size : (int, int)
        Image (width, height), pixels.
    near, far : float
        Clipping depths along the optical axis, metres, ``0 < near < far``.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    W, H = float(size[0]), float(size[1])
    fx, s, cx = float(K[0, 0]), float(K[0, 1]), float(K[0, 2])
    fy, cy = float(K[1, 1]), float(K[1, 2])
    n, f = float(near), float(far)
    return np.array([
        [2 * fx / W, -2 * s / W, -(2 * (cx + 0.5) / W - 1), 0.0],
        [0.0, 2 * fy / H, 2 * (cy + 0.5) / H - 1, 0.0],
        [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
        [0.0, 0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Canvas:
    """The undistorted pinhole image a distorted camera's render is drawn on first.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Intrinsics of the canvas: the camera's ``K`` with the principal point moved by the margin.
    size : (int, int)
        Canvas (width, height), pixels.
    map_x, map_y : ndarray of float32, shape (H, W), or None
        For every pixel of the distorted image, where to sample the canvas
        (``cv2.remap``); None for a camera without distortion (the canvas is the image).
    """

    K: np.ndarray
    size: tuple
    map_x: np.ndarray | None
    map_y: np.ndarray | None

    def scaled(self, factor: int) -> Canvas:
        """The same canvas sampled ``factor`` times finer (pixel edges scale: ``u' + 0.5 = f (u + 0.5)``)."""
        f = int(factor)
        if f == 1:
            return self
        K = self.K.copy()
        K[:2] *= f
        K[0, 2] = f * (self.K[0, 2] + 0.5) - 0.5
        K[1, 2] = f * (self.K[1, 2] + 0.5) - 0.5
        mx = None if self.map_x is None else (f * (self.map_x + 0.5) - 0.5).astype(np.float32)
        my = None if self.map_y is None else (f * (self.map_y + 0.5) - 0.5).astype(np.float32)
        return Canvas(K, (self.size[0] * f, self.size[1] * f), mx, my)

    def warp(self, image: np.ndarray, nearest: bool = False, fill=0) -> np.ndarray:
        """Canvas image (h, w, ...) -> camera image (H, W, ...)."""
        if self.map_x is None:
            return image
        import cv2

        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(image, self.map_x, self.map_y, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)


def _canvas_key(camera: Camera) -> tuple:
    return (np.asarray(camera.K, float).tobytes(), np.asarray(camera.dist, float).tobytes(), tuple(camera.size))


@lru_cache(maxsize=32)
def _canvas_cached(key: tuple, max_margin: float) -> Canvas:
    import cv2

    K = np.frombuffer(key[0]).reshape(3, 3).copy()
    dist = np.frombuffer(key[1]).copy()
    W, H = key[2]
    if not np.any(dist):
        return Canvas(K, (W, H), None, None)
    mx, my = cv2.initInverseRectificationMap(K, dist, np.eye(3), K, (W, H), cv2.CV_32FC1)
    # how far beyond the image the distorted image's rays reach on the canvas, pixels
    over_x = max(0.0, -float(mx.min()) - 0.5, float(mx.max()) - (W - 0.5))
    over_y = max(0.0, -float(my.min()) - 0.5, float(my.max()) - (H - 0.5))
    px = int(min(math.ceil(over_x) + 2, max_margin * W))
    py = int(min(math.ceil(over_y) + 2, max_margin * H))
    Kc = K.copy()
    Kc[0, 2] += px
    Kc[1, 2] += py
    return Canvas(Kc, (W + 2 * px, H + 2 * py), (mx + px).astype(np.float32), (my + py).astype(np.float32))


def pinhole_canvas(camera: Camera, max_margin: float = 0.5) -> Canvas:
    """The undistorted canvas and the remap into ``camera``'s distorted image (cached per camera).

    Parameters
    ----------
    camera : Camera
    max_margin : float
        Largest margin on each side, as a fraction of the image size (a wildly distorted
        calibration would otherwise ask for a huge canvas; rays beyond it render empty).

    Returns
    -------
    Canvas
    """
    return _canvas_cached(_canvas_key(camera), float(max_margin))


def clip_range(camera: Camera, meshes, default=(0.5, 500.0)) -> tuple[float, float]:
    """Near and far clipping depths (metres) that hold every vertex in front of ``camera``.

    ``near`` is half the nearest depth (at least 5 cm, at most 5 m), ``far`` 1.5 times the
    farthest; depth precision stays below a millimetre at broadcast distances.
    """
    zs = []
    for m in meshes:
        v = _vertices(m)
        if len(v):
            z = camera.to_camera(v)[:, 2]
            zs.append(z[z > 1e-3])
    z = np.concatenate(zs) if zs else np.zeros(0)
    if len(z) == 0:
        return default
    near = float(np.clip(0.5 * z.min(), 0.05, 5.0))
    far = float(max(1.5 * z.max(), near * 10))
    return near, far


_PLOTTERS: dict = {}
_GL_PID: list = []
"""The process that created this module's GL contexts (a forked child inherits the list)."""


def _plotter(size, lighting: str = "light kit", antialias: int = 4):
    """An off-screen plotter sized ``size``, reused within a process.

    Creating one and compiling its shaders costs 0.3-3 s on llvmpipe; a reused one is
    resized instead.

    Raises
    ------
    RuntimeError
        In a process forked from one that had already rendered (Mesa hangs there): workers
        that render must be forked before the parent's first render, or spawned.
    """
    import os

    from workbench.render.offscreen import check_offscreen

    check_offscreen()
    import pyvista as pv

    key = (os.getpid(), lighting, int(antialias))
    if _GL_PID and _GL_PID[0] != key[0]:
        raise RuntimeError(
            f"off-screen rendering in process {key[0]}, forked from process {_GL_PID[0]} that had already rendered: "
            "Mesa's GL state does not survive fork (the render would hang). Render in the parent only, fork the "
            "workers before the parent's first render, or start them with the 'spawn' context")
    pl = _PLOTTERS.get(key)
    if pl is None or getattr(pl, "_closed", False) or pl.ren_win is None:
        _GL_PID[:] = [key[0]]
        from workbench.render.offscreen import mark_gl_used

        mark_gl_used()
        pl = pv.Plotter(off_screen=True, window_size=(int(size[0]), int(size[1])), lighting=lighting)
        pl.ren_win.SetMultiSamples(int(antialias))
        pl.set_background("black")
        _PLOTTERS[key] = pl
    elif tuple(pl.window_size) != (int(size[0]), int(size[1])):
        pl.window_size = (int(size[0]), int(size[1]))  # same GL context: compiled shaders are kept
    return pl


def _screenshot(pl) -> np.ndarray:
    """Render, grab RGBA and empty the plotter for its next use.

    The explicit ``Render()`` matters: on a reused plotter PyVista's ``screenshot`` reads
    the buffer without rendering (it would return the previous image).
    """
    try:
        pl.ren_win.Render()
        return np.ascontiguousarray(pl.screenshot(return_img=True, transparent_background=True))
    finally:
        pl.clear_actors()


def _set_camera(pl, camera: Camera, K: np.ndarray, size, near: float, far: float) -> None:
    from vtkmodules.vtkCommonMath import vtkMatrix4x4  # (``import vtk`` loads every VTK module: seconds)

    vc = pl.camera
    C = camera.centre
    vc.position = tuple(map(float, C))
    vc.focal_point = tuple(map(float, C + camera.R[2]))
    vc.up = tuple(map(float, -camera.R[1]))
    P = opengl_projection(K, size, near, far)
    m = vtkMatrix4x4()
    for i in range(4):
        for j in range(4):
            m.SetElement(i, j, float(P[i, j]))
    vc.SetExplicitProjectionTransformMatrix(m)
    vc.SetUseExplicitProjectionTransformMatrix(True)
    pl.camera_set = True


def _colour01(c):
    if isinstance(c, str):
        return c
    c = np.asarray(c, float)
    return tuple((c / 255.0 if c.max() > 1.0 else c).tolist())


def _n_faces(m) -> int:
    return int(m.n_cells) if hasattr(m, "n_cells") else len(m.faces)


def _vertices(m) -> np.ndarray:
    return np.asarray(m.points if hasattr(m, "n_cells") else m.vertices, float)


def _add_items(pl, items, flat: bool = False) -> None:
    import pyvista as pv

    for it in items:
        m = it["mesh"]
        if _n_faces(m) == 0:
            continue
        pm = pv.wrap(m) if not isinstance(m, pv.DataSet) else m
        kw = dict(opacity=float(it.get("opacity", 1.0)), smooth_shading=bool(it.get("smooth", False)) and not flat,
                  show_edges=False, lighting=not flat and it.get("lighting", True))
        if it.get("face_colors") is not None:
            pm = pm.copy()
            pm.cell_data["rgb"] = np.asarray(it["face_colors"], np.uint8)[:, :3]
            kw.update(scalars="rgb", rgb=True)
        else:
            kw.update(color=_colour01(it.get("color", (200, 200, 200))))
        if flat:
            kw.update(ambient=1.0, diffuse=0.0, specular=0.0)
        else:
            kw.update(ambient=float(it.get("ambient", 0.25)), diffuse=float(it.get("diffuse", 0.8)),
                      specular=float(it.get("specular", 0.1)))
        pl.add_mesh(pm, render=False, **kw)


def render_in_camera(items, camera: Camera, *, antialias: bool = True, background=None,
                     near_far=None, where: str = "camera") -> np.ndarray:
    """Render meshes as ``camera`` sees them; RGBA, to the pixel of its frames.

    Parameters
    ----------
    items : list of dict
        ``{"mesh": trimesh.Trimesh, "color": (r, g, b) 0-255 or 0-1, "opacity": float,
        "smooth": bool, "face_colors": (F, 3) uint8 (instead of "color"), "ambient",
        "diffuse", "specular": floats}``; world metres.
    camera : Camera
        OpenCV camera (K, distortion, R, t, size); checked by :func:`check_camera`.
    antialias : bool
        4x multisampling (edges blend into the alpha channel).
    background : None or ndarray of uint8, shape (H, W, 3)
        An image to composite the render over (alpha blending); None returns the render
        with its alpha.
    near_far : (float, float), optional
        Clipping depths, metres (default :func:`clip_range`).
    where : str
        What the camera is, for error messages.

    Returns
    -------
    ndarray of uint8, shape (H, W, 4) if ``background`` is None, else (H, W, 3)
        Alpha 0 where nothing was drawn.
    """
    check_camera(camera, where)
    canvas = pinhole_canvas(camera)
    meshes = [it["mesh"] for it in items]
    near, far = near_far or clip_range(camera, meshes)
    pl = _plotter(canvas.size, antialias=4 if antialias else 0)
    _add_items(pl, items)
    _set_camera(pl, camera, canvas.K, canvas.size, near, far)
    img = _screenshot(pl)
    rgba = canvas.warp(np.ascontiguousarray(img), fill=(0, 0, 0, 0))
    if background is None:
        return rgba
    return composite(rgba, background)


def composite(rgba: np.ndarray, background: np.ndarray, opacity: float = 1.0) -> np.ndarray:
    """Alpha-blend an RGBA render over an RGB image of the same size (uint8)."""
    a = rgba[..., 3:4].astype(np.float32) / 255.0 * float(opacity)
    out = rgba[..., :3].astype(np.float32) * a + np.asarray(background, np.float32)[..., :3] * (1 - a)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def render_labels(meshes, camera: Camera, near_far=None, where: str = "camera", supersample: int | None = None) -> np.ndarray:
    """Which mesh each pixel of ``camera`` sees: an index image (the silhouettes, exactly).

    Flat colours, no lighting, no anti-aliasing: a pixel belongs to a mesh when its centre
    falls inside the mesh's projection (nearest mesh wins), as a rasteriser's pixel-centre
    rule. Without distortion this is exact. With distortion the undistorted canvas is
    rendered ``supersample`` times finer (default 2) and remapped by nearest neighbour,
    so an outline is placed to within ``0.5 / supersample`` pixel.

    Parameters
    ----------
    meshes : list of trimesh.Trimesh or pyvista.PolyData
        World metres; at most 2^24 - 1 of them.
    camera : Camera
    supersample : int, optional
        Canvas oversampling for distorted cameras (default 2; 1 without distortion).

    Returns
    -------
    ndarray of int32, shape (H, W)
        Index into ``meshes``, -1 where no mesh is seen.
    """
    check_camera(camera, where)
    canvas = pinhole_canvas(camera)
    if canvas.map_x is not None:
        canvas = canvas.scaled(2 if supersample is None else supersample)
    near, far = near_far or clip_range(camera, meshes)
    pl = _plotter(canvas.size, lighting="none", antialias=0)
    import pyvista as pv

    for i, m in enumerate(meshes):
        if _n_faces(m) == 0:
            continue
        code = i + 1  # exact integer colours: 8 bits a channel, no lighting, no blending
        c = np.array([code & 255, (code >> 8) & 255, (code >> 16) & 255], float) / 255.0
        pm = pv.wrap(m) if not isinstance(m, pv.DataSet) else m
        pl.add_mesh(pm, color=tuple(c.tolist()), lighting=False, ambient=1.0, diffuse=0.0, specular=0.0,
                    show_edges=False, smooth_shading=False, render=False)
    _set_camera(pl, camera, canvas.K, canvas.size, near, far)
    img = _screenshot(pl)[..., :3].copy()
    img = canvas.warp(np.ascontiguousarray(img), nearest=True)
    code = img[..., 0].astype(np.int32) | (img[..., 1].astype(np.int32) << 8) | (img[..., 2].astype(np.int32) << 16)
    return code - 1


def orbit_camera(target, distance: float, azimuth_deg: float, elevation_deg: float, size=(1280, 720),
                 fov_deg: float = 30.0, name: str = "virtual") -> Camera:
    """A free (virtual) camera on a sphere about ``target``, looking at it, no distortion.

    Parameters
    ----------
    target : array-like, shape (3,)
        World metres.
    distance : float
        Metres from the target.
    azimuth_deg : float
        Direction from the target to the camera, degrees about +Z from +X (-90: from the
        south touchline, where the main broadcast cameras stand).
    elevation_deg : float
        Degrees above the horizontal.
    size : (int, int)
        Image (width, height), pixels.
    fov_deg : float
        Horizontal field of view, degrees.

    Returns
    -------
    Camera
    """
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    d = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    tgt = np.asarray(target, float)
    pos = tgt + float(distance) * d
    w, h = int(size[0]), int(size[1])
    f = 0.5 * w / math.tan(0.5 * math.radians(fov_deg))
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    R = look_at_rotation(pos, tgt)
    return Camera(K, np.zeros(5), R, -R @ pos, (w, h), name)


def fit_orbit_camera(points, azimuth_deg: float = -70.0, elevation_deg: float = 32.0, size=(1280, 720),
                     fov_deg: float = 30.0, fill: float = 0.82, min_distance: float = 6.0) -> Camera:
    """The nearest :func:`orbit_camera` that frames every point within ``fill`` of the image.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        What must be seen (e.g. the corners of every player's box), world metres.
    fill : float
        Largest fraction of the half-width / half-height any point may reach from the centre.

    Returns
    -------
    Camera
    """
    P = np.asarray(points, float).reshape(-1, 3)
    lo, hi = P.min(0), P.max(0)
    target = 0.5 * (lo + hi)
    w, h = size

    def fits(dist):
        cam = orbit_camera(target, dist, azimuth_deg, elevation_deg, size, fov_deg)
        uv, z = cam.project(P)
        if np.any(z <= 0.1):
            return False
        dx = np.abs(uv[:, 0] - (w - 1) / 2) / (w / 2)
        dy = np.abs(uv[:, 1] - (h - 1) / 2) / (h / 2)
        return bool(max(dx.max(), dy.max()) <= fill)

    a, b = float(min_distance), float(max(min_distance * 2, 4 * np.linalg.norm(hi - lo) + 10))
    while not fits(b):
        b *= 2
        if b > 1e5:
            break
    if fits(a):
        b = a
    for _ in range(40):
        m = 0.5 * (a + b)
        if fits(m):
            b = m
        else:
            a = m
    return orbit_camera(target, b, azimuth_deg, elevation_deg, size, fov_deg)
