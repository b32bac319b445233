"""House style of the renders: one colour per track, readable labels, captions.

Every view colours a track the same way (:func:`track_colour`, keyed by the stable track
id, so a player keeps its colour in the CVH, the proxies, the GLB and the dashboard), and
labels players with a tag holding the track id (:func:`draw_labels`). Text is drawn with
Pillow in DejaVu Sans (shipped with matplotlib), sized from the image height so a label
reads at 540 and at 2160 lines alike.

Examples
--------
>>> track_colour(3)
(145, 30, 180)
>>> img = np.zeros((120, 200, 3), np.uint8)
>>> out, boxes = draw_labels(img, [(100.0, 60.0)], ["7"], [track_colour(7)])
>>> out.shape, len(boxes)
((120, 200, 3), 1)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["PALETTE", "BALL_COLOUR", "CLUTTER_COLOUR", "track_colour", "text_colour", "font", "text_size", "draw_labels",
           "draw_caption", "dim_frame"]

PALETTE = (
    (230, 25, 75),    # red
    (67, 99, 216),    # blue
    (245, 130, 49),   # orange
    (145, 30, 180),   # purple
    (255, 225, 25),   # yellow
    (66, 212, 244),   # cyan
    (240, 50, 230),   # magenta
    (154, 99, 36),    # brown
    (250, 190, 212),  # pink
    (255, 250, 200),  # beige
    (220, 190, 255),  # lavender
    (255, 120, 170),  # rose
    (70, 153, 144),   # teal
    (255, 216, 177),  # apricot
    (128, 128, 0),    # olive
    (170, 255, 195),  # mint
)
"""Track colours (RGB 0-255): Sasha Trubetskoy's distinct colours without the greens and
greys that vanish on a pitch, and with navy and maroon swapped for beige and rose (too
dark over the dimmed frames of the CVH and proxy views); track id ``i`` takes
``PALETTE[i % 16]``."""

BALL_COLOUR = (250, 250, 250)
"""Colour of ball tracks."""
CLUTTER_COLOUR = (95, 95, 100)
"""Colour of clutter tracks (phantom volumes, stewards): a dim grey, unlike any of :data:`PALETTE`."""


def track_colour(track_id: int, kind: str = "player") -> tuple:
    """RGB (0-255 ints) of a track, stable across views: ``PALETTE[id % len(PALETTE)]``.

    Parameters
    ----------
    track_id : int
        The track's identity (``Tracks.ids``), not its column.
    kind : {'player', 'ball', 'clutter'}
        A clutter track (:mod:`workbench.reconstruct.track_class`) is drawn dimmed,
        :data:`CLUTTER_COLOUR`, whatever its id.
    """
    if kind == "ball":
        return BALL_COLOUR
    if kind == "clutter":
        return CLUTTER_COLOUR
    return PALETTE[int(track_id) % len(PALETTE)]


def text_colour(rgb) -> tuple:
    """Black or white, whichever reads better on ``rgb``: the one text-colour rule of every
    render and of the dashboard's camera-view labels.

    Parameters
    ----------
    rgb : sequence of 3 numbers
        Background colour, 0-255.

    Returns
    -------
    tuple of 3 ints
        ``(0, 0, 0)`` when the Rec. 709 luma of the (gamma-encoded) colour, 0-1, is above
        0.45, else ``(255, 255, 255)``.

    Examples
    --------
    >>> text_colour((255, 225, 25)), text_colour((67, 99, 216))
    ((0, 0, 0), (255, 255, 255))
    """
    r, g, b = (np.asarray(rgb, float) / 255.0).tolist()
    lum = 0.2126 * r + 0.7152 * g + 0.0722 * b
    return (0, 0, 0) if lum > 0.45 else (255, 255, 255)


@lru_cache(maxsize=16)
def font(size_px: int, bold: bool = True):
    """DejaVu Sans at ``size_px`` pixels (Pillow); Pillow's default font if it cannot be found."""
    from PIL import ImageFont

    try:
        from matplotlib import font_manager

        path = font_manager.findfont(f"DejaVu Sans:{'bold' if bold else 'normal'}", fallback_to_default=True)
        return ImageFont.truetype(path, int(size_px))
    except Exception:  # noqa: BLE001 - any font trouble falls back to the built-in font
        return ImageFont.load_default(int(size_px))


def text_size(text: str, size_px: int, bold: bool = True) -> tuple[int, int]:
    """Width and height in pixels of ``text`` drawn at ``size_px``."""
    l, t, r, b = font(size_px, bold).getbbox(text)
    return int(r - l), int(b - t)


def _overlaps(a, b, pad: int = 2) -> bool:
    return not (a[2] + pad <= b[0] or b[2] + pad <= a[0] or a[3] + pad <= b[1] or b[3] + pad <= a[1])


