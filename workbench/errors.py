"""Errors the workbench raises for bad input: each names the file and the field at fault."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DataError"]


class DataError(ValueError):
    """Bad input data: names the file (or source) and the field or line that is wrong.

    Parameters
    ----------
    source : str or path-like
        The file (or object) the bad data came from.
    problem : str
        What is wrong, naming the field, line or element.

    Examples
    --------
    >>> str(DataError("walk.txt", "frame 3: expected 44 numbers, got 12"))
    'walk.txt: frame 3: expected 44 numbers, got 12'
    """

    def __init__(self, source: str | Path, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")
