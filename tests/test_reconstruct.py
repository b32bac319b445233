"""`workbench reconstruct` end to end on a small synthetic session."""

import dataclasses
import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.reconstruct.cvh import CVHParams
from workbench.reconstruct.hull import Hull
from workbench.reconstruct.run import ReconstructParams, reconstruct_session, truth_volume_kept
from workbench.session import open_session


@pytest.fixture(scope="module")
def session_path(tiny_session):
    # its own copy: the tests below reconstruct into it
    return tiny_session(players=4, cameras=8, frames=6, size=(960, 540), seed=1, copy=True)


def test_truth_volume_kept():
    body = np.argwhere(np.ones((4, 4, 10), bool))
    hull = Hull(0.02, np.concatenate([body[:20], body[:20] + [50, 0, 0]]))
    r = truth_volume_kept(hull, [body])
    assert r["kept"] == pytest.approx(20 / 160) and r["excess"] == pytest.approx(20 / 160)


@pytest.mark.slow
def test_reconstruct_cli_json(session_path, capsys):
    rc = main(["reconstruct", str(session_path), "--json", "--workers", "1", "--eval-every", "3",
               "--true-mattes"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # exact mattes and the given (1-2 px) calibration: the conservative hull keeps nearly all
    assert rep["conservative"]["truth_volume_kept"] > 0.95
    assert rep["conservative"]["truth_volume_kept"] > rep["classic"]["truth_volume_kept"]
    # the worst evaluated frame (frames 0 and 3 of 6): no better than the mean, and one of them
    c = rep["conservative"]
    assert c["frames"] == 2 and c["truth_volume_kept_min_frame_t"] in (0, 3)
    assert c["truth_volume_kept_min_body"] <= c["truth_volume_kept_min_frame"] <= c["truth_volume_kept"]
    assert {"id_switches", "merged_frames"} <= set(rep["tracks"])
    s = open_session(session_path)
    doc = s.json("tracks")
    assert s.has("tracks_voxels") and "reconstruct" in s.stages
    frames = s.json("cvh_frames")
    assert len(frames) == 6
    # the per-region consensus is off by default: nothing overruled
    assert rep["consensus_overrules"] == 0 and all(f["overruled"] == [] for f in frames)
    assert len(doc["label"]) == 6


@pytest.mark.slow
def test_reconstruct_with_the_consensus(session_path):
    # the per-region consensus only adds voxels: never less of the truth, never less excess
    base = ReconstructParams(mattes="degraded", eval_every=2)
    off = reconstruct_session(open_session(session_path), base, progress=False, workers=1)
    on = reconstruct_session(open_session(session_path), dataclasses.replace(base, cvh=CVHParams(consensus=True)),
                             progress=False, workers=1)
    s = open_session(session_path)
    frames = s.json("cvh_frames")  # of the last run, the one with the consensus
    assert on["conservative"]["truth_volume_kept"] >= off["conservative"]["truth_volume_kept"]
    assert on["conservative"]["excess_volume_ratio"] >= off["conservative"]["excess_volume_ratio"]
    assert on["classic"] == off["classic"]  # the classic hull has no consensus
    assert on["consensus_overrules"] == sum(len(f["overruled"]) for f in frames)
    assert on["consensus_frames"] == sum(bool(f["overruled"]) for f in frames)
    assert all(o["camera"] in s.camera_names and 0 < o["share"] <= 1 and o["widen_px"] > 0
               for f in frames for o in f["overruled"])
    assert off["consensus_overrules"] == 0


@pytest.mark.slow
def test_reconstruct_degraded_and_text(session_path, capsys):
    rc = main(["reconstruct", str(session_path), "--workers", "1", "--eval-every", "5"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "conservative" in out and "tracks:" in out


def test_figure2(session_path, tmp_path, offscreen):
    pytest.importorskip("pyvista")
    from workbench.render.figures import figure2

    r = figure2(open_session(session_path), tmp_path / "fig2.png", t=2, mattes="true")
    assert (tmp_path / "fig2.png").stat().st_size > 20_000
    assert r["kept"]["conservative"] >= r["kept"]["classic"]
    # by default the figure carves the mattes the session's hull was carved from
    s = open_session(session_path)
    params = s.stages.get("reconstruct", {}).get("params", {})
    s.record_stage("reconstruct", {**params, "mattes": "degraded"})
    assert figure2(s, tmp_path / "fig2d.png", t=2)["mattes"] == "degraded"
    s.record_stage("reconstruct", {**params, "mattes": "true"})
    t = figure2(s, tmp_path / "fig2t.png", t=2)
    assert t["mattes"] == "true" and t["kept"] == r["kept"]


@pytest.mark.slow
def test_reconstruct_analyst_exclusion(session_path, capsys):
    name = open_session(session_path).camera_names[1]
    rc = main(["reconstruct", str(session_path), "--json", "--workers", "1", "--eval-every", "3",
               "--exclude", f"{name}:2:4"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    cf = rep["camera_faults"]
    assert cf["analyst"] == [{"camera": name, "start": 2, "stop": 4}]
    # no unusable windows in this session: nothing found, nothing to find
    assert cf["detected"] == [] and cf["recall"] is None and cf["truth_camera_frames"]["wrong_framing"] == 0
    s = open_session(session_path)
    for f in s.json("cvh_frames"):
        left_out = 2 <= f["t"] < 4
        assert (name in f["excluded"]) == left_out
        assert ([c["reason"] for c in f["cameras"] if c["camera"] == name] == ["analyst"]) == left_out
    assert s.stages["reconstruct"]["params"]["exclude"] == [f"{name}:2:4"]
    # a camera the session does not have: a clear error naming the field, nothing carved
    assert main(["reconstruct", str(session_path), "--json", "--exclude", "nosuchcam:1:2"]) == 2
    err = capsys.readouterr().err
    assert "reconstruct.exclude" in err and "nosuchcam" in err


def test_exclusion_from_a_parameter_file(tmp_path):
    from workbench.errors import DataError
    from workbench.pipeline import load_params

    f = tmp_path / "p.toml"
    f.write_text('[reconstruct]\nexclude = ["cam03:10:40", "cam05"]\n')
    assert load_params(f).reconstruct.exclude == ("cam03:10:40", "cam05")
    f.write_text('[reconstruct]\nexclude = ["cam03:40:10"]\n')
    with pytest.raises(DataError, match="reconstruct.exclude"):
        load_params(f)
