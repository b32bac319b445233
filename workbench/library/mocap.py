"""Motion clips: the DeepMimic library bundled with pybullet, resampling, looping, mirroring.

A :class:`Clip` is a pose sequence on a :class:`~workbench.library.body.Skeleton`: root
positions in world coordinates (Z up, metres, DESIGN.md section 3) and local link
rotations. The DeepMimic files are Y up; the change to Z up is made once, here, at load
time, by pre-multiplying the root's rotation and position by :data:`Y_UP_TO_Z_UP`.

Cyclic (``wrap``) clips are stored without the file's duplicate last frame; their
``period`` (seconds) and ``cycle_displacement`` (metres, horizontal) say how one cycle
joins the next, so :func:`resample` can loop them for any duration.

Examples
--------
>>> from workbench.library.clips import load_clip
>>> walk = load_clip("walk")
>>> walk.n_frames, walk.loop, round(walk.period, 3)
(38, 'wrap', 1.267)
>>> w25 = resample(walk, 25.0, duration=4.0)   # 100 frames, 3.2 cycles
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import find_peaks
from scipy.spatial.transform import Rotation, Slerp

from workbench.errors import DataError
from workbench.library.body import LinkFrames, Skeleton, forward_kinematics, humanoid_skeleton

__all__ = [
    "Clip",
    "Scissor",
    "DEEPMIMIC_CLIPS",
    "Y_UP_TO_Z_UP",
    "load_deepmimic",
    "resample",
    "mirror",
    "scissor_poses",
    "is_gait",
    "library_scissors",
]

DEEPMIMIC_CLIPS = (
    "walk", "run", "jump", "kick", "spinkick", "punch", "roll", "crawl", "cartwheel",
    "backflip", "dance_a", "dance_b", "getup_facedown", "getup_faceup", "spin",
)
"""The 15 humanoid3d clips of pybullet_data."""

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation from the motion files' frame (X forward, Y up, Z right) to the world (Z up).

The character's forward +X stays +X, up +Y becomes +Z, its right +Z becomes -Y."""

# DeepMimic frame layout: (link name, first column, number of columns)
_DEEPMIMIC_LAYOUT = (
    ("chest", 8, 4), ("neck", 12, 4),
    ("right_hip", 16, 4), ("right_knee", 20, 1), ("right_ankle", 21, 4),
    ("right_shoulder", 25, 4), ("right_elbow", 29, 1),
    ("left_hip", 30, 4), ("left_knee", 34, 1), ("left_ankle", 35, 4),
    ("left_shoulder", 39, 4), ("left_elbow", 43, 1),
)
_DEEPMIMIC_COLUMNS = 44


@dataclass(frozen=True)
class Scissor:
    """A scissor pose: a frame where the feet are furthest apart along the motion.

    Attributes
    ----------
    frame : int
        Frame index in the clip.
    side : {'left', 'right'}
        Which foot is forward.
    separation : float
        Foot separation along the direction of motion at that frame, metres.
    """

    frame: int
    side: str
    separation: float = 0.0

    def as_dict(self) -> dict:
        return {"frame": int(self.frame), "side": self.side, "separation_m": round(float(self.separation), 4)}


