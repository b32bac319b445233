"""Joint names of the rigs people use, mapped onto one small set of body joints.

A BVH file names its joints as its rig does: CMU (``Hips``, ``LHipJoint``, ``LeftUpLeg``,
``LeftLeg``, ``LeftFoot``, ``LeftArm``, ``LeftForeArm``, ``LeftHand``), Mixamo (the same with a
``mixamorig:`` prefix), LAFAN1 / Ubisoft (``LeftToe``), Rigify / FreeMoCap (``DEF-thigh.L``,
``shin.L``, ``upper_arm.L``, ``forearm.L``, ``hand.L``, ``left_knee``), and plain files
(``Hips``, ``Chest``, ``LeftHip``, ``LeftKnee``, ``LeftAnkle``, ``LeftCollar``,
``LeftShoulder``, ``LeftElbow``, ``LeftWrist``). :func:`map_joints` finds, by name and then
by the tree, the nodes that play the part of each :data:`BODY_JOINTS` entry.

Names are compared after normalising: a namespace prefix (``mixamorig:``, ``DEF-``,
``ORG-``) is dropped, the side is read from a ``Left``/``Right``/``L``/``R`` prefix or a
``.L``/``_l``/``_Left`` suffix, and what is left is lower-cased without separators.

The upper arm and the thigh are found from the tree, not by name: the upper arm is the
parent of the elbow, the thigh the parent of the knee (skipping twist and roll bones).
This settles ``LeftShoulder``, which is the collar bone in CMU and Mixamo files and the
upper arm in files that also have a ``LeftCollar``.

Examples
--------
>>> names = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot")
>>> normalise("mixamorig:LeftForeArm")
('left', 'forearm')
"""

from __future__ import annotations

import re

import numpy as np

from workbench.errors import DataError

__all__ = ["BODY_JOINTS", "REQUIRED", "COMMON_JOINTS", "normalise", "map_joints", "canonical_names",
           "guess_units", "guess_up", "UNITS"]

BODY_JOINTS = ("pelvis", "chest", "neck", "head", "head_top",
               "left_hip", "left_knee", "left_ankle", "left_toe",
               "right_hip", "right_knee", "right_ankle", "right_toe",
               "left_collar", "left_shoulder", "left_elbow", "left_wrist",
               "right_collar", "right_shoulder", "right_elbow", "right_wrist")
"""Body joints a rig is mapped onto (``hip`` is the thigh's joint, ``shoulder`` the upper
arm's, ``collar`` the collar bone's; ``head_top`` and the toes are often End Sites)."""

