"""BVH motion files (CMU style): an own parser and a loader into a world Z-up :class:`Clip`.

A BVH file has a HIERARCHY (a tree of joints: ``ROOT``, ``JOINT`` and leaf ``End Site``
blocks, each with an ``OFFSET`` from its parent in the parent's frame and, for joints, a
``CHANNELS`` list) and a MOTION section (``Frames:``, ``Frame Time:`` and one row of channel
values per frame, the joints' channels concatenated in file order).

Conventions read from the files
-------------------------------
- Rotation channels are degrees, applied in the order listed, intrinsic: ``Zrotation
  Xrotation Yrotation`` means ``R = Rz @ Rx @ Ry`` (scipy ``from_euler('ZXY', ...)``).
- A joint's local rotation is relative to its parent; the root's is its orientation in the
  file's frame. There are no rest rotations: at zero angles every frame is parallel to the
  file's axes.
- Position channels replace the matching component of the joint's ``OFFSET`` (as Blender
  and bvhio read them); CMU roots have a zero OFFSET, so the channels are the root position.

:func:`load_bvh` makes a :class:`~workbench.library.body.Skeleton` of the joints plus the
End Sites (as ``'fixed'`` links named ``<parent>_end``), with capsules along the bones as the
body volume, and converts the root to the world's Z up once (DESIGN.md section 3), as
:mod:`workbench.library.mocap` does for the DeepMimic clips.

Examples
--------
>>> clip = load_bvh("02_01.bvh", scale=0.056444)    # CMU units to metres  # doctest: +SKIP
>>> clip.skeleton.names[:3]                                                 # doctest: +SKIP
('Hips', 'LeftHipJoint', 'LeftUpLeg')
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.errors import DataError, finite_number
from workbench.library.body import Shape, Skeleton
from workbench.library.mocap import Y_UP_TO_Z_UP, Clip

__all__ = ["BvhData", "CHANNEL_NAMES", "parse_bvh", "load_bvh"]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
"""The channel names a BVH CHANNELS line may list (matched case-insensitively)."""

_CHANNEL_BY_LOWER = {c.lower(): c for c in CHANNEL_NAMES}


@dataclass(frozen=True)
class BvhData:
    """The content of a BVH file, as written (file units, file axes).

    Nodes are the file's ``ROOT``, ``JOINT`` and ``End Site`` blocks in file order, so every
    parent comes before its children and node 0 is the root.

    Attributes
    ----------
    names : tuple of str, length N
        Node names. An End Site is named ``<parent>_end`` (made unique with ``_2``, ``_3``...
        when that name is taken).
    parents : ndarray of int, shape (N,)
        Parent node index, -1 for the root.
    offsets : ndarray, shape (N, 3)
        ``OFFSET`` of each node in its parent's frame, file units.
    channels : tuple of tuple of str, length N
        Channel names per node in file order (canonical spelling, e.g. ``'Zrotation'``);
        empty for End Sites.
    is_end_site : ndarray of bool, shape (N,)
    lines : ndarray of int, shape (N,)
        1-based line number of each node's ``ROOT`` / ``JOINT`` / ``End Site`` line.
    channel_lines : ndarray of int, shape (N,)
        1-based line number of each node's ``CHANNELS`` line (0 for End Sites).
    frame_time : float
        Seconds per frame (``Frame Time:``).
    motion : ndarray, shape (F, C)
        Channel values per frame, C the sum of the CHANNELS counts; degrees for rotations,
        file units for positions.
    frames_line : int
        1-based line number of the ``Frames:`` line.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple
    is_end_site: np.ndarray
    lines: np.ndarray
    channel_lines: np.ndarray
    frame_time: float
    motion: np.ndarray
    frames_line: int = 0

    @property
    def n_nodes(self) -> int:
        return len(self.names)

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def n_channels(self) -> int:
        return int(sum(len(c) for c in self.channels))

    def column_start(self) -> np.ndarray:
        """First motion column of every node's channels, shape (N,) (ints)."""
        counts = np.array([len(c) for c in self.channels], dtype=int)
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)

    def rotation_order(self, node: int) -> str:
        """The node's rotation axes in file order, uppercase (``'ZXY'``; ``''`` if none)."""
        return "".join(c[0] for c in self.channels[node] if c.endswith("rotation"))

    def local_rotations(self, node: int) -> Rotation:
        """The node's local rotation for every frame (F rotations; identity if it has none)."""
        order = self.rotation_order(node)
        F = self.n_frames
        if not order:
            return Rotation.identity(F)
        start = self.column_start()[node]
        cols = [start + k for k, c in enumerate(self.channels[node]) if c.endswith("rotation")]
        return Rotation.from_euler(order, self.motion[:, cols], degrees=True)

    def local_positions(self, node: int) -> np.ndarray:
        """The node's translation from its parent for every frame, shape (F, 3), file units.

        The OFFSET with each position channel's component replaced by the channel value.
        """
        pos = np.tile(self.offsets[node], (self.n_frames, 1))
        start = self.column_start()[node]
        for k, c in enumerate(self.channels[node]):
            if c.endswith("position"):
                pos[:, "XYZ".index(c[0])] = self.motion[:, start + k]
        return pos


