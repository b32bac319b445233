"""The workbench's main job: every stage over a session, in order, skipping what is current.

Stages (:data:`STAGES`), each a plain function over the session, each recorded in
``session.json`` with its parameters and the versions of what it read and wrote
(:meth:`~workbench.session.model.Session.record_stage`):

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
``render``       figures and renders into the output folder (:mod:`workbench.demo`)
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
from dataclasses import dataclass, field
from pathlib import Path

from workbench.capture.keying import KeyingParams
from workbench.evaluate.judge import JudgeParams
from workbench.matching.match import MatchParams
from workbench.reconstruct.cvh import CVHParams
from workbench.reconstruct.run import ReconstructParams
from workbench.reconstruct.sources import MATTE_SOURCES, matte_source

__all__ = ["STAGES", "PipelineParams", "load_params", "resolve", "run_pipeline", "stage_status"]

STAGES = ("keying", "reconstruct", "match", "evaluate", "render")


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
        Keyword arguments of the render stage (see :func:`workbench.demo.write_figures`).
    """

    keying: KeyingParams = KeyingParams()
    plate: str = "auto"
    reconstruct: ReconstructParams = ReconstructParams()
    match: MatchParams = MatchParams()
    judge: JudgeParams = JudgeParams()
    render: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"keying": {**self.keying.as_dict(), "plate": self.plate}, "reconstruct": self.reconstruct.as_dict(), "match": self.match.as_dict(),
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
    return PipelineParams(keying=keying, plate=plate, reconstruct=rec, match=match, judge=judge, render=dict(doc.get("render", {})))


def _has_truth(session) -> bool:
    return session.has("truth_root")


def resolve(session, params: PipelineParams) -> PipelineParams:
    """``params`` with the matte source resolved for ``session`` (:func:`matte_source`)."""
    src = matte_source(session, params.reconstruct.mattes)
    if src == params.reconstruct.mattes:
        return params
    return dataclasses.replace(params, reconstruct=dataclasses.replace(params.reconstruct, mattes=src))


def _stage_args(session, params: PipelineParams) -> dict:
    """name -> (params dict, inputs) as the stage records them (``params`` resolved)."""
    from workbench.capture.keying_stage import footage_inputs, keying_record

    src = MATTE_SOURCES[params.reconstruct.mattes]
    mp = params.match
    if mp.library.rate_hz != session.rate_hz:
        mp = dataclasses.replace(mp, library=dataclasses.replace(mp.library, rate_hz=float(session.rate_hz)))
    return {
        "keying": (keying_record(params.keying, params.plate), footage_inputs(session)),
        "reconstruct": (params.reconstruct.as_dict(), [src]),
        "match": (mp.as_dict(), ["tracks"]),
        "evaluate": ({"judge": dataclasses.asdict(params.judge), "methods": list(mp.methods)}, ["matches"]),
        "render": (dict(params.render), ["matches"]),
    }


def stage_status(session, params: PipelineParams = PipelineParams()) -> dict:
    """Whether each stage is current ('current'), due ('due') or not applicable ('skip')."""
    params = resolve(session, params)
    args = _stage_args(session, params)
    out = {}
    for name in STAGES:
        if name == "keying" and params.reconstruct.mattes != "keyed":
            out[name] = "skip"
        elif name == "evaluate" and not _has_truth(session):
            out[name] = "skip"
        else:
            p, inputs = args[name]
            out[name] = "current" if session.stage_current(name, p, inputs) else "due"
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
    args = _stage_args(session, params)
    forced = STAGES.index(from_stage) if from_stage else len(STAGES)
    report: dict = {"session": session.name, "mattes": params.reconstruct.mattes, "stages": {}, "seconds": {}}
    upstream_ran = False
    for k, name in enumerate(STAGES):
        if name == "keying" and params.reconstruct.mattes != "keyed":
            report["stages"][name] = "not applicable"
            continue
        if name == "evaluate" and not _has_truth(session):
            report["stages"][name] = "not applicable"
            continue
        if name == "render" and out is None:
            report["stages"][name] = "not applicable"
            continue
        p, inputs = args[name]
        current = session.stage_current(name, p, inputs)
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
        if name == "keying":
            from workbench.capture.keying_stage import key_footage

            report["keying"] = key_footage(session, params.keying, params.plate, executor=executor, progress=progress)
        elif name == "reconstruct":
            report["reconstruct"] = __import__("workbench.reconstruct.run", fromlist=["x"]).reconstruct_session(
                session, params.reconstruct, progress=progress, executor=executor, key=False)
        elif name == "match":
            from workbench.matching.match import match_session

            report["match"] = match_session(session, params.match, progress=progress, executor=executor)
        elif name == "evaluate":
            from workbench.evaluate.judge import judge_session
            from workbench.evaluate.table import table_one

            judged = judge_session(session, params=params.judge)
            table = table_one(judged)
            session.put_json("table1", table)
            session.record_stage("evaluate", p, inputs=inputs, outputs=["judge", "table1"])
            report["table"] = table
        elif name == "render":
            from workbench.demo import write_figures

            report["figures"] = write_figures(session, out, **params.render)
            session.record_stage("render", p, inputs=inputs, outputs=[])
        upstream_ran = True
        report["stages"][name] = "ran"
        report["seconds"][name] = round(time.perf_counter() - t0, 2)
        log(f"[{name}] done in {report['seconds'][name]:.1f} s")
        if stop_after == name:
            break
    return report


def _table(session) -> dict | None:
    return session.json("table1") if session.has("table1") else None
