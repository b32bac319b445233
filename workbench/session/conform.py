"""One image size for a rig whose cameras differ: each camera scaled and cropped, its intrinsics with it.

A session's image arrays are ``(T, C, H, W)`` (:mod:`workbench.session.store`), so its
cameras share one image size. Real rigs do not always: Pose2Sim's ``Demo_SinglePerson``
has two cameras 1080 pixels wide and two 1088 wide, and a rig may mix 4K and HD cameras.
:func:`import_recording <workbench.session.recording.import_recording>` brings every
camera to one size (:func:`common_size`, or the one asked for) by a :class:`Conform`:
the image scaled by ``s = max(W' / W, H' / H)`` (so that it covers the target) and then
cropped about its centre. Both are linear maps of the pixel coordinates, so the camera
stays exact: its intrinsic matrix becomes ``A K`` (:meth:`Conform.matrix`) and its
distortion, which acts on normalised coordinates, is unchanged. What the crop cuts off
is lost to the session (:attr:`Conform.kept`); the import says how much.

Pixel coordinates follow OpenCV: pixel centres at integers, so a resize by ``s`` maps
``u`` to ``s (u + 1/2) - 1/2`` (``cv2.resize``'s own rule).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from workbench.capture.camera import CameraSequence

__all__ = ["Conform", "common_size"]


def common_size(sizes) -> tuple[int, int]:
    """The size a rig is brought to: the smallest width and the smallest height.

    Parameters
    ----------
    sizes : sequence of (width, height)
        The cameras' image sizes, pixels.

    Returns
    -------
    tuple of int
        (width, height). No camera is enlarged: each is shrunk (or kept) and cropped.
    """
    sizes = [tuple(int(v) for v in s) for s in sizes]
    return min(s[0] for s in sizes), min(s[1] for s in sizes)


@dataclass(frozen=True)
class Conform:
    """A camera's images brought to ``size``: resized to ``scaled``, then cropped at ``offset``.

    Attributes
    ----------
    source : tuple of int
        (W, H), the camera's own image size, pixels.
    size : tuple of int
        (W', H'), the session's.
    scaled : tuple of int
        The size after the resize (each at least the target's).
    offset : tuple of int
        (x, y) of the crop's first pixel in the resized image: the excess split evenly.
    """

    source: tuple
    size: tuple
    scaled: tuple
    offset: tuple

    @classmethod
    def to(cls, source, size) -> Conform:
        """The conform of an image of ``source`` (W, H) to ``size`` (W', H'): scaled by
        ``max(W' / W, H' / H)`` (each side rounded, at least the target's) and centre-cropped."""
        (W, H), (Wt, Ht) = (int(v) for v in source), (int(v) for v in size)
        if min(W, H, Wt, Ht) <= 0:
            raise ValueError(f"image sizes must be positive, got {W}x{H} -> {Wt}x{Ht}")
        s = max(Wt / W, Ht / H)
        Wn, Hn = max(Wt, round(W * s)), max(Ht, round(H * s))
        return cls((W, H), (Wt, Ht), (Wn, Hn), ((Wn - Wt) // 2, (Hn - Ht) // 2))

    @property
    def identity(self) -> bool:
        """Whether the images are kept as they are."""
        return self.source == self.size

    @property
    def scale(self) -> tuple[float, float]:
        """(sx, sy): the resize's factors (equal up to the rounding of the sides)."""
        return self.scaled[0] / self.source[0], self.scaled[1] / self.source[1]

    @property
    def kept(self) -> float:
        """The fraction of the camera's view the session keeps (the crop's share of the resized image)."""
        return self.size[0] * self.size[1] / (self.scaled[0] * self.scaled[1])

    def matrix(self) -> np.ndarray:
        """The map of pixel coordinates, homogeneous (3, 3): ``u' = sx (u + 1/2) - 1/2 - x0``
        (and so for ``v``), ``(x0, y0)`` the :attr:`offset`."""
        sx, sy = self.scale
        ox, oy = self.offset
        return np.array([[sx, 0.0, 0.5 * sx - 0.5 - ox], [0.0, sy, 0.5 * sy - 0.5 - oy], [0.0, 0.0, 1.0]])

    def camera(self, cam: CameraSequence) -> CameraSequence:
        """``cam`` seeing the conformed images: ``K`` (T, 3, 3) becomes ``A K``, the size the target's."""
        if tuple(cam.size) != self.source:
            raise ValueError(f"camera {cam.name!r} is {cam.size[0]}x{cam.size[1]}, the conform is for "
                             f"{self.source[0]}x{self.source[1]}")
        if self.identity:
            return cam
        return dataclasses.replace(cam, K=self.matrix() @ np.asarray(cam.K, float), size=self.size,
                                   meta={**cam.meta, "conformed_from": list(self.source)})

    def image(self, img: np.ndarray) -> np.ndarray:
        """An image (H, W[, 3]) of the camera conformed: ``cv2.resize`` (``INTER_AREA`` when
        shrinking, ``INTER_LINEAR`` when enlarging) and the crop; its dtype kept."""
        import cv2

        if img.shape[:2] != (self.source[1], self.source[0]):
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, the conform is for "
                             f"{self.source[0]}x{self.source[1]}")
        if self.identity:
            return img
        out = img
        if self.scaled != self.source:
            shrink = self.scaled[0] * self.scaled[1] < self.source[0] * self.source[1]
            out = cv2.resize(img, self.scaled, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        (ox, oy), (W, H) = self.offset, self.size
        return np.ascontiguousarray(out[oy:oy + H, ox:ox + W])

    def matte(self, m: np.ndarray) -> np.ndarray:
        """A matte (H, W) uint8, 0 background to 255 foreground (as
        :func:`~workbench.session.matte_import.read_matte` gives), conformed: resized as a
        coverage and thresholded at one half; uint8 0 / 255 (H', W')."""
        if self.identity:
            return m
        cover = self.image(np.asarray(m, np.float32))
        return np.where(cover >= 127.5, np.uint8(255), np.uint8(0))