# ---------------------------------------------------------------------------------------
# Parsing


class _Tokens:
    """The hierarchy's whitespace-separated tokens with their 1-based line numbers."""

    def __init__(self, lines: list[str], end_line: int):
        self.items: list[tuple[int, str]] = []
        for n, line in enumerate(lines, start=1):
            for t in line.split():
                # braces glued to words ("{OFFSET", "Site{") are tokens of their own
                for part in re.split(r"([{}])", t):
                    if part:
                        self.items.append((n, part))
        self.i = 0
        self.end_line = end_line

    def peek(self) -> tuple[int, str] | None:
        return self.items[self.i] if self.i < len(self.items) else None

    def next(self) -> tuple[int, str] | None:
        tok = self.peek()
        if tok is not None:
            self.i += 1
        return tok

    def rest_of_line(self, line: int) -> list[str]:
        """Consume and return the tokens left on ``line``, stopping before a brace."""
        out = []
        while self.i < len(self.items) and self.items[self.i][0] == line and self.items[self.i][1] not in "{}":
            out.append(self.items[self.i][1])
            self.i += 1
        return out


def _number(text: str, path, line: int, what: str) -> float:
    return finite_number(text, path, f"line {line}: {what}")


def _parse_hierarchy(tok: _Tokens, path, stop: str):
    """Parse ROOT ... } into node lists. ``stop`` says what ends the token stream."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray | None] = []
    channels: list[tuple] = []
    is_end: list[bool] = []
    lines: list[int] = []
    channel_lines: list[int] = []
    first_seen: dict[str, int] = {}

    def expect_open(kind: str, name: str, line: int):
        t = tok.next()
        if t is None:
            raise DataError(path, f"line {tok.end_line}: expected '{{' after {kind} {name!r} (line {line}), "
                                  f"found {stop}")
        if t[1] != "{":
            raise DataError(path, f"line {t[0]}: expected '{{' after {kind} {name!r} (line {line}), found {t[1]!r}")

    def new_node(name: str, parent: int, end: bool, line: int) -> int:
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append(())
        is_end.append(end)
        lines.append(line)
        channel_lines.append(0)
        return len(names) - 1

    def parse_block(node: int, kind: str):
        """Body of a ROOT/JOINT (kind 'joint') or End Site (kind 'end') after its '{'."""
        label = f"End Site of {names[parents[node]]!r}" if kind == "end" else f"joint {names[node]!r}"
        while True:
            t = tok.next()
            if t is None:
                raise DataError(path, f"line {tok.end_line}: {label} (line {lines[node]}) is missing its "
                                      f"closing '}}' ({stop})")
            line, word = t
            key = word.upper()
            if word == "}":
                break
            if key == "OFFSET":
                args = tok.rest_of_line(line)
                if offsets[node] is not None:
                    raise DataError(path, f"line {line}: second OFFSET in {label}")
                if len(args) != 3:
                    raise DataError(path, f"line {line}: OFFSET needs 3 numbers, got {len(args)}")
                offsets[node] = np.array([_number(a, path, line, "OFFSET value") for a in args])
            elif key == "CHANNELS":
                if kind == "end":
                    raise DataError(path, f"line {line}: an End Site has no CHANNELS (only an OFFSET)")
                if channel_lines[node]:
                    raise DataError(path, f"line {line}: second CHANNELS in {label} "
                                          f"(first at line {channel_lines[node]})")
                args = tok.rest_of_line(line)
                if not args:
                    raise DataError(path, f"line {line}: CHANNELS needs a count and the channel names")
                try:
                    count = int(args[0])
                except ValueError:
                    raise DataError(path, f"line {line}: CHANNELS count {args[0]!r} is not an integer") from None
                listed = args[1:]
                if count != len(listed):
                    raise DataError(path, f"line {line}: CHANNELS says {count} but lists {len(listed)} "
                                          f"channel names")
                canon = []
                for c in listed:
                    if c.lower() not in _CHANNEL_BY_LOWER:
                        raise DataError(path, f"line {line}: unknown channel {c!r} (expected one of "
                                              f"{', '.join(CHANNEL_NAMES)})")
                    canon.append(_CHANNEL_BY_LOWER[c.lower()])
                if len(set(canon)) != len(canon):
                    raise DataError(path, f"line {line}: CHANNELS lists a channel twice: {' '.join(listed)}")
                channels[node] = tuple(canon)
                channel_lines[node] = line
            elif key == "JOINT" and kind == "joint":
                parse_joint(line, node, "JOINT")
            elif key == "END" and kind == "joint":
                site = tok.peek()
                if site is None or site[0] != line or site[1].upper() != "SITE":
                    raise DataError(path, f"line {line}: expected 'End Site', found 'End' alone")
                tok.next()
                extra = tok.rest_of_line(line)
                if extra:
                    raise DataError(path, f"line {line}: unexpected {' '.join(extra)!r} after 'End Site'")
                child = new_node(None, node, True, line)  # named once all joint names are known
                expect_open("End Site of", names[node], line)
                parse_block(child, "end")
            elif word == "{":
                raise DataError(path, f"line {line}: unexpected '{{' in {label}")
            else:
                where = "an End Site" if kind == "end" else label
                allowed = "OFFSET or '}'" if kind == "end" else "OFFSET, CHANNELS, JOINT, End Site or '}'"
                raise DataError(path, f"line {line}: unknown keyword {word!r} in {where} (expected {allowed})")
        if offsets[node] is None:
            raise DataError(path, f"line {lines[node]}: {label} has no OFFSET")
        if kind == "joint" and not channel_lines[node]:
            raise DataError(path, f"line {lines[node]}: {label} has no CHANNELS")

    def parse_joint(line: int, parent: int, kind: str):
        parts = tok.rest_of_line(line)
        if not parts:
            raise DataError(path, f"line {line}: {kind} needs a name")
        name = " ".join(parts)
        if name in first_seen:
            raise DataError(path, f"line {line}: joint name {name!r} is used twice (first at line {first_seen[name]})")
        first_seen[name] = line
        node = new_node(name, parent, False, line)
        expect_open(kind, name, line)
        parse_block(node, "joint")

    t = tok.next()
    if t is None:
        raise DataError(path, f"line {tok.end_line}: expected HIERARCHY, found {stop}")
    if t[1].upper() != "HIERARCHY":
        raise DataError(path, f"line {t[0]}: expected HIERARCHY, found {t[1]!r}")
    t = tok.next()
    if t is None:
        raise DataError(path, f"line {tok.end_line}: expected ROOT after HIERARCHY, found {stop}")
    if t[1].upper() != "ROOT":
        raise DataError(path, f"line {t[0]}: expected ROOT after HIERARCHY, found {t[1]!r}")
    parse_joint(t[0], -1, "ROOT")
    t = tok.next()
    if t is not None:
        if t[1].upper() == "ROOT":
            raise DataError(path, f"line {t[0]}: a second ROOT; only one skeleton per file is supported")
        if t[1] == "}":
            raise DataError(path, f"line {t[0]}: unmatched '}}' after the ROOT block closed")
        raise DataError(path, f"line {t[0]}: unknown keyword {t[1]!r} after the hierarchy (expected MOTION)")
    taken = set(first_seen)
    for j, n in enumerate(names):
        if n is None:
            base = f"{names[parents[j]]}_end"
            n, k = base, 2
            while n in taken:
                n, k = f"{base}_{k}", k + 1
            names[j] = n
            taken.add(n)
    return (tuple(names), np.array(parents, dtype=int), np.array(offsets, dtype=float).reshape(-1, 3),
            tuple(channels), np.array(is_end, dtype=bool), np.array(lines, dtype=int),
            np.array(channel_lines, dtype=int))


def _parse_motion(lines: list[str], start: int, n_channels: int, path):
    """Parse from the line after MOTION. ``start`` is the 0-based index of that line."""
    n_lines = len(lines)

    def next_nonblank(j: int) -> int:
        while j < n_lines and not lines[j].strip():
            j += 1
        return j

    i = next_nonblank(start)
    if i >= n_lines:
        raise DataError(path, f"line {n_lines}: expected 'Frames:' after MOTION, found end of file")
    m = re.fullmatch(r"\s*Frames\s*:\s*(\S*)\s*", lines[i], flags=re.IGNORECASE)
    if not m:
        raise DataError(path, f"line {i + 1}: expected 'Frames: <count>' after MOTION, found {lines[i].strip()!r}")
    try:
        n_frames = int(m.group(1))
    except ValueError:
        raise DataError(path, f"line {i + 1}: Frames: count {m.group(1)!r} is not an integer") from None
    if n_frames < 0:
        raise DataError(path, f"line {i + 1}: Frames: count {n_frames} is negative")
    frames_line = i + 1
    i = next_nonblank(i + 1)
    if i >= n_lines:
        raise DataError(path, f"line {n_lines}: expected 'Frame Time: <seconds>' after Frames:, found end of file")
    m = re.fullmatch(r"\s*Frame\s+Time\s*:\s*(\S*)\s*", lines[i], flags=re.IGNORECASE)
    if not m:
        raise DataError(path, f"line {i + 1}: expected 'Frame Time: <seconds>' after Frames:, "
                              f"found {lines[i].strip()!r}")
    frame_time = _number(m.group(1), path, i + 1, "Frame Time")
    if frame_time <= 0:
        raise DataError(path, f"line {i + 1}: Frame Time must be positive, got {frame_time}")
    row_lines: list[int] = []
    values: list[str] = []
    for j in range(i + 1, n_lines):
        parts = lines[j].split()
        if not parts:
            continue
        k = len(row_lines)
        if k == n_frames:
            raise DataError(path, f"line {j + 1}: a row beyond the {n_frames} frames that 'Frames:' "
                                  f"(line {frames_line}) announces")
        if len(parts) != n_channels:
            hint = ""
            if next_nonblank(j + 1) >= n_lines and k + 1 < n_frames:
                hint = f" (the file seems truncated: 'Frames:' says {n_frames})"
            raise DataError(path, f"line {j + 1}: frame {k} has {len(parts)} values, expected {n_channels} "
                                  f"(sum of CHANNELS){hint}")
        row_lines.append(j + 1)
        values.extend(parts)
    if len(row_lines) < n_frames:
        raise DataError(path, f"line {n_lines}: the file ends after {len(row_lines)} of the {n_frames} frames "
                              f"that 'Frames:' (line {frames_line}) announces (truncated?)")
    try:
        flat = np.array(values, dtype=float)
    except ValueError:
        flat = np.empty(len(values))
        for idx, v in enumerate(values):
            try:
                flat[idx] = float(v)
            except ValueError:
                k, c = divmod(idx, n_channels)
                raise DataError(path, f"line {row_lines[k]}: frame {k}, value {c + 1} ({v!r}) is not a number") \
                    from None
    bad = ~np.isfinite(flat)
    if np.any(bad):
        idx = int(np.argmax(bad))
        k, c = divmod(idx, n_channels)
        raise DataError(path, f"line {row_lines[k]}: frame {k}, value {c + 1} is {values[idx]!r}, "
                              f"not a finite number")
    return frame_time, flat.reshape(n_frames, n_channels), frames_line


def parse_bvh(path: str | Path) -> BvhData:
    """Parse a BVH file into a :class:`BvhData` (file units, file axes, degrees).

    Parameters
    ----------
    path : path-like
        The ``.bvh`` file (text; keywords matched case-insensitively; braces may share a line
        with other tokens).

    Returns
    -------
    BvhData

    Raises
    ------
    DataError
        Naming the file, the 1-based line and the problem: unreadable file, missing
        ``HIERARCHY`` / ``ROOT``, unknown keyword, missing or unmatched brace, ``OFFSET``
        without 3 numbers, ``CHANNELS`` whose count differs from the names listed or that
        names an unknown channel, a joint without OFFSET or CHANNELS, duplicate joint names,
        no ``MOTION`` section, a bad ``Frames:`` or ``Frame Time:`` line, a row whose number
        of values is not the sum of the CHANNELS counts (frames counted from 0), fewer or
        more rows than ``Frames:`` says (a truncated file), a value that is not a number or
        is NaN / infinite.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DataError(path, f"cannot read BVH file: {e.strerror}") from None
    text = raw.decode("utf-8", errors="replace").lstrip("\ufeff")
    lines = text.splitlines()
    motion_at = next((k for k, ln in enumerate(lines) if ln.split()[:1] and ln.split()[0].upper() == "MOTION"),
                     None)
    head = lines if motion_at is None else lines[:motion_at]
    stop = "end of file" if motion_at is None else f"MOTION (line {motion_at + 1})"
    end_line = max(len(lines), 1) if motion_at is None else motion_at + 1
    tok = _Tokens(head, end_line)
    try:
        names, parents, offsets, channels, is_end, node_lines, channel_lines = _parse_hierarchy(tok, path, stop)
    except RecursionError:
        raise DataError(path, "HIERARCHY: joints nested too deeply to be a skeleton (thousands of levels); "
                              "the file is damaged or not a BVH") from None
    if motion_at is None:
        raise DataError(path, f"line {max(len(lines), 1)}: no MOTION section after the HIERARCHY "
                              f"(the file ends at line {len(lines)})")
    extra = lines[motion_at].split()[1:]
    if extra:
        raise DataError(path, f"line {motion_at + 1}: unexpected {' '.join(extra)!r} after MOTION")
    n_channels = int(sum(len(c) for c in channels))
    frame_time, motion, frames_line = _parse_motion(lines, motion_at + 1, n_channels, path)
    return BvhData(names=names, parents=parents, offsets=offsets, channels=channels, is_end_site=is_end,
                   lines=node_lines, channel_lines=channel_lines, frame_time=frame_time, motion=motion,
                   frames_line=frames_line)


