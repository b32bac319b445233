"""The OpenCV pinhole camera with lens distortion, and cameras that move per frame.

Model (DESIGN.md section 3): ``x_cam = R X + t``; normalised ``(x, y) = x_cam[:2] / z``;
OpenCV's radial-tangential distortion with coefficients ``(k1, k2, p1, p2, k3)``::

    r2 = x^2 + y^2
    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y

and ``pixel = K (x_d, y_d, 1)``. :meth:`Camera.project` equals ``cv2.projectPoints``
(tested) but is vectorised over any number of points and also returns depth, so points
behind the camera can be masked.

Examples
--------
>>> cam = Camera.look_at(position=[0, -50, 20], target=[0, 0, 0], focal_px=2000, size=(1920, 1080))
>>> uv, z = cam.project(np.array([[0.0, 0.0, 0.0]]))
>>> np.round(uv, 1).tolist()
[[960.0, 540.0]]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.errors import DataError

__all__ = ["Camera", "CameraSequence", "look_at_rotation", "distort_normalised"]


def look_at_rotation(position, target, up=(0.0, 0.0, 1.0), roll: float = 0.0) -> np.ndarray:
    """World-to-camera rotation R for a camera at ``position`` looking at ``target``.

    OpenCV axes: +Z along the view, +X to the image right, +Y down the image.

    Parameters
    ----------
    position, target : array-like, shape (3,)
        World metres.
    up : array-like, shape (3,)
        World direction that appears up in the image.
    roll : float
        Rotation about the view axis, radians.

    Returns
    -------
    ndarray, shape (3, 3)
        Rows are the camera's X, Y, Z axes in world coordinates.
    """
    p = np.asarray(position, dtype=float)
    z = np.asarray(target, dtype=float) - p
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("view direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if roll:
        c, s = np.cos(roll), np.sin(roll)
        R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    return R


def distort_normalised(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's (k1, k2, p1, p2, k3) distortion to normalised coordinates (N, 2)."""
    k1, k2, p1, p2, k3 = (list(map(float, dist)) + [0.0] * 5)[:5]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


@dataclass
class Camera:
    """One calibrated camera at one instant.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Intrinsics, pixels.
    dist : ndarray, shape (5,)
        OpenCV distortion (k1, k2, p1, p2, k3).
    R : ndarray, shape (3, 3)
        World-to-camera rotation.
    t : ndarray, shape (3,)
        World-to-camera translation, metres.
    size : tuple of int
        Image (width, height), pixels.
    name : str
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple
    name: str = "camera"

    @classmethod
    def look_at(cls, position, target, focal_px: float, size=(1920, 1080), dist=None, roll: float = 0.0,
                name: str = "camera") -> Camera:
        """A camera at ``position`` aimed at ``target`` with square pixels, centred principal point."""
        w, h = size
        K = np.array([[focal_px, 0.0, (w - 1) / 2], [0.0, focal_px, (h - 1) / 2], [0.0, 0.0, 1.0]])
        R = look_at_rotation(position, target, roll=roll)
        t = -R @ np.asarray(position, dtype=float)
        return cls(K, np.zeros(5) if dist is None else np.asarray(dist, float), R, t, (int(w), int(h)), name)

    @property
    def centre(self) -> np.ndarray:
        """Optical centre in world coordinates, metres."""
        return -self.R.T @ self.t

    @property
    def width(self) -> int:
        return int(self.size[0])

    @property
    def height(self) -> int:
        return int(self.size[1])

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points (N, 3) to camera coordinates (N, 3)."""
        X = np.asarray(X)
        if X.dtype != np.float32:
            X = X.astype(np.float64, copy=False)
        # written out: a (N, 3) @ (3, 3) matmul goes through BLAS with k = 3 and is
        # several times slower than three fused multiply-adds per row here; Python float
        # coefficients keep float32 input float32 (the carving's hot path)
        R, t = self.R.tolist(), self.t.tolist()
        x, y, z = X[:, 0], X[:, 1], X[:, 2]
        out = np.empty_like(X)
        for i in range(3):
            out[:, i] = R[i][0] * x + R[i][1] * y + R[i][2] * z + t[i]
        return out

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of world points.

        Parameters
        ----------
        X : ndarray, shape (N, 3)
            World metres; float32 input is projected in float32 (faster), anything else
            in float64.

        Returns
        -------
        uv : ndarray, shape (N, 2)
            Pixels (x right, y down; the centre of the top-left pixel is (0, 0)).
            Meaningless where ``depth <= 0``.
        depth : ndarray, shape (N,)
            Camera z, metres.
        """
        Xc = self.to_camera(X)
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(np.abs(z) > 1e-12, z, 1e-12)
        xy = Xc[:, :2]
        xy *= inv[:, None]
        if np.any(self.dist):
            xy = distort_normalised(xy, self.dist)
        K = self.K.tolist()
        uv = np.empty_like(xy)
        uv[:, 0] = K[0][0] * xy[:, 0] + K[0][1] * xy[:, 1] + K[0][2]
        uv[:, 1] = K[1][1] * xy[:, 1] + K[1][2]
        return uv, z

    def in_image(self, uv: np.ndarray, depth: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether projections fall inside the image (and in front of the camera); bool (N,)."""
        w, h = self.size
        return ((depth > 0) & (uv[:, 0] >= -0.5 - margin) & (uv[:, 0] < w - 0.5 + margin)
                & (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] < h - 0.5 + margin))

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Normalised, undistorted image coordinates (N, 2) of pixels (N, 2) (cv2.undistortPoints)."""
        import cv2

        pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist):
            xy = (pts.reshape(-1, 2) - self.K[:2, 2]) @ np.linalg.inv(self.K[:2, :2]).T
            return xy
        return cv2.undistortPoints(pts, self.K, self.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)).reshape(-1, 2)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit world directions (N, 3) of the viewing rays through pixels (N, 2)."""
        xy = self.undistort_pixels(uv)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ self.R  # R^T d_cam
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def ground_points(self, uv: np.ndarray, z: float = 0.0) -> np.ndarray:
        """Where the rays through pixels meet the plane ``Z = z``; NaN where they miss (N, 3)."""
        d = self.rays(uv)
        c = self.centre
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z - c[2]) / d[:, 2]
        out = c + s[:, None] * d
        out[~(s > 0)] = np.nan
        return out

    def validate(self, where: str = "camera") -> None:
        """Raise :class:`DataError` naming the field if a parameter is not finite or not sane."""
        for fname, v, shape in (("K", self.K, (3, 3)), ("dist", self.dist, (5,)), ("R", self.R, (3, 3)),
                                ("t", self.t, (3,))):
            v = np.asarray(v)
            if v.shape != shape:
                raise DataError(where, f"field '{fname}' has shape {v.shape}, expected {shape}")
            if not np.all(np.isfinite(v)):
                raise DataError(where, f"field '{fname}' holds a NaN or infinite value")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise DataError(where, "field 'R' is not a rotation matrix")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise DataError(where, "field 'K' has a non-positive focal length")
        if len(self.size) != 2 or min(self.size) <= 0:
            raise DataError(where, f"field 'size' must be (width, height) > 0, got {self.size}")


