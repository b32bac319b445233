"""Motion-JPEG footage read by index: any frame at once, decoded at the size it is shown (the dashboard).

A session's footage is Motion-JPEG in AVI (:mod:`workbench.session.video`): every frame is
a JPEG of its own. OpenCV's reader decodes them in order cheaply (~25 ms a 1920 x 1080
frame), but a seek costs it 350-400 ms (measured on the 2-core box under load), and the
dashboard's frame order (the steps, and the pre-sending outward from the current frame, two
ahead for one behind) seeks on every third frame. :class:`JpegFrames` instead finds every
frame's JPEG in the AVI once (the ``movi`` list's chunks) and decodes the one asked for
with :func:`cv2.imdecode`, at a half or a quarter of its size when the view is that small
(the JPEG decoder scales in the DCT: about a third of the full decode's time).

The pixels may differ from FFmpeg's decode by the JPEG decoders' rounding (a picture for
the eye, never for a measure).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from workbench.errors import DataError

__all__ = ["JpegFrames", "reduction"]

_REDUCED = {1: None, 2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4", 8: "IMREAD_REDUCED_COLOR_8"}


def reduction(size, width: int) -> int:
    """The largest JPEG decode reduction (1, 2, 4 or 8) whose picture is still at least
    ``width`` pixels wide, for frames of ``size`` (W, H).

    Examples
    --------
    >>> reduction((1920, 1080), 640), reduction((1920, 1080), 480), reduction((640, 360), 640)
    (2, 4, 1)
    """
    k = 1
    while k < 8 and size[0] // (2 * k) >= width:
        k *= 2
    return k


class JpegFrames:
    """The frames of one Motion-JPEG AVI, by index, without seeking a decoder.

    Parameters
    ----------
    path : path-like
        The AVI (its bytes are not verified here: the caller checks them against the session).
    n_frames : int
        Frames the session expects.

    Raises
    ------
    DataError
        The file is not a RIFF AVI, or its ``movi`` list does not hold ``n_frames`` video
        frames (the caller then reads it with the session's own reader).
    """

    def __init__(self, path: str | Path, n_frames: int):
        self.path = Path(path)
        self.offsets: list[tuple[int, int]] = []       # (byte offset, length) of each frame's JPEG
        with open(self.path, "rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
                raise DataError(self.path, "not a RIFF AVI file")
            f.seek(0, 2)
            end = f.tell()
            self._walk(f, 0, end, top=True)
        if len(self.offsets) != int(n_frames):
            raise DataError(self.path, f"the AVI's movi list holds {len(self.offsets)} video frames, "
                                       f"the session has {n_frames}")
        self.n_frames = len(self.offsets)

    def _walk(self, f, start: int, end: int, top: bool = False, movi: bool = False) -> None:
        """Collect the video chunks (``00dc`` / ``00db``) of the RIFF / LIST chunks in bytes start..end."""
        i = start
        while i + 8 <= end:
            f.seek(i)
            h = f.read(12)
            if len(h) < 8:
                return
            cid, size = h[:4], struct.unpack("<I", h[4:8])[0]
            if cid in (b"RIFF", b"LIST") and len(h) == 12:
                kind = h[8:12]
                if top or kind in (b"movi", b"rec ") or cid == b"RIFF":
                    self._walk(f, i + 12, min(end, i + 8 + size), movi=movi or kind == b"movi")
            elif movi and cid[:2] == b"00" and cid[2:] in (b"dc", b"db") and size > 0:
                self.offsets.append((i + 8, size))
            i += 8 + size + (size & 1)     # (the top level: RIFF AVI, then RIFF AVIX in OpenDML files)

    def jpeg(self, t: int) -> bytes:
        """Frame ``t``'s JPEG bytes."""
        if not 0 <= t < self.n_frames:
            raise IndexError(f"frame {t} outside 0..{self.n_frames - 1}")
        off, n = self.offsets[t]
        with open(self.path, "rb") as f:
            f.seek(off)
            return f.read(n)

    def read(self, t: int, reduce: int = 1) -> np.ndarray:
        """Frame ``t`` as RGB (H / reduce, W / reduce, 3) uint8 (``reduce`` 1, 2, 4 or 8).

        Raises
        ------
        DataError
            The frame's JPEG does not decode (a damaged file).
        """
        import cv2

        if reduce not in _REDUCED:
            raise ValueError(f"reduce must be 1, 2, 4 or 8, not {reduce}")
        flag = cv2.IMREAD_COLOR if reduce == 1 else getattr(cv2, _REDUCED[reduce])
        bgr = cv2.imdecode(np.frombuffer(self.jpeg(int(t)), np.uint8), flag)
        if bgr is None:
            raise DataError(self.path, f"frame {t} cannot be decoded (a damaged JPEG in the AVI)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