# ---------------------------------------------------------------------------------------
# Loading into a Clip

# side markers that Skeleton.mirror_permutation does not recognise, renamed to left/right:
# "LHipJoint" -> "LeftHipJoint", "l_hip" -> "left_hip", "L_Hip" -> "Left_Hip", "hip_l" -> "left_hip"
_SIDE_WORD = {"L": "Left", "R": "Right", "l": "left", "r": "right"}
_OTHER_SIDE = {"L": "R", "R": "L", "l": "r", "r": "l"}
_SIDE_FORMS = (
    # (pattern, the name with the other side, the new name)
    (re.compile(r"^([LR])([A-Z0-9].*)$"), lambda m: _OTHER_SIDE[m[1]] + m[2], lambda m: _SIDE_WORD[m[1]] + m[2]),
    (re.compile(r"^([LlRr])([_.\-].+)$"), lambda m: _OTHER_SIDE[m[1]] + m[2],
     lambda m: _SIDE_WORD[m[1]] + "_" + m[2][1:]),
    (re.compile(r"^(.+?)[_.\-]([LlRr])$"), lambda m: m[0][:-1] + _OTHER_SIDE[m[2]],
     lambda m: _SIDE_WORD[m[2]] + "_" + m[1]),
)


def _side_names(names: tuple) -> tuple:
    """Rename links with L/R side markers so ``Skeleton.mirror_permutation`` pairs them.

    Only names whose counterpart (the same name with the other side letter) exists are
    renamed; names already starting with left/right are kept. When a new name would clash
    with another, the file's names are kept unchanged.
    """
    present = set(names)
    out = list(names)
    for i, n in enumerate(names):
        if n.lower().startswith(("left", "right")):
            continue
        for rx, other, make in _SIDE_FORMS:
            m = rx.match(n)
            if m and other(m) in present:
                out[i] = make(m)
                break
    if len(set(out)) != len(out):
        return tuple(names)
    return tuple(out)


