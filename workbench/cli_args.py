"""Argument types shared by the command-line modules."""

from __future__ import annotations

import argparse

__all__ = ["parse_size"]


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``1920x1080``) as (width, height) pixels, for ``argparse`` ``type=``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"image size must look like 1920x1080, got {text!r}") from None
    if w < 32 or h < 32:
        raise argparse.ArgumentTypeError(f"image size {text!r} is too small")
    return w, h
