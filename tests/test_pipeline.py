"""The pipeline: its stage table, what each stage records, skipping what is current.

Two tiny synthetic sessions (:mod:`pipeline_sessions`): one with footage, keyed then
carved by the module's first run (the keying stage's record, its skipping and rerunning),
and one whose "reconstruction" is the true volumes (the match and evaluate stages, a run
killed in the middle, parameter files). And the stage table against the records: every
stage that runs is recorded once, by the pipeline, with the table's parameters, inputs and
outputs.
"""

import ast
import json
from pathlib import Path

import numpy as np
import pytest
from pipeline_sessions import keyed_copy, matched_session, truth_reconstruction

import workbench
from workbench.capture.keying import KeyingParams
from workbench.errors import DataError
from workbench.pipeline import (
    STAGES,
    TABLE,
    PipelineParams,
    load_params,
    resolve,
    run_pipeline,
    run_stage,
    stage,
    stage_status,
)
from workbench.reconstruct.run import ReconstructParams
from workbench.reconstruct.tracks import load_tracks, save_tracks
from workbench.session import open_session

FAST = ReconstructParams(eval_every=3)  # the matte source stays 'auto'


@pytest.fixture(scope="module")
def _keyed(keyed_template, tmp_path_factory):
    """This module's copy of the keyed session and its first run (keying then reconstruct)."""
    return keyed_copy(keyed_template, tmp_path_factory.mktemp("keyed") / "s")


@pytest.fixture(scope="module")
def keyed_path(_keyed):
    return _keyed[0]


@pytest.fixture(scope="module")
def keyed_run(_keyed):
    """The first run: keying then reconstruct, both recorded."""
    return _keyed[1]


@pytest.fixture(scope="module")
def session_path(tmp_path_factory):
    return matched_session(tmp_path_factory.mktemp("match") / "s")


# ---------------------------------------------------------------------------------------
# The keying stage


def test_footage_is_keyed_first_and_carved(keyed_path, keyed_run):
    rep = keyed_run
    assert rep["mattes"] == "keyed"
    assert rep["stages"]["keying"] == "ran" and rep["stages"]["reconstruct"] == "ran"
    s = open_session(keyed_path)
    assert s.array("mattes_keyed").shape == (6, 4, 360, 640)
    rec = s.stages["keying"]
    assert rec["params"] == json.loads(json.dumps({"params": KeyingParams().as_dict(), "plate": "auto"}))
    assert set(rec["inputs"]) == {f"video_{n}" for n in s.camera_names} | {
        f"plate_{n}" for c, n in enumerate(s.camera_names) if s.cameras[c].kind == "static"}
    # no unsure band by default: no wide mattes written (they would be the keyed mattes)
    assert rec["outputs"] == {"mattes_keyed": s.version("mattes_keyed")} and not s.has("mattes_keyed_wide")
    assert s.stages["reconstruct"]["params"]["mattes"] == "keyed"
    assert s.stages["reconstruct"]["inputs"] == {"mattes_keyed": s.version("mattes_keyed")}
    assert rep["keying"]["camera_frames"] == 24 and rep["keying"]["steps_s"]["key_s"] > 0
    # the keyed mattes are the players (not empty, not everything)
    m = np.asarray(s.array("mattes_keyed")[3, 0])
    assert 0 < m.mean() < 0.2

