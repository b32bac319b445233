"""A client-side 3-D view: WebGL in the browser, actors updated in place frame after frame.

:class:`GLView` is a :class:`panel.custom.JSComponent` with an inline ES module and no
imports (nothing is fetched from outside the server). Python sends *actors*, named
triangle meshes or line sets with a colour, an opacity and an optional pick id; the browser
keeps one set of GPU buffers per actor name and re-fills them when a frame step sends the
actor again (the scene is never rebuilt), drops the actors no longer sent, and draws:

- orbit with the left mouse button, pan with the right one (or shift + left), zoom with
  the wheel, all in the browser (no round trip to the server);
- a click that does not drag picks the actor under the pointer (an off-screen pass that
  draws each pickable actor in a colour encoding its pick id) and reports its id to Python
  (:meth:`GLView.on_pick`);
- the ``<canvas>`` (class ``wb-gl`` plus ``css_name``) carries ``data-frame`` once the
  frame's actors have been drawn, and ``data-azimuth`` / ``data-elevation`` /
  ``data-distance`` of the current orbit, ``data-names`` of the actors drawn (what the
  browser tests read), and a ``wbPick(x, y)`` method (the pick id at a canvas pixel).

Geometry helpers (:func:`mesh_actor`, :func:`bone_prisms`, :func:`frustum_lines`,
:func:`camera_marker`) turn the model's arrays into actors. Points are world metres, Z up.
"""

from __future__ import annotations

import base64

import numpy as np
import panel as pn
import param

from workbench.dashboard.widgets import BUFFER_CAP, HUB_JS

__all__ = ["GLView", "mesh_actor", "lines_actor", "bone_prisms", "frustum_lines", "look_depth", "camera_marker",
           "orbit_view", "fit_view", "project"]


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _packed(P: np.ndarray, I: np.ndarray) -> dict:
    """Points and indices as the browser reads them, in half the bytes of float32 / uint32:
    points as uint16 steps over their bounding box (``q``: origin x, y, z and step x, y, z,
    metres; a step is the box / 65535, under a millimetre for a 60 m pitch), indices as
    uint16 when there are at most 65536 points (``i16``)."""
    P = np.asarray(P, np.float64).reshape(-1, 3)
    if len(P):
        lo, hi = P.min(0), P.max(0)
        step = np.maximum(hi - lo, 1e-9) / 65535.0
        Q = np.rint((P - lo) / step).astype(np.uint16)
    else:
        lo, step, Q = np.zeros(3), np.ones(3), np.zeros((0, 3), np.uint16)
    small = len(P) <= 65536
    return {"pos": _b64(Q, np.uint16), "q": [float(v) for v in lo] + [float(v) for v in step],
            "idx": _b64(I, np.uint16 if small else np.uint32), "i16": bool(small)}


def mesh_actor(points: np.ndarray, faces: np.ndarray, colour, opacity: float = 1.0, pick: int | None = None,
               lit: bool = True) -> dict:
    """A triangle-mesh actor.

    Parameters
    ----------
    points : ndarray, shape (V, 3)
        World metres.
    faces : ndarray of int, shape (F, 3)
        Triangles (indices into ``points``).
    colour : sequence of 3 int
        RGB 0-255.
    opacity : float
        0..1; below 1 the actor is drawn after the opaque ones, without writing depth.
    pick : int, optional
        The id a click on this actor reports (a track id); None: not pickable.
    lit : bool
        Shaded by a headlight (False: flat colour, e.g. the pitch).

    Returns
    -------
    dict
        ``kind`` "mesh", ``pos`` / ``idx`` / ``q`` / ``i16`` (base64 uint16 steps over the
        points' box and uint16 or uint32 indices: :func:`_packed`), ``n`` (index count),
        ``colour``, ``opacity``, ``pick`` (-1: none), ``lit``.
    """
    P = np.asarray(points, np.float32).reshape(-1, 3)
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(F) and (F.min() < 0 or F.max() >= len(P)):
        raise ValueError(f"face indices out of range 0..{len(P) - 1}")
    return {"kind": "mesh", **_packed(P, F), "n": int(F.size),
            "colour": [int(c) for c in colour[:3]], "opacity": float(opacity), "pick": -1 if pick is None else int(pick),
            "lit": bool(lit)}


