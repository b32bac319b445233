"""The workbench's main job: every stage over a session, in order, skipping what is current.

The stages are one table (:data:`TABLE`, a :class:`Stage` a row: name, function,
recorded parameters, inputs, outputs), run in order. Each function is a plain function
over the session that returns its report; the pipeline, and nothing else, records each
stage that ran in ``session.json`` with its parameters and the versions of what it read
and wrote (:meth:`~workbench.session.model.Session.record_stage`). :func:`run_stage` runs
one stage and records it (``workbench reconstruct``, ``workbench match``, the dashboard's
re-match); :func:`record_synth` records the session the generator made
(``workbench synth``, ``workbench demo``).

===============  =======================================================================
``keying``       mattes keyed from the footage (:mod:`workbench.capture.keying_stage`):
                 whenever the matte source is ``keyed``, the default for a session with
                 footage (``reconstruct.mattes = 'auto'``, see
                 :func:`~workbench.reconstruct.sources.matte_source`)
``reconstruct``  conservative visual hull per frame, its components (the meshes' voxels)
                 and the greedy tracks (paper 3.1-3.3)
``match``        per track: shape histograms, Psi, the key-pose detector, the Markov
                 model + Viterbi paths of every method (paper 4-5)
``evaluate``     the automatic judge and Table 1 (synthetic sessions only)
``render``       figures and renders into the output folder (:mod:`workbench.report`)
===============  =======================================================================

A stage whose record matches its parameters and whose inputs and outputs still have the
recorded versions is skipped; ``from_stage`` forces a rerun from there on. Every stage
commits atomically at its end, so an interrupted run (Ctrl-C, a kill) leaves the session
loadable at the last finished stage, and rerunning resumes there.

Parameters come from a TOML file (``[keying]``, ``[reconstruct]``, ``[reconstruct.cvh]``,
``[match]``, ``[match.library]``, ``[judge]`` tables; :func:`load_params`) or from flags,
with the paper's values as defaults. The keying stage records every
:class:`~workbench.capture.keying.KeyingParams` field and the plate mode, so changing any
of them keys again (and so carves, matches and judges again).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from workbench.capture.keying import KeyingParams
from workbench.capture.keying_stage import KEYED, KEYED_WIDE, footage_inputs, keying_record
from workbench.evaluate.judge import JudgeParams
from workbench.matching.match import MatchParams
from workbench.reconstruct.cvh import CVHParams
from workbench.reconstruct.exclusions import EXCLUSIONS
from workbench.reconstruct.run import ReconstructParams
from workbench.reconstruct.sources import carved_array, matte_source, reads_strict

__all__ = ["STAGES", "TABLE", "Stage", "StageRun", "PipelineParams", "load_params", "resolve", "run_pipeline",
           "run_stage", "record", "record_synth", "synth_record", "stage", "stage_status"]


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of every stage.

    Attributes
    ----------
    keying : KeyingParams
        The keying stage's parameters (used when the matte source is ``keyed``).
    plate : {"auto", "none"}
        The keying stage's background plates (:func:`~workbench.capture.keying.iter_keyed`).
    reconstruct : ReconstructParams
    match : MatchParams
    judge : JudgeParams
    render : dict
        Keyword arguments of the render stage (see :func:`workbench.report.write_figures`).
    """

    keying: KeyingParams = KeyingParams()
    plate: str = "auto"
    reconstruct: ReconstructParams = ReconstructParams()
    match: MatchParams = MatchParams()
    judge: JudgeParams = JudgeParams()
    render: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"keying": {**self.keying.as_dict(), "plate": self.plate}, "reconstruct": self.reconstruct.as_dict(),
                "match": self.match.as_dict(),
                "judge": dataclasses.asdict(self.judge), "render": dict(self.render)}


def _build(cls, d: dict, where: str):
    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(d) - names)
    if bad:
        raise ValueError(f"{where}: unknown parameter(s) {bad}; known: {sorted(names)}")
    return cls(**{k: tuple(_tuples(v)) if isinstance(v, list) else v for k, v in d.items()})


def _tuples(v):
    """A TOML/YAML list as a tuple, nested lists too (``region = [[-10, 10], ...]``)."""
    return [tuple(_tuples(x)) if isinstance(x, list) else x for x in v]


