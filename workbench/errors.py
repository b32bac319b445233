"""Errors the workbench raises for bad input: each names the file and the field at fault.

- :class:`DataError`: bad data in a file (or another source): names it and the field.
- :class:`ParameterError`: a parameter out of its range: names the parameter (the CLI
  flag or the dataclass field) and the value; a :class:`DataError`, so every reader of
  errors treats it the same.
- :class:`StaleError`: a product computed from inputs that changed since; names the
  product and the command that brings it up to date.

Every one of them pickles (a worker's error reaches the parent intact) and the command
line turns each into a one-line message and exit status 2.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DataError", "ParameterError", "StaleError", "check_range"]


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
    >>> import pickle
    >>> str(pickle.loads(pickle.dumps(DataError("walk.txt", "frame 3"))))
    'walk.txt: frame 3'
    """

    def __init__(self, source: str | Path, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")

    def __reduce__(self):
        # Exception pickles as cls(*self.args), i.e. with the one formatted message: keep
        # both arguments so a worker's error survives the trip to the parent process.
        return (type(self), (self.source, self.problem))


class ParameterError(DataError):
    """A parameter outside its valid range (the source is where the parameters came from).

    Examples
    --------
    >>> str(ParameterError("ReconstructParams", "field 'cvh.tolerance_px' must be >= 0, got -5"))
    "ReconstructParams: field 'cvh.tolerance_px' must be >= 0, got -5"
    """


class StaleError(DataError):
    """A product older than the inputs it was computed from.

    Examples
    --------
    >>> str(StaleError("s/session.json", "product 'matches' was made from 'tracks' v1, now v2; run `workbench match s`"))
    "s/session.json: product 'matches' was made from 'tracks' v1, now v2; run `workbench match s`"
    """


def check_range(source: str, field: str, value, *, lo=None, hi=None, lo_open: bool = False,
                integer: bool = False, choices=None) -> None:
    """Raise :class:`ParameterError` unless ``value`` lies in its range.

    Parameters
    ----------
    source : str
        Where the parameter came from (a dataclass name or a parameter file).
    field : str
        The parameter's name, as the user wrote it.
    value : object
        The value to check.
    lo, hi : float, optional
        Bounds (``lo`` inclusive unless ``lo_open``; ``hi`` inclusive).
    integer : bool
        Require an integer (a bool is not one).
    choices : iterable, optional
        The allowed values.

    Examples
    --------
    >>> check_range("P", "frames", 10, lo=1, integer=True)
    >>> check_range("P", "frames", 0, lo=1, integer=True)
    Traceback (most recent call last):
    ...
    workbench.errors.ParameterError: P: field 'frames' must be >= 1, got 0
    """
    import math
    import numbers

    if choices is not None:
        choices = tuple(choices)
        if value not in choices:
            raise ParameterError(source, f"field '{field}' must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(source, f"field '{field}' must be a number, got {value!r}")
    if integer and int(value) != value:
        raise ParameterError(source, f"field '{field}' must be an integer, got {value!r}")
    if not math.isfinite(float(value)):
        raise ParameterError(source, f"field '{field}' must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ParameterError(source, f"field '{field}' must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and value > hi:
        raise ParameterError(source, f"field '{field}' must be <= {hi:g}, got {value!r}")
