"""Kits of the synthetic bodies: what a team's players (and the referee and the ball) wear.

* :class:`Kit` -- shirt, shorts, socks, skin and hair colours; :data:`DEFAULT_KITS` names
  the home, away, referee and ball kits.
* :func:`kit_colours` -- the kit's main colour per shape of a skeleton;
  :func:`face_colours` -- the colour per face of the body meshes
  (:func:`~workbench.library.body_mesh.body_primitives`), two-tone details included
  (sleeves, shorts, socks, hair).
* :func:`ball_skeleton` -- a one-link skeleton holding one sphere.

Colours are RGB, uint8.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from workbench.library.body import Shape, Skeleton
from workbench.library.body_mesh import BodyPrimitives

__all__ = [
    "Kit",
    "HOME_KIT",
    "AWAY_KIT",
    "REFEREE_KIT",
    "BALL_KIT",
    "DEFAULT_KITS",
    "kit_colours",
    "ball_skeleton",
    "face_colours",
]

# ---------------------------------------------------------------------------------------
# Kits


@dataclass(frozen=True)
class Kit:
    """The colours a body wears (RGB, 0-255).

    Attributes
    ----------
    shirt : tuple of int
        Chest, upper half of the root (pelvis) region, upper arms (short sleeves).
    shorts : tuple of int
        Lower half of the root region, upper thighs.
    socks : tuple of int
        Shins (below the knee).
    skin : tuple of int
        Head, neck, forearms, hands, knees, lower thighs.
    boots : tuple of int
        Feet.
    hair : tuple of int
        Top and back of the head.
    name : str
    """

    shirt: tuple = (200, 30, 40)
    shorts: tuple = (240, 240, 240)
    socks: tuple = (200, 30, 40)
    skin: tuple = (222, 170, 130)
    boots: tuple = (25, 25, 25)
    hair: tuple = (45, 30, 20)
    name: str = "home"


HOME_KIT = Kit()
AWAY_KIT = Kit(shirt=(235, 235, 240), shorts=(25, 35, 90), socks=(235, 235, 240), skin=(150, 100, 70),
               boots=(240, 240, 240), hair=(20, 15, 10), name="away")
REFEREE_KIT = Kit(shirt=(240, 205, 30), shorts=(20, 20, 20), socks=(20, 20, 20), skin=(230, 185, 150),
                  boots=(15, 15, 15), hair=(90, 70, 50), name="referee")
BALL_KIT = Kit(shirt=(245, 245, 245), shorts=(245, 245, 245), socks=(245, 245, 245), skin=(245, 245, 245),
               boots=(245, 245, 245), hair=(245, 245, 245), name="ball")
DEFAULT_KITS = {"home": HOME_KIT, "away": AWAY_KIT, "referee": REFEREE_KIT, "ball": BALL_KIT}

# where the second colour of a two-tone limb starts, on the axial coordinate u that runs
# from +1 at the parent joint end of the capsule to -1 at the child end
_SLEEVE_END = 0.05
_SHORTS_END = -0.1
_SOCKS_TOP = 0.55


def _role(name: str) -> str:
    """Body part of a link, from its name (DeepMimic and common BVH names)."""
    n = name.lower()
    if any(k in n for k in ("ankle", "foot", "toe")):
        return "foot"
    if "knee" in n or "shin" in n or (n.endswith("leg") and "up" not in n):
        return "shin"
    if any(k in n for k in ("hip", "thigh", "upleg")):
        return "thigh"
    if any(k in n for k in ("wrist", "hand", "finger")):
        return "hand"
    if "elbow" in n or "forearm" in n:
        return "forearm"
    if "shoulder" in n or "arm" in n:
        return "upper_arm"
    if "neck" in n or "head" in n:
        return "head"
    return "torso"


_ROLE_COLOUR = {"torso": "shirt", "upper_arm": "shirt", "forearm": "skin", "hand": "skin", "head": "skin",
                "thigh": "shorts", "shin": "socks", "foot": "boots"}


def kit_colours(skeleton: Skeleton, kit: Kit = HOME_KIT) -> np.ndarray:
    """The main colour of every shape of ``skeleton`` in ``kit``.

    Shirt: chest, root region, upper arms; shorts: hips/thighs; socks: shins; skin:
    neck/head, forearms, wrists; boots: feet (by link name, see ``_role``). Two-tone
    details (sleeves, the skin below the shorts and above the socks, hair) are added by
    :func:`~workbench.synth.render.render_rgb` on top of these.

    Returns
    -------
    ndarray of uint8, shape (S, 3)
        RGB per shape, in ``skeleton.shapes`` order.
    """
    return np.array([getattr(kit, _ROLE_COLOUR[_role(skeleton.names[s.link])]) for s in skeleton.shapes],
                    dtype=np.uint8).reshape(-1, 3)


def ball_skeleton(radius: float = 0.11) -> Skeleton:
    """A one-link skeleton holding one sphere (a size 5 ball: radius 0.11 m)."""
    shape = Shape(0, "sphere", np.zeros(3), np.eye(3), radius=float(radius))
    return Skeleton(("ball",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)), (shape,),
                    lateral_axis=2, name="ball")


# ---------------------------------------------------------------------------------------
# Kit colours of the body meshes


_FACE_COLOURS: OrderedDict[tuple, tuple] = OrderedDict()


def face_colours(prims: BodyPrimitives, kit: Kit | None = None, colours: np.ndarray | None = None) -> np.ndarray:
    """RGB per face (F, 3) uint8 of ``prims``: the kit's main colour per shape plus its two-tone details.

    ``colours`` (S, 3), when given, paints each shape in one flat colour instead. Cached
    per (primitives object, kit).
    """
    if colours is not None:
        return np.asarray(colours, np.uint8)[prims.face_shape]
    kit = kit or HOME_KIT
    key = (id(prims), kit)
    hit = _FACE_COLOURS.get(key)
    if hit is not None and hit[0] is prims:
        _FACE_COLOURS.move_to_end(key)
        return hit[1]
    base = kit_colours(prims.skeleton, kit)[prims.face_shape].copy()
    roles = np.array([_role(prims.skeleton.names[lk]) for lk in prims.shape_link])[prims.face_shape]
    u = prims.face_axial
    d = prims.face_direction
    skin = np.array(kit.skin, np.uint8)
    base[(roles == "upper_arm") & (u < _SLEEVE_END)] = skin
    base[(roles == "thigh") & (u < _SHORTS_END)] = skin
    base[(roles == "shin") & (u > _SOCKS_TOP)] = skin
    base[(roles == "torso") & (np.array([prims.skeleton.parents[lk] < 0 for lk in prims.shape_link])[
        prims.face_shape]) & (d[:, 1] < 0.1)] = np.array(kit.shorts, np.uint8)  # the root's lower half
    hair = (roles == "head") & ((d[:, 1] > 0.45) | ((d[:, 0] < -0.3) & (d[:, 1] > -0.2)))
    base[hair] = np.array(kit.hair, np.uint8)
    base.setflags(write=False)
    _FACE_COLOURS[key] = (prims, base)
    while len(_FACE_COLOURS) > 256:
        _FACE_COLOURS.popitem(last=False)
    return base