def load_params(path: str | Path | None = None, overrides: dict | None = None) -> PipelineParams:
    """Pipeline parameters from a TOML (or YAML) file, then ``overrides`` on top.

    Parameters
    ----------
    path : path-like, optional
        ``.toml`` (read with :mod:`tomllib`) or ``.yaml`` / ``.yml`` (needs PyYAML).
    overrides : dict, optional
        Same nesting as the file, e.g. ``{"reconstruct": {"cvh": {"tolerance_px": 2}}}``.
        ``[keying]`` takes :class:`~workbench.capture.keying.KeyingParams` fields and
        ``plate``.

    Raises
    ------
    DataError
        If the file cannot be read or parsed, naming the file (and the table at fault).
    """
    from workbench.errors import DataError, ParameterError

    doc: dict = {}
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise DataError(p, f"cannot read the parameter file: {e.strerror}") from None
        try:
            if p.suffix.lower() in (".yaml", ".yml"):
                import yaml

                doc = yaml.safe_load(text) or {}
            else:
                import tomllib

                doc = tomllib.loads(text)
        except Exception as e:  # noqa: BLE001 - the parser's message names the line
            raise DataError(p, f"not valid {p.suffix.lstrip('.') or 'TOML'}: {e}") from None
    for k, v in (overrides or {}).items():
        if isinstance(v, dict):
            cur = doc.setdefault(k, {})
            for k2, v2 in v.items():
                if isinstance(v2, dict):
                    cur.setdefault(k2, {}).update(v2)
                else:
                    cur[k2] = v2
        else:
            doc[k] = v
    bad = sorted(set(doc) - {"keying", "reconstruct", "match", "judge", "render"})
    if bad:
        raise DataError(path or "overrides", f"unknown table(s) {bad}; known: keying, reconstruct, match, judge, render")
    try:
        k = dict(doc.get("keying", {}))
        plate = k.pop("plate", "auto")
        if plate not in ("auto", "none"):
            raise ValueError(f"[keying] plate is 'auto' or 'none', got {plate!r}")
        keying = _build(KeyingParams, k, "[keying]")
        r = dict(doc.get("reconstruct", {}))
        cvh = _build(CVHParams, r.pop("cvh", {}), "[reconstruct.cvh]")
        rec = _build(ReconstructParams, {**r, "cvh": cvh}, "[reconstruct]")
        m = dict(doc.get("match", {}))
        lib_d = m.pop("library", None)
        if m:
            _build(MatchParams, m, "[match]")  # to name every unknown key
        if lib_d:
            from workbench.library.build import LibraryParams

            _build(LibraryParams, lib_d, "[match.library]")
        match = MatchParams.from_dict({**m, "library": lib_d or {}}) if (m or lib_d) else MatchParams()
        judge = _build(JudgeParams, doc.get("judge", {}), "[judge]")
    except ParameterError as e:   # name the file and the table.field at fault
        table = {"CVHParams": "reconstruct.cvh.", "ReconstructParams": "reconstruct.", "MatchParams": "match.",
                 "LibraryParams": "match.library.", "JudgeParams": "judge."}.get(e.source, "")
        raise e.within(path or "overrides", table) from None
    except (TypeError, ValueError) as e:
        raise DataError(path or "overrides", str(e)) from None
    return PipelineParams(keying=keying, plate=plate, reconstruct=rec, match=match, judge=judge,
                          render=dict(doc.get("render", {})))


def _has_truth(session) -> bool:
    return session.has("truth_root")


def resolve(session, params: PipelineParams) -> PipelineParams:
    """``params`` with the matte source resolved for ``session`` (:func:`matte_source`)."""
    src = matte_source(session, params.reconstruct.mattes)
    if src == params.reconstruct.mattes:
        return params
    return dataclasses.replace(params, reconstruct=dataclasses.replace(params.reconstruct, mattes=src))


# ---------------------------------------------------------------------------------------
# The stage table


@dataclass(frozen=True)
class Stage:
    """One row of the stage table (:data:`TABLE`).

    Attributes
    ----------
    name : str
        The stage's name in ``session.json``'s records and in ``--from``.
    function : callable
        ``function(session, params, run) -> dict``: does the work (the session's arrays and
        products written and committed) and returns the stage's report; ``params`` is the
        resolved :class:`PipelineParams`, ``run`` a :class:`StageRun`.
    parameters : callable
        ``parameters(session, params) -> dict``: what the stage records, and compares with its
        record to know whether it is current.
    inputs : callable
        ``inputs(session, params) -> list of str``: the arrays and products it reads.
    outputs : tuple of str, or callable
        The arrays and products it writes, or ``outputs(session, params) -> tuple of str``
        when that depends on the parameters (``keying`` writes ``mattes_keyed_wide`` only
        with an unsure band).
    applies : callable
        ``applies(session, params) -> bool``: False when the stage has nothing to do for this
        session (no keying without the ``keyed`` source, no judge without a truth).
    report_key : str
        Where :func:`run_pipeline`'s report puts the stage's report.
    """

    name: str
    function: Callable
    parameters: Callable
    inputs: Callable
    outputs: tuple | Callable
    applies: Callable
    report_key: str


