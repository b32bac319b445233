"""`workbench study`: the histogram's options, the noise readings, the scoring helpers, Table 1's
out-of-library columns and the ordering line, the readings of equation 13."""


import json
from pathlib import Path

import numpy as np
import pytest

from workbench.evaluate.table import format_table_one, ordering_holds, table_one
from workbench.library.body import voxelize_body
from workbench.library.build import LibraryParams, build_library
from workbench.shape.histogram import largest_part, radial_scale, shape_histogram
from workbench.study.measures import apply_reading, auc_of, diagonal_rank, ground_truth

SMALL = LibraryParams(clips=("walk", "run"), rate_hz=25.0)   # 104 states, as test_measures


@pytest.fixture(scope="module")
def small_library():
    return build_library(SMALL)


@pytest.fixture(scope="module")
def body_points():
    from workbench.shape.measures import _library_clip

    c = _library_clip("walk", 25.0)
    return voxelize_body(c.skeleton, c.link_frames(), 0.02, 5).points()


# ---------------------------------------------------------------------------------------
# The histogram's options


def test_one_stray_voxel_rescales_the_farthest_voxel_histogram_only(body_points):
    """The paper's radial scale (farthest voxel at 1) moves most of the mass inwards for one
    stray voxel 3 m away; the 95th percentile and the fixed body scale hardly move, and the
    largest connected part drops the stray voxel."""
    fwd = [1.0, 0.0, 0.0]
    stray = np.vstack([body_points, body_points.mean(0) + [3.01, 0.0, 0.0]])
    l1 = {}
    for rad in ("max", "p95", "body"):
        l1[rad] = float(np.abs(shape_histogram(stray, fwd, radial=rad) - shape_histogram(body_points, fwd, radial=rad)).sum())
    assert l1["max"] > 0.5 and l1["p95"] < 0.05 and l1["body"] < 0.05, l1
    # the largest 26-connected part of a solid block with a stray voxel is the block
    block = (np.argwhere(np.ones((10, 8, 30), bool)) + 0.5) * 0.02 + [0.013, 0.0, 0.0]   # off the world lattice
    kept = largest_part(np.vstack([block, block[-1] + [0.0, 0.0, 0.06]]), 0.02)
    assert len(kept) == len(block) and np.allclose(np.sort(kept, 0), np.sort(block, 0))
    assert len(largest_part(np.vstack([block, block[-1] + [0.02, 0.02, 0.02]]), 0.02)) == len(block) + 1  # a corner joins
    # the default is the paper's reading, bit for bit
    assert np.array_equal(shape_histogram(body_points, fwd), shape_histogram(body_points, fwd, radial="max"))
    r = np.linalg.norm(body_points - body_points.mean(0), axis=1)
    assert radial_scale(r, "p95") == pytest.approx(np.percentile(r, 95)) and radial_scale(r, 0.7) == 0.7
    with pytest.raises(ValueError, match="radial scale"):
        radial_scale(r, "widest")


def test_shot_noise_readings(body_points):
    rng = np.random.default_rng(0)
    empty = np.zeros((40, 40, 40), bool)
    # impulse of density d: d / 2 forced occupied; flip: d flipped; surface: nothing without a body
    assert apply_reading(empty, "impulse", 0.4, rng).mean() == pytest.approx(0.2, abs=0.01)
    assert apply_reading(empty, "flip", 0.4, rng).mean() == pytest.approx(0.4, abs=0.01)
    assert not apply_reading(empty, "surface", 0.4, rng).any()
    block = np.zeros((30, 30, 30), bool)
    block[10:20, 10:20, 10:20] = True
    rough = apply_reading(block, "surface", 1.0, rng)
    assert rough[block].all() and rough.sum() > block.sum()
    grown = np.zeros_like(block)
    grown[9:21, 9:21, 9:21] = True
    assert not (rough & ~grown).any()      # only 26-neighbours of the body are turned on
    with pytest.raises(ValueError, match="reading"):
        apply_reading(block, "salt", 0.1, rng)


def test_scoring_helpers_on_a_known_case(small_library):
    L = small_library.histograms
    G, sigma, tau = ground_truth(L[:10], L)
    assert G[np.arange(10), np.arange(10)].all() and tau == pytest.approx(0.2 * sigma)
    # N = S exactly: the measures rank the true pairs first (AUC near 1)
    auc = auc_of(L[:10], L, G, measures=("euclidean", "chi2_1", "kld"))
    assert list(auc) == ["euclidean", "chi2_1", "kld"] and min(auc.values()) > 0.99, auc
    P = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 3.0], [2.0, 1.0, 5.0]])
    assert diagonal_rank(P) == pytest.approx((0 + 0 + 1.0) / 3)


