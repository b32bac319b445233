"""Matching over a session, the judge on it, and the pipeline's stage skipping.

The fixture session is synthetic (ground truth, tiny images) and its "reconstruction" is
the true body volumes, tracked by the real tracker: the matching stages then see clean
shapes, so the methods' hit rates are meaningful and the test stays fast.
"""

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.evaluate.judge import JudgeParams, judge_session
from workbench.evaluate.table import table_one
from workbench.matching.match import MatchParams, load_matches, match_session
from workbench.pipeline import PipelineParams, load_params, run_pipeline, stage_status
from workbench.reconstruct.mesh import Component
from workbench.reconstruct.run import ReconstructParams
from workbench.reconstruct.tracking import track_components
from workbench.reconstruct.tracks import load_tracks, save_tracks
from workbench.session import open_session
from workbench.session.truth import SessionTruth
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams

VOXEL = 0.03


def _truth_reconstruction(session):
    truth = SessionTruth(session)
    frames = []
    for t in range(session.n_frames):
        comps = []
        for a in range(len(truth.actors)):
            idx = truth.body_voxels(t, a, VOXEL)
            comps.append(Component.from_indices(idx, VOXEL, frame=t, label=a))
        frames.append(comps)
    tracks = track_components(frames, session.rate_hz)
    save_tracks(session, tracks, frames)
    # recorded as the default reconstruct stage of a session without footage (its matte source
    # resolves to the degraded truth), so that the pipeline takes these tracks as current
    session.record_stage("reconstruct", ReconstructParams(mattes="degraded").as_dict(), inputs=["mattes"],
                         outputs=["tracks", "tracks_voxels"])


@pytest.fixture(scope="module")
def session_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("match") / "s"
    params = SynthParams(scene=SceneParams(n_players=3, n_frames=60, seed=5, close_passes=0, out_of_library=0.34),
                         rig=RigParams(n_cameras=2, image_size=(160, 90), seed=5),
                         noise=NoiseParams(seed=5, unusable_rate=0.0, phantoms=0), rgb=False, workers=1)
    s, _ = synthesize_session(out, params, progress=False)
    _truth_reconstruction(s)
    return out


def test_match_session_saves_paths_and_matrices(session_path):
    s = open_session(session_path)
    r = match_session(s, MatchParams(), progress=False)
    s = open_session(session_path)
    m = load_matches(s)
    tr = load_tracks(s)
    assert r["tracks"] == len(tr.players()) == len(m.track_ids)
    lib = m.library()
    for tid in m.track_ids:
        for method in m.methods:
            st = m.state(method, tid)
            assert st.shape == (s.n_frames,) and st.min() >= 0 and st.max() < lib.n_states
        K = m.kld(tid)
        assert K.shape == (s.n_frames, lib.n_states) and np.isfinite(K).all()
        E = m.log_emission("action+pose", tid)
        assert np.allclose(np.logaddexp.reduce(E.astype(np.float64), axis=1), 0.0, atol=1e-3)
        assert m.keypose_score(tid).shape == (s.n_frames,)
        assert m.position(tid).shape == (s.n_frames, 3)
    # frame-first arrays, as every session array
    assert s.array("match_kld").shape[0] == s.n_frames
    with pytest.raises(KeyError):
        m.log_emission("shape", int(m.track_ids[0]))


def test_rematching_one_track_keeps_the_others(session_path):
    s = open_session(session_path)
    m0 = load_matches(s)
    ids = m0.track_ids.tolist()
    before = {t: m0.state("action+pose", t) for t in ids}
    K_other = m0.kld(ids[1])
    r = match_session(s, MatchParams(), track_ids=[ids[0]], progress=False)
    assert r["rematched"] == 1
    m1 = load_matches(open_session(session_path))
    for t in ids:
        assert np.array_equal(m1.state("action+pose", t), before[t])
    assert np.array_equal(m1.kld(ids[1]), K_other)


def test_clean_volumes_are_matched_well_and_ordered(session_path):
    s = open_session(session_path)
    judged = judge_session(s, params=JudgeParams(every=5))
    table = table_one(judged)["methods"]
    rates = {k: table[k]["in_library_hit_rate"] for k in ("shape", "action", "action+pose")}
    # clean shapes: the Markov methods are nearly always right on in-library players
    assert rates["action+pose"] >= 0.85, rates
    assert rates["action"] >= rates["shape"], rates
    assert table["action+pose"]["sync_error_frames_median"] <= 2
    # every judged row names its player and a label
    rows = judged["methods"]["action+pose"]
    assert {r["label"] for r in rows} <= {"exact", "near", "mirror", "miss"}
    assert len(rows) == 3 * len(range(0, s.n_frames, 5))
    assert open_session(session_path).json("judge")["every"] == 5


def test_evaluate_cli_json_has_the_table(session_path, capsys, tmp_path):
    assert main(["evaluate", str(session_path), "--json", "--out", str(tmp_path / "figs")]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for m in ("shape", "action", "action+pose"):
        assert {"exact", "near", "mirror", "hits", "misses", "hit_rate", "in_library_hit_rate"} <= set(d["methods"][m])
        r = d["methods"][m]
        assert r["hits"] == r["exact"] + r["near"] + r["mirror"]
        assert 0.0 <= r["hit_rate"] <= 1.0
    pngs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert any(p.startswith("lambda_") for p in pngs) and any(p.startswith("emission_") for p in pngs)


def test_pipeline_skips_current_stages_and_reruns_from(session_path):
    s = open_session(session_path)
    params = PipelineParams()
    # reconstruct was recorded by the fixture with other parameters: keep it, run from match
    rep = run_pipeline(s, params, from_stage="match", progress=False, log=None)
    assert rep["stages"]["reconstruct"].startswith("skipped")
    assert rep["stages"]["match"] == "ran" and rep["stages"]["evaluate"] == "ran"
    assert rep["table"]["methods"]["action+pose"]["hits"] >= 0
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
    _truth_reconstruction(open_session(path))  # the tracks of an earlier test may have been edited
    v0 = open_session(path).version("tracks")
    r = subprocess.run([sys.executable, "-c", KILLED_RUN, str(path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == -9, r.stderr[-2000:]
    s = open_session(path)  # loadable
    st = stage_status(s, PipelineParams())
    assert st["reconstruct"] == "current" and st["match"] == "current" and st["evaluate"] == "due"
    assert s.version("tracks") == v0
    rep = run_pipeline(s, PipelineParams(), progress=False, log=None)
    assert rep["stages"]["match"].startswith("skipped") and rep["stages"]["evaluate"] == "ran"