@dataclass(frozen=True)
class StageRun:
    """How a stage is run: the executor, progress bars, the render folder, and options of one
    stage's function (``track_ids`` for ``match``)."""

    executor: object = None
    progress: bool = True
    out: Path | None = None
    options: dict = field(default_factory=dict)


def _match_params(session, params: PipelineParams) -> MatchParams:
    """The match parameters at the session's frame rate (what :func:`match_session` uses)."""
    mp = params.match
    if mp.library.rate_hz != session.rate_hz:
        mp = dataclasses.replace(mp, library=dataclasses.replace(mp.library, rate_hz=float(session.rate_hz)))
    return mp


def _key(session, params: PipelineParams, run: StageRun) -> dict:
    from workbench.capture.keying_stage import key_footage

    return key_footage(session, params.keying, params.plate, executor=run.executor, progress=run.progress)


def _reconstruct(session, params: PipelineParams, run: StageRun) -> dict:
    from workbench.reconstruct.run import reconstruct_session

    return reconstruct_session(session, params.reconstruct, progress=run.progress, executor=run.executor)


def _match(session, params: PipelineParams, run: StageRun) -> dict:
    from workbench.matching.match import match_session

    return match_session(session, params.match, progress=run.progress, executor=run.executor, **run.options)


def _evaluate(session, params: PipelineParams, run: StageRun) -> dict:
    from workbench.evaluate.judge import judge_session
    from workbench.evaluate.table import table_one

    table = table_one(judge_session(session, params=params.judge))
    session.put_json("table1", table)
    return table


def _render(session, params: PipelineParams, run: StageRun) -> dict:
    from workbench.report import write_figures

    return write_figures(session, run.out, **params.render)


def _always(session, params) -> bool:
    return True


#: The stages, in order: name, function, recorded parameters, inputs, outputs.
def _reconstruct_inputs(session, params) -> list:
    """The matte source carved and, once ``workbench calibrate`` has replaced the cameras, its
    ``calibration`` product (a new calibration makes the hull due); the analyst's kept camera
    exclusions (:mod:`~workbench.reconstruct.exclusions`) when there are any."""
    r = params.reconstruct
    src = carved_array(session, r.mattes, r.unsure_band)
    strict = [KEYED] if reads_strict(session, r) else []
    kept = [EXCLUSIONS] if session.has(EXCLUSIONS) else []      # the dashboard's camera exclusions
    return [src] + strict + (["calibration"] if session.has("calibration") else []) + kept


def _keying_outputs(session, params) -> tuple:
    """``mattes_keyed``, and ``mattes_keyed_wide`` when the key has an unsure band (``unsure_px`` > 0)."""
    return (KEYED, KEYED_WIDE) if params.keying.unsure_px > 0 else (KEYED,)


TABLE = (
    Stage("keying", _key, lambda s, p: keying_record(p.keying, p.plate), lambda s, p: footage_inputs(s), _keying_outputs,
          lambda s, p: p.reconstruct.mattes == "keyed", "keying"),
    Stage("reconstruct", _reconstruct, lambda s, p: p.reconstruct.as_dict(),
          _reconstruct_inputs, ("tracks", "tracks_voxels", "cvh_frames"), _always,
          "reconstruct"),
    Stage("match", _match, lambda s, p: _match_params(s, p).as_dict(), lambda s, p: ["tracks"],
          ("matches", "match_histograms", "match_kld", "match_log_emission", "match_lambda"), _always, "match"),
    Stage("evaluate", _evaluate,
          lambda s, p: {"judge": dataclasses.asdict(p.judge), "methods": list(_match_params(s, p).methods)},
          lambda s, p: ["matches"], ("judge", "table1"), lambda s, p: _has_truth(s), "table"),
    Stage("render", _render, lambda s, p: dict(p.render), lambda s, p: ["matches"], (), _always, "figures"),
)
STAGES = tuple(st.name for st in TABLE)
_BY_NAME = {st.name: st for st in TABLE}


def stage(name: str) -> Stage:
    """The row of stage ``name``; ValueError naming the stages if there is none."""
    if name not in _BY_NAME:
        raise ValueError(f"no stage {name!r}; the stages are {STAGES}")
    return _BY_NAME[name]


