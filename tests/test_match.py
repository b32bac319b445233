"""Matching over a session and the judge on it (the pipeline's stages: test_pipeline.py).

The fixture session is synthetic (ground truth, tiny images) and its "reconstruction" is
the true body volumes, tracked by the real tracker: the matching stages then see clean
shapes, so the methods' hit rates are meaningful and the test stays fast
(:func:`pipeline_sessions.matched_session`).
"""

import json

import numpy as np
import pytest
from pipeline_sessions import matched_session

from workbench.cli import main
from workbench.evaluate.judge import JudgeParams, judge_session
from workbench.evaluate.table import table_one
from workbench.matching.match import MatchParams, load_matches, match_session
from workbench.reconstruct.tracks import load_tracks
from workbench.session import open_session


@pytest.fixture(scope="module")
def session_path(tmp_path_factory):
    return matched_session(tmp_path_factory.mktemp("match") / "s")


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
        assert r["hit_rate"] == pytest.approx(r["hits"] / (r["hits"] + r["misses"]), abs=1e-4)
    pngs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert any(p.startswith("lambda_") for p in pngs) and any(p.startswith("emission_") for p in pngs)


def test_a_track_classed_clutter_gets_no_match_no_proxy_and_is_counted(session_path, tmp_path):
    """The analyst classes one player track clutter: the re-match drops it (the others' matches
    kept), it has no proxy, the judge does not judge it and Table 1 counts it."""
    import shutil

    from workbench.evaluate.table import format_table_one
    from workbench.reconstruct.tracks import load_track_classes, set_track_class, undo_correction
    from workbench.render.proxies import session_proxies

    shutil.copytree(session_path, tmp_path / "s")
    s = open_session(tmp_path / "s")
    m0 = load_matches(s)
    ids = [int(i) for i in m0.track_ids]
    assert [c.category for c in load_track_classes(s).values()] == ["player"] * len(ids)
    keep = {i: m0.state("action+pose", i) for i in ids[1:]}
    c = set_track_class(s, ids[0], "clutter")
    assert c.changed == [ids[0]] and c.rematch == []
    r = match_session(s, MatchParams(), track_ids=c.rematch, progress=False)
    assert r["tracks"] == len(ids) - 1 and r["rematched"] == 0
    m1 = load_matches(open_session(tmp_path / "s"))
    assert [int(i) for i in m1.track_ids] == ids[1:]
    for i in ids[1:]:
        assert np.array_equal(m1.state("action+pose", i), keep[i])
    prox = session_proxies(open_session(tmp_path / "s"), "action+pose")
    assert ids[0] not in [int(i) for i in prox.track_ids] and len(prox.track_ids) == len(ids) - 1
    judged = judge_session(open_session(tmp_path / "s"), params=JudgeParams(every=10), save=False)
    assert judged["tracks"]["clutter"] == 1 and judged["tracks"]["clutter_ids"] == [ids[0]]
    assert all(r["track_id"] != ids[0] for r in judged["methods"]["action+pose"])
    table = table_one(judged)
    assert table["tracks"]["matched"] == len(ids) - 1
    assert "1 clutter (no proxy, not judged)" in format_table_one(table)
    # undone: the track is a player again and the re-match gives it a match again
    s = open_session(tmp_path / "s")
    u = undo_correction(s)
    assert u.rematch == [ids[0]]
    match_session(s, MatchParams(), track_ids=u.rematch, progress=False)
    assert [int(i) for i in load_matches(open_session(tmp_path / "s")).track_ids] == ids