def _rest_positions(parents: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Node positions at zero rotation relative to the root, shape (N, 3)."""
    pos = np.zeros_like(offsets)
    for j in range(1, len(parents)):
        pos[j] = pos[parents[j]] + offsets[j]
    return pos


def _lateral_axis(names: tuple, rest: np.ndarray, perm: np.ndarray) -> int:
    """Rest-pose axis along which the left and right hips differ most (fallbacks documented)."""
    def best(cands):
        diffs = [rest[i] - rest[perm[i]] for i in cands if perm[i] != i]
        if not diffs:
            return None
        d = max(diffs, key=lambda v: float(np.abs(v).max()))
        if np.abs(d).max() <= 1e-12 * max(1.0, float(np.abs(rest).max())):
            return None
        return int(np.argmax(np.abs(d)))

    low = [n.lower() for n in names]
    hips = [i for i, n in enumerate(low) if "left" in n and any(k in n for k in ("hip", "upleg", "thigh"))]
    axis = best(hips)
    if axis is None:
        axis = best([i for i, n in enumerate(low) if n.startswith("left")])
    return 0 if axis is None else axis


def _capsule_frame(d: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose Z column is the unit vector ``d``."""
    z = d / np.linalg.norm(d)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def load_bvh(path: str | Path, scale: float | None = 1.0, up: str | None = "y", name: str | None = None,
             radius: float = 0.05, body: str = "bones") -> Clip:
    """Read a BVH file into a world Z-up :class:`~workbench.library.mocap.Clip`.

    The skeleton's links are the file's nodes in file order: the root (joint type
    ``'root'``), every JOINT (``'spherical'``, or ``'fixed'`` when it has no rotation
    channels) and every End Site (``'fixed'``, named ``<parent>_end``). Link frames keep
    the file's axes; offsets are scaled to metres. The body volume is one capsule per bone
    (on the parent link, from the parent joint to the child joint or End Site, ``radius``
    metres; zero-length bones get none).

    Left/right: links named with an ``L``/``R`` side marker whose counterpart exists
    (CMU's ``LHipJoint``/``RHipJoint``, ``l_hip``, ``hip_L``) are renamed to start with
    ``Left``/``Right`` (``LeftHipJoint``, ``left_hip``, ``Left_hip``) so that
    :meth:`Skeleton.mirror_permutation` pairs them; :func:`parse_bvh` keeps the file's
    names. ``lateral_axis`` is the rest-pose axis along which the left and right hips
    (names with 'left'/'right' and 'hip', 'upleg' or 'thigh') lie furthest apart; failing
    that any left/right pair; failing that 0 (X, the lateral axis of CMU files).

    Parameters
    ----------
    path : path-like
    scale : float or None
        Metres per file unit (e.g. 0.01 for centimetres; about 0.0564 for CMU's files).
        None: guessed from the rest pose's height (``body='parts'`` only;
        :func:`~workbench.library.rigs.guess_units`).
    up : {'y', 'z'} or None
        The file's up axis. ``'y'`` (CMU, most BVH): the root's world rotation and position
        are pre-multiplied by :data:`~workbench.library.mocap.Y_UP_TO_Z_UP`; ``'z'``: the
        file's frame is the world. None: the axis along which the rest pose's head and
        ankles lie furthest apart (``body='parts'`` only).
    name : str, optional
        Clip and skeleton name; defaults to the file name without extension.
    radius : float
        Capsule radius of the body volume, metres (``body='bones'``).
    body : {'bones', 'parts'}
        ``'bones'``: one capsule of ``radius`` along every bone, the file's names kept (but
        for the side markers). ``'parts'``: the joints are mapped onto the body joints
        (:func:`~workbench.library.rigs.map_joints`; mapped links are renamed to them,
        ``left_knee``...) and the body is built by :func:`part_shapes` from a table by
        body part, so that its volume compares with the library humanoid's.

    Returns
    -------
    Clip
        ``times = arange(F) * frame_time`` (s); ``root_position`` (F, 3) world metres, Z up;
        ``rotations`` (F, J, 4) scipy (x, y, z, w): the root's world orientation, then each
        link's rotation relative to its parent (identity for End Sites); ``loop='none'``;
        ``source=str(path)``.

    Raises
    ------
    DataError
        Everything :func:`parse_bvh` raises; a file with no frames; a non-root joint whose
        position channels change over the frames (a Clip has fixed bone lengths). Position
        channels on a non-root joint that hold one value for all frames are accepted and
        used as that joint's offset.
    ValueError
        For a bad ``scale``, ``up`` or ``radius``.
    """
    if body not in ("bones", "parts"):
        raise ValueError(f"body must be 'bones' or 'parts', got {body!r}")
    if (scale is None or up is None) and body != "parts":
        raise ValueError("scale and up can only be guessed with body='parts'")
    path = Path(path)
    data = parse_bvh(path)
    mapping = None
    if body == "parts":
        from workbench.library.rigs import guess_units, guess_up, map_joints

        mapping = map_joints(data.names, data.parents, path, data.is_end_site)
        rest0 = _rest_positions(data.parents, data.offsets)
        if up is None:
            up = guess_up(rest0, mapping)
        if scale is None:
            ax = 1 if up == "y" else 2
            height = rest0[:, ax].max() - rest0[:, ax].min()
            scale = guess_units(float(height))[1]
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number of metres per file unit, got {scale!r}")
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be positive (metres), got {radius!r}")
    F, N = data.n_frames, data.n_nodes
    if F == 0:
        raise DataError(path, f"line {data.frames_line}: the MOTION section has no frames (Frames: 0)")

    # effective offsets: non-root position channels must be constant over the frames
    offsets = data.offsets.copy()
    for j in range(1, N):
        if not any(c.endswith("position") for c in data.channels[j]):
            continue
        pos = data.local_positions(j)
        spread = np.ptp(pos, axis=0)
        tol = 1e-6 * max(1.0, float(np.abs(pos).max()))
        if np.any(spread > tol):
            axis = int(np.argmax(spread))
            raise DataError(path, f"line {data.channel_lines[j]}: joint {data.names[j]!r} translates "
                                  f"({'XYZ'[axis]}position varies by {spread[axis]:.6g} file units over the "
                                  f"frames); only the root may translate (a Clip has fixed bone lengths)")
        offsets[j] = pos[0]

    if mapping is not None:
        from workbench.library.rigs import canonical_names

        names = _side_names(canonical_names(data.names, mapping))
    else:
        names = _side_names(data.names)
    C = Y_UP_TO_Z_UP if up == "y" else np.eye(3)

    rot = np.zeros((F, N, 4))
    rot[..., 3] = 1.0
    for j in range(N):
        if data.rotation_order(j):
            rot[:, j] = data.local_rotations(j).as_quat()
    rot[:, 0] = (Rotation.from_matrix(C) * Rotation.from_quat(rot[:, 0])).as_quat()
    root = (data.local_positions(0) * scale) @ C.T

    sk_offsets = offsets * scale
    sk_offsets[0] = 0.0
    types = ["root"] + ["fixed" if data.is_end_site[j] or not data.rotation_order(j) else "spherical"
                        for j in range(1, N)]
    shapes = []
    if mapping is not None:
        shapes = part_shapes(data.parents, sk_offsets, mapping)
    else:
        for j in range(1, N):
            o = sk_offsets[j]
            length = float(np.linalg.norm(o))
            if length <= 1e-9:
                continue
            shapes.append(Shape(int(data.parents[j]), "capsule", 0.5 * o, _capsule_frame(o), radius=float(radius),
                                length=length))
    sk_name = name or path.stem
    tmp = Skeleton(names, data.parents.copy(), sk_offsets, tuple(types), np.zeros((N, 3)), tuple(shapes),
                   lateral_axis=0, name=sk_name)
    lateral = _lateral_axis(names, _rest_positions(data.parents, sk_offsets), tmp.mirror_permutation())
    sk = Skeleton(names, data.parents.copy(), sk_offsets, tuple(types), np.zeros((N, 3)), tuple(shapes),
                  lateral_axis=lateral, name=sk_name)
    return Clip(name=sk_name, skeleton=sk, times=np.arange(F) * data.frame_time, root_position=root,
                rotations=rot, loop="none", source=str(path))


# ---------------------------------------------------------------------------------------
# A body by body part

HUMANOID_LEG_M = 0.4215 + 0.4099
"""Hip-to-ankle length of the library humanoid, metres (MOCAP.md)."""

PART_RADII = {
    # part: (radius as a fraction of the bone's length, or None for a fixed radius;
    #        radius in metres for a body of the humanoid's size)
    "thigh": (0.13, 0.055), "shin": (0.12, 0.05), "upper_arm": (0.16, 0.045), "forearm": (0.15, 0.04),
    "foot": (None, 0.04), "toe": (None, 0.03), "hand": (None, 0.04), "head": (0.55, 0.1025),
    "neck": (None, 0.03), "spine": (None, 0.065), "shoulders": (None, 0.03), "hips": (None, 0.04),
}
"""Radii of the body parts of :func:`part_shapes`, read off the library humanoid's URDF
(thigh 0.055 m on a 0.42 m bone, shin 0.05 on 0.41, upper arm 0.045 on 0.27, forearm 0.04 on
0.26, hand sphere 0.04, head sphere 0.1025). The torso's radii were chosen on DeepMimic clips
written as BVH (:func:`write_bvh`) so that the two bodies' histograms of the same frame are
closer than the humanoid's adjacent frames are to each other: the humanoid's torso is two
spheres (pelvis 0.09 m, chest 0.11 m) with a gap at the waist, thinner than a capsule chain of
the same radii would be."""


def part_shapes(parents: np.ndarray, offsets: np.ndarray, mapping: dict) -> list[Shape]:
    """A body volume for any mapped skeleton: capsules along the limb bones, a torso, a head.

    The body is built as the library humanoid's is, so that histograms of the two compare
    (same voxelisation, similar volume: about 33 L at the humanoid's size):

    - limbs: a capsule along each of the thigh, shin, upper arm and forearm, of radius
      ``fraction * bone length`` (:data:`PART_RADII`), and a capsule from the ankle to the
      toe (and on to the toe's End Site), a sphere at the wrist for the hand;
    - the torso: capsules along the spine chain from the pelvis to the neck, one across
      the hips (between the thigh joints) and one across the shoulders (between the upper
      arm joints), of fixed radii scaled by the body's size ``s`` = leg length / the
      humanoid's (0.83 m);
    - the head: a sphere half way from the head joint to the head top (or one radius above
      the head joint), radius ``0.55 * head length`` (or ``0.1025 s`` without a head top),
      and a neck capsule.

    Parameters
    ----------
    parents : ndarray of int, shape (N,)
    offsets : ndarray, shape (N, 3)
        Bone offsets in the parent's frame, metres; node 0 the root.
    mapping : dict
        Body joint -> node index (:func:`~workbench.library.rigs.map_joints`).

    Returns
    -------
    list of Shape
    """
    from workbench.library.body import _capsule_between

    rest = _rest_positions(parents, offsets)
    m = mapping
    leg = np.mean([np.linalg.norm(rest[m[f"{s}_knee"]] - rest[m[f"{s}_hip"]]) +
                   np.linalg.norm(rest[m[f"{s}_ankle"]] - rest[m[f"{s}_knee"]]) for s in ("left", "right")])
    size = leg / HUMANOID_LEG_M
    shapes: list[Shape] = []

    def radius(part, length):
        frac, fixed = PART_RADII[part]
        return float(frac * length) if frac is not None else float(fixed * size)

    def bone(link, a, b, part):
        """A capsule on ``link`` between rest positions a and b."""
        if np.linalg.norm(b - a) < 1e-6:
            return
        shapes.append(_capsule_between(link, a - rest[link], b - rest[link],
                                       radius(part, float(np.linalg.norm(b - a)))))

    for s in ("left", "right"):
        for a, b, part in (("hip", "knee", "thigh"), ("knee", "ankle", "shin"),
                           ("shoulder", "elbow", "upper_arm"), ("elbow", "wrist", "forearm")):
            i = m[f"{s}_{a}"]
            bone(i, rest[i], rest[m[f"{s}_{b}"]], part)
        ank = m[f"{s}_ankle"]
        toe = m.get(f"{s}_toe")
        if toe is not None:
            bone(ank, rest[ank], rest[toe], "foot")
            ends = [j for j in range(len(parents)) if parents[j] == toe]
            if len(ends) == 1:
                bone(toe, rest[toe], rest[ends[0]], "toe")
        w = m[f"{s}_wrist"]
        shapes.append(Shape(w, "sphere", np.zeros(3), np.eye(3), radius=radius("hand", 0.0)))
    # the spine chain from the pelvis up to the neck (or the chest, or the head)
    top = m.get("neck", m.get("chest", m["head"]))
    chain = []
    j = top
    while j >= 0 and j != m["pelvis"]:
        chain.append(j)
        j = parents[j]
    chain.append(m["pelvis"])
    chain = chain[::-1]
    for a, b in zip(chain[:-1], chain[1:]):
        bone(a, rest[a], rest[b], "spine")
    if len(chain) == 1:
        shapes.append(Shape(m["pelvis"], "sphere", np.zeros(3), np.eye(3), radius=radius("spine", 0.0)))
    bone(m["pelvis"], rest[m["left_hip"]], rest[m["right_hip"]], "hips")
    chest = m.get("chest", top)
    bone(chest, rest[m["left_shoulder"]], rest[m["right_shoulder"]], "shoulders")
    head = m["head"]
    if "neck" in m and m["neck"] != head:
        bone(m["neck"], rest[m["neck"]], rest[head], "neck")
    if "head_top" in m:
        ht = rest[m["head_top"]] - rest[head]
        r = float(np.clip(PART_RADII["head"][0] * np.linalg.norm(ht), 0.7 * PART_RADII["head"][1] * size,
                          1.3 * PART_RADII["head"][1] * size))
        centre = 0.5 * ht
    else:
        r = PART_RADII["head"][1] * size
        below = rest[head] - rest[parents[head]]
        centre = r * below / max(np.linalg.norm(below), 1e-9)
    shapes.append(Shape(head, "sphere", centre, np.eye(3), radius=r))
    return shapes


# ---------------------------------------------------------------------------------------
# Writing

HUMANOID_BVH_EXTRA = (
    ("head", "neck", (0.0, 0.0725, 0.0)), ("head_end", "head", (0.0, 0.205, 0.0)),
    ("left_ankle_end", "left_ankle", (0.1335, -0.05, 0.0)), ("right_ankle_end", "right_ankle", (0.1335, -0.05, 0.0)),
    ("left_wrist_end", "left_wrist", (0.0, -0.08, 0.0)), ("right_wrist_end", "right_wrist", (0.0, -0.08, 0.0)),
)
"""Nodes the library humanoid lacks as links, for :func:`write_bvh`: a head joint at the base
of its head sphere with the head top above it, toes at the front of the foot box and hand
ends (metres, in the parent link's frame)."""


def write_bvh(clip: Clip, path: str | Path, units_per_m: float = 100.0, up: str = "y", extra=()) -> Path:
    """Write a clip as a BVH file (ZXY rotation channels on every joint, 6 channels on the root).

    Valid for skeletons whose link frames are parallel at zero rotation (BVH's rule; the
    URDF humanoid's joint origins have no rotation, and :func:`load_bvh`'s skeletons keep
    the file's frames). Used to make BVH fixtures from the DeepMimic clips, in centimetres
    with Y up as most BVH files are.

    Parameters
    ----------
    clip : Clip
        World Z up, metres.
    path : path-like
    units_per_m : float
        File units per metre (100: centimetres).
    up : {'y', 'z'}
        The file's up axis.
    extra : sequence of (name, parent name, offset)
        Nodes to add (offset in metres in the parent's frame): a leaf becomes an End Site,
        a node with children a JOINT with no channels. :data:`HUMANOID_BVH_EXTRA` gives the
        humanoid a head, toes and hands.

    Returns
    -------
    Path
    """
    sk = clip.skeleton
    C = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    names = list(sk.names)
    parents = list(int(p) for p in sk.parents)
    offsets = [np.asarray(o, float) for o in sk.offsets]
    fixed = [False] * len(names)
    for n, p, o in extra:
        names.append(n)
        parents.append(names.index(p))
        offsets.append(np.asarray(o, float))
        fixed.append(True)
    kids = {i: [j for j in range(len(names)) if parents[j] == i] for i in range(len(names))}
    F = clip.n_frames
    cols = []
    root_rot = Rotation.from_matrix(C.T) * Rotation.from_quat(clip.rotations[:, 0])
    cols.append(clip.root_position @ C * units_per_m)  # C^T p, as rows
    cols.append(root_rot.as_euler("ZXY", degrees=True))
    lines = ["HIERARCHY"]

    def write(i, depth):
        ind = "\t" * depth
        o = offsets[i] * units_per_m if i else np.zeros(3)
        if fixed[i] and not kids[i]:
            lines.extend([f"{ind}End Site", f"{ind}{{", f"{ind}\tOFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}", f"{ind}}}"])
            return
        lines.append(f"{ind}{'ROOT' if i == 0 else 'JOINT'} {names[i]}")
        lines.extend([f"{ind}{{", f"{ind}\tOFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}"])
        if i == 0:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        elif fixed[i]:
            lines.append(f"{ind}\tCHANNELS 0")
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Xrotation Yrotation")
            cols.append(Rotation.from_quat(clip.rotations[:, i]).as_euler("ZXY", degrees=True))
        for k in kids[i]:
            write(k, depth + 1)
        lines.append(f"{ind}}}")

    write(0, 0)
    dt = float(np.median(np.diff(clip.times))) if F > 1 else 1.0 / 30.0
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {dt:.8f}"]
    motion = np.concatenate(cols, axis=1)
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path