def _run(session, st: Stage, params: PipelineParams, run: StageRun) -> dict:
    """Run one stage (``params`` resolved) and record it."""
    doc, inputs = st.parameters(session, params), st.inputs(session, params)
    result = st.function(session, params, run)
    _record(session, st, doc, inputs, _outputs(session, st, params))
    return result


def _outputs(session, st: Stage, params: PipelineParams) -> list:
    """What stage ``st`` writes with ``params``."""
    return list(st.outputs(session, params) if callable(st.outputs) else st.outputs)


def _record(session, st: Stage, doc: dict, inputs: list, outputs: list) -> dict:
    """The one place a stage of the table is recorded."""
    return session.record_stage(st.name, doc, inputs=inputs, outputs=outputs)


def record(session, name: str, params: PipelineParams = PipelineParams()) -> dict:
    """Record stage ``name`` as run with ``params``, its outputs as they are now.

    For products a stage's own function wrote outside the pipeline (e.g. the keyed mattes
    of :func:`~workbench.capture.keying.key_session` with ``store="mattes_keyed"``): the
    record is the one the stage would make (the table's parameters, inputs and outputs).

    Returns
    -------
    dict
        The record (:meth:`~workbench.session.model.Session.record_stage`).
    """
    st = stage(name)
    if name in ("keying", "reconstruct"):     # the matte source matters to these only
        params = resolve(session, params)
    return _record(session, st, st.parameters(session, params), st.inputs(session, params),
                   _outputs(session, st, params))


def synth_record(params) -> dict:
    """The ``synth`` stage parameters :func:`record_synth` records for a session made from
    ``params`` (normalised as a stage record's are: JSON types); one definition, as
    :func:`workbench.synth.cached.derive_cached` compares a source's record with it."""
    import json

    from workbench.records import record_doc
    from workbench.session.store import jsonable

    rgb_cams = (list(range(params.rig.n_cameras)) if params.rgb_cameras is None
                else sorted({int(c) for c in params.rgb_cameras})) if params.rgb else []
    doc = {"scene": params.scene.as_dict(), "rig": params.rig.as_dict(), "noise": params.noise.as_dict(),
           "rgb": params.rgb, "rgb_cameras": rgb_cams, "plates": params.plates}
    late = record_doc(params)        # SynthParams.RECORDED_WHEN_SET: older records stay current
    doc.update({k: late[k] for k in type(params).RECORDED_WHEN_SET if k in late})
    return json.loads(json.dumps(doc, default=jsonable))


def record_synth(session, params) -> dict:
    """Record the ``synth`` stage of a session the generator made: its parameters, its arrays.

    Parameters
    ----------
    session : Session
        Made by :func:`workbench.synth.generate.synthesize_session` with ``params``.
    params : workbench.synth.generate.SynthParams

    Returns
    -------
    dict
        The record (:meth:`~workbench.session.model.Session.record_stage`).
    """
    return session.record_stage("synth", synth_record(params), outputs=list(session.array_names))


def record_calibrate(session, cameras: list) -> dict:
    """Record the ``calibrate`` stage (``workbench calibrate``, outside the table): the pitch
    model, the cameras it calibrated and the footage it read; its output is the
    ``calibration`` product, which the reconstruct stage then reads.

    Parameters
    ----------
    session : Session
        Whose cameras :func:`~workbench.capture.calibrate_track.store_calibration` replaced.
    cameras : list of str
        The cameras calibrated.

    Returns
    -------
    dict
        The record (:meth:`~workbench.session.model.Session.record_stage`).
    """
    return session.record_stage("calibrate", {"model": "pitch_ifab", "cameras": list(cameras)},
                                inputs=[n for n in session.product_names if n.startswith("video_")],
                                outputs=["calibration"])


