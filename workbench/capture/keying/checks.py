"""Input checks of the keying stage: frames and masks, with errors naming the source.

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import numpy as np

from workbench.errors import DataError

__all__ = ["check_frame"]


def check_frame(frame, source: str = "frame", size: tuple | None = None) -> np.ndarray:
    """Check that ``frame`` is a usable RGB image and return it as a contiguous array.

    Parameters
    ----------
    frame : array-like, shape (H, W, 3), uint8
    source : str
        Named in the error (e.g. ``"cam02 frame 17"``).
    size : tuple of int, optional
        Expected (width, height), pixels.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3), C-contiguous

    Raises
    ------
    DataError
        Wrong type, dtype or shape, wrong size, or an all-black frame (no signal).
    """
    if not isinstance(frame, np.ndarray):
        raise DataError(source, f"expected an RGB image as a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise DataError(source, f"expected dtype uint8 (0..255 RGB), got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise DataError(source, f"expected shape (H, W, 3) RGB, got {frame.shape}")
    if size is not None and (frame.shape[1], frame.shape[0]) != tuple(int(s) for s in size):
        raise DataError(source, f"frame is {frame.shape[1]}x{frame.shape[0]}, expected {size[0]}x{size[1]}")
    if frame.shape[0] < 8 or frame.shape[1] < 8:
        raise DataError(source, f"frame {frame.shape[1]}x{frame.shape[0]} is too small to key")
    if not frame.any():
        raise DataError(source, "frame is all black (no signal)")
    return np.ascontiguousarray(frame)


def _check_mask(mask, shape, source: str, what: str) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise DataError(source, f"{what} has shape {mask.shape}, expected {tuple(shape)}")
    return mask.astype(bool, copy=False)