def draw_labels(image: np.ndarray, anchors, texts, colours, size_px: int | None = None,
                leader: bool = True) -> tuple[np.ndarray, list]:
    """Draw one tag per player above its anchor (the projected head top), avoiding overlaps.

    Each tag is a rounded box filled with the track's colour and holding the text in black
    or white (:func:`text_colour`), with a thin leader line down to the anchor. A tag that
    would overlap one already placed (players are placed nearest the camera first) moves
    beside it, then up; tags are kept inside the image.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W, 3)
    anchors : sequence of (x, y)
        Pixels; NaN anchors (behind the camera) are skipped.
    texts : sequence of str
    colours : sequence of (r, g, b)
        0-255.
    size_px : int, optional
        Text height; default ``max(11, H / 36)``.
    leader : bool
        Draw the leader lines.

    Returns
    -------
    image : ndarray of uint8, shape (H, W, 3)
        A new image.
    boxes : list of (int, (x0, y0, x1, y1))
        Index of the anchor and box of every tag drawn, pixels.
    """
    from PIL import Image, ImageDraw

    H, W = image.shape[:2]
    size_px = int(size_px or max(11, round(H / 36)))
    f = font(size_px)
    pil = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    draw = ImageDraw.Draw(pil)
    pad_x, pad_y = max(3, size_px // 3), max(2, size_px // 5)
    gap = max(4, size_px // 2)
    order = np.argsort([a[1] if np.isfinite(a[1]) else np.inf for a in anchors])[::-1]  # lowest first
    placed: list = []
    drawn = []
    for i in order:
        x, y = anchors[i]
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        if x < 0 or x > W or y < -0.3 * H or y > H:  # players out of view get no tag
            continue
        text = str(texts[i])
        l, t, r, b = f.getbbox(text)
        bw, bh = (r - l) + 2 * pad_x, (b - t) + 2 * pad_y
        x0 = int(round(min(max(x - bw / 2, 1), W - bw - 1)))
        y0 = int(round(min(max(y - gap - bh, 1), H - bh - 1)))
        box = None
        # beside first (short leaders, no leader crossing a neighbour's tag), then above
        for dy in range(0, 6):
            for dx in (0, 1, -1, 2, -2):
                cx = min(max(x0 + dx * (bw + 2), 1), W - bw - 1)
                cy = min(max(y0 - dy * (bh + 2), 1), H - bh - 1)
                cand = (cx, cy, cx + bw, cy + bh)
                if not any(_overlaps(cand, p) for p in placed):
                    box = cand
                    break
            if box is not None:
                break
        if box is None:
            box = (x0, y0, x0 + bw, y0 + bh)
        placed.append(box)
        drawn.append((i, box))
    lw = max(1, size_px // 10)
    if leader:  # all leaders first, so that no tag is crossed by another's leader
        for i, box in drawn:
            x, y = anchors[i]
            lx = min(max(x, box[0] + 2), box[2] - 2)
            ly = box[3] if y >= box[3] else (box[1] if y <= box[1] else None)
            if ly is not None:
                draw.line([(lx, ly), (x, y)], fill=tuple(int(c) for c in colours[i]), width=lw)
    for i, box in drawn:
        col = tuple(int(c) for c in colours[i])
        draw.rounded_rectangle(box, radius=max(2, size_px // 4), fill=col, outline=(20, 20, 20),
                               width=max(1, size_px // 14))
        l, t, r, b = f.getbbox(str(texts[i]))
        draw.text((box[0] + pad_x - l, box[1] + pad_y - t), str(texts[i]), font=f, fill=text_colour(col))
    return np.asarray(pil), drawn


def draw_caption(image: np.ndarray, text: str, xy, size_px: int | None = None, anchor: str = "lt",
                 alpha: float = 0.62) -> tuple[np.ndarray, tuple]:
    """White text on a translucent dark box, e.g. a region's name.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W, 3)
    text : str
    xy : (int, int)
        Where the box's corner named by ``anchor`` goes, pixels.
    anchor : {'lt', 'rt', 'lb', 'rb'}
        Which corner of the box ``xy`` is (left/right, top/bottom).
    alpha : float
        Opacity of the box.

    Returns
    -------
    image : ndarray of uint8, shape (H, W, 3)
    box : (x0, y0, x1, y1)
    """
    from PIL import Image, ImageDraw

    H, W = image.shape[:2]
    size_px = int(size_px or max(11, round(H / 34)))
    f = font(size_px)
    l, t, r, b = f.getbbox(text)
    pad = max(3, size_px // 3)
    bw, bh = (r - l) + 2 * pad, (b - t) + 2 * pad
    x, y = int(xy[0]), int(xy[1])
    x0 = x - bw if anchor[0] == "r" else x
    y0 = y - bh if anchor[1] == "b" else y
    box = (x0, y0, x0 + bw, y0 + bh)
    base = Image.fromarray(np.ascontiguousarray(image[..., :3])).convert("RGBA")
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    d = ImageDraw.Draw(layer)
    d.rounded_rectangle(box, radius=max(2, size_px // 4), fill=(15, 18, 24, int(255 * alpha)))
    d.text((x0 + pad - l, y0 + pad - t), text, font=f, fill=(255, 255, 255, 255))
    out = Image.alpha_composite(base, layer).convert("RGB")
    return np.asarray(out), box


def dim_frame(frame: np.ndarray, brightness: float = 0.42, saturation: float = 0.3) -> np.ndarray:
    """A camera frame pushed into the background: desaturated and darkened (uint8 RGB)."""
    f = np.asarray(frame, np.float32)[..., :3]
    grey = f @ np.array([0.299, 0.587, 0.114], np.float32)
    out = (saturation * f + (1 - saturation) * grey[..., None]) * brightness
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