def run_stage(session, name: str, params: PipelineParams = PipelineParams(), *, executor=None, progress: bool = True,
              out: str | Path | None = None, **options) -> dict:
    """Run one stage over ``session`` and record it (``workbench reconstruct``, ``workbench match``).

    The stage runs whether or not it is current. ``reconstruct`` on the ``keyed`` source
    first runs the ``keying`` stage unless its record is current (the views are checked
    before); its report then holds the keying's (``keying``, ``timings_s["keying_s"]``).

    Parameters
    ----------
    session : Session
    name : str
        One of :data:`STAGES`.
    params : PipelineParams
        Resolved here (:func:`resolve`).
    executor : workbench.executor.Executor, optional
        Maps frames, cameras or tracks (default: each stage's own, a local process pool).
    progress : bool
    out : path-like, optional
        The render stage's folder (required by it).
    **options
        Keyword arguments of the stage's function (``track_ids=`` for ``match``).

    Returns
    -------
    dict
        The stage's report.
    """
    st = stage(name)
    if name in ("keying", "reconstruct"):     # the matte source matters to these only
        params = resolve(session, params)
    if name == "render" and out is None:
        raise ValueError("the render stage needs an output folder (out=)")
    run = StageRun(executor, progress, None if out is None else Path(out), dict(options))
    if name != "reconstruct" or params.reconstruct.mattes != "keyed":
        return _run(session, st, params, run)
    from workbench.reconstruct.budget import check_views
    from workbench.reconstruct.run import with_session_volume

    check_views(session, with_session_volume(session, params.reconstruct))    # before keying or carving
    keyed = None
    ks = stage("keying")
    if not session.stage_current("keying", ks.parameters(session, params), ks.inputs(session, params)) \
            or not all(session.has(n) for n in _outputs(session, ks, params)):
        keyed = _run(session, ks, params, StageRun(executor, progress))
    report = _run(session, st, params, run)
    if keyed is None:
        return report
    timings = report.pop("timings_s")
    report["keying"] = keyed
    timings = {"keying_s": keyed["seconds"], **timings}
    timings["total_s"] = round(timings["total_s"] + keyed["seconds"], 3)
    report["timings_s"] = timings
    return report


def stage_status(session, params: PipelineParams = PipelineParams()) -> dict:
    """Whether each stage is current ('current'), due ('due') or not applicable ('skip')."""
    params = resolve(session, params)
    out = {}
    for st in TABLE:
        if not st.applies(session, params):
            out[st.name] = "skip"
        else:
            current = session.stage_current(st.name, st.parameters(session, params), st.inputs(session, params))
            out[st.name] = "current" if current else "due"
    return out


def run_pipeline(session, params: PipelineParams = PipelineParams(), from_stage: str | None = None,
                 out: str | Path | None = None, executor=None, progress: bool = True, stop_after: str | None = None,
                 log=print) -> dict:
    """Run the stages over ``session`` in order; skip current ones; return a report.

    Parameters
    ----------
    session : Session
    params : PipelineParams
    from_stage : str, optional
        Force this stage and every later one to run.
    out : path-like, optional
        Folder of the render stage (no render stage without it).
    executor : workbench.executor.Executor, optional
        Maps frames and tracks (default: a local process pool).
    progress : bool
        Progress bars.
    stop_after : str, optional
        Last stage to run.
    log : callable
        Where one-line stage messages go (``print``; ``None`` for silence).

    Returns
    -------
    dict
        ``mattes`` (the matte source carved), ``stages`` {name: 'ran' | 'skipped (current)'
        | 'not applicable'}, ``seconds`` per stage, ``keying`` / ``reconstruct`` / ``match``
        reports of the stages that ran, ``table``
        (Table 1, on synthetic sessions), ``figures`` (render stage).
    """
    from workbench.executor import get_executor

    if from_stage is not None and from_stage not in STAGES:
        raise ValueError(f"from_stage is one of {STAGES}, got {from_stage!r}")
    log = log or (lambda *a, **k: None)
    executor = executor or get_executor("local")
    params = resolve(session, params)
    run = StageRun(executor, progress, None if out is None else Path(out))
    forced = STAGES.index(from_stage) if from_stage else len(STAGES)
    report: dict = {"session": session.name, "mattes": params.reconstruct.mattes, "stages": {}, "seconds": {}}
    upstream_ran = False
    for k, st in enumerate(TABLE):
        name = st.name
        if not st.applies(session, params) or (name == "render" and out is None):
            report["stages"][name] = "not applicable"
            continue
        current = session.stage_current(name, st.parameters(session, params), st.inputs(session, params))
        if name == "render":
            current = current and Path(out, "index.md").exists() and not upstream_ran
        if current and k < forced:
            report["stages"][name] = "skipped (current)"
            log(f"[{name}] current, skipped")
            if name == "evaluate":
                report["table"] = _table(session)
            continue
        t0 = time.perf_counter()
        log(f"[{name}] running")
        report[st.report_key] = _run(session, st, params, run)
        upstream_ran = True
        report["stages"][name] = "ran"
        report["seconds"][name] = round(time.perf_counter() - t0, 2)
        log(f"[{name}] done in {report['seconds'][name]:.1f} s")
        if stop_after == name:
            break
    return report


def _table(session) -> dict | None:
    return session.json("table1") if session.has("table1") else None