@dataclass
class Clip:
    """A motion clip on a skeleton.

    Attributes
    ----------
    name : str
    skeleton : Skeleton
    times : ndarray, shape (F,)
        Seconds from the first frame (per-frame durations honoured).
    root_position : ndarray, shape (F, 3)
        World metres, Z up.
    rotations : ndarray, shape (F, J, 4)
        Unit quaternions (x, y, z, w): the root's world orientation, then each link's
        rotation relative to its parent.
    loop : {'wrap', 'none'}
    period : float or None
        Seconds per cycle for ``wrap`` clips (the time from the first frame to the
        dropped duplicate).
    cycle_displacement : ndarray, shape (3,)
        Root displacement that one cycle adds (horizontal; zero for ``none`` clips).
    derived : bool
        True when made from other clips rather than read from a file.
    mirrored : bool
        True for a left/right mirror of another clip.
    source : str
        The file it came from, or how it was made.
    """

    name: str
    skeleton: Skeleton
    times: np.ndarray
    root_position: np.ndarray
    rotations: np.ndarray
    loop: str = "none"
    period: float | None = None
    cycle_displacement: np.ndarray = field(default_factory=lambda: np.zeros(3))
    derived: bool = False
    mirrored: bool = False
    source: str = ""
    _frames: LinkFrames | None = field(default=None, repr=False, compare=False)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    @property
    def rate_hz(self) -> float:
        """Frame rate, Hz (from the median frame duration)."""
        if self.n_frames < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.times)))

    @property
    def duration(self) -> float:
        """Seconds covered: the period for cyclic clips, else first to last frame."""
        if self.loop == "wrap" and self.period is not None:
            return float(self.period)
        return float(self.times[-1] - self.times[0])

    @property
    def label(self) -> str:
        """Name with a ``~m`` suffix for mirrored clips (library state labels)."""
        return self.name + ("~m" if self.mirrored else "")

    def link_frames(self) -> LinkFrames:
        """World frames of every link for every frame (computed once, then cached)."""
        if self._frames is None:
            self._frames = forward_kinematics(self.skeleton, self.root_position, self.rotations)
        return self._frames

    def joint_positions(self) -> np.ndarray:
        """Joint (link origin) positions, shape (F, J, 3), world metres."""
        return self.link_frames().positions

    def with_skeleton(self, skeleton: Skeleton) -> Clip:
        """The same motion on another skeleton with the same links (e.g. a varied body)."""
        if skeleton.names != self.skeleton.names:
            raise ValueError("skeletons differ in their links")
        return dataclasses.replace(self, skeleton=skeleton, _frames=None)

    def mean_speed(self) -> float:
        """Mean horizontal root speed over the clip (or one cycle), m/s."""
        if self.loop == "wrap" and self.period:
            d = self.cycle_displacement
        else:
            d = self.root_position[-1] - self.root_position[0]
        return float(np.hypot(d[0], d[1]) / max(self.duration, 1e-9))


# ---------------------------------------------------------------------------------------
# Loading


def _normalise(q: np.ndarray, where: str) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-8):
        raise DataError(where, "zero-length quaternion")
    return q / n


