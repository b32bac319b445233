"""A fisheye camera brought to the pinhole model: its images undistorted, its intrinsics replaced.

The workbench's camera model is the pinhole with OpenCV's five-term (k1, k2, p1, p2, k3)
distortion (:class:`~workbench.capture.camera.Camera`). A fisheye lens (OpenCV's
``cv2.fisheye`` model, Kannala-Brandt: ``r_d = theta (1 + k1 theta^2 + k2 theta^4 + k3
theta^6 + k4 theta^8)``, as anipose and FreeMoCap write it with ``fisheye = true``) is not
one of those: the five-term model fitted to a GoPro-like lens of 75 degrees is off by
1.4-2.8 px inside the image (measured on a real anipose calibration, session 17), more than
the hull's tolerance allows. So the import undistorts such a camera's images instead:
every frame, plate and matte is remapped (``cv2.fisheye.initUndistortRectifyMap``) to a
pinhole camera with the same centre, rotation and image size, whose intrinsic matrix is
``cv2.fisheye.estimateNewCameraMatrixForUndistortRectify`` with ``balance`` 0 (every pixel
of the result seen by the lens, none black; the corners of the fisheye view are cut off)
and no distortion. The session then holds a pinhole camera and its images, exactly.

Examples
--------
>>> import numpy as np
>>> K = np.array([[400.0, 0, 319.5], [0, 400.0, 179.5], [0, 0, 1]])
>>> u = Undistort.of(K, [-0.05, 0.0, 0.0, 0.0], (640, 360))
>>> u.image(np.zeros((360, 640, 3), np.uint8)).shape, bool(u.K[0, 0] < 400.0)
((360, 640, 3), True)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Undistort"]


@dataclass(frozen=True)
class Undistort:
    """The remap of a fisheye camera's images to a pinhole camera's.

    Attributes
    ----------
    K_fisheye : ndarray, shape (3, 3)
        The fisheye calibration's intrinsic matrix, pixels.
    D : ndarray, shape (4,)
        Its ``cv2.fisheye`` coefficients k1 .. k4.
    K : ndarray, shape (3, 3)
        The pinhole camera's, pixels (no distortion).
    size : tuple of int
        (W, H) of both images, pixels.
    """

    K_fisheye: np.ndarray
    D: np.ndarray
    K: np.ndarray
    size: tuple

    @classmethod
    def of(cls, K, D, size, balance: float = 0.0) -> Undistort:
        """The undistortion of a fisheye camera (``K`` (3, 3), ``D`` (4,), ``size`` (W, H)) to the
        pinhole camera of ``cv2.fisheye.estimateNewCameraMatrixForUndistortRectify``."""
        import cv2

        K = np.asarray(K, float)
        D = np.asarray(D, float).reshape(4)
        size = (int(size[0]), int(size[1]))
        P = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D.reshape(4, 1), size, np.eye(3),
                                                                    balance=float(balance))
        return cls(K, D, np.asarray(P, float), size)

    @cached_property
    def _maps(self):
        import cv2

        return cv2.fisheye.initUndistortRectifyMap(self.K_fisheye, self.D.reshape(4, 1), np.eye(3), self.K,
                                                   self.size, cv2.CV_32FC1)

    def image(self, img: np.ndarray) -> np.ndarray:
        """A fisheye image (H, W[, 3]) as the pinhole camera sees it (bilinear); its dtype kept."""
        import cv2

        if img.shape[:2] != (self.size[1], self.size[0]):
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, the camera {self.size[0]}x{self.size[1]}")
        mx, my = self._maps
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def matte(self, m: np.ndarray) -> np.ndarray:
        """A matte (H, W) uint8 (0 background, 255 foreground) remapped as a coverage and
        thresholded at one half; uint8 0 / 255."""
        cover = self.image(np.asarray(m, np.float32))
        return np.where(cover >= 127.5, np.uint8(255), np.uint8(0))

    def project(self, X) -> np.ndarray:
        """Pixels (N, 2) in the fisheye image of points (N, 3) in the camera frame (for checks)."""
        import cv2

        X = np.asarray(X, float).reshape(-1, 1, 3)
        return cv2.fisheye.projectPoints(X, np.zeros(3), np.zeros(3), self.K_fisheye, self.D.reshape(4, 1))[0] \
            .reshape(-1, 2)

    def as_dict(self) -> dict:
        """JSON-able record (the session's ``meta``)."""
        return {"K_fisheye": self.K_fisheye.tolist(), "D": self.D.tolist(), "K": self.K.tolist(),
                "size": list(self.size)}