def lines_actor(points: np.ndarray, segments: np.ndarray, colour, opacity: float = 1.0) -> dict:
    """A line-set actor (one pixel wide, not pickable): ``segments`` (K, 2) indices into ``points`` (N, 3)."""
    P = np.asarray(points, np.float32).reshape(-1, 3)
    S = np.asarray(segments, np.int64).reshape(-1, 2)
    return {"kind": "lines", **_packed(P, S), "n": int(S.size),
            "colour": [int(c) for c in colour[:3]], "opacity": float(opacity), "pick": -1, "lit": False}


def bone_prisms(joints: np.ndarray, bones: np.ndarray, radius: float = 0.025) -> tuple[np.ndarray, np.ndarray]:
    """Sticks of a skeleton as thin square prisms (WebGL draws lines one pixel wide).

    Parameters
    ----------
    joints : ndarray, shape (J, 3)
        World metres.
    bones : ndarray of int, shape (K, 2)
        (joint, parent) pairs.
    radius : float
        Half the prism's side, metres.

    Returns
    -------
    points : ndarray of float32, shape (8 K, 3)
    faces : ndarray of int64, shape (12 K, 3)
        Four sides and two caps per bone.
    """
    J = np.asarray(joints, float).reshape(-1, 3)
    B = np.asarray(bones, int).reshape(-1, 2)
    if len(B) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    a, b = J[B[:, 0]], J[B[:, 1]]
    d = b - a
    n = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(n > 1e-9, d / np.maximum(n, 1e-9), [0.0, 0.0, 1.0])
    ref = np.where(np.abs(d[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(d, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    corners = np.stack([u + v, -u + v, -u - v, u - v], 1) * radius          # (K, 4, 3)
    pts = np.concatenate([a[:, None] + corners, b[:, None] + corners], 1)   # (K, 8, 3)
    quad = []
    for k in range(4):
        k1 = (k + 1) % 4
        quad += [(k, k1, 4 + k1), (k, 4 + k1, 4 + k)]
    quad += [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]
    q = np.array(quad, np.int64)
    faces = (q[None] + 8 * np.arange(len(B))[:, None, None]).reshape(-1, 3)
    return pts.reshape(-1, 3).astype(np.float32), faces


def look_depth(camera, ground_z: float = 0.0, fallback: float = 30.0, most: float = 400.0) -> float:
    """How far along its optical axis a camera looks at the pitch: the distance from its
    centre to where the axis meets the plane z = ``ground_z`` (metres), or ``fallback`` when
    the axis does not come down to it (a camera looking level or up), at most ``most``.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)     # looking along +y, level
    >>> look_depth(NS(R=R, t=-R @ [0, -50, 10])), look_depth(NS(R=R, t=-R @ [0, -50, 10]), fallback=7)
    (30.0, 7.0)
    >>> a = np.deg2rad(45); R2 = np.array([[1, 0, 0], [0, -np.sin(a), -np.cos(a)], [0, np.cos(a), -np.sin(a)]])
    >>> round(look_depth(NS(R=R2, t=-R2 @ [0, -10, 10])), 3)                  # 45 degrees down from 10 m
    14.142
    """
    R = np.asarray(camera.R, float)
    t = np.asarray(camera.t, float).reshape(3)
    C = -R.T @ t
    axis = R[2]                                            # the optical axis in the world (R.T @ [0, 0, 1])
    if axis[2] < -1e-6 and C[2] > ground_z:
        return float(min(most, (C[2] - ground_z) / -axis[2]))
    return float(fallback)


def frustum_lines(camera, depth: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A camera's frustum as line segments: its centre, the image corners ``depth`` metres
    out along the optical axis, and the axis itself.

    Parameters
    ----------
    camera : workbench.capture.camera.Camera
        ``K``, ``R``, ``t`` (x_cam = R X + t) and ``size`` (W, H); distortion ignored.
    depth : float, optional
        Distance of the image corners along the optical axis, metres. None: as far as the
        camera looks at the pitch (:func:`look_depth`), so the frustum reaches from the
        camera to the part of the pitch it sees, and is as visible from 100 m as from 5.

    Returns
    -------
    points : ndarray, shape (6, 3)
        The centre, the four corners (image order: top left, top right, bottom right,
        bottom left) and the point the axis reaches.
    segments : ndarray of int, shape (9, 2)
    """
    K = np.asarray(camera.K, float)
    R = np.asarray(camera.R, float)
    t = np.asarray(camera.t, float).reshape(3)
    W, H = camera.size
    if depth is None:
        depth = look_depth(camera)
    C = -R.T @ t
    uv = np.array([[0, 0, 1], [W, 0, 1], [W, H, 1], [0, H, 1], [K[0, 2], K[1, 2], 1]], float)
    rays = (np.linalg.inv(K) @ uv.T).T                     # camera frame, z = 1
    X = C + depth * (rays @ R)                             # R.T @ ray for each
    P = np.vstack([C, X])
    S = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1], [0, 5]])
    return P, S


def camera_marker(frustum_points: np.ndarray, fraction: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
    """A solid pyramid at a camera (apex at its centre, base toward what it sees), the first
    ``fraction`` of its frustum (:func:`frustum_lines`): a one-pixel frustum line is faint
    from a distance, the pyramid shows where the camera stands and where it points.

    Returns
    -------
    points : ndarray of float32, shape (5, 3)
    faces : ndarray of int64, shape (6, 3)
        Four sides and the base.
    """
    P = np.asarray(frustum_points, float).reshape(-1, 3)
    C = P[0]
    base = C + float(fraction) * (P[1:5] - C)
    pts = np.vstack([C, base]).astype(np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]], np.int64)
    return pts, faces


def orbit_view(target, azimuth_deg: float, elevation_deg: float, distance: float, fov_deg: float = 30.0,
               token: int = 0, keep_orbit: bool = False) -> dict:
    """The orbit a :class:`GLView` applies when ``token`` changes (``keep_orbit``: move the
    target only, keep the analyst's azimuth, elevation and distance)."""
    return {"target": [float(v) for v in target], "azimuth": float(azimuth_deg), "elevation": float(elevation_deg),
            "distance": float(distance), "fov": float(fov_deg), "token": int(token), "keep_orbit": bool(keep_orbit)}


def fit_view(points, azimuth_deg: float = -65.0, elevation_deg: float = 35.0, fov_deg: float = 30.0,
             aspect: float = 1.0, margin: float = 1.05, token: int = 0) -> dict:
    """The orbit (:func:`orbit_view`) from which every one of ``points`` is in view: aimed at
    the centre of their bounding box, at the distance where the sphere around it fits the
    view's narrower half-angle.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        World metres (non-finite rows are left out).
    azimuth_deg, elevation_deg : float
        Direction of the eye from the target, degrees.
    fov_deg : float
        Vertical field of view, degrees (the view's ``fov``).
    aspect : float
        Canvas width / height.
    margin : float
        Factor on the distance (1: the sphere touches the view's edges).

    Examples
    --------
    >>> P = np.array([[0, 0, 0], [40, 0, 10], [-30, 25, 12], [5, -30, 8]], float)
    >>> v = fit_view(P, aspect=440 / 300)
    >>> ndc = project(v, P, aspect=440 / 300)
    >>> bool((np.abs(ndc[:, :2]) <= 1).all() and (ndc[:, 2] > -1).all() and (ndc[:, 2] < 1).all())
    True
    """
    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    if len(P) == 0:
        P = np.zeros((1, 3))
    c = 0.5 * (P.min(0) + P.max(0))
    r = max(float(np.linalg.norm(P - c, axis=1).max()), 0.5)
    half = np.deg2rad(fov_deg) / 2
    half = min(half, np.arctan(np.tan(half) * max(float(aspect), 1e-6)))
    return orbit_view(c, azimuth_deg, elevation_deg, margin * r / np.sin(half), fov_deg, token=token)


def project(view: dict, points, aspect: float = 1.0) -> np.ndarray:
    """Normalised device coordinates (N, 3) of world ``points`` in a :class:`GLView` with
    orbit ``view`` (:func:`orbit_view`): the page's eye, look-at and perspective (near and
    far planes at 0.02 and 50 times the distance); in view when x, y, z are all in -1..1."""
    t = np.asarray(view["target"], float)
    a, e, d = np.deg2rad(view["azimuth"]), np.deg2rad(view["elevation"]), float(view["distance"])
    eye = t + d * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    z = (eye - t) / np.linalg.norm(eye - t)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    P = np.asarray(points, float).reshape(-1, 3) - eye
    cam = np.stack([P @ x, P @ y, P @ z], 1)
    n, f = 0.02 * d, 50.0 * d
    ft = 1.0 / np.tan(np.deg2rad(view["fov"]) / 2)
    w = -cam[:, 2]
    return np.stack([ft / aspect * cam[:, 0] / w, ft * cam[:, 1] / w,
                     ((f + n) / (n - f) * cam[:, 2] + 2 * f * n / (n - f)) / w], 1)


class GLView(pn.custom.JSComponent):
    """A WebGL view of named actors (see the module docstring).

    Parameters
    ----------
    actors : dict
        Name -> actor (:func:`mesh_actor`, :func:`lines_actor`) drawn this frame.
    static : dict
        Name -> actor that stays (the pitch): sent once.
    view : dict
        :func:`orbit_view`; applied when its ``token`` changes.
    frame : int
        The frame the actors show (written to the canvas's ``data-frame`` once drawn).
    css_name : str
        Extra class of the ``<canvas>``.
    background : list
        RGB 0-255.
    """

    actors = param.Dict(default={})
    static = param.Dict(default={})
    view = param.Dict(default={})
    frame = param.Integer(default=-1)
    gen = param.Integer(default=-1, doc="the buffer generation ``actors`` belong to (-1: not kept)")
    cued = param.Dict(default={}, doc="{frame, gen}: draw that frame's pre-sent actors")
    css_name = param.String(default="")
    background = param.List(default=[247, 247, 245])

    _esm = r"""
    // points come as uint16 steps over their box (qo: origin, qs: step, metres): the shader
    // places them, nothing is converted on a frame step
    const VS = `attribute vec3 p; attribute vec3 n; uniform mat4 mvp; uniform vec3 eye; uniform vec3 qo; uniform vec3 qs;
      varying vec3 vn; varying vec3 vd; varying vec3 vp;
      void main() { vec3 w = qo + qs * p; vn = n; vd = eye - w; vp = w; gl_Position = mvp * vec4(w, 1.0); }`;
    const FS = `precision mediump float; uniform vec4 col; uniform float lit; varying vec3 vn; varying vec3 vd;
      void main() {
        float s = 1.0;
        if (lit > 0.5) { vec3 nn = normalize(vn); vec3 d = normalize(vd);
          s = 0.38 + 0.62 * abs(dot(nn, d)); }
        gl_FragColor = vec4(col.rgb * s, col.a); }`;
    // with OES_standard_derivatives: each face's normal from the screen derivatives of the
    // position (flat shading), no normals to compute and upload on a frame step
    const FS_FLAT = `#extension GL_OES_standard_derivatives : enable
      precision mediump float; uniform vec4 col; uniform float lit; varying vec3 vd; varying vec3 vp;
      void main() {
        float s = 1.0;
        if (lit > 0.5) { vec3 nn = normalize(cross(dFdx(vp), dFdy(vp))); vec3 d = normalize(vd);
          s = 0.38 + 0.62 * abs(dot(nn, d)); }
        gl_FragColor = vec4(col.rgb * s, col.a); }`;
    function mul(a, b) { const o = new Float32Array(16);
      for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) { let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k]; o[i * 4 + j] = s; } return o; }
    function persp(fov, asp, n, f) { const t = 1 / Math.tan(fov / 2); const o = new Float32Array(16);
      o[0] = t / asp; o[5] = t; o[10] = (f + n) / (n - f); o[11] = -1; o[14] = 2 * f * n / (n - f); return o; }
    function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
    function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
    function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
    function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
    function lookAt(e, c, up) { const z = norm(sub(e, c)); const x = norm(cross(up, z)); const y = cross(z, x);
      return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                               -dot(x, e), -dot(y, e), -dot(z, e), 1]); }
    function decode(s, T) { const b = atob(s); const u = new Uint8Array(b.length);
      for (let i = 0; i < b.length; i++) u[i] = b.charCodeAt(i); return new T(u.buffer); }
    function points(Q, q) { const P = new Float32Array(Q.length);
      for (let i = 0; i < Q.length; i += 3) { P[i] = q[0] + q[3] * Q[i]; P[i + 1] = q[1] + q[4] * Q[i + 1];
        P[i + 2] = q[2] + q[5] * Q[i + 2]; } return P; }
    // uint16 indices are drawn as they come (no copy to uint32 on a frame step)
    function indices(a) { return a.i16 ? decode(a.idx, Uint16Array) : decode(a.idx, Uint32Array); }
    function normals(P, I) { const N = new Float32Array(P.length);
      for (let f = 0; f < I.length; f += 3) { const a = 3 * I[f], b = 3 * I[f + 1], c = 3 * I[f + 2];
        const u = [P[b] - P[a], P[b + 1] - P[a + 1], P[b + 2] - P[a + 2]];
        const v = [P[c] - P[a], P[c + 1] - P[a + 1], P[c + 2] - P[a + 2]]; const n = cross(u, v);
        for (const k of [a, b, c]) { N[k] += n[0]; N[k + 1] += n[1]; N[k + 2] += n[2]; } }
      return N; }

    export function render({ model, el }) {
      const canvas = document.createElement('canvas');
      canvas.className = 'wb-gl ' + model.css_name;
      canvas.style.display = 'block'; canvas.style.borderRadius = '3px'; canvas.style.cursor = 'grab';
      canvas.style.touchAction = 'none';
      // no multisampling: without a GPU (software WebGL) it costs more than the rest of a frame step
      const gl = canvas.getContext('webgl', {preserveDrawingBuffer: true, antialias: false});
      if (!gl) { const d = document.createElement('div'); d.className = 'wb-gl-missing';
        d.textContent = 'this browser has no WebGL: the 3-D view cannot be shown'; return d; }
      gl.getExtension('OES_element_index_uint');
      const flat = !!gl.getExtension('OES_standard_derivatives');
      const sh = (type, src) => { const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s); return s; };
      const prog = gl.createProgram();
      gl.attachShader(prog, sh(gl.VERTEX_SHADER, VS)); gl.attachShader(prog, sh(gl.FRAGMENT_SHADER, flat ? FS_FLAT : FS));
      gl.linkProgram(prog);
      const loc = {p: gl.getAttribLocation(prog, 'p'), n: gl.getAttribLocation(prog, 'n'),
        mvp: gl.getUniformLocation(prog, 'mvp'), eye: gl.getUniformLocation(prog, 'eye'),
        col: gl.getUniformLocation(prog, 'col'), lit: gl.getUniformLocation(prog, 'lit'),
        qo: gl.getUniformLocation(prog, 'qo'), qs: gl.getUniformLocation(prog, 'qs')};
      const actors = new Map();       // name -> GPU buffers, re-filled in place
      const orbit = {target: [0, 0, 1], az: -65, el: 30, dist: 20, fov: 30};
      let token = null, frame = -1;
      // an actor's base64 text decoded once, when it arrives (not when its frame is shown
      // while playing: 10 to 20 ms a frame), and dropped
      const prep = (a) => {
        if (a && a._Q === undefined && a.pos !== undefined) {
          a._Q = decode(a.pos, Uint16Array); a._I = indices(a); delete a.pos; delete a.idx; } };
      const put = (name, a) => {
        let g = actors.get(name);
        if (!g) { g = {vbo: gl.createBuffer(), nbo: gl.createBuffer(), ibo: gl.createBuffer()}; actors.set(name, g); }
        if (g.src !== a) {
          prep(a);
          const Q = a._Q, I = a._I;
          gl.bindBuffer(gl.ARRAY_BUFFER, g.vbo); gl.bufferData(gl.ARRAY_BUFFER, Q, gl.DYNAMIC_DRAW);
          if (!flat) { const P = points(Q, a.q); gl.bindBuffer(gl.ARRAY_BUFFER, g.nbo);
            gl.bufferData(gl.ARRAY_BUFFER, a.kind === 'mesh' ? normals(P, I) : new Float32Array(P.length), gl.DYNAMIC_DRAW); }
          gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, g.ibo); gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, I, gl.DYNAMIC_DRAW);
          g.src = a; g.q = a.q; g.itype = a.i16 ? gl.UNSIGNED_SHORT : gl.UNSIGNED_INT;
        }
        Object.assign(g, {kind: a.kind, n: a.n, colour: a.colour, opacity: a.opacity, pick: a.pick, lit: a.lit, live: true});
      };
      // actors pre-sent for frames ahead ({gen, frames: {frame: actors}}): a key press draws
      // the frame's actors from here at once; an older gen's (another selection...) are dropped
      HUB
      const buf = new Map();
      let gen = -1, current = model.actors || {};
      const keep = (g, f, a) => {
        if (g < gen) return false;
        if (g > gen) { buf.clear(); gen = g; canvas.dataset.gen = String(g); }
        for (const x of Object.values(a || {})) prep(x);
        buf.set(f, a);
        canvas.dataset.buffered = String(buf.size);
        if (buf.size > CAP) {
          const far = [...buf.keys()].sort((x, y) => Math.abs(y - frame) - Math.abs(x - frame));
          for (const k of far.slice(0, buf.size - CAP)) buf.delete(k);
        }
        return true;
      };
      const sync = () => {
        for (const g of actors.values()) g.live = false;
        for (const [k, a] of Object.entries(model.static || {})) put('static:' + k, a);
        for (const [k, a] of Object.entries(current || {})) put(k, a);
        for (const [k, g] of [...actors.entries()]) if (!g.live) {
          gl.deleteBuffer(g.vbo); gl.deleteBuffer(g.nbo); gl.deleteBuffer(g.ibo); actors.delete(k); }
      };
      const applyView = () => {
        const v = model.view || {};
        if (v.token === undefined || v.token === token) return;
        token = v.token;
        orbit.target = v.target.slice();
        if (!v.keep_orbit || orbit.fresh === undefined) {
          orbit.az = v.azimuth; orbit.el = v.elevation; orbit.dist = v.distance; orbit.fov = v.fov; orbit.fresh = false; }
      };
      const eyeOf = () => { const a = orbit.az * Math.PI / 180, e = orbit.el * Math.PI / 180, t = orbit.target;
        return [t[0] + orbit.dist * Math.cos(e) * Math.cos(a), t[1] + orbit.dist * Math.cos(e) * Math.sin(a),
                t[2] + orbit.dist * Math.sin(e)]; };
      const matrix = () => { const e = eyeOf();
        const P = persp(orbit.fov * Math.PI / 180, canvas.width / Math.max(canvas.height, 1), orbit.dist * 0.02, orbit.dist * 50);
        return [mul(P, lookAt(e, orbit.target, [0, 0, 1])), e]; };
      const drawActor = (g, col) => {
        gl.uniform4fv(loc.col, col); gl.uniform1f(loc.lit, g.lit ? 1 : 0);
        gl.uniform3f(loc.qo, g.q[0], g.q[1], g.q[2]); gl.uniform3f(loc.qs, g.q[3], g.q[4], g.q[5]);
        gl.bindBuffer(gl.ARRAY_BUFFER, g.vbo); gl.vertexAttribPointer(loc.p, 3, gl.UNSIGNED_SHORT, false, 0, 0);
        if (!flat) { gl.bindBuffer(gl.ARRAY_BUFFER, g.nbo); gl.vertexAttribPointer(loc.n, 3, gl.FLOAT, false, 0, 0); }
        gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, g.ibo);
        gl.drawElements(g.kind === 'mesh' ? gl.TRIANGLES : gl.LINES, g.n, g.itype, 0);
      };
      const setup = () => { const [M, e] = matrix(); gl.useProgram(prog);
        gl.uniformMatrix4fv(loc.mvp, false, M); gl.uniform3fv(loc.eye, e);
        gl.enableVertexAttribArray(loc.p); if (!flat && loc.n >= 0) gl.enableVertexAttribArray(loc.n);
        gl.enable(gl.DEPTH_TEST); };
      const draw = () => {
        const bg = model.background || [247, 247, 245];
        gl.viewport(0, 0, canvas.width, canvas.height);
        gl.clearColor(bg[0] / 255, bg[1] / 255, bg[2] / 255, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
        setup();
        const list = [...actors.values()];
        gl.disable(gl.BLEND); gl.depthMask(true);
        const rgba = (g, a) => [g.colour[0] / 255, g.colour[1] / 255, g.colour[2] / 255, a];
        for (const g of list) if (g.opacity >= 1) drawActor(g, rgba(g, 1));
        gl.enable(gl.BLEND); gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA); gl.depthMask(false);
        for (const g of list) if (g.opacity < 1) drawActor(g, rgba(g, g.opacity));
        gl.depthMask(true); gl.disable(gl.BLEND);
        canvas.dataset.azimuth = orbit.az.toFixed(1); canvas.dataset.elevation = orbit.el.toFixed(1);
        canvas.dataset.distance = orbit.dist.toFixed(2); canvas.dataset.actors = String(actors.size);
        canvas.dataset.names = [...actors.keys()].sort().join(' ');
        canvas.dataset.frame = String(frame);
      };
      let queued = false;
      const redraw = () => { if (queued) return; queued = true;
        requestAnimationFrame(() => { queued = false; draw(); }); };
      const pick = (x, y) => {
        const w = canvas.width, h = canvas.height;
        const fb = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
        const tex = gl.createTexture(); gl.bindTexture(gl.TEXTURE_2D, tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, w, h, 0, gl.RGBA, gl.UNSIGNED_BYTE, null);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
        gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
        const rb = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, rb);
        gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT16, w, h);
        gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, rb);
        gl.viewport(0, 0, w, h); gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
        setup(); gl.disable(gl.BLEND);
        for (const g of actors.values()) {
          if (g.kind !== 'mesh') continue;
          const id = g.pick + 1;        // 0: nothing; actors that are not pickable still hide what is behind them
          const c = g.pick >= 0 ? [(id & 255) / 255, ((id >> 8) & 255) / 255, ((id >> 16) & 255) / 255, 1] : [0, 0, 0, 0];
          const lit = g.lit; g.lit = false; drawActor(g, c); g.lit = lit;
        }
        const px = new Uint8Array(4);
        gl.readPixels(Math.round(x), Math.round(h - 1 - y), 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        gl.bindFramebuffer(gl.FRAMEBUFFER, null);
        gl.deleteFramebuffer(fb); gl.deleteTexture(tex); gl.deleteRenderbuffer(rb);
        draw();
        const id = px[0] + (px[1] << 8) + (px[2] << 16);
        return px[3] > 0 ? id - 1 : -1;
      };
      // ---- mouse: orbit (left), pan (right or shift+left), zoom (wheel), pick (click without drag)
      let drag = null;
      canvas.addEventListener('contextmenu', (e) => e.preventDefault());
      canvas.addEventListener('pointerdown', (e) => {
        drag = {x: e.clientX, y: e.clientY, x0: e.clientX, y0: e.clientY, pan: e.button === 2 || e.shiftKey, moved: false};
        canvas.setPointerCapture(e.pointerId); canvas.style.cursor = 'grabbing'; });
      canvas.addEventListener('pointermove', (e) => {
        if (!drag) return;
        const dx = e.clientX - drag.x, dy = e.clientY - drag.y; drag.x = e.clientX; drag.y = e.clientY;
        if (Math.abs(e.clientX - drag.x0) + Math.abs(e.clientY - drag.y0) > 3) drag.moved = true;
        if (drag.pan) {
          const a = orbit.az * Math.PI / 180, s = orbit.dist * 0.0016;
          const right = [-Math.sin(a), Math.cos(a)];
          orbit.target[0] -= s * (dx * right[0]) - s * dy * Math.cos(a) * 0;
          orbit.target[1] -= s * (dx * right[1]);
          orbit.target[2] += s * dy;
        } else {
          orbit.az -= 0.4 * dx; orbit.el = Math.max(-5, Math.min(89, orbit.el + 0.3 * dy));
        }
        redraw(); });
      canvas.addEventListener('pointerup', (e) => {
        if (!drag) return;
        const d = drag; drag = null; canvas.style.cursor = 'grab';
        if (!d.moved && e.button === 0) {
          const r = canvas.getBoundingClientRect();
          const id = pick((e.clientX - r.left) * canvas.width / r.width, (e.clientY - r.top) * canvas.height / r.height);
          canvas.dataset.picked = String(id);
          if (id >= 0) model.send_msg({pick: id});
        } else { model.send_msg({orbit: {azimuth: orbit.az, elevation: orbit.el, distance: orbit.dist}}); } });
      canvas.addEventListener('wheel', (e) => { e.preventDefault();
        orbit.dist = Math.max(0.5, Math.min(500, orbit.dist * Math.exp(0.0012 * e.deltaY))); redraw(); },
        {passive: false});
      // ---- size: the component's width (it may stretch) and height
      const fit = () => { const w = Math.max(50, Math.round(el.clientWidth || model.width || 400));
        const h = Math.max(50, Math.round(el.clientHeight || model.height || 300));
        if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h;
          canvas.style.width = w + 'px'; canvas.style.height = h + 'px'; redraw(); } };
      const ro = new ResizeObserver(fit); ro.observe(el);
      canvas.wbPick = (x, y) => pick(x, y);      // the pick id at canvas pixel (x, y), -1 for none (tests)
      let last = 'full';          // the server's last word: actors sent ('full') or a frame cued
      const update = () => {
        last = 'full';
        if (model.gen >= 0 && model.frame >= 0) keep(model.gen, model.frame, model.actors);
        if (!hub.stale(model.frame)) { current = model.actors; frame = model.frame; }
        sync(); applyView(); redraw(); };
      const cue = () => {
        last = 'cue';
        const c = model.cued || {};
        if (c.frame === undefined || hub.stale(c.frame)) return;
        const a = c.gen === gen ? buf.get(c.frame) : undefined;
        if (a === undefined) { model.send_msg({missing: c.frame}); return; }
        if (frame === c.frame && current === a) return;
        current = a; frame = c.frame; sync(); redraw(); };
      const seek = (f) => {
        if (f === null) {                 // the server's last word, if another frame is drawn
          const sf = last === 'cue' ? (model.cued || {}).frame : model.frame;
          if (sf !== frame) { if (last === 'cue') cue(); else update(); }
          return; }
        const a = buf.get(f); if (a === undefined) return;
        canvas.dataset.seek = String(f);   // drawn from the buffer (at the next animation frame)
        current = a; frame = f; sync();
        // while the page plays, seek runs in its animation frame: drawn now, not one frame later
        if (hub.playing) draw(); else redraw(); };
      hub.subs.add(seek);
      model.on('msg:custom', (msg) => {
        if (!msg || !msg.frames) return;
        for (const [f, a] of Object.entries(msg.frames)) keep(msg.gen, Number(f), a);
        if (hub.target !== null && hub.target !== frame) seek(hub.target);
      });
      model.on('actors', update); model.on('static', update); model.on('view', update);
      // 'gen' too: a frame shown afresh under a new generation changes the actors and gen
      // (not the frame), and a handler that ran before gen changed kept it under the old one,
      // which the new generation's first pre-sent frame then dropped (99 of 100 frames buffered)
      model.on('frame', update); model.on('gen', update); model.on('cued', cue); model.on('background', redraw);
      model.on('remove', () => { ro.disconnect(); hub.subs.delete(seek); });
      fit(); update();
      model.send_msg({ready: true});     // an empty buffer: the server pre-sends again
      return canvas;
    }
    """.replace("HUB", HUB_JS.strip()).replace("CAP", str(BUFFER_CAP))

    def __init__(self, **params):
        super().__init__(**params)
        self._pick, self._orbit, self._missing = [], [], []
        self.orbit = None
        self._n = 0

    def on_missing(self, callback) -> None:
        """``callback(frame)`` when the browser got a cue (:meth:`cue`) for actors it does not
        have; ``callback(None)`` when the view was (re)drawn in the page, with an empty buffer."""
        self._missing.append(callback)

    def on_pick(self, callback) -> None:
        """``callback(pick_id)`` when the analyst clicks an actor with a pick id."""
        self._pick.append(callback)

    def _handle_msg(self, msg):
        if "ready" in msg:
            for cb in self._missing:
                cb(None)
        if "missing" in msg:
            for cb in self._missing:
                cb(int(msg["missing"]))
        if "pick" in msg:
            for cb in self._pick:
                cb(int(msg["pick"]))
        if "orbit" in msg:
            self.orbit = dict(msg["orbit"])

    def show(self, actors: dict, frame: int, gen: int = -1) -> None:
        """Draw ``actors`` for ``frame`` (one message to the browser; kept in its buffer under ``gen`` >= 0)."""
        self.param.update(actors=actors, frame=int(frame), gen=int(gen))

    def cue(self, frame: int, gen: int) -> None:
        """Draw frame ``frame``'s actors from the browser's buffer (sent with :meth:`send_frames`)."""
        self._n += 1
        self.param.update(cued={"frame": int(frame), "gen": int(gen), "n": self._n})

    def send_frames(self, gen: int, frames: dict) -> None:
        """Pre-send actors: ``frames`` {frame: actors} for the browser's buffer under ``gen``."""
        self._send_msg({"gen": int(gen), "frames": {str(int(f)): a for f, a in frames.items()}})