def load_deepmimic(path: str | Path, name: str | None = None, skeleton: Skeleton | None = None) -> Clip:
    """Read a DeepMimic motion file (``humanoid3d_*.txt``) into a world Z-up :class:`Clip`.

    Per-frame durations are honoured (not one rate for all), quaternions (stored w, x, y, z)
    are normalised (some are not unit length), the root is converted from Y up to Z up, and a
    ``wrap`` clip's duplicate last frame is dropped (its displacement from the first frame
    becomes ``cycle_displacement``; only its horizontal part is kept).

    Parameters
    ----------
    path : path-like
    name : str, optional
        Defaults to the file name without ``humanoid3d_`` and the extension.
    skeleton : Skeleton, optional
        Defaults to the humanoid of pybullet_data.

    Raises
    ------
    DataError
        Naming the file and the field or frame that is wrong: unreadable, not JSON (with the
        line and column), no ``Frames``, a frame with the wrong number of values, a value
        that is not a finite number, negative durations.
    """
    path = Path(path)
    sk = skeleton or humanoid_skeleton()
    name = name or path.stem.replace("humanoid3d_", "")
    try:
        text = path.read_text()
    except OSError as e:
        raise DataError(path, f"cannot read motion file: {e.strerror}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(path, f"not valid JSON (truncated?): {e.msg} at line {e.lineno}, column {e.colno}") from None
    if not isinstance(doc, dict) or "Frames" not in doc:
        raise DataError(path, "field 'Frames' is missing")
    loop = doc.get("Loop", "none")
    if loop not in ("wrap", "none"):
        raise DataError(path, f"field 'Loop' must be 'wrap' or 'none', got {loop!r}")
    rows = doc["Frames"]
    if not isinstance(rows, list) or len(rows) < 2:
        raise DataError(path, "field 'Frames' must be a list of at least 2 frames")
    for i, r in enumerate(rows):
        if not isinstance(r, list) or len(r) != _DEEPMIMIC_COLUMNS:
            got = len(r) if isinstance(r, list) else type(r).__name__
            raise DataError(path, f"Frames[{i}]: expected {_DEEPMIMIC_COLUMNS} numbers, got {got}")
    try:
        F = np.array(rows, dtype=float)
    except (TypeError, ValueError):
        bad = next(i for i, r in enumerate(rows) if not all(isinstance(v, (int, float)) for v in r))
        raise DataError(path, f"Frames[{bad}]: holds a value that is not a number") from None
    if not np.all(np.isfinite(F)):
        i, j = np.argwhere(~np.isfinite(F))[0]
        raise DataError(path, f"Frames[{i}][{j}]: not a finite number")
    dur = F[:, 0]
    if np.any(dur[:-1] <= 0):
        i = int(np.argmax(dur[:-1] <= 0))
        raise DataError(path, f"Frames[{i}][0]: frame duration must be positive, got {dur[i]}")
    times = np.concatenate([[0.0], np.cumsum(dur[:-1])])

    n = len(F)
    rot = np.zeros((n, sk.n_links, 4))
    rot[..., 3] = 1.0
    # root: file (w, x, y, z) in the Y-up frame -> world rotation C R
    q_root = _normalise(F[:, 4:8], f"{path}: root quaternion")
    R_root = Rotation.from_quat(q_root[:, [1, 2, 3, 0]])
    rot[:, 0] = (Rotation.from_matrix(Y_UP_TO_Z_UP) * R_root).as_quat()
    for link, col, width in _DEEPMIMIC_LAYOUT:
        j = sk.index(link)
        if width == 4:
            q = _normalise(F[:, col:col + 4], f"{path}: {link} quaternion")
            rot[:, j] = q[:, [1, 2, 3, 0]]
        else:
            axis = sk.axes[j] / np.linalg.norm(sk.axes[j])
            rot[:, j] = Rotation.from_rotvec(F[:, col:col + 1] * axis).as_quat()
    root = F[:, 1:4] @ Y_UP_TO_Z_UP.T

    period = None
    disp = np.zeros(3)
    if loop == "wrap":
        period = float(times[-1])
        disp = root[-1] - root[0]
        disp[2] = 0.0
        times, root, rot = times[:-1], root[:-1], rot[:-1]
    return Clip(name=name, skeleton=sk, times=times, root_position=root, rotations=rot, loop=loop,
                period=period, cycle_displacement=disp, source=str(path))


# ---------------------------------------------------------------------------------------
# Resampling and looping


def _key_frames(clip: Clip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key times, positions and rotations; a wrap clip gains its first frame one cycle on."""
    if clip.loop == "wrap" and clip.period is not None:
        t = np.concatenate([clip.times, [clip.period]])
        p = np.concatenate([clip.root_position, clip.root_position[:1] + clip.cycle_displacement])
        r = np.concatenate([clip.rotations, clip.rotations[:1]])
        return t, p, r
    return clip.times, clip.root_position, clip.rotations


def sample(clip: Clip, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of ``clip`` at arbitrary times (s): root positions (N, 3), rotations (N, J, 4).

    Wrap clips loop: time ``t`` falls in cycle ``c = floor(t / period)``, the root moves on
    by ``c * cycle_displacement``, and the last frame interpolates into the next cycle's
    first (no duplicate, no stall). Other clips hold their first and last pose outside their
    time range. Positions interpolate linearly, rotations by quaternion slerp.
    """
    t = np.asarray(t, dtype=float)
    kt, kp, kr = _key_frames(clip)
    if clip.loop == "wrap" and clip.period:
        cyc = np.floor(t / clip.period)
        tp = t - cyc * clip.period
    else:
        cyc = np.zeros_like(t)
        tp = np.clip(t, kt[0], kt[-1])
    tp = np.clip(tp, kt[0], kt[-1])
    pos = np.stack([np.interp(tp, kt, kp[:, k]) for k in range(3)], axis=1)
    pos += cyc[:, None] * clip.cycle_displacement
    J = kr.shape[1]
    rot = np.empty((len(t), J, 4))
    for j in range(J):
        rot[:, j] = Slerp(kt, Rotation.from_quat(kr[:, j]))(tp).as_quat()
    return pos, rot


def resample(clip: Clip, rate_hz: float, duration: float | None = None, speed: float = 1.0,
             start: float = 0.0) -> Clip:
    """The clip at a new frame rate, optionally looped or time-warped.

    Parameters
    ----------
    clip : Clip
    rate_hz : float
        Output frame rate, Hz (25, 30 and 50 are the broadcast rates).
    duration : float, optional
        Seconds of output. Defaults to one cycle for wrap clips (the output then is itself a
        seamless cycle) and the clip's length for others. A wrap clip loops for any duration,
        its root carried on by ``cycle_displacement`` each cycle.
    speed : float
        Time warp: 1.2 plays the motion 20 % faster (the synthetic scenes use 0.85-1.15).
    start : float
        Clip time (s) of the first output frame (a phase offset for cyclic clips).

    Returns
    -------
    Clip
        ``times = k / rate_hz``. One cycle of a wrap clip stays ``loop='wrap'`` with
        ``round(period / speed * rate_hz)`` frames (the cycle warped by under half a frame
        so it closes); a longer sampling is a plain ``loop='none'`` sequence.
    """
    if rate_hz <= 0 or speed <= 0:
        raise ValueError("rate_hz and speed must be positive")
    one_cycle = duration is None and clip.loop == "wrap" and clip.period is not None
    if one_cycle:
        # a whole number of frames per cycle: the cycle is time-warped by under half a
        # frame so that the last frame is followed by the first (cyclic library states)
        n = max(1, int(round(clip.period / speed * rate_hz)))
        t_out = np.arange(n) / rate_hz
        pos, rot = sample(clip, start + np.arange(n) * clip.period / n)
    else:
        if duration is None:
            duration = clip.duration / speed
        n = max(1, int(np.floor(duration * rate_hz + 1e-9)) + 1)
        t_out = np.arange(n) / rate_hz
        pos, rot = sample(clip, start + t_out * speed)
    out = dataclasses.replace(clip, times=t_out, root_position=pos, rotations=rot, _frames=None)
    if one_cycle:
        out.period = n / rate_hz
    else:
        out.loop = "none"
        out.period = None
        out.cycle_displacement = np.zeros(3)
    return out


# ---------------------------------------------------------------------------------------
# Mirroring


def _reflection(axis: int) -> np.ndarray:
    s = np.eye(3)
    s[axis, axis] = -1.0
    return s


def mirror(clip: Clip, world_axis: int = 1) -> Clip:
    """The left/right mirror of a clip.

    The world is reflected across the vertical plane normal to ``world_axis`` (Y: the
    clips travel along X) and every link frame across its lateral axis
    (``skeleton.lateral_axis``), so rotations stay proper: ``R' = S_w R S_l`` for the root,
    ``r' = S_l r S_l`` for the joints (for the humanoid this is MOCAP.md's
    ``(w, x, y, z) -> (w, -x, -y, z)``); root position ``p' = S_w p``; left and right links
    swap. Knee and elbow angles are kept (their axis is the lateral one).
    """
    sk = clip.skeleton
    Sw = _reflection(world_axis)
    Sl = _reflection(sk.lateral_axis)
    perm = sk.mirror_permutation()
    F, J = clip.rotations.shape[:2]
    R = Rotation.from_quat(clip.rotations.reshape(-1, 4)).as_matrix().reshape(F, J, 3, 3)
    R = R[:, perm]
    out = np.empty_like(R)
    out[:, 0] = Sw @ R[:, 0] @ Sl
    out[:, 1:] = Sl @ R[:, 1:] @ Sl
    rot = Rotation.from_matrix(out.reshape(-1, 3, 3)).as_quat().reshape(F, J, 4)
    name = clip.name
    return dataclasses.replace(
        clip, name=name, rotations=rot, root_position=clip.root_position @ Sw.T,
        cycle_displacement=clip.cycle_displacement @ Sw.T, mirrored=not clip.mirrored, _frames=None)


# ---------------------------------------------------------------------------------------
# Scissor poses


def foot_positions(clip: Clip) -> tuple[np.ndarray, np.ndarray]:
    """World centres of the left and right feet, each shape (F, 3).

    The foot is the ankle link's shape centre when it has one, else the ankle joint.
    """
    sk = clip.skeleton
    fr = clip.link_frames()
    out = []
    for side in ("left", "right"):
        cands = [i for i, n in enumerate(sk.names) if n.lower().startswith(side) and
                 any(k in n.lower() for k in ("ankle", "foot"))]
        if not cands:
            raise ValueError(f"skeleton {sk.name!r} has no {side} ankle or foot link")
        j = cands[-1]
        shapes = [s for s in sk.shapes if s.link == j]
        c = shapes[0].centre if shapes else np.zeros(3)
        out.append(fr.positions[:, j] + fr.rotations[:, j] @ c)
    return out[0], out[1]


def motion_direction(clip: Clip) -> np.ndarray:
    """Unit horizontal direction of the root's travel over the clip (or one cycle), shape (3,)."""
    d = clip.cycle_displacement if clip.loop == "wrap" else clip.root_position[-1] - clip.root_position[0]
    d = np.array([d[0], d[1], 0.0])
    n = np.linalg.norm(d)
    return d / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def scissor_poses(clip: Clip, min_speed: float = 0.5, min_separation: float = 0.2) -> list[Scissor]:
    """Frames where the feet are furthest apart along the direction of motion.

    The signed separation ``s(t) = (foot_left(t) - foot_right(t)) . d`` with ``d`` the
    clip's horizontal direction of travel; its local maxima are left-foot-forward scissors,
    its local minima right-foot-forward ones (circularly for wrap clips). Only locomotion
    has scissor poses: a clip slower than ``min_speed`` (m/s) has none, and a peak must
    separate the feet by at least ``min_separation`` (m) with that much prominence.

    Returns
    -------
    list of Scissor, sorted by frame
    """
    if clip.mean_speed() < min_speed or clip.n_frames < 3:
        return []
    left, right = foot_positions(clip)
    s = (left - right) @ motion_direction(clip)
    n = len(s)
    out = []
    for sign, side in ((1.0, "left"), (-1.0, "right")):
        x = sign * s
        if clip.loop == "wrap":
            ext = np.concatenate([x, x, x])
            peaks, _ = find_peaks(ext, height=min_separation, prominence=min_separation)
            peaks = sorted({int(p - n) for p in peaks if n <= p < 2 * n})
        else:
            peaks, _ = find_peaks(x, height=min_separation, prominence=min_separation)
        out += [Scissor(int(p), side, float(s[p])) for p in peaks]
    return sorted(out, key=lambda c: c.frame)


def is_gait(clip: Clip, min_speed: float = 0.5) -> bool:
    """Whether a clip is a walking or running gait, the clips that have scissor poses.

    A gait here is a cyclic clip that travels at ``min_speed`` m/s or more with the trunk
    upright throughout (the root's up axis within 45 degrees of vertical) and whose foot
    separation has exactly one left and one right scissor a cycle, about half a cycle apart
    (0.4-0.6). This keeps walk, run and jog and rules out dances, spins and cartwheels whose
    feet also pass each other.
    """
    if clip.loop != "wrap" or clip.mean_speed() < min_speed:
        return False
    up = clip.link_frames().rotations[:, 0, :, 1]  # root link's Y axis in the world
    if bool(np.any(up[:, 2] < np.cos(np.pi / 4))):
        return False
    sc = scissor_poses(clip, min_speed=min_speed)
    sides = [s.side for s in sc]
    if sorted(sides) != ["left", "right"]:
        return False
    gap = abs(clip.times[sc[1].frame] - clip.times[sc[0].frame]) / clip.duration
    return bool(0.4 <= gap <= 0.6)


def library_scissors(clip: Clip) -> list[Scissor]:
    """The scissor labels of a library clip: :func:`scissor_poses` of gaits, none otherwise."""
    return scissor_poses(clip) if is_gait(clip) else []
