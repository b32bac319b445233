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

__all__ = ["DataError", "ParameterError", "StaleError", "check_range", "check_pair", "finite_number"]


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
    """A parameter outside its valid range.

    Parameters
    ----------
    source : str or path-like
        Where the parameters came from: a dataclass name, a parameter file.
    field : str
        The parameter (dotted for nested tables: ``reconstruct.cvh.tolerance_px``).
    detail : str
        What is wrong with its value.

    Examples
    --------
    >>> e = ParameterError("CVHParams", "tolerance_px", "must be >= 0, got -5")
    >>> str(e)
    "CVHParams: field 'tolerance_px' must be >= 0, got -5"
    >>> str(e.within("run.toml", "reconstruct.cvh."))
    "run.toml: field 'reconstruct.cvh.tolerance_px' must be >= 0, got -5"
    """

    def __init__(self, source: str | Path, field: str, detail: str):
        self.field = field
        self.detail = detail
        super().__init__(source, f"field '{field}' {detail}")

    def __reduce__(self):
        return (type(self), (self.source, self.field, self.detail))

    def within(self, source: str | Path, prefix: str = "") -> ParameterError:
        """The same error seen from an enclosing source (a file, a table ``prefix``)."""
        return ParameterError(source, prefix + self.field, self.detail)


class StaleError(DataError):
    """A product older than the inputs it was computed from.

    Examples
    --------
    >>> str(StaleError("s/session.json", "product 'matches' was made from 'tracks' v1, now v2; run `workbench match s`"))
    "s/session.json: product 'matches' was made from 'tracks' v1, now v2; run `workbench match s`"
    """


def finite_number(text: str, source, what: str) -> float:
    """A number written as text in a file, finite, or a :class:`DataError` naming ``what``.

    Examples
    --------
    >>> finite_number("2.5", "walk.bvh", "line 3: channel")
    2.5
    >>> finite_number("nan", "walk.bvh", "line 3: channel")
    Traceback (most recent call last):
    ...
    workbench.errors.DataError: walk.bvh: line 3: channel is 'nan', not a finite number
    """
    import math

    try:
        v = float(text)
    except (TypeError, ValueError):
        raise DataError(source, f"{what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DataError(source, f"{what} is {text!r}, not a finite number")
    return v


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
            raise ParameterError(source, field, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(source, field, f"must be a number, got {value!r}")
    if integer and int(value) != value:
        raise ParameterError(source, field, f"must be an integer, got {value!r}")
    if not math.isfinite(float(value)):
        raise ParameterError(source, field, f"must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ParameterError(source, field, f"must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and value > hi:
        raise ParameterError(source, field, f"must be <= {hi:g}, got {value!r}")


def check_pair(source: str, field: str, value, *, lo=None, hi=None, lo_open: bool = False,
               integer: bool = False) -> None:
    """Raise :class:`ParameterError` unless ``value`` is a (low, high) pair in range, low <= high.

    Examples
    --------
    >>> check_pair("P", "segment_s", (1.5, 4.0), lo=0, lo_open=True)
    >>> check_pair("P", "segment_s", (4.0, 1.5))
    Traceback (most recent call last):
    ...
    workbench.errors.ParameterError: P: field 'segment_s' must be (low, high) with low <= high, got (4.0, 1.5)
    """
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ParameterError(source, field, f"must be a (low, high) pair, got {value!r}") from None
    for v in (a, b):
        check_range(source, field, v, lo=lo, hi=hi, lo_open=lo_open, integer=integer)
    if a > b:
        raise ParameterError(source, field, f"must be (low, high) with low <= high, got {tuple(value)!r}")