# ---------------------------------------------------------------------------------------
# Table 1: out-of-library columns and the ordering claim


def _rows(labels_in, labels_out):
    return ([{"label": x, "in_library": True} for x in labels_in]
            + [{"label": x, "in_library": False} for x in labels_out])


def test_table_one_has_out_of_library_columns_and_reads_the_order_in_library():
    judged = {"every": 10, "methods": {
        "shape": _rows(["exact", "miss", "miss", "near"], ["near", "near"]),
        "action": _rows(["exact", "exact", "miss", "near"], ["miss", "miss"]),
        "action+pose": _rows(["exact", "exact", "mirror", "near"], ["miss", "miss"])}}
    t = table_one(judged)
    s, a, ap = (t["methods"][m] for m in ("shape", "action", "action+pose"))
    assert (s["hit_rate"], s["in_library_hit_rate"], s["out_of_library_hit_rate"]) == (round(4 / 6, 4), 0.5, 1.0)
    assert s["out_of_library"] == {"near": 2, "hits": 2, "misses": 0} and s["judged_out_of_library"] == 2
    assert ap["out_of_library_hit_rate"] == 0.0 and a["in_library_hit_rate"] == 0.75
    # over all frames shape (4/6) beats action (3/6) on its out-of-library nears; in library the order holds
    assert ordering_holds(t) is True and ordering_holds(t, key="hit_rate") is False
    text = format_table_one(t)
    assert "out-lib near" in text and "2/2" in text and "on in-library frames" in text and "holds" in text
    judged["methods"]["action+pose"] = _rows(["miss", "miss", "miss", "near"], [])
    assert ordering_holds(table_one(judged)) is False


# ---------------------------------------------------------------------------------------
# Readings of equation 13


def test_dense_viterbi_agrees_and_the_transition_boost_lands_on_the_scissor(small_library):
    from workbench.matching.markov import build_markov_model, dense_log_transitions, log_emission, near_scissor_states
    from workbench.matching.viterbi import viterbi
    from workbench.shape.distances import kld_matrix
    from workbench.study.boost import transition_bonus, viterbi_bonus

    lib = small_library
    model = build_markov_model(lib)
    rng = np.random.default_rng(1)
    walk = np.arange(lib.clip_start[0], lib.clip_start[1])
    H = lib.histograms[np.r_[walk, walk][:40]] + rng.random((40, lib.histograms.shape[1])).astype(np.float32) * 1e-3
    H /= H.sum(1, keepdims=True)
    E = log_emission(kld_matrix(H, lib.histograms), tau=0.5)
    logT = dense_log_transitions(model)
    ours, _ = viterbi_bonus(logT, E)
    ref, _ = viterbi(model, E)
    assert np.array_equal(ours, ref)
    # a huge transition boost at frame 20 for the left scissor: the path arrives there then
    left = near_scissor_states(model, 1, 0)
    bonus = transition_bonus([(20, "left")], len(E), model, 1e200, hit_window=0)
    st, _ = viterbi_bonus(logT, E, bonus)
    assert left[st[20]] and not near_scissor_states(model, 1, 1)[st[19]]



# ---------------------------------------------------------------------------------------
# `study conditions`: the condition sessions from one base recipe, cached


def test_condition_recipes_differ_where_they_should():
    from workbench.evaluate.conditions import BASE, CONDITIONS, condition_doc, condition_params

    bvh = "walk.bvh"
    docs = {n: condition_doc(n, BASE, bvh=bvh) for n in CONDITIONS}
    base = docs["base"]
    # the 6- and 8-camera conditions are the base scene and mattes carved from fewer cameras
    for n, k in (("6 cameras", 6), ("8 cameras", 4)):
        assert docs[n]["synth"] == base["synth"] and len(docs[n]["reconstruct"]["exclude"]) == k
    assert docs["1280x720"]["synth"]["rig"]["image_size"] == [1280, 720]
    assert docs["heavier matte noise"]["synth"]["noise"]["boundary_px"] == [2, 4]
    p = condition_params("12.5 Hz", **BASE)
    assert p.scene.rate_hz == 12.5 and p.scene.n_frames == BASE["frames"] // 2      # the same seconds
    assert docs["BVH motion"]["synth"]["scene"]["motions"] != base["synth"]["scene"]["motions"]
    assert len({json.dumps(d["synth"], sort_keys=True) for d in docs.values()}) == len(CONDITIONS) - 2
    with pytest.raises(ValueError, match="needs a BVH file"):
        condition_params("BVH motion", **BASE)