def test_unchanged_keying_is_skipped_changed_reruns(keyed_path, keyed_run):
    s = open_session(keyed_path)
    v = s.version("mattes_keyed")
    st = stage_status(s, PipelineParams(reconstruct=FAST))
    assert st["keying"] == "current" and st["reconstruct"] == "current"
    rep = run_pipeline(s, PipelineParams(reconstruct=FAST), stop_after="reconstruct", progress=False, log=None)
    assert rep["stages"]["keying"] == "skipped (current)" and rep["stages"]["reconstruct"] == "skipped (current)"
    assert open_session(keyed_path).version("mattes_keyed") == v
    # one keying parameter changed (from a parameter file's [keying] table): key again, then carve again
    changed = load_params(None, {"keying": {"diff_chroma": KeyingParams().diff_chroma + 4.0},
                                 "reconstruct": {"eval_every": 3}})
    assert changed.keying != KeyingParams()
    assert stage_status(open_session(keyed_path), changed)["keying"] == "due"
    rep2 = run_pipeline(open_session(keyed_path), changed, stop_after="reconstruct", progress=False, log=None)
    assert rep2["stages"]["keying"] == "ran" and rep2["stages"]["reconstruct"] == "ran"
    s2 = open_session(keyed_path)
    assert s2.version("mattes_keyed") == v + 1
    assert s2.stages["keying"]["params"]["params"]["diff_chroma"] == changed.keying.diff_chroma
    # and back: the defaults key again too (the record holds the changed value)
    assert stage_status(s2, PipelineParams(reconstruct=FAST))["keying"] == "due"

