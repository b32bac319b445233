"""Which mattes a reconstruction carves: the matte sources and the session arrays they name.

A session may hold several sets of mattes: ``mattes_keyed`` (keyed from footage),
``mattes`` (imported with a recording, or, on a synthetic session, the truth's silhouettes
degraded by the noise model) and ``mattes_true`` (synthetic sessions). A reconstruction
names its source (:attr:`~workbench.reconstruct.run.ReconstructParams.mattes`);
:func:`matte_source` resolves ``auto`` and checks the session has it. Keyed mattes come
with ``mattes_keyed_wide``, the keyed matte plus the pixels next to it the key was unsure
of: the conservative hull carves that one (:func:`carved_array`), so an unsure limb is
kept rather than carved away.
"""

from __future__ import annotations

from workbench.errors import DataError

__all__ = ["MATTE_SOURCES", "KEYED_WIDE", "matte_source", "carved_array"]

#: matte source -> the session array it carves. ``given`` and ``degraded`` are both the
#: ``mattes`` array: mattes imported with a recording, or (synthetic sessions) the truth's
#: silhouettes degraded by the noise model, an experiment.
MATTE_SOURCES = {"keyed": "mattes_keyed", "given": "mattes", "degraded": "mattes", "true": "mattes_true"}

#: The keyed mattes with their unsure band (``workbench.capture.keying_stage`` writes both).
KEYED_WIDE = "mattes_keyed_wide"


def carved_array(session, source: str, unsure_band: bool = True) -> str:
    """The session array a reconstruction from ``source`` carves.

    Parameters
    ----------
    session : Session
    source : str
        A resolved source (:func:`matte_source`).
    unsure_band : bool
        ``keyed``: carve ``mattes_keyed_wide`` (matte plus unsure band) when the session has
        it; otherwise, and for the other sources, :data:`MATTE_SOURCES`' array.

    Returns
    -------
    str
    """
    if source == "keyed" and unsure_band and session.has(KEYED_WIDE):
        return KEYED_WIDE
    return MATTE_SOURCES[source]


def matte_source(session, requested: str = "auto") -> str:
    """The matte source a reconstruction of ``session`` carves.

    Parameters
    ----------
    session : Session
    requested : {'auto', 'keyed', 'given', 'degraded', 'true'}
        ``auto``: ``keyed`` when every camera has footage (keyed first), else the mattes the
        session holds (``degraded`` on a synthetic session, ``given`` otherwise).
        ``degraded`` and ``true`` need a synthetic session; ``given`` / ``degraded`` on a
        session of the other kind name the same ``mattes`` array and are resolved to its kind.

    Returns
    -------
    str
        One of ``keyed``, ``given``, ``degraded``, ``true``.

    Raises
    ------
    DataError
        If the session has neither footage nor the mattes asked for.
    """
    synthetic = session.has("truth_root")
    footage = bool(session.n_cameras) and all(session.has_footage(c) for c in range(session.n_cameras))
    if requested == "auto":
        if footage:
            return "keyed"
        if session.has("mattes"):
            return "degraded" if synthetic else "given"
        raise DataError(session.path, "the session has neither footage for every camera (to key) nor 'mattes'")
    if requested not in MATTE_SOURCES:
        raise ValueError(f"mattes is one of auto, {', '.join(MATTE_SOURCES)}; got {requested!r}")
    if requested == "keyed" and not footage and not session.has("mattes_keyed"):
        raise DataError(session.path, "mattes='keyed' needs footage for every camera; cameras without: "
                        f"{[n for i, n in enumerate(session.camera_names) if not session.has_footage(i)]}")
    if requested in ("given", "degraded"):
        requested = "degraded" if synthetic else "given"
    if not session.has(MATTE_SOURCES[requested]) and requested != "keyed":
        raise DataError(session.path, f"mattes={requested!r}: the session has no {MATTE_SOURCES[requested]!r} array")
    return requested