REQUIRED = ("pelvis", "head", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
            "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
"""Joints without which a skeleton cannot be given a body (or be judged)."""

COMMON_JOINTS = ("head", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
                 "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
"""The joint set poses are compared on, whatever the rig (the automatic judge)."""

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "cmu": 0.056444}
"""Metres per file unit of the unit names ``--units`` accepts (``cmu``: CMU's own files)."""

# normalised base names (no side) of each body part, in order of preference
_ALIASES = {
    "pelvis": ("hips", "hip", "pelvis", "root", "spine"),  # Rigify's DEF-spine is the pelvis
    "neck": ("neck", "neck1", "spine004", "neck01"),
    "head": ("head", "spine006", "skull"),
    "head_top": ("headtopend", "headtop", "headend", "headsite", "headnub", "headendsite"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toe", "toes", "ball", "toe0", "foottoe"),
    "knee": ("leg", "knee", "shin", "lowerleg", "calf", "loleg", "legdown", "lowleg"),
    "wrist": ("hand", "wrist"),
    "elbow": ("forearm", "elbow", "lowerarm", "loarm", "armdown", "lowarm"),
    "collar": ("collar", "clavicle", "shoulder"),
}
_TWIST = re.compile(r"(twist|roll|\d{3}$)")


def normalise(name: str) -> tuple[str, str]:
    """(side, base) of a joint name: side in {'left', 'right', ''}, base lower-case, no separators.

    Examples: ``mixamorig:LeftForeArm`` -> ('left', 'forearm'); ``LHipJoint`` -> ('left',
    'hipjoint'); ``DEF-thigh.L`` -> ('left', 'thigh'); ``left_knee`` -> ('left', 'knee');
    ``Spine1`` -> ('', 'spine1').
    """
    n = name.split(":")[-1].split("|")[-1]
    n = re.sub(r"^(DEF|ORG|MCH|def|org|mch)[-_.]", "", n)
    n = re.sub(r"_end(_\d+)?$", "end", n)
    side = ""
    m = re.match(r"^(left|right)[_.\-\s]?(.+)$", n, flags=re.IGNORECASE)
    if m:
        side, n = m[1].lower(), m[2]
    else:
        m = re.match(r"^([LR])([A-Z].*)$", n) or re.match(r"^([LlRr])[_.\-](.+)$", n)
        if m:
            side, n = ("left" if m[1] in "Ll" else "right"), m[2]
        else:
            m = re.match(r"^(.+?)[_.\-](L|R|l|r|left|right|Left|Right)(\.\d+)?$", n)
            if m:
                side, n = ("left" if m[2][0] in "Ll" else "right"), m[1] + (m[3] or "")
    base = re.sub(r"[^a-z0-9]", "", n.lower())
    return side, base


def _find(norm: list, side: str, bases: tuple, exclude=()) -> int | None:
    for b in bases:
        for i, (s, n) in enumerate(norm):
            if s == side and n == b and i not in exclude:
                return i
    return None


def map_joints(names, parents, path="skeleton", end_site=None) -> dict:
    """Which node plays each body joint.

    Parameters
    ----------
    names : sequence of str, length N
        Node names (a BVH file's joints and End Sites, in file order).
    parents : ndarray of int, shape (N,)
        Parent index per node, -1 for the root.
    path : path-like or str
        Named in the error.
    end_site : ndarray of bool, shape (N,), optional
        Which nodes are End Sites (a head's or a foot's End Site can stand for the head
        top or the toe).

    Returns
    -------
    dict
        Body joint name (:data:`BODY_JOINTS`) -> node index; optional joints that the rig
        lacks are left out.

    Raises
    ------
    DataError
        When a joint of :data:`REQUIRED` cannot be found; the message names every missing
        joint and lists the file's joint names.
    """
    parents = np.asarray(parents, int)
    N = len(names)
    end_site = np.zeros(N, bool) if end_site is None else np.asarray(end_site, bool)
    norm = [normalise(n) for n in names]
    kids = {i: [j for j in range(N) if parents[j] == i] for i in range(N)}
    out: dict = {}

    def up_from(j):
        """The first ancestor of j that is not a twist/roll bone or a zero-length helper."""
        p = parents[j]
        while p >= 0 and _TWIST.search(norm[p][1]) and parents[p] >= 0:
            p = parents[p]
        return int(p) if p >= 0 else None

    for side in ("left", "right"):
        for part in ("ankle", "knee", "wrist", "elbow", "collar", "toe"):
            i = _find(norm, side, _ALIASES[part])
            if i is not None:
                out[f"{side}_{part}"] = i
        # the thigh and the upper arm are the parents of the knee and the elbow
        if f"{side}_knee" in out:
            p = up_from(out[f"{side}_knee"])
            if p is not None:
                out[f"{side}_hip"] = p
        if f"{side}_elbow" in out:
            p = up_from(out[f"{side}_elbow"])
            if p is not None:
                out[f"{side}_shoulder"] = p
                # the collar is the upper arm's parent, when that is a sided bone
                c = up_from(p)
                if c is not None and norm[c][0] == side:
                    out[f"{side}_collar"] = c
                elif out.get(f"{side}_collar") == p:
                    del out[f"{side}_collar"]
        if f"{side}_ankle" in out and f"{side}_toe" not in out:
            ch = kids[out[f"{side}_ankle"]]
            if len(ch) == 1:
                out[f"{side}_toe"] = ch[0]
    # the pelvis: a named hips/pelvis node above both thighs, else the root
    out["pelvis"] = 0
    for b in _ALIASES["pelvis"][:4]:
        i = _find(norm, "", (b,))
        if i is not None and i <= min(out.get("left_hip", N), out.get("right_hip", N)):
            out["pelvis"] = i
            break
    for part in ("neck", "head", "head_top"):
        i = _find(norm, "", _ALIASES[part], exclude=set(out.values()))
        if i is not None:
            out[part] = i
    if "head" not in out and "neck" in out:
        ch = [j for j in kids[out["neck"]] if not norm[j][0]]
        if len(ch) == 1:  # the neck's one child (often an End Site) is the head
            out["head"] = ch[0]
    if "head" in out and "head_top" not in out:
        ch = [j for j in kids[out["head"]] if not norm[j][0]]
        if len(ch) == 1:
            out["head_top"] = ch[0]
    # the chest: the lowest node that is an ancestor of both shoulders' collars (or arms)
    if "left_shoulder" in out and "right_shoulder" in out:
        def chain(j):
            c = []
            while j >= 0:
                c.append(j)
                j = parents[j]
            return c
        a = chain(out["left_shoulder"])
        b = set(chain(out["right_shoulder"]))
        common = [j for j in a if j in b]
        if common:
            out["chest"] = common[0]
    missing = [j for j in REQUIRED if j not in out]
    if missing:
        shown = ", ".join(n for n, e in zip(names, end_site) if not e)
        raise DataError(path, f"cannot map the skeleton's joints onto a body: found no {', '.join(missing)} "
                              f"(rigs known: CMU, Mixamo, LAFAN1, Rigify/FreeMoCap, Hips/Chest/LeftUpLeg...; "
                              f"the file's joints: {shown})")
    return out


def canonical_names(names, mapping: dict) -> tuple:
    """Node names with the mapped ones replaced by their body joint name (others: the
    namespace prefix dropped, kept unique)."""
    inv = {i: j for j, i in mapping.items()}
    out = []
    for i, n in enumerate(names):
        out.append(inv.get(i, n.split(":")[-1]))
    seen: dict = {}
    for i, n in enumerate(out):
        if n in seen:
            out[i] = f"{n}_{i}"
        seen[n] = i
    return tuple(out)


def guess_units(height: float) -> tuple[str, float]:
    """Unit name and metres per unit that make a standing height look like a person's (1.7 m).

    Parameters
    ----------
    height : float
        Head-to-foot extent of the rest pose, file units.
    """
    if not np.isfinite(height) or height <= 0:
        return "m", 1.0
    best = min(UNITS.items(), key=lambda kv: abs(np.log(height * kv[1] / 1.7)))
    return best


def guess_up(rest: np.ndarray, mapping: dict) -> str:
    """The up axis of a rest pose: 'y' or 'z', the axis along which head and ankles differ most.

    Parameters
    ----------
    rest : ndarray, shape (N, 3)
        Node positions at zero rotation, file units.
    mapping : dict
        From :func:`map_joints`.
    """
    d = rest[mapping["head"]] - 0.5 * (rest[mapping["left_ankle"]] + rest[mapping["right_ankle"]])
    return "z" if abs(d[2]) > abs(d[1]) else "y"
