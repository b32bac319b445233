"""The user's motion library: BVH clips added beside the bundled ones.

``workbench library add FILE.bvh`` copies the file into the library folder
(``$WORKBENCH_LIBRARY``, default ``~/.local/share/workbench/library``) with a small JSON
document beside it (name, action label, frame range, units, up axis, the file's sha256).
Every later run's default library (:class:`~workbench.library.build.LibraryParams`) holds
these clips too; a parameter file can name the library instead (``[match.library] clips``,
``bvh``).

A BVH clip is made ready for the library once (:func:`load_spec`, cached by the file's
content):

- joints mapped onto the body joints and a body built by part
  (:func:`~workbench.library.bvh.load_bvh` with ``body='parts'``), units and up axis
  read from the file's rest pose unless given;
- a walk captured on the spot (a treadmill or an "in place" export: the root does not
  travel while the feet step) is given the travel its stance foot implies
  (:func:`add_travel`), so it moves like a gait;
- a clip that repeats is cut to one cycle and marked cyclic (:func:`find_cycle`), so a
  gait gets its scissor poses from the same test as the bundled clips
  (:func:`~workbench.library.mocap.library_scissors`).

Examples
--------
>>> spec = parse_motion_spec("walk.bvh:0:60:walk")       # doctest: +SKIP
>>> clip = load_spec(spec)                                 # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from workbench.errors import DataError
from workbench.library.joints import aligned_common, common_facing
from workbench.library.rigs import UNITS

__all__ = ["BvhSpec", "library_dir", "user_specs", "parse_motion_spec", "file_sha256", "load_spec",
           "add_travel", "find_cycle", "add_bvh", "bvh_catalog"]


@dataclass(frozen=True)
class BvhSpec:
    """One BVH clip of a library or a scene: which file, which frames, what it shows.

    Attributes
    ----------
    path : str
        The ``.bvh`` file.
    name : str
        Clip name (library state labels are ``name:frame``); default: the file's stem.
    label : str
        The action it shows (the judge's action name); default: the name.
    start, stop : int or None
        Frame range of the file, ``stop`` exclusive (None: all).
    units : float or None
        Metres per file unit (None: guessed from the rest pose's height).
    up : {'y', 'z'} or None
        The file's up axis (None: guessed).
    """

    path: str
    name: str = ""
    label: str = ""
    start: int | None = None
    stop: int | None = None
    units: float | None = None
    up: str | None = None

    def __post_init__(self):
        if not self.name:
            object.__setattr__(self, "name", Path(self.path).stem)
        if not self.label:
            object.__setattr__(self, "label", self.name)

    @classmethod
    def coerce(cls, x) -> BvhSpec:
        """A spec from a spec, a dict (a parameter file, a session record) or a string
        ``FILE[:START:END[:LABEL]]``."""
        if isinstance(x, cls):
            return x
        if isinstance(x, dict):
            names = {f.name for f in dataclasses.fields(cls)}
            bad = sorted(set(x) - names)
            if bad:
                raise DataError("[match.library] bvh", f"unknown key(s) {bad}; known: {sorted(names)}")
            return cls(**x)
        if isinstance(x, str):
            return parse_motion_spec(x)
        raise DataError("[match.library] bvh", f"expected a file name or a table, got {x!r}")


def parse_motion_spec(text: str, units=None, up=None) -> BvhSpec:
    """``FILE.bvh[:START:END[:LABEL]]`` -> :class:`BvhSpec` (START/END frames, END exclusive,
    either may be empty).

    Raises
    ------
    DataError
        Naming the spec when START or END is not an integer or the range is empty.
    """
    parts = str(text).split(":")
    # a Windows drive letter or a path holding ':' is not expected; the file is the first part
    path = parts[0]
    if len(parts) not in (1, 3, 4):
        raise DataError(text, "expected FILE.bvh, FILE.bvh:START:END or FILE.bvh:START:END:LABEL")
    start = stop = None
    label = ""
    if len(parts) >= 3:
        try:
            start = int(parts[1]) if parts[1] else None
            stop = int(parts[2]) if parts[2] else None
        except ValueError:
            raise DataError(text, f"START and END must be frame numbers, got {parts[1]!r} and {parts[2]!r}") from None
        if start is not None and stop is not None and stop <= start:
            raise DataError(text, f"empty frame range {start}:{stop} (END is exclusive)")
    if len(parts) == 4:
        label = parts[3]
    return BvhSpec(path=path, label=label, start=start, stop=stop, units=units, up=up)


def library_dir() -> Path:
    """The user's library folder: ``$WORKBENCH_LIBRARY`` or ``~/.local/share/workbench/library``."""
    return Path(os.environ.get("WORKBENCH_LIBRARY", Path.home() / ".local" / "share" / "workbench" / "library"))


def user_specs(folder: str | Path | None = None) -> tuple:
    """The clips added to the user's library, as specs sorted by name.

    Raises
    ------
    DataError
        Naming the document when one of the library's JSON files is damaged.
    """
    folder = Path(folder) if folder is not None else library_dir()
    if not folder.is_dir():
        return ()
    out = []
    for doc_path in sorted(folder.glob("*.json")):
        try:
            doc = json.loads(doc_path.read_text())
            spec = BvhSpec(path=str(folder / doc["file"]), name=doc["name"], label=doc["label"],
                           start=doc.get("start"), stop=doc.get("stop"), units=doc.get("units"), up=doc.get("up"))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise DataError(doc_path, f"not a readable library entry: {e}") from None
        out.append(spec)
    return tuple(out)


def file_sha256(path: str | Path) -> str:
    """sha256 of a file's content (the cache key of BVH clips; never Python's salted hash)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        raise DataError(path, f"cannot read BVH file: {e.strerror}") from None
    return h.hexdigest()


# ---------------------------------------------------------------------------------------
# Making a BVH clip ready for the library


def add_travel(clip, min_speed: float = 0.15, min_step: float = 0.2, smooth_s: float = 0.5):
    """Straighten a walk and, when it was captured on the spot, give it the travel its feet imply.

    A clip is taken for locomotion when its root's path (the sum of its horizontal steps)
    runs at ``min_speed`` m/s or more, or when an ankle swings back and forth by more than
    ``min_step`` m relative to the root (a treadmill, an "in place" export). Other clips
    (a crouch, a kick, a spin) are returned unchanged.

    (Stepping: the ankles' separation along the facing swings from ``+min_step / 2`` to
    ``-min_step / 2`` or wider, the feet passing each other.) A walk's turning is removed:
    the body's facing, smoothed over ``smooth_s`` seconds, is held at its first value (the
    root rotated back about the vertical) and the root's
    horizontal velocity is turned with it, so a walk that turns round becomes a straight
    walk with the same speed profile (the scene turns its actors along their own paths).
    When the straightened root still travels slower than ``min_speed``, the lower ankle of
    each frame is taken as standing: its backward speed along the facing is the walking
    speed, and the root is moved forward at the median of it.

    Parameters
    ----------
    clip : Clip
        On a skeleton with body joint names (``left_ankle``...).

    Returns
    -------
    Clip
    """
    from scipy.ndimage import gaussian_filter1d
    from scipy.spatial.transform import Rotation

    F = clip.n_frames
    if F < 4:
        return clip
    root = clip.root_position
    dur = clip.times[-1] - clip.times[0]
    path_speed = float(np.linalg.norm(np.diff(root[:, :2], axis=0), axis=1).sum() / max(dur, 1e-9))
    sk = clip.skeleton
    ank_i = [sk.index("left_ankle"), sk.index("right_ankle")]
    pos = clip.joint_positions()
    yaw0 = common_facing(clip)
    sep = np.einsum("fk,fk->f", pos[:, ank_i[0], :2] - pos[:, ank_i[1], :2], np.stack([np.cos(yaw0), np.sin(yaw0)], 1))
    stepping = bool(sep.max() > 0.5 * min_step and sep.min() < -0.5 * min_step)  # the feet pass each other
    if path_speed < min_speed and not stepping:
        return clip
    yaw = np.unwrap(yaw0)
    turn = gaussian_filter1d(yaw, max(smooth_s * clip.rate_hz, 1e-3), mode="nearest")
    turn = turn - turn[0]
    Rz = Rotation.from_euler("z", -turn[:, None])
    rot = clip.rotations.copy()
    rot[:, 0] = (Rz * Rotation.from_quat(rot[:, 0])).as_quat()
    step = np.diff(root, axis=0)
    step = Rotation.from_euler("z", -0.5 * (turn[1:] + turn[:-1])[:, None]).apply(step)
    new = np.concatenate([root[:1], root[:1] + np.cumsum(step, axis=0)])
    new[:, 2] = root[:, 2]
    straight = dataclasses.replace(clip, rotations=rot, root_position=new, _frames=None)
    note = f" (walk: {np.degrees(abs(turn[-1])):.0f} deg of turning removed"
    travel = np.linalg.norm(new[-1, :2] - new[0, :2]) / max(dur, 1e-9)
    if travel < min_speed and stepping:
        ank = straight.joint_positions()[:, ank_i]
        f0 = float(np.median(common_facing(straight)))
        fwd = np.array([np.cos(f0), np.sin(f0)])
        dt = np.diff(clip.times)
        v = np.diff(ank[..., :2], axis=0) / dt[:, None, None]            # (F-1, 2, 2)
        lower = np.argmin(0.5 * (ank[1:, :, 2] + ank[:-1, :, 2]), axis=1)  # the standing foot
        speed = float(np.median(-(v[np.arange(F - 1), lower] @ fwd)))
        if np.isfinite(speed) and speed > 0.1:
            new = new.copy()
            new[:, :2] += (clip.times - clip.times[0])[:, None] * speed * fwd
            straight = dataclasses.replace(straight, root_position=new, _frames=None)
            note += f"; captured on the spot: travel {speed:.2f} m/s added"
    return dataclasses.replace(straight, source=clip.source + note + ")")


def find_cycle(clip, min_s: float = 0.5, max_s: float = 2.5, max_error_cm: float = 10.0):
    """Cut a repeating clip to one cycle and mark it cyclic (``loop='wrap'``).

    The period P (frames) is the lag in ``[min_s, max_s]`` seconds that minimises the mean
    distance between the root- and heading-aligned body joints of frames i and i + P; when
    that distance is under ``max_error_cm`` and under 0.8 of its median over the lags (a
    clip that barely moves matches itself at every lag) the clip is cut to one cycle: of the
    cycles of P - 2 to P + 2 frames starting anywhere whose wrap error is within 2 cm of the
    best, the most even (left and right scissor poses half a cycle apart), with
    ``period = P / rate`` and ``cycle_displacement`` the root's horizontal travel over
    them. Otherwise the clip is returned unchanged (``loop='none'``).
    """
    from workbench.library.mocap import scissor_poses

    F = clip.n_frames
    rate = clip.rate_hz
    lo, hi = int(np.ceil(min_s * rate)), min(int(max_s * rate), F - 2)
    if F < 8 or hi < lo:
        return clip
    A = aligned_common(clip)  # (F, K, 3)
    errs = []
    for P in range(lo, hi + 1):
        n = F - P
        if n < max(3, P // 2):
            break
        errs.append((float(np.linalg.norm(A[P:] - A[:n], axis=-1).mean()) * 100.0, P))
    if not errs:
        return clip
    err, P = min(errs)
    if err > max_error_cm or err > 0.8 * float(np.median([e for e, _ in errs])):
        return clip  # no repeat, or a clip that barely moves (every lag looks alike)

    def cut(s0, p):
        disp = clip.root_position[s0 + p] - clip.root_position[s0]
        disp[2] = 0.0
        return dataclasses.replace(clip, times=clip.times[s0:s0 + p] - clip.times[s0],
                                   root_position=clip.root_position[s0:s0 + p], rotations=clip.rotations[s0:s0 + p],
                                   loop="wrap", period=float(p / rate), cycle_displacement=disp, _frames=None)

    # where in the clip: of the cycles whose wrap is within 2 cm of the best, the most even
    # one (left and right scissors half a cycle apart), then the one with the smaller wrap
    cands = []
    for p in range(max(lo, P - 2), P + 3):
        for s0 in range(0, F - p):
            e = float(np.linalg.norm(A[s0 + p] - A[s0], axis=-1).mean()) * 100.0
            cands.append((e, s0, p))
    best = min(c[0] for c in cands)
    scored = []
    for e, s0, p in cands:
        if e > best + 2.0:
            continue
        sc = scissor_poses(cut(s0, p))
        left = [x.frame for x in sc if x.side == "left"]
        right = [x.frame for x in sc if x.side == "right"]
        uneven = abs(abs(left[0] - right[0]) / p - 0.5) if len(left) == 1 and len(right) == 1 else 1.0
        scored.append((round(uneven, 2), e, s0, p))
    uneven, err, s0, P = min(scored)
    out = cut(s0, P)
    return dataclasses.replace(out, source=clip.source + f" (cycle: frames {s0}-{s0 + P - 1}, pose error "
                                                         f"{err:.1f} cm at the wrap)")


@lru_cache(maxsize=32)
def _load(spec: BvhSpec, sha: str):
    from workbench.library.bvh import load_bvh

    clip = load_bvh(spec.path, scale=spec.units, up=spec.up, name=spec.name, body="parts")
    F = clip.n_frames
    a = 0 if spec.start is None else spec.start
    b = F if spec.stop is None else spec.stop
    if not (0 <= a < b <= F):
        raise DataError(spec.path, f"frame range {spec.start}:{spec.stop} is outside the file's {F} frames")
    if (a, b) != (0, F):
        clip = dataclasses.replace(clip, times=clip.times[a:b] - clip.times[a], root_position=clip.root_position[a:b],
                                   rotations=clip.rotations[a:b], _frames=None)
    walk = add_travel(clip)
    if walk is not clip:  # only locomotion is searched for a cycle
        clip = find_cycle(walk)
    return dataclasses.replace(clip, source=f"bvh {spec.path} sha256 {sha[:12]}" + clip.source[len(str(spec.path)):])


def load_spec(spec: BvhSpec):
    """The clip of a BVH spec, ready for the library (module notes); cached by content.

    Returns
    -------
    Clip
        On the file's skeleton (mapped links renamed to the body joints, a body by part),
        world Z up, metres; one cycle when the motion repeats.
    """
    spec = BvhSpec.coerce(spec)
    return dataclasses.replace(_load(spec, file_sha256(spec.path)))


# ---------------------------------------------------------------------------------------
# The library folder


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def add_bvh(file: str | Path, name: str | None = None, label: str | None = None, frames: str | None = None,
            units: str | float | None = None, up: str | None = None, folder: str | Path | None = None) -> dict:
    """Add a BVH clip to the user's library (copied in, with its JSON document).

    Parameters
    ----------
    file : path-like
    name, label : str, optional
        Clip name (default the file's stem) and action label (default the name).
    frames : str, optional
        ``A:B``, the file's frames to keep (B exclusive; either may be empty).
    units : str or float, optional
        ``m``, ``cm``, ``mm``, ``in``, ``cmu`` or metres per unit (default: guessed).
    up : {'y', 'z'}, optional
        The file's up axis (default: guessed).
    folder : path-like, optional
        Default :func:`library_dir`.

    Returns
    -------
    dict
        The clip's catalogue row (:func:`bvh_catalog`), with ``"replaced"``.

    Raises
    ------
    DataError
        For a file that does not parse or whose skeleton cannot be mapped (naming the
        joints), a bad range, units or up axis. Nothing is written then.
    """
    file = Path(file)
    folder = Path(folder) if folder is not None else library_dir()
    if isinstance(units, str):
        try:
            units = UNITS[units.lower()] if units.lower() in UNITS else float(units)
        except ValueError:
            raise DataError(file, f"--units {units!r}: expected one of {', '.join(UNITS)} or metres per unit") from None
    if units is not None and not (np.isfinite(units) and units > 0):
        raise DataError(file, f"--units must be positive metres per file unit, got {units}")
    if up is not None and up.lower() not in ("y", "z"):
        raise DataError(file, f"--up must be y or z, got {up!r}")
    up = up.lower() if up else None
    start = stop = None
    if frames:
        s = parse_motion_spec(f"{file}:{frames}")
        start, stop = s.start, s.stop
    name = name or file.stem
    if not name or any(c in name for c in "/\\:") or name.startswith("."):
        raise DataError(file, f"--name {name!r}: a clip name cannot hold '/', '\\\\' or ':' or start with '.'")
    from workbench.library.mocap import DEEPMIMIC_CLIPS

    if name in DEEPMIMIC_CLIPS + ("stand", "jog"):
        raise DataError(file, f"--name {name!r} is a bundled clip's name; choose another")
    spec = BvhSpec(path=str(file), name=name, label=label or "", start=start, stop=stop, units=units, up=up)
    row = bvh_catalog([spec])[0]  # loads and checks everything before writing
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{name}.bvh"
    replaced = (folder / f"{name}.json").exists()
    if file.resolve() != target.resolve():
        tmp = target.with_suffix(".bvh.tmp")
        shutil.copyfile(file, tmp)
        os.replace(tmp, target)
    doc = {"name": name, "label": spec.label, "file": target.name, "start": start, "stop": stop, "units": units,
           "up": up, "sha256": file_sha256(target), "added_from": str(file.resolve())}
    _write_atomic(folder / f"{name}.json", json.dumps(doc, indent=1).encode())
    return {**row, "file": str(target), "replaced": replaced}


def bvh_catalog(specs=None) -> list[dict]:
    """One summary per BVH clip (default: the user's library), as ``workbench library`` lists.

    Returns
    -------
    list of dict
        ``name``, ``source`` ('bvh'), ``label``, ``frames``, ``rate_hz``, ``seconds``,
        ``loop``, ``derived`` (False), ``speed_mps``, ``gait``, ``scissors`` (list of
        ``{frame, side, separation_m}`` at the file's own frame rate), ``file``,
        ``sha256``, ``range``, ``units_m``, ``up``, ``joints``.
    """
    from workbench.library.mocap import is_gait, library_scissors

    out = []
    for spec in (user_specs() if specs is None else specs):
        spec = BvhSpec.coerce(spec)
        c = load_spec(spec)
        out.append({
            "name": spec.name, "source": "bvh", "label": spec.label, "frames": int(c.n_frames),
            "rate_hz": round(float(c.rate_hz), 3), "seconds": round(float(c.duration), 3), "loop": c.loop,
            "derived": False, "speed_mps": round(float(c.mean_speed()), 3), "gait": bool(is_gait(c)),
            "scissors": [s.as_dict() for s in library_scissors(c)], "file": str(spec.path),
            "sha256": file_sha256(spec.path), "range": [spec.start, spec.stop],
            "units_m": spec.units, "up": spec.up, "joints": int(c.skeleton.n_links), "notes": c.source,
        })
    return out
