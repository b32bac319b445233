"""Cache keys: a short sha256 of a canonical JSON of the parameters.

One function for every on-disk cache keyed by parameters (the shape library,
:meth:`~workbench.library.build.LibraryParams.key`; the section 4.3 measures,
:func:`workbench.report.measures`). Unlike :func:`hash`, which is salted per process for
``str``, the key is the same in every process and on every machine, so a cache entry made
by one run is found by the next.
"""

from __future__ import annotations

import hashlib
import json

__all__ = ["params_key"]


def params_key(doc, length: int = 16) -> str:
    """A hex key of ``doc``: the sha256 of its JSON with sorted keys.

    Parameters
    ----------
    doc : JSON-serialisable
        Dicts, lists, strings, numbers (e.g. :func:`dataclasses.asdict` of the parameters);
        any other value is written as its ``str`` (a :class:`~pathlib.Path`).
    length : int
        Hex digits kept (16 = 64 bits).

    Returns
    -------
    str
        ``length`` lowercase hex digits.

    Examples
    --------
    >>> params_key({"b": 1, "a": [2, 3]}) == params_key({"a": [2, 3], "b": 1})
    True
    """
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]
