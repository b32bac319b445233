"""A broadcast camera rig like the paper's Figure 8: cameras around a stadium.

Half of the cameras are static wide shots, each framing one half of the pitch from the
stands or from behind a goal; the other half are operator cameras that pan, tilt and zoom
to follow the play (a critically damped follow of the play centre with a little operator
jitter; the framed width drifts between ``zoom_width_m``). All stand 10-25 m high and
30-60 m back from the touchlines (or goal lines). Lenses have a little barrel distortion,
more on the wide shots.

Examples
--------
>>> from workbench.synth.scene import SceneParams, synthesize_scene
>>> scene = synthesize_scene(SceneParams(n_players=4, n_frames=20))
>>> rig = broadcast_rig(scene, RigParams(n_cameras=6, image_size=(640, 360)))
>>> [c.kind for c in rig]
['static', 'static', 'static', 'operator', 'operator', 'operator']
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from workbench.capture.camera import Camera, CameraSequence, look_at_rotation

__all__ = ["RigParams", "broadcast_rig", "views_per_actor"]


@dataclass(frozen=True)
class RigParams:
    """The camera rig's numbers.

    Attributes
    ----------
    n_cameras : int
        Total cameras; half static wide shots, half operator cameras.
    image_size : tuple of int
        (width, height) pixels.
    height_m : tuple of float
        Camera height range, metres.
    setback_m : tuple of float
        Distance behind the touchline or goal line, metres.
    zoom_width_m : tuple of float
        Range of the pitch width an operator camera frames, metres.
    follow_s : float
        Time constant of an operator's pan/tilt follow, seconds.
    jitter_deg : float
        Operator jitter (standard deviation of the aim), degrees.
    k1_wide, k1_tele : tuple of float
        Radial distortion ranges for wide and operator lenses.
    seed : int
    """

    n_cameras: int = 12
    image_size: tuple = (1920, 1080)
    height_m: tuple = (10.0, 25.0)
    setback_m: tuple = (30.0, 60.0)
    zoom_width_m: tuple = (30.0, 50.0)
    follow_s: float = 0.8
    jitter_deg: float = 0.08
    k1_wide: tuple = (-0.08, -0.02)
    k1_tele: tuple = (-0.02, 0.01)
    seed: int = 0

    def __post_init__(self):
        from workbench.errors import ParameterError, check_pair, check_range
        from workbench.limits import MAX_CAMERAS, MIN_CAMERAS

        src = "RigParams"
        check_range(src, "n_cameras", self.n_cameras, lo=MIN_CAMERAS, hi=MAX_CAMERAS, integer=True)
        try:
            w, h = self.image_size
        except (TypeError, ValueError):
            raise ParameterError(src, "image_size", f"must be (width, height) pixels, got {self.image_size!r}") from None
        check_range(src, "image_size", w, lo=32, hi=16384, integer=True)
        check_range(src, "image_size", h, lo=32, hi=16384, integer=True)
        for f in ("height_m", "setback_m", "zoom_width_m"):
            check_pair(src, f, getattr(self, f), lo=0, lo_open=True)
        check_range(src, "follow_s", self.follow_s, lo=0, lo_open=True)
        check_range(src, "jitter_deg", self.jitter_deg, lo=0)
        check_pair(src, "k1_wide", self.k1_wide)
        check_pair(src, "k1_tele", self.k1_tele)
        check_range(src, "seed", self.seed, lo=0, integer=True)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _stand_position(rng, pitch, params: RigParams, side: str, along: float) -> np.ndarray:
    """A camera position in the stands: side 'south'/'north' (touchlines) or 'west'/'east' (goals)."""
    h = rng.uniform(*params.height_m)
    back = rng.uniform(*params.setback_m)
    L, W = pitch.length / 2, pitch.width / 2
    if side == "south":
        return np.array([along, -W - back, h])
    if side == "north":
        return np.array([along, W + back, h])
    if side == "west":
        return np.array([-L - back, along, h])
    return np.array([L + back, along, h])


def _focal_to_fit(position, target, points, size, margin=0.92) -> float:
    """Focal length (px) at which all ``points`` (N, 3) fit the image around ``target``."""
    R = look_at_rotation(position, target)
    Xc = (np.asarray(points) - position) @ R.T
    xy = np.abs(Xc[:, :2] / Xc[:, 2:3])
    w, h = size
    return float(min(margin * w / 2 / xy[:, 0].max(), margin * h / 2 / xy[:, 1].max()))


def _distortion(rng, k1_range) -> np.ndarray:
    k1 = rng.uniform(*k1_range)
    return np.array([k1, -0.3 * k1 * rng.uniform(0, 1), rng.normal(0, 2e-4), rng.normal(0, 2e-4), 0.0])


def _intrinsics(f: float, size) -> np.ndarray:
    w, h = size
    return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


def broadcast_rig(scene, params: RigParams = RigParams(), pitch=None) -> list[CameraSequence]:
    """The true cameras of a scene: static wide shots and operator cameras following play.

    Parameters
    ----------
    scene : workbench.synth.scene.Scene
        Its play centre (T, 2) drives the operator cameras.
    params : RigParams
    pitch : Pitch, optional

    Returns
    -------
    list of CameraSequence
        ``n_cameras // 2`` static (``kind='static'``) then the operator cameras.
    """
    if pitch is None:
        from workbench.capture.pitch import Pitch

        pitch = Pitch()
    rng = np.random.default_rng(params.seed + 7919)
    T = scene.n_frames
    size = tuple(params.image_size)
    L, W = pitch.length / 2, pitch.width / 2
    n_static = params.n_cameras // 2
    n_op = params.n_cameras - n_static
    cams: list[CameraSequence] = []

    # static wide shots: alternate ends; positions cycle through the two stands and behind the goal
    sides = ("south", "north", "behind")
    for i in range(n_static):
        end = -1.0 if i % 2 == 0 else 1.0
        where = sides[(i // 2) % 3]
        if where == "behind":
            pos = _stand_position(rng, pitch, params, "west" if end < 0 else "east", rng.uniform(-15, 15))
        else:
            pos = _stand_position(rng, pitch, params, where, end * rng.uniform(10, 35))
        half = np.array([[end * x, y, 0.0] for x in (-2.0, L + 2.0) for y in (-W - 2.0, W + 2.0)])
        target = np.array([end * L / 2, rng.uniform(-4, 4), 0.0])
        f = _focal_to_fit(pos, target, np.concatenate([half, half + [0, 0, 2.0]]), size)
        K = _intrinsics(f, size)
        R = look_at_rotation(pos, target)
        dist = _distortion(rng, params.k1_wide)
        seq = CameraSequence(f"cam{i:02d}", "static", np.repeat(K[None], T, 0), np.repeat(dist[None], T, 0),
                             np.repeat(R[None], T, 0), np.repeat((-R @ pos)[None], T, 0), size,
                             meta={"position": pos.tolist(), "aim": target.tolist(), "shot": f"wide {where}"})
        cams.append(seq)

    # operator cameras: main camera on the halfway line, then 18-yard lines, opposite, behind goals
    layout = [("south", 0.0), ("south", -L + 16.5), ("south", L - 16.5), ("north", 0.0), ("west", 0.0), ("east", 0.0)]
    play = np.concatenate([scene.play_centre, np.zeros((T, 1))], axis=1)
    dt = 1.0 / scene.params.rate_hz
    for j in range(n_op):
        side, along = layout[j % len(layout)]
        pos = _stand_position(rng, pitch, params, side, along + rng.uniform(-5, 5))
        # critically damped follow of the play centre, plus jitter
        aim = np.empty((T, 3))
        x, v = play[0].copy(), np.zeros(3)
        w0 = 2.0 / params.follow_s
        for t in range(T):
            a = w0 * w0 * (play[t] - x) - 2 * w0 * v
            v = v + a * dt
            x = x + v * dt
            aim[t] = x
        dist_to = np.linalg.norm(aim - pos, axis=1)
        jit = np.deg2rad(params.jitter_deg) * dist_to[:, None] * _smooth_noise(rng, T, 3, 6)
        aim = aim + jit * [1.0, 1.0, 0.3]
        # the framed width drifts slowly between the zoom limits: zoom in and out
        lo, hi = params.zoom_width_m
        width = lo + (hi - lo) * (0.5 + 0.5 * np.sin(rng.uniform(0, 2 * np.pi) + np.arange(T) * dt
                                                      * 2 * np.pi / rng.uniform(6, 12)))
        f = size[0] * dist_to / width
        K = np.stack([_intrinsics(fi, size) for fi in f])
        R = np.stack([look_at_rotation(pos, aim[t]) for t in range(T)])
        t_vec = -np.einsum("tij,j->ti", R, pos)
        dist = np.repeat(_distortion(rng, params.k1_tele)[None], T, 0)
        cams.append(CameraSequence(f"cam{n_static + j:02d}", "operator", K, dist, R, t_vec, size,
                                   meta={"position": pos.tolist(), "shot": f"operator {side}"}))
    return cams


def _smooth_noise(rng, T: int, dims: int, window: int) -> np.ndarray:
    """Unit-variance noise low-passed over ``window`` frames, shape (T, dims)."""
    x = rng.normal(size=(T + 2 * window, dims))
    k = np.hanning(2 * window + 1)
    k /= np.sqrt((k * k).sum())
    y = np.stack([np.convolve(x[:, d], k, mode="same") for d in range(dims)], axis=1)
    return y[window:window + T]


def views_per_actor(cams: list[CameraSequence], points: np.ndarray) -> np.ndarray:
    """How many cameras see each point in each frame.

    Parameters
    ----------
    cams : list of CameraSequence
    points : ndarray, shape (T, A, 3)
        E.g. the actors' root positions.

    Returns
    -------
    ndarray of int, shape (T, A)
    """
    T, A = points.shape[:2]
    out = np.zeros((T, A), dtype=int)
    for c in cams:
        for t in range(T):
            cam: Camera = c.at(t)
            uv, z = cam.project(points[t])
            out[t] += cam.in_image(uv, z, margin=-10)
    return out