def test_bad_keying_table_names_the_field(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[keying]\ndiff_chrom = 20.0\n")
    with pytest.raises(DataError, match="p.toml.*diff_chrom"):
        load_params(f)
    f.write_text("[keying]\nplate = 'median'\n")
    with pytest.raises(DataError, match="plate"):
        load_params(f)


# ---------------------------------------------------------------------------------------
# The match and evaluate stages; parameter files; a killed run


def test_pipeline_skips_current_stages_and_reruns_from(session_path):
    s = open_session(session_path)
    params = PipelineParams()
    # reconstruct was recorded by the fixture with other parameters: keep it, run from match
    rep = run_pipeline(s, params, from_stage="match", progress=False, log=None)
    assert rep["stages"]["reconstruct"].startswith("skipped")
    assert rep["stages"]["match"] == "ran" and rep["stages"]["evaluate"] == "ran"
    ap = rep["table"]["methods"]["action+pose"]
    assert ap["hits"] == ap["exact"] + ap["near"] + ap["mirror"] and ap["hits"] + ap["misses"] == ap["judged"] > 0
    status = stage_status(open_session(session_path), params)
    assert status["match"] == "current" and status["evaluate"] == "current"
    v = open_session(session_path).version("matches")
    rep2 = run_pipeline(open_session(session_path), params, from_stage="match", progress=False, log=None)
    assert rep2["stages"]["match"] == "ran"
    assert open_session(session_path).version("matches") == v + 1
    # nothing forced: the match and evaluate stages are current and skipped
    rep3 = run_pipeline(open_session(session_path), PipelineParams(reconstruct=params.reconstruct), from_stage=None,
                        progress=False, log=None)
    assert rep3["stages"]["match"].startswith("skipped") and rep3["stages"]["evaluate"].startswith("skipped")
    assert rep3["table"] is not None

def test_a_correction_keeps_reconstruct_current_and_makes_match_due(session_path):
    """An analyst's correction (and its undo) is an edit of the reconstruct stage's output,
    not a stale one: ``run`` must not carve again (that would throw the correction away);
    the match stage, which reads the tracks, is due."""
    from workbench.reconstruct.tracks import correct_tracks, undo_correction

    params = PipelineParams()
    assert stage_status(open_session(session_path), params)["match"] == "current"  # the test above ran it
    s = open_session(session_path)
    victim = int(load_tracks(s).players()[-1])
    correct_tracks(s, "delete", victim)
    s = open_session(session_path)
    st = stage_status(s, params)
    assert st["reconstruct"] == "current" and st["match"] == "due"
    rec = s.stages["reconstruct"]
    assert rec["outputs"]["tracks"] == s.version("tracks")
    assert rec["edits"][-1]["product"] == "tracks" and rec["edits"][-1]["edit"].startswith("correction")
    assert victim not in [int(i) for i in load_tracks(s).players()]
    undo_correction(s)
    s = open_session(session_path)
    assert stage_status(s, params)["reconstruct"] == "current"
    assert [e["edit"].split(":")[0] for e in s.stages["reconstruct"]["edits"][-2:]] == ["correction", "undo"]
    assert victim in [int(i) for i in load_tracks(s).players()]


def test_pipeline_reruns_match_when_tracks_change(session_path):
    s = open_session(session_path)
    tr = load_tracks(s)
    save_tracks(s, tr.delete(int(tr.players()[-1])), None)
    st = stage_status(open_session(session_path), PipelineParams())
    assert st["match"] == "due"

def test_load_params_toml_and_errors(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[reconstruct.cvh]\ntolerance_px = 2.0\n[match]\nboost = 1.5\n[judge]\nevery = 5\n")
    p = load_params(f)
    assert p.reconstruct.cvh.tolerance_px == 2.0 and p.match.boost == 1.5 and p.judge.every == 5
    y = tmp_path / "p.yaml"
    y.write_text("reconstruct:\n  cvh:\n    tolerance_px: 2.5\njudge:\n  every: 20\n")
    py = load_params(y)
    assert py.reconstruct.cvh.tolerance_px == 2.5 and py.judge.every == 20
    bad = tmp_path / "bad.toml"
    bad.write_text("[match]\nbost = 1.5\n")
    from workbench.errors import DataError

    with pytest.raises(DataError, match="bad.toml.*bost"):
        load_params(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[match\n")
    with pytest.raises(DataError, match="broken.toml"):
        load_params(broken)
    with pytest.raises(DataError, match="missing.toml"):
        load_params(tmp_path / "missing.toml")

KILLED_RUN = """
import os, signal, sys
import workbench.evaluate.judge as judge
from workbench.executor import get_executor
from workbench.pipeline import PipelineParams, run_pipeline
from workbench.session import open_session

def killed(*a, **k):
    os.kill(os.getpid(), signal.SIGKILL)   # as a kill -9 in the middle of the evaluate stage

judge.judge_session = killed
run_pipeline(open_session(sys.argv[1]), PipelineParams(), from_stage="match", executor=get_executor("serial"),
             progress=False, log=None)
"""


def test_killed_pipeline_resumes_at_the_last_finished_stage(session_path, tmp_path):
    import shutil
    import subprocess
    import sys

    path = tmp_path / "s"
    shutil.copytree(session_path, path)
    truth_reconstruction(open_session(path))  # the tracks of an earlier test may have been edited
    v0 = open_session(path).version("tracks")
    r = subprocess.run([sys.executable, "-c", KILLED_RUN, str(path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == -9, r.stderr[-2000:]
    s = open_session(path)  # loadable
    st = stage_status(s, PipelineParams())
    assert st["reconstruct"] == "current" and st["match"] == "current" and st["evaluate"] == "due"
    assert s.version("tracks") == v0
    rep = run_pipeline(s, PipelineParams(), progress=False, log=None)
    assert rep["stages"]["match"].startswith("skipped") and rep["stages"]["evaluate"] == "ran"


# ---------------------------------------------------------------------------------------
# The stage table against the records


def _spy_records(monkeypatch, session) -> list:
    """Every ``record_stage`` call from now on: the stage, what it recorded, the calling module."""
    import sys

    cls = type(session)
    real = cls.record_stage
    calls = []

    def spy(self, name, params, inputs=(), outputs=()):
        calls.append({"name": name, "params": params, "inputs": list(inputs), "outputs": list(outputs),
                      "caller": sys._getframe(1).f_globals.get("__name__")})
        return real(self, name, params, inputs, outputs)

    monkeypatch.setattr(cls, "record_stage", spy)
    return calls


def _agree(session, calls, params) -> None:
    """Each call recorded the table's parameters, inputs and outputs, from the pipeline; the
    session holds them."""
    p = resolve(session, params)
    for c in calls:
        st = stage(c["name"])
        assert c["caller"] == "workbench.pipeline", c
        assert c["params"] == st.parameters(session, p), c["name"]
        outputs = st.outputs(session, p) if callable(st.outputs) else st.outputs   # keying: by its params
        assert c["inputs"] == st.inputs(session, p) and c["outputs"] == list(outputs), c["name"]
        rec = session.stages[c["name"]]
        assert rec["params"] == json.loads(json.dumps(c["params"])), c["name"]
        assert set(rec["inputs"]) == set(c["inputs"]) and set(rec["outputs"]) == set(outputs), c["name"]
        assert all(session.version(n) == v for n, v in rec["outputs"].items()), c["name"]


def test_the_stage_table():
    assert STAGES == ("keying", "reconstruct", "match", "evaluate", "render") == tuple(st.name for st in TABLE)
    assert all(callable(st.function) and callable(st.parameters) and callable(st.inputs) for st in TABLE)
    with pytest.raises(ValueError, match="no stage 'carve'.*keying"):
        stage("carve")
    with pytest.raises(ValueError, match="from_stage"):
        run_pipeline(None, from_stage="carve")


def test_stages_run_are_recorded_once_by_the_pipeline(session_path, tmp_path, monkeypatch):
    """match, evaluate and render forced over a copy of the matched session: each recorded once,
    by the pipeline, with the table's parameters (the render stage's figures stubbed: they
    take minutes; test_demo.py draws them)."""
    import shutil

    import workbench.report

    def figures(session, out, **kw):
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "index.md").write_text(f"{session.name} {sorted(kw)}\n")
        return {"index": str(Path(out) / "index.md")}

    monkeypatch.setattr(workbench.report, "write_figures", figures)
    path = tmp_path / "s"
    shutil.copytree(session_path, path)
    truth_reconstruction(open_session(path))  # the tracks of an earlier test may have been edited
    s = open_session(path)
    params = PipelineParams(render={"tracks": 1})
    calls = _spy_records(monkeypatch, s)
    rep = run_pipeline(s, params, from_stage="match", out=tmp_path / "figs", progress=False, log=None)
    ran = [n for n in STAGES if rep["stages"][n] == "ran"]
    assert ran == ["match", "evaluate", "render"] and rep["stages"]["keying"] == "not applicable"
    assert [c["name"] for c in calls] == ran
    _agree(s, calls, params)
    assert all(v in ("current", "skip") for v in stage_status(open_session(path), params).values())
    # one stage run alone (what `workbench match` does) is recorded the same way
    del calls[:]
    r = run_stage(s, "match", params, progress=False)
    assert r["tracks"] == rep["match"]["tracks"] and [c["name"] for c in calls] == ["match"]
    _agree(s, calls, params)


def test_reconstruct_alone_keys_first_when_due_and_records_both(keyed_path, keyed_run, tmp_path, monkeypatch):
    """``workbench reconstruct`` on footage: the keying stage first when its record is not
    current (here a keying parameter changed), both recorded by the pipeline."""
    import shutil

    path = tmp_path / "s"
    shutil.copytree(keyed_path, path)
    s = open_session(path)
    recorded = s.stages["keying"]["params"]["params"]["diff_chroma"]   # an earlier test may have changed it
    params = load_params(None, {"keying": {"diff_chroma": recorded + 2.0},
                                "reconstruct": {"eval_every": 3, "cvh": {"voxel": 0.08}}})
    calls = _spy_records(monkeypatch, s)
    r = run_stage(s, "reconstruct", params, progress=False)
    assert [c["name"] for c in calls] == ["keying", "reconstruct"]
    assert r["mattes"] == "keyed" and r["keying"]["camera_frames"] == 24 and r["timings_s"]["keying_s"] > 0
    _agree(s, calls, params)
    assert stage_status(open_session(path), params)["keying"] == "current"   # a rerun carves, not keys


def test_only_the_pipeline_records_stages():
    """No module but workbench/pipeline.py calls ``record_stage`` (the stage functions return
    their reports; the pipeline records them from its table)."""
    root = Path(workbench.__file__).parent
    found = []
    for f in sorted(root.rglob("*.py")):
        tree = ast.parse(f.read_text(), str(f))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "record_stage":
                found.append(f"{f.relative_to(root)}:{node.lineno}")
    assert found and all(x.startswith("pipeline.py:") for x in found), found
