"""The analyst's camera exclusions kept in the session (the dashboard's), beside ``--exclude``.

``workbench reconstruct --exclude cam03:10:40`` and ``[reconstruct] exclude`` in a parameter
file leave a camera out of a range of frames for one run. The dashboard's *Cameras* tab
keeps them in the session instead, as the JSON product ``camera_exclusions``
(``{"exclude": ["cam03:10:40", ...]}``, the same ``CAMERA[:START[:STOP]]`` specs,
:func:`~workbench.reconstruct.cvh.parse_exclusion`): every later ``reconstruct`` (the command,
``workbench run``, the pipeline) adds them to its parameters' ``exclude``, and the product is
an input of the reconstruct stage, so a change makes the stage due.
"""

from __future__ import annotations

from workbench.reconstruct.cvh import parse_exclusion

__all__ = ["EXCLUSIONS", "session_exclusions", "set_session_exclusions"]

EXCLUSIONS = "camera_exclusions"
"""Name of the session product that holds the analyst's kept exclusions."""


def _checked(session, specs) -> tuple[str, ...]:
    out = []
    for spec in specs:
        if not isinstance(spec, str):
            from workbench.errors import DataError

            raise DataError(EXCLUSIONS, f"an exclusion is a text CAMERA[:START[:STOP]], got {spec!r}")
        parse_exclusion(spec, list(session.camera_names), session.n_frames, where=EXCLUSIONS)
        if spec not in out:
            out.append(spec)
    return tuple(out)


def session_exclusions(session) -> tuple[str, ...]:
    """The exclusions kept in ``session`` (none when it has no ``camera_exclusions``).

    Raises
    ------
    DataError
        Naming ``camera_exclusions`` when the document is not ``{"exclude": [spec, ...]}``
        or a spec names no camera of the session or a frame past its end.
    """
    if not session.has(EXCLUSIONS):
        return ()
    doc = session.json(EXCLUSIONS)
    if not isinstance(doc, dict) or not isinstance(doc.get("exclude"), list):
        from workbench.errors import DataError

        raise DataError(EXCLUSIONS, f"must be {{'exclude': [CAMERA[:START[:STOP]], ...]}}, got {doc!r}")
    return _checked(session, doc["exclude"])


def set_session_exclusions(session, specs) -> tuple[str, ...]:
    """Check ``specs`` against ``session`` and save them as its ``camera_exclusions`` (at once).

    Parameters
    ----------
    session : Session
    specs : iterable of str
        ``CAMERA[:START[:STOP]]`` each; duplicates are kept once, in order.

    Returns
    -------
    tuple of str
        What was saved.

    Raises
    ------
    DataError
        Naming ``camera_exclusions`` and the bad spec; nothing is saved then.
    """
    kept = _checked(session, specs)
    session.put_json(EXCLUSIONS, {"exclude": list(kept)})
    return kept
