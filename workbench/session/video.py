"""Camera footage as one video file per camera (Motion-JPEG, or lossless FFV1, in AVI; OpenCV's FFmpeg backend).

Broadcast footage is compressed video, and a session's RGB frames are by far its largest
data (12 cameras x 150 frames of 1920 x 1080 RGB is 11 GB raw; losslessly compressed
synthetic frames still take 3 GB). Motion-JPEG keeps every frame independently decodable,
so a frame seeks exactly, at about 200 KB a frame at quality 92; FFV1 (:data:`CODECS`) is
written with every frame a key frame, for the same reason. The videos are session
file products named ``video_<camera>``; :class:`VideoFrames` reads them a frame at a time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.errors import DataError

__all__ = ["VideoFrames", "VideoWriters", "video_product", "verify_footage", "QUALITY", "CODECS"]

QUALITY = 92
"""JPEG quality of the frames (0-100)."""

CODECS = {"mjpeg": "MJPG", "ffv1": "FFV1"}
"""Footage codecs a :class:`VideoWriters` writes (name -> FourCC), both intra-only (every
frame decodes alone, so a frame seeks exactly). ``mjpeg``: Motion-JPEG at :data:`QUALITY`,
4:2:0 chroma (FFmpeg's), about 200 KB a 1080p frame; what broadcast footage is like
after a lossy link, and the default. ``ffv1``: FFmpeg's lossless FFV1, about 4 times the
bytes: the rendered pixels exactly, for experiments that must tell the keying's error from
the compression's (README, Keying)."""


def video_product(camera_name: str) -> str:
    """Name of the file product that holds a camera's footage."""
    return f"video_{camera_name}"


def verify_footage(path: str | Path, n_bytes: int, sha256: str, field: str) -> None:
    """Check a video against the size and SHA-256 the session recorded, reading it in blocks.

    A damaged video of the right size can still decode (a garbled Motion-JPEG frame comes
    out as a grey block), so its bytes are checked before a frame is used.

    Parameters
    ----------
    path : path-like
    n_bytes : int
        The recorded size.
    sha256 : str
        The recorded checksum, hex.
    field : str
        The session.json field that holds them (for the message).

    Raises
    ------
    DataError
        The file is missing, of another size or of other content.
    """
    import hashlib

    path = Path(path)
    try:
        size = path.stat().st_size
        if size != n_bytes:
            raise DataError(path, f"footage is {size} bytes, session.json field '{field}' records {n_bytes}: "
                                  "the video is truncated or was replaced")
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except FileNotFoundError:
        raise DataError(path, f"footage (session.json field '{field}') does not exist") from None
    if h.hexdigest() != sha256:
        raise DataError(path, f"footage does not match its checksum (session.json field '{field}.sha256'): "
                              "the video is damaged or was replaced")


class VideoFrames:
    """Random and sequential access to one camera's video, RGB frames (H, W, 3) uint8.

    Parameters
    ----------
    path : path-like
    n_frames : int
        Frames the session expects (checked on open).
    size : tuple of int
        (width, height) the session expects.

    Attributes
    ----------
    n_frames : int
    size : tuple of int
        (width, height).
    fourcc : str
        The video's codec as its FourCC, as the container names it ("MJPG", "FFV1", ...).
    """

    def __init__(self, path: str | Path, n_frames: int | None = None, size: tuple | None = None):
        import cv2

        self.path = Path(path)
        self._cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
        if not self._cap.isOpened():
            raise DataError(self.path, "cannot open the video (missing or not a video file)")
        n = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if n_frames is not None and n != n_frames:
            raise DataError(self.path, f"video has {n} frames, the session has {n_frames}")
        if size is not None and (w, h) != tuple(size):
            raise DataError(self.path, f"video frames are {w}x{h}, the camera's image size is {size[0]}x{size[1]}")
        v = int(self._cap.get(cv2.CAP_PROP_FOURCC))
        self.n_frames, self.size = n, (w, h)
        self.fourcc = "".join(chr((v >> 8 * k) & 0xFF) for k in range(4))   # "MJPG", "FFV1", ...
        self._next = 0

    def read(self, t: int) -> np.ndarray:
        """Frame ``t`` as RGB (H, W, 3) uint8 (seeks only when not reading in order)."""
        import cv2

        if not 0 <= t < self.n_frames:
            raise IndexError(f"frame {t} outside 0..{self.n_frames - 1}")
        if t != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, t)
        ok, bgr = self._cap.read()
        if not ok:
            raise DataError(self.path, f"frame {t} cannot be decoded (truncated or damaged video)")
        self._next = t + 1
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        self._cap.release()


class VideoWriters:
    """One video writer per camera (Motion-JPEG, or a codec of :data:`CODECS`), fed a frame
    (all cameras) at a time, in order.

    Parameters
    ----------
    folder : path-like
        Where the videos are written (a temporary folder; the session then takes them in).
    names : list of str
        Camera names.
    size : tuple of int
        (width, height).
    rate_hz : float
    quality : int
        JPEG quality (``mjpeg``).
    codec : str
        A key of :data:`CODECS`.
    """

    def __init__(self, folder: str | Path, names: list[str], size: tuple, rate_hz: float, quality: int = QUALITY,
                 codec: str = "mjpeg"):
        import cv2

        if codec not in CODECS:
            raise ValueError(f"codec must be one of {sorted(CODECS)}, not {codec!r}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.paths = [self.folder / f"{n}.avi" for n in names]
        self._w = []
        for p in self.paths:
            # FFV1 in FFmpeg is not intra-only by default (a key frame every 12 frames, so a seek
            # decodes up to 11 more): a group of pictures of 1 makes every frame a key frame
            extra = [cv2.VIDEOWRITER_PROP_GOP_SIZE, 1] if codec == "ffv1" else []
            w = cv2.VideoWriter(str(p), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*CODECS[codec]), float(rate_hz),
                                tuple(int(v) for v in size), extra)
            if not w.isOpened():
                raise RuntimeError(f"OpenCV cannot write {codec} video to {p} (no FFmpeg backend?)")
            if codec == "mjpeg":
                w.set(cv2.VIDEOWRITER_PROP_QUALITY, quality)
            self._w.append(w)
        self.frames = 0

    def write(self, images: np.ndarray) -> None:
        """Append one frame of every camera: RGB (C, H, W, 3) uint8."""
        import cv2

        for w, img in zip(self._w, images):
            w.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> list[Path]:
        for w in self._w:
            w.release()
        return self.paths
