"""A synthetic session kept by its recipe: made once, reused while the recipe is the same.

The demo (:mod:`workbench.demo`) and the conditions study (:mod:`workbench.evaluate.conditions`)
each keep a synthetic session in a folder of their own and make it again only when its recipe
changed or the folder cannot be read.
"""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["synthesize_cached"]


def synthesize_cached(path, params, key: str, recipe: dict, *, meta: dict | None = None, progress: bool = False,
                      log=None, label: str = "synth", what: str | None = None):
    """The session at ``path`` if its ``session.meta[key]`` is ``recipe``; else one made afresh.

    A session that cannot be opened (damaged, truncated) is made again, and the log says why;
    a readable session without ``meta[key]`` (one an analyst made or imported there) is never
    overwritten: :class:`~workbench.errors.DataError`.
    A session made here has its ``synth`` stage recorded
    (:func:`workbench.pipeline.record_synth`), and ``recipe`` under ``meta[key]``.

    Parameters
    ----------
    path : path-like
        The session folder (overwritten when the session is made again).
    params : workbench.synth.generate.SynthParams
    key : str
        The ``session.meta`` key the recipe is kept under.
    recipe : dict
        JSON-like document of what the session is made from; compared with ``==``.
    meta : dict, optional
        More ``session.meta`` entries for a new session.
    progress : bool
        The generator's progress bar.
    log : callable, optional
        Takes one line of text; prefixed ``[label]``.
    label : str
    what : str, optional
        Said when the session is made (default: "synthesising PATH").

    Returns
    -------
    session : workbench.session.model.Session
    seconds : float or None
        Wall seconds the generator took; None when the session was reused.
    """
    from workbench.pipeline import record_synth
    from workbench.session import open_session
    from workbench.synth.generate import synthesize_session

    log = log or (lambda *a, **k: None)
    path = Path(path)
    if (path / "session.json").exists():
        try:
            session = open_session(path)
        except Exception as e:  # noqa: BLE001 - a damaged kept session is made again, and said so
            log(f"[{label}] {path} cannot be reused ({e}); synthesising again")
        else:
            if key not in session.meta:
                from workbench.errors import DataError

                raise DataError(session.session_file, f"holds a session this command did not make (no field "
                                f"'meta.{key}'); it is not overwritten: give another folder")
            if session.meta[key] == recipe:
                log(f"[{label}] reusing {path}")
                return session, None
    log(f"[{label}] {what or f'synthesising {path}'}")
    t0 = time.perf_counter()
    session, _ = synthesize_session(path, params, progress=progress, overwrite=True)
    record_synth(session, params)
    session.meta.update(meta or {})
    session.meta[key] = recipe
    session.save()
    return session, round(time.perf_counter() - t0, 2)
