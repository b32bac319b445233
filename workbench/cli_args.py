"""Argument types shared by the command-line modules."""

from __future__ import annotations

import argparse
import math

__all__ = ["parse_size", "positive_int", "nonnegative_int", "positive_float", "nonnegative_float", "fraction",
           "port", "frame_range", "executor_spec", "output_folder", "output_png", "int_in"]


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``1920x1080``) as (width, height) pixels, for ``argparse`` ``type=``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"image size must look like 1920x1080, got {text!r}") from None
    if w < 32 or h < 32:
        raise argparse.ArgumentTypeError(f"image size {text!r} is too small")
    return w, h


def _number(text: str, kind, what: str):
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1 (frames, players, workers, every-N), for ``argparse`` ``type=``.

    Examples
    --------
    >>> positive_int("3")
    3
    >>> positive_int("0")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: must be an integer >= 1, got '0'
    """
    v = _number(text, int, "an integer >= 1")
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (a seed, a count that may be zero)."""
    v = _number(text, int, "an integer >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0 (a rate in Hz, a voxel edge in metres)."""
    v = _number(text, float, "a number > 0")
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (a tolerance in pixels)."""
    v = _number(text, float, "a number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def fraction(text: str) -> float:
    """A number in [0, 1]."""
    v = _number(text, float, "a number in [0, 1]")
    if not 0 <= v <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return v


def port(text: str) -> int:
    """A TCP port, 1-65535 (0: any free port)."""
    v = _number(text, int, "a port number 0-65535")
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number 0-65535, got {text!r}")
    return v


def frame_range(text: str) -> tuple[int, int]:
    """``START:STOP`` frames, 0 <= START < STOP (STOP exclusive).

    Examples
    --------
    >>> frame_range("0:60")
    (0, 60)
    >>> frame_range("8:2")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: frames must be START:STOP with 0 <= START < STOP, got '8:2'
    """
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must look like 0:60 (start:stop), got {text!r}") from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"frames must be START:STOP with 0 <= START < STOP, got {text!r}")
    return a, b


def executor_spec(text: str) -> str:
    """``local``, ``serial``, ``dask`` or ``dask:ADDRESS``."""
    t = text.strip()
    if t in ("local", "serial", "dask") or (t.startswith("dask:") and len(t) > 5):
        return t
    raise argparse.ArgumentTypeError(f"must be local, serial, dask or dask:ADDRESS, got {text!r}")


def output_folder(text: str) -> str:
    """A folder to write into: absent (it is made) or a folder, never an existing file."""
    from pathlib import Path

    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
    return text


def output_png(text: str) -> str:
    """A PNG file to write: not a folder (whether it may replace a file is ``--overwrite``'s)."""
    from pathlib import Path

    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give the PNG's file name, e.g. {str(p / 'view.png')!r}")
    if p.suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"{text!r} must end in .png")
    return text


def int_in(lo: int, hi: int):
    """An ``argparse`` type: an integer in [lo, hi].

    Examples
    --------
    >>> int_in(2, 64)("12")
    12
    """

    def parse(text: str) -> int:
        v = _number(text, int, f"an integer {lo}-{hi}")
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer {lo}-{hi}, got {text!r}")
        return v

    parse.__name__ = f"int_{lo}_{hi}"
    return parse
