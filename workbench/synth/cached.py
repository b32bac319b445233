"""A synthetic session kept by its recipe: made once, reused while the recipe is the same.

The demo (:mod:`workbench.demo`) and the conditions study (:mod:`workbench.evaluate.conditions`)
each keep a synthetic session in a folder of their own and make it again only when its recipe
changed or the folder cannot be read. :func:`derive_cached` makes one by copying the synthesis of
another session made from the same synthesis parameters (the study's 6- and 8-camera conditions
are the base scene carved from fewer cameras), instead of synthesising the same scene again.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from workbench.pipeline import synth_record

__all__ = ["synthesize_cached", "derive_cached", "synth_record"]


def synthesize_cached(path, params, key: str, recipe: dict, *, meta: dict | None = None, progress: bool = False,
                      log=None, label: str = "synth", what: str | None = None):
    """The session at ``path`` if its ``session.meta[key]`` is ``recipe``; else one made afresh.

    A session that cannot be opened (damaged, truncated) or whose synthesis was interrupted
    (its ``meta`` still carries :data:`~workbench.synth.generate.INCOMPLETE`, which the
    generator clears at its end) is made again, and the log says why;
    a finished session without ``meta[key]`` (one an analyst made or imported there) is never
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
    from workbench.synth.generate import synthesize_session

    log = log or (lambda *a, **k: None)
    path = Path(path)
    kept = _kept(path, key, recipe, log, label)
    if kept is not None:
        return kept, None
    log(f"[{label}] {what or f'synthesising {path}'}")
    t0 = time.perf_counter()
    from workbench.synth.generate import INCOMPLETE

    session, _ = synthesize_session(path, params, progress=progress, overwrite=True, finish=False)
    record_synth(session, params)
    session.meta.update(meta or {})
    session.meta[key] = recipe
    session.meta.pop(INCOMPLETE, None)  # finished with the recipe recorded: one save
    session.save()
    return session, round(time.perf_counter() - t0, 2)


def _kept(path: Path, key: str, recipe: dict, log, label: str):
    """The session at ``path`` if it is readable and ``meta[key] == recipe``; None when it is
    missing, unreadable or an interrupted synthesis (both said in the log) or of another recipe;
    DataError when it is a finished session without ``meta[key]`` (never overwritten)."""
    from workbench.session import open_session
    from workbench.synth.generate import INCOMPLETE

    if (path / "session.json").exists():
        try:
            session = open_session(path)
        except Exception as e:  # noqa: BLE001 - a damaged kept session is made again, and said so
            log(f"[{label}] {path} cannot be reused ({e}); synthesising again")
        else:
            if session.meta.get(INCOMPLETE):
                # the generator writes session.json before it renders; the flag is cleared
                # in the save that records the recipe: this synthesis was interrupted
                # (Ctrl-C), whether or not it got as far as meta[key]. A finished one without
                # a 'synth' stage (made by synthesize_session itself) is not this.
                log(f"[{label}] {path} holds an interrupted synthesis (meta '{INCOMPLETE}' still set); "
                    "synthesising again")
                return None
            if key not in session.meta:
                from workbench.errors import DataError

                raise DataError(session.session_file, f"holds a session this command did not make (no field "
                                f"'meta.{key}'); it is not overwritten: give another folder")
            if session.meta[key] == recipe:
                log(f"[{label}] reusing {path}")
                return session
    return None


def derive_cached(path, source, params, key: str, recipe: dict, *, meta: dict | None = None, log=None,
                  label: str = "synth"):
    """The session at ``path`` made from the synthesis of the session at ``source``, when both
    come from the same synthesis parameters; else None (the caller synthesises).

    A kept session at ``path`` with ``meta[key] == recipe`` is reused (as
    :func:`synthesize_cached` does). Otherwise, when ``source`` holds a readable session whose
    recorded ``synth`` stage has exactly the parameters ``params`` would record
    (:func:`synth_record`) and whose synthesised arrays are current, the folder is copied and
    everything but the synthesis is dropped from the copy: the other stages' records and the
    arrays and products that are not the synth stage's outputs, footage (``video_*``) or plates
    (``plate_*``). The scene, its truth, calibrations and mattes are then the bytes a synthesis
    of ``params`` would write (the generator is deterministic in its parameters), at the cost of
    a copy. A source calibrated since (a ``calibrate`` stage or a ``calibration_given``
    product: its cameras are an estimate) is not copied.

    Parameters
    ----------
    path : path-like
        The session folder (replaced when made).
    source : path-like
        A session made by :func:`synthesize_cached` (or ``workbench synth``) from the same
        synthesis parameters.
    params : workbench.synth.generate.SynthParams
    key, recipe, meta, log, label
        As :func:`synthesize_cached`'s.

    Returns
    -------
    tuple of (Session, float or None) or None
        The session and the wall seconds the copy took (None: reused); None when ``source``
        cannot be used.

    Raises
    ------
    FileExistsError
        ``path`` is a folder that is neither empty nor a session (nothing is deleted).
    DataError
        ``path`` holds a finished session without ``meta[key]`` (as :func:`synthesize_cached`).
    """
    import shutil

    from workbench.session import open_session

    log = log or (lambda *a, **k: None)
    path, source = Path(path), Path(source)
    kept = _kept(path, key, recipe, log, label)
    if kept is not None:
        return kept, None
    if path.resolve() == source.resolve() or not (source / "session.json").exists():
        return None
    try:
        src = open_session(source)
    except Exception:  # noqa: BLE001 - an unreadable source is not used; the caller synthesises
        return None
    rec = src.stages.get("synth")
    if rec is None or rec.get("params") != synth_record(params) or not src.stage_current("synth", rec["params"]):
        return None
    if "calibrate" in src.stages or src.has("calibration_given"):
        # the source's cameras are an estimate now (workbench calibrate), not the synthesised
        # given calibration the copy would pass off as its own
        log(f"[{label}] {source} was calibrated since its synthesis; synthesising {path} instead of copying it")
        return None
    from workbench.session.store import check_new_session

    check_new_session(path, overwrite=True)  # an analyst's folder that is not a session is refused, not emptied
    log(f"[{label}] the synthesis of {source} (same synthesis parameters), copied")
    t0 = time.perf_counter()
    tmp = path.with_name(f".{path.name}.derive-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(source, tmp, symlinks=True, ignore=shutil.ignore_patterns(".session.lock", ".*.tmp*"))
        session = open_session(tmp)
        keep = set(rec.get("outputs", {}))
        for name in list(session.array_names) + list(session.product_names):
            if name not in keep and not name.startswith(("video_", "plate_")):
                session.delete(name)
        session.stages = {"synth": session.stages["synth"]}
        session.name = path.name
        session.meta.update(meta or {})
        session.meta[key] = recipe
        session.save()
        shutil.rmtree(path, ignore_errors=True)
        tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return open_session(path), round(time.perf_counter() - t0, 2)