def test_study_conditions_makes_a_session_once_then_reuses_it(tmp_path, monkeypatch):
    """A tiny base (1 player, 4 cameras at 160 x 90, 4 frames): the first call synthesises the
    session and hands it to the pipeline; the second finds the same recipe's session and does
    not synthesise again; another recipe in the same folder is made again. (The pipeline is
    recorded, not run: the condition sessions' own run is the study's, README.)"""
    import workbench.pipeline as pipeline
    from workbench.evaluate.conditions import make_conditions
    from workbench.session import open_session

    calls = []

    def fake_run(session, params, **kw):
        calls.append((session.meta["study_condition"], params.reconstruct.exclude, params.judge.every))
        return {"seconds": {"reconstruct": 0.0}, "reconstruct": None}

    monkeypatch.setattr(pipeline, "run_pipeline", fake_run)
    base = {"players": 1, "frames": 4, "cameras": 12, "size": (160, 90), "seed": 1, "out_of_library": 0.0}
    first = make_conditions(tmp_path, ["base", "12.5 Hz", "8 cameras"], base=base, workers=1)
    assert [m["name"] for m in first] == ["base", "12.5 Hz", "8 cameras"] and all(m["made"] for m in first)
    assert calls == [("base", (), 1), ("12.5 Hz", (), 1), ("8 cameras", ("cam01", "cam04", "cam07", "cam10"), 1)]
    s = open_session(first[1]["session"])
    assert s.n_frames == 2 and s.rate_hz == 12.5 and s.stages["synth"]
    again = make_conditions(tmp_path, ["base", "12.5 Hz"], base=base, workers=1)
    assert not any(m["made"] for m in again) and len(calls) == 5
    other = make_conditions(tmp_path, ["base"], base={**base, "seed": 2}, workers=1)
    assert other[0]["made"] and open_session(other[0]["session"]).meta["study_condition_doc"]["base"]["seed"] == 2
    # a kept session that cannot be read (a truncated session.json) is made again, and the log says why
    (Path(other[0]["session"]) / "session.json").write_text('{"version": ')
    lines = []
    remade = make_conditions(tmp_path, ["base"], base={**base, "seed": 2}, workers=1, log=lines.append)
    assert remade[0]["made"] and any("cannot be reused" in line for line in lines), lines
    assert open_session(remade[0]["session"]).meta["study_condition"] == "base"
    # a synthesis interrupted while it renders (session.json written, no synth stage, no recipe)
    # is made again, and the log says so
    import workbench.synth.generate as generate

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(generate, "render_frame", interrupted)
        with pytest.raises(KeyboardInterrupt):
            make_conditions(tmp_path, ["base"], base={**base, "seed": 3}, workers=1)
    lines = []
    resumed = make_conditions(tmp_path, ["base"], base={**base, "seed": 3}, workers=1, log=lines.append)
    assert resumed[0]["made"] and any("interrupted synthesis" in line for line in lines), lines
    # a session the study did not make is never overwritten
    from workbench.errors import DataError

    s = open_session(remade[0]["session"])
    del s.meta["study_condition_doc"]
    s.save()
    with pytest.raises(DataError, match="study_condition_doc.*not overwritten"):
        make_conditions(tmp_path, ["base"], base={**base, "seed": 2}, workers=1)
    assert open_session(remade[0]["session"]).meta["study_condition"] == "base"


def test_two_sessions_of_one_condition_keep_a_row_each_in_the_gain_table():
    from types import SimpleNamespace

    from workbench.study.boost import condition_names
    from workbench.study.report import gain_table

    # the base of seed 4 and of seed 5: one name, two folders
    sessions = [SimpleNamespace(meta={"study_condition": "base"}, name="base", path=Path(f"/s{k}/sessions/base"))
                for k in (4, 5)] + [SimpleNamespace(meta={}, name="other", path=Path("/o"))]
    names = condition_names(sessions)
    assert names == ["base (/s4/sessions/base)", "base (/s5/sessions/base)", "other"]

    def rows(name, a, b):
        m = {"shape": {"in_library_hit_rate": 0.5}, "action": {"in_library_hit_rate": a}}
        return [{"name": name, "variant": "stored (b=1.2)", "judged_in_library": 10,
                 "methods": {**m, "action+pose": {"in_library_hit_rate": b}}},
                {"name": f"{name}, b=2.0", "variant": "b=2.0", "judged_in_library": 10,
                 "methods": {**m, "action+pose": {"in_library_hit_rate": b + 0.1}}}]

    text = gain_table({"conditions": rows(names[0], 0.5, 0.6) + rows(names[1], 0.7, 0.7)})
    lines = [ln for ln in text.splitlines() if ln.startswith("| base")]
    assert len(lines) == 2, text
    assert "+10.0" in lines[0] and "+20.0" in lines[0] and "+0.0" in lines[1] and "+10.0" in lines[1], text