@dataclass
class CameraSequence:
    """A camera over a sequence: its parameters per frame (pan, tilt and zoom allowed).

    Attributes
    ----------
    name : str
    kind : str
        'static' or 'operator' (pans, tilts, zooms).
    K : ndarray, shape (T, 3, 3)
    dist : ndarray, shape (T, 5)
    R : ndarray, shape (T, 3, 3)
    t : ndarray, shape (T, 3)
    size : tuple of int
        (width, height), pixels; fixed over the sequence.
    """

    name: str
    kind: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.K)

    def at(self, frame: int) -> Camera:
        """The camera at one frame."""
        return Camera(self.K[frame], self.dist[frame], self.R[frame], self.t[frame], tuple(self.size), self.name)

    @classmethod
    def from_cameras(cls, cams: list[Camera], kind: str = "static", name: str | None = None) -> CameraSequence:
        return cls(name or cams[0].name, kind, np.stack([c.K for c in cams]), np.stack([c.dist for c in cams]),
                   np.stack([c.R for c in cams]), np.stack([c.t for c in cams]), tuple(cams[0].size))

    def moving_fields(self, atol: float = 0.0) -> list[str]:
        """The parameters (of ``K``, ``dist``, ``R``, ``t``) that change over the frames by more
        than ``atol``; empty for a camera that holds still."""
        return [k for k in ("K", "dist", "R", "t")
                if not np.allclose(getattr(self, k), getattr(self, k)[:1], atol=atol, rtol=0)]

    @property
    def centres(self) -> np.ndarray:
        """Optical centres per frame, shape (T, 3)."""
        return -np.einsum("tji,tj->ti", self.R, self.t)

    def validate(self, where: str = "camera") -> None:
        """Raise :class:`DataError` naming the camera, frame and field at fault."""
        T = len(self.K)
        for fname, shape in (("K", (T, 3, 3)), ("dist", (T, 5)), ("R", (T, 3, 3)), ("t", (T, 3))):
            v = np.asarray(getattr(self, fname))
            if v.shape != shape:
                raise DataError(where, f"camera {self.name!r}: field '{fname}' has shape {v.shape}, expected {shape}")
            bad = ~np.isfinite(v.reshape(T, -1)).all(axis=1)
            if bad.any():
                raise DataError(where, f"camera {self.name!r}: field '{fname}' holds a NaN or infinite value "
                                       f"at frame {int(np.argmax(bad))}")
        eye = np.einsum("tij,tkj->tik", self.R, self.R) - np.eye(3)
        bad = (np.abs(eye).reshape(T, -1).max(axis=1) > 1e-6) | (np.linalg.det(self.R) < 0)
        if bad.any():
            raise DataError(where, f"camera {self.name!r}: field 'R' is not a rotation matrix at frame "
                                   f"{int(np.argmax(bad))}")
        bad = (self.K[:, 0, 0] <= 0) | (self.K[:, 1, 1] <= 0)
        if bad.any():
            raise DataError(where, f"camera {self.name!r}: field 'K' has a non-positive focal length at frame "
                                   f"{int(np.argmax(bad))}")
        if len(self.size) != 2 or min(self.size) <= 0:
            raise DataError(where, f"camera {self.name!r}: field 'size' must be (width, height) > 0, got {self.size}")
