"""The football pitch: its markings per the Laws of the Game and a ground texture.

World frame (DESIGN.md section 3): metres, origin at the centre spot, X along the length
(towards the "right" goal), Y across, Z up; the pitch lies on ``z = 0``.

The markings are the *centre lines* of the painted lines at the nominal dimensions (the
12 cm paint straddles them). A later calibration stage fits these polylines, and the
texture paints exactly them, so the two agree by construction.

Examples
--------
>>> pitch = Pitch()
>>> lines = pitch.markings()
>>> len(lines), lines[0].shape[1]
(19, 2)
>>> image, origin, res = pitch.texture(resolution_m=0.1)
>>> image.dtype, res
(dtype('uint8'), 0.1)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Pitch", "PitchTexture", "texel_of"]

class PitchTexture(tuple):
    """``(image uint8 (H, W, 3) RGB, origin (2,) metres, resolution metres per texel)``.

    A plain 3-tuple (unpack it as such) that also remembers its :class:`Pitch` in
    ``.pitch``, so the renderer can find the boards and stands.
    """

    def __new__(cls, image, origin, resolution, pitch=None):
        obj = super().__new__(cls, (image, origin, resolution))
        obj.pitch = pitch
        return obj

    def __reduce__(self):
        return (PitchTexture, (self[0], self[1], self[2], self.pitch))


@dataclass(frozen=True)
class Pitch:
    """A pitch per the Laws of the Game (Law 1), with the run-off and surround around it.

    Attributes
    ----------
    length, width : float
        Touchline and goal line lengths, metres (105 x 68, the FIFA recommendation).
    line_width : float
        Width of the painted lines, metres (at most 0.12).
    centre_circle_radius : float
        9.15 m; also the penalty arc radius.
    penalty_area : tuple of float
        (depth from the goal line, width), metres: 16.5 x 40.32.
    goal_area : tuple of float
        (depth, width): 5.5 x 18.32.
    penalty_spot : float
        Distance of the penalty spot from the goal line, 11 m.
    corner_arc_radius : float
        1 m.
    spot_radius : float
        Radius of the painted centre and penalty spots, metres.
    goal_width, goal_height : float
        7.32 x 2.44 m (between the posts' inner edges; not drawn on the ground).
    stripe_width : float
        Width of one mowing band across the length, metres (105 / 20 = 5.25).
    runoff : float
        Grass beyond the touch and goal lines, up to the advertising boards, metres.
    board_height : float
        Height of the advertising boards at the foot of the stands, metres.
    stand_height : float
        Height of the stands' top, metres.
    stand_slope_deg : float
        Rake of the stands (a plane rising from the boards' foot), degrees.
    surround : float
        Width of the band beyond the boards that holds the stands' texture, metres.
        :func:`~workbench.synth.background.render_background` folds each stand onto it
        (height ``z`` at ``z * surround / stand_height`` beyond the boards); seen from
        above, the band is the boards, then a dark crowd.
    """

    length: float = 105.0
    width: float = 68.0
    line_width: float = 0.12
    centre_circle_radius: float = 9.15
    penalty_area: tuple = (16.5, 40.32)
    goal_area: tuple = (5.5, 18.32)
    penalty_spot: float = 11.0
    corner_arc_radius: float = 1.0
    spot_radius: float = 0.11
    goal_width: float = 7.32
    goal_height: float = 2.44
    stripe_width: float = 5.25
    runoff: float = 6.0
    board_height: float = 0.9
    stand_height: float = 18.0
    stand_slope_deg: float = 35.0
    surround: float = 6.0

    # ------------------------------------------------------------------ markings

    def named_markings(self, arc_step: float = 0.1) -> dict:
        """Every painted marking as a named polyline.

        Parameters
        ----------
        arc_step : float
            Arc length between samples on circles and arcs, metres (the chord error at
            9.15 m radius and 0.1 m steps is 0.14 mm).

        Returns
        -------
        dict of str -> ndarray, shape (N, 2)
            Ground coordinates (x, y), metres. Closed curves (circles, spots) repeat
            their first point at the end; straight lines have two points.
        """
        a, b = self.length / 2, self.width / 2
        out = {
            "touchline_south": np.array([[-a, -b], [a, -b]]),
            "touchline_north": np.array([[-a, b], [a, b]]),
            "goal_line_west": np.array([[-a, -b], [-a, b]]),
            "goal_line_east": np.array([[a, -b], [a, b]]),
            "halfway_line": np.array([[0.0, -b], [0.0, b]]),
            "centre_circle": _arc((0.0, 0.0), self.centre_circle_radius, 0.0, 2 * np.pi, arc_step),
            "centre_spot": _arc((0.0, 0.0), self.spot_radius, 0.0, 2 * np.pi, min(arc_step, 0.02)),
        }
        pd, pw = self.penalty_area
        gd, gw = self.goal_area
        r = self.centre_circle_radius
        for side, s in (("west", -1.0), ("east", 1.0)):
            out[f"penalty_area_{side}"] = np.array(
                [[s * a, -pw / 2], [s * (a - pd), -pw / 2], [s * (a - pd), pw / 2], [s * a, pw / 2]])
            out[f"goal_area_{side}"] = np.array(
                [[s * a, -gw / 2], [s * (a - gd), -gw / 2], [s * (a - gd), gw / 2], [s * a, gw / 2]])
            spot = (s * (a - self.penalty_spot), 0.0)
            out[f"penalty_spot_{side}"] = _arc(spot, self.spot_radius, 0.0, 2 * np.pi, min(arc_step, 0.02))
            # the arc: the part of the 9.15 m circle about the spot outside the penalty area
            half = np.arccos((pd - self.penalty_spot) / r)
            towards_centre = np.pi if s > 0 else 0.0
            out[f"penalty_arc_{side}"] = _arc(spot, r, towards_centre - half, towards_centre + half, arc_step)
        rc = self.corner_arc_radius
        for name, (cx, cy) in (("sw", (-a, -b)), ("se", (a, -b)), ("nw", (-a, b)), ("ne", (a, b))):
            th0 = {"sw": 0.0, "se": 0.5 * np.pi, "ne": np.pi, "nw": 1.5 * np.pi}[name]  # inward quadrant
            out[f"corner_arc_{name}"] = _arc((cx, cy), rc, th0, th0 + 0.5 * np.pi, min(arc_step, 0.05))
        return out

    def markings(self, arc_step: float = 0.1) -> list:
        """The markings as a list of polylines (N, 2), metres (see :meth:`named_markings`)."""
        return list(self.named_markings(arc_step).values())

    def marking_mesh(self, z: float = 0.01, arc_step: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
        """The markings as flat triangles ``line_width`` wide, ``z`` metres above the grass.

        Returns
        -------
        vertices : ndarray, shape (V, 3), metres
        faces : ndarray of int, shape (F, 3)
        """
        lv, lf, n = [], [], 0
        hw = self.line_width / 2
        for line in self.markings(arc_step):
            pts = np.asarray(line, float)
            d = np.diff(pts, axis=0)
            nrm = np.c_[-d[:, 1], d[:, 0]]
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
            quads = np.stack([pts[:-1] - hw * nrm, pts[1:] - hw * nrm, pts[1:] + hw * nrm, pts[:-1] + hw * nrm], 1)
            m = len(quads)
            lv.append(np.c_[quads.reshape(-1, 2), np.full(4 * m, float(z))])
            base = n + 4 * np.arange(m)[:, None]
            lf.append(np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]))
            n += 4 * m
        return np.concatenate(lv), np.concatenate(lf)

    def spots(self) -> dict:
        """Named points of the pitch (x, y), metres: centre spot, penalty spots, corners."""
        a, b = self.length / 2, self.width / 2
        return {"centre_spot": np.array([0.0, 0.0]),
                "penalty_spot_west": np.array([-a + self.penalty_spot, 0.0]),
                "penalty_spot_east": np.array([a - self.penalty_spot, 0.0]),
                "corner_sw": np.array([-a, -b]), "corner_se": np.array([a, -b]),
                "corner_nw": np.array([-a, b]), "corner_ne": np.array([a, b])}

    # ------------------------------------------------------------------ texture

    @property
    def extent(self) -> tuple:
        """Half sizes (x, y) of the textured ground, metres (pitch + run-off + boards + surround)."""
        m = self.runoff + self.surround
        return self.length / 2 + m, self.width / 2 + m

    @property
    def boards(self) -> tuple:
        """Half sizes (x, y) of the rectangle of the boards' foot (pitch + run-off), metres."""
        return self.length / 2 + self.runoff, self.width / 2 + self.runoff

    def texture(self, resolution_m: float = 0.02, seed: int = 7) -> PitchTexture:
        """A ground texture of the pitch seen from above.

        Mowing stripes (alternating light and dark bands ``stripe_width`` wide across the
        length, continued into the run-off), a little low-frequency and grain variation,
        the white lines (antialiased), and beyond the run-off the stands folded flat (see
        ``surround``): advertising boards, a wall, tiers of seats and crowd, a fascia.
        The result is cached per (pitch, resolution, seed) and read-only.

        Parameters
        ----------
        resolution_m : float
            Metres per texel (0.02 gives about 6600 x 4800 texels, 95 MB).
        seed : int
            Seed of the grass variation and crowd speckle.

        Returns
        -------
        PitchTexture, a tuple of:

        image : ndarray of uint8, shape (H, W, 3)
            RGB. Row ``i``, column ``j`` is the texel whose centre is at world
            ``(origin[0] + j * resolution, origin[1] + i * resolution)``.
        origin : ndarray, shape (2,)
            World (x, y) of the centre of texel (0, 0), metres.
        resolution : float
            Metres per texel.
        """
        return _texture(self, float(resolution_m), int(seed))


def texel_of(texture: PitchTexture, xy: np.ndarray) -> np.ndarray:
    """Texel coordinates (column, row) of ground points (N, 2) metres; float (N, 2)."""
    _, origin, res = texture
    return (np.asarray(xy, float) - origin) / res


def _arc(centre, radius, th0, th1, step) -> np.ndarray:
    n = max(int(np.ceil(abs(th1 - th0) * radius / step)), 8)
    th = np.linspace(th0, th1, n + 1)
    return np.stack([centre[0] + radius * np.cos(th), centre[1] + radius * np.sin(th)], axis=1)


# colours (RGB)
_GRASS_LIGHT = np.array([82, 146, 62])
_GRASS_DARK = np.array([66, 124, 50])
_LINE = (238, 240, 232)
_BOARDS = ((20, 60, 160), (235, 235, 235), (200, 30, 40), (20, 20, 20), (250, 190, 20), (0, 120, 190))


@lru_cache(maxsize=4)
def _texture(pitch: Pitch, res: float, seed: int) -> PitchTexture:
    import cv2

    rng = np.random.default_rng(seed)
    ex, ey = pitch.extent
    W = int(np.ceil(2 * ex / res)) + 1
    H = int(np.ceil(2 * ey / res)) + 1
    origin = np.array([-ex, -ey])
    xs = origin[0] + np.arange(W) * res
    ys = origin[1] + np.arange(H) * res
    a = pitch.length / 2

    # mowing stripes: colour per column
    band = np.floor((xs + a) / pitch.stripe_width).astype(int)
    col = np.where((band % 2 == 0)[:, None], _GRASS_LIGHT, _GRASS_DARK).astype(np.int16)  # (W, 3)
    img = np.empty((H, W, 3), np.uint8)
    img[:] = col.astype(np.uint8)[None]

    # brightness variation: low frequency (metres) + grain (texels), one int16 offset map
    lo = rng.normal(0.0, 1.0, size=(int(H * res / 3.0) + 2, int(W * res / 3.0) + 2)).astype(np.float32)
    var = cv2.resize(lo, (W, H), interpolation=cv2.INTER_CUBIC) * 4.0
    mid = rng.normal(0.0, 1.0, size=(int(H * res / 0.4) + 2, int(W * res / 0.4) + 2)).astype(np.float32)
    var += cv2.resize(mid, (W, H), interpolation=cv2.INTER_LINEAR) * 2.0
    grain = np.empty((H, W), np.int16)
    cv2.randn(grain, 0, 3)
    off = var.astype(np.int16)
    del var
    off += grain
    del grain
    for c in range(3):
        ch = img[..., c].astype(np.int16)
        ch += off
        np.clip(ch, 0, 255, out=ch)
        img[..., c] = ch
    del off

    # beyond the boards: the stands, folded flat (outward distance w <-> height w / fold)
    bx, by = pitch.boards
    stands = (np.abs(xs)[None, :] > bx) | (np.abs(ys)[:, None] > by)
    ri, ci = np.nonzero(stands)
    X, Y = np.abs(xs[ci]), np.abs(ys[ri])
    side_x = (X - bx) >= (Y - by)
    fold = pitch.surround / pitch.stand_height
    zs = np.maximum(X - bx, Y - by) / fold  # height on the stand, metres (Chebyshev outward distance)
    al = np.where(side_x, ys[ri], xs[ci])
    del X, Y
    sub = np.zeros((len(ri), 3), np.float32)
    # crowd: people on ~0.55 m seats, 0.8 m rows, in muted random colours, some empty seats
    seat = np.floor(al / 0.55).astype(np.int64)
    row = np.floor(zs / 0.8).astype(np.int64)
    h = (seat * 73856093) ^ (row * 19349663) ^ (side_x.astype(np.int64) * 83492791) ^ seed
    hh = (h * 2654435761) % 4294967296
    people = rng.integers(40, 215, size=(4096, 3)).astype(np.float32)
    people = 0.55 * people + 0.45 * people.mean(axis=1, keepdims=True)  # muted clothes
    person = people[hh % 4096]
    empty = ((hh >> 12) % 10) < 3
    seat_col = np.array([30, 60, 120], np.float32)
    col = np.where(empty[:, None], seat_col, person) * 0.55
    # within a row: the head/shoulders band brighter than the seat backs below
    frac = zs / 0.8 - row
    col *= np.where(frac > 0.45, 1.0, 0.6)[:, None]
    sub[:] = col
    # the wall between the boards and the first row, the fascia at the top
    sub[(zs > pitch.board_height) & (zs < pitch.board_height + 1.2)] = (35, 38, 42)
    sub[zs > pitch.stand_height - 1.0] = (60, 62, 70)
    # the boards: panels 6 m long along the perimeter
    palette = np.array(_BOARDS, np.float32)
    on_board = zs <= pitch.board_height
    sub[on_board] = palette[(np.floor(al[on_board] / 6.0).astype(np.int64)) % len(palette)]
    img[ri, ci] = np.clip(sub, 0, 255).astype(np.uint8)
    del ri, ci, sub, zs, al, seat, row, h, hh, person, empty, col, frac, stands

    # the white lines, antialiased, with sub-texel precision
    shift = 4
    thick = max(int(round(pitch.line_width / res)), 1)
    for name, pl in pitch.named_markings(arc_step=max(res, 0.05)).items():
        pts = np.round((pl - origin) / res * (1 << shift)).astype(np.int32)
        if "spot" in name:
            cv2.fillPoly(img, [pts], _LINE, lineType=cv2.LINE_AA, shift=shift)
        else:
            cv2.polylines(img, [pts], False, _LINE, thickness=thick, lineType=cv2.LINE_AA, shift=shift)
    img.setflags(write=False)
    return PitchTexture(img, origin, res, pitch)