def test_study_conditions_refuses_bad_input(tmp_path, capsys):
    from workbench.cli import main

    assert main(["study", "conditions", str(tmp_path / "o"), "--conditions", "base,foggy"]) == 2
    assert "unknown 'foggy'" in capsys.readouterr().err
    # an empty list is not "all seven"
    assert main(["study", "conditions", str(tmp_path / "o"), "--conditions", ","]) == 2
    assert "--conditions: no condition named" in capsys.readouterr().err
    # options of one subcommand are not silently dropped by another
    assert main(["study", "boost", str(tmp_path / "o"), "--seed", "3"]) == 2
    assert "--seed: options of `study conditions` only" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "o"), "--out", str(tmp_path / "r")]) == 2
    assert "--out: `study conditions` writes" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "o"), "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "o"), "--conditions", "12.5 Hz", "--frames", "1"]) == 2
    assert "at least 2" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "o")]) == 2
    assert "--bvh FILE is needed" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "o"), "--bvh", str(tmp_path / "none.bvh")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["study", "conditions", str(tmp_path / "a"), str(tmp_path / "b"), "--conditions", "base"]) == 2
    assert "one output folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_camera_conditions_copy_the_base_synthesis_instead_of_making_it_again(tmp_path, monkeypatch):
    """The 8-camera condition is the base scene carved from fewer cameras: its session is the
    base session's synthesis, copied (the generator runs once), holding the bytes a synthesis
    of its own parameters writes, and none of the base's pipeline results."""
    import hashlib

    import workbench.pipeline as pipeline
    import workbench.synth.generate as generate
    from workbench.evaluate.conditions import condition_params, make_conditions
    from workbench.session import open_session

    def fake_run(session, params, **kw):      # the base's pipeline leaves a result behind
        if session.meta["study_condition"] == "base":
            session.put_array("cvh_stand_in", np.arange(4))
            session.record_stage("cvh", {}, outputs=["cvh_stand_in"])
        return {"seconds": {"reconstruct": 0.0}, "reconstruct": None}

    made = []
    real = generate.synthesize_session
    monkeypatch.setattr(generate, "synthesize_session", lambda out, *a, **k: made.append(out) or real(out, *a, **k))
    monkeypatch.setattr(pipeline, "run_pipeline", fake_run)
    base = {"players": 1, "frames": 4, "cameras": 12, "size": (160, 90), "seed": 1, "out_of_library": 0.0}
    got = make_conditions(tmp_path / "c", ["8 cameras", "base"], base=base, workers=1)
    assert [m["name"] for m in got] == ["8 cameras", "base"] and len(made) == 1
    assert got[0]["made"] and got[0]["derived"] and not got[1]["derived"] and "derive" in got[0]["seconds"]
    s = open_session(got[0]["session"])
    assert s.meta["study_condition"] == "8 cameras" and s.name == "8-cameras" and set(s.stages) == {"synth"}
    assert not s.has("cvh_stand_in") and open_session(got[1]["session"]).has("cvh_stand_in")
    direct, _ = real(tmp_path / "direct", condition_params("8 cameras", workers=1, **base), progress=False)

    def digest(session, name):
        return hashlib.sha256(np.ascontiguousarray(session.array(name)[:]).tobytes()).hexdigest()

    assert sorted(direct.array_names) == sorted(s.array_names)
    for name in direct.array_names:
        assert digest(s, name) == digest(direct, name), name
    docs = [json.loads((p / "session.json").read_text()) for p in (Path(got[0]["session"]), direct.path)]
    assert docs[0]["cameras"] == docs[1]["cameras"] and docs[0]["cameras_true"] == docs[1]["cameras_true"]
    # a second run reuses both; the pipeline's own results are its to redo
    again = make_conditions(tmp_path / "c", ["base", "8 cameras"], base=base, workers=1)
    assert not any(m["made"] for m in again) and len(made) == 1
