"""Track classes (workbench.reconstruct.track_class): player, ball or clutter; the analyst's
override, kept through re-classification and undone like a correction; the CLI."""

import json
import shutil

import numpy as np
import pytest
from voxel_shapes import cylinder

from workbench.cli import main
from workbench.reconstruct.hull import Hull
from workbench.reconstruct.mesh import connected_components
from workbench.reconstruct.track_class import (
    ClassParams,
    classes_to_json,
    classify_tracks,
    component_tops,
    track_features,
)
from workbench.reconstruct.tracking import track_components
from workbench.reconstruct.tracks import (
    classify_session,
    correct_tracks,
    corrections,
    load_track_classes,
    player_columns,
    save_tracks,
    set_track_class,
    track_voxels,
    undo_correction,
)

V = 0.05
RATE = 25.0
T = 30


# what each body is, where it is at frame t, its radius and height (m), the frames it is seen
BODIES = {
    "runner": (lambda s: (-3.0 + 5 * s, 0.0), 0.25, 1.8, range(T)),              # 5 m in 1.2 s
    "standing player": (lambda s: (10.0, 5.0), 0.25, 1.75, range(T)),          # still, on the pitch
    "steward": (lambda s: (0.0, 35.6), 0.25, 1.8, range(T)),                   # still, 1.6 m off the pitch
    "low phantom": (lambda s: (-10.0 + 0.3 * s, -5.0), 0.35, 0.8, range(T)),   # a drifting patch
    "fragment": (lambda s: (20.0, -8.0), 0.25, 1.8, range(8)),                 # seen for 8 frames
    "still phantom": (lambda s: (-20.0, 10.0), 0.3, 1.4, range(T)),            # a still column, 1.4 m
}
EXPECTED = {"runner": "player", "standing player": "player", "steward": "clutter", "low phantom": "clutter",
            "fragment": "clutter", "still phantom": "clutter"}


def _frames():
    out = []
    for t in range(T):
        s = t / (T - 1)
        parts = [cylinder(*where(s), r, h) for where, r, h, seen in BODIES.values() if t in seen]
        out.append(connected_components(Hull(V, np.unique(np.concatenate(parts), axis=0)), frame=t))
    return out


def _names(tracks):
    """track id -> body name, by the first observed centroid."""
    out = {}
    for p in range(tracks.n_tracks):
        t = int(np.flatnonzero(tracks.label[:, p] >= 0)[0])
        c = tracks.centroid[t, p, :2]
        out[int(tracks.ids[p])] = min(BODIES, key=lambda n: np.linalg.norm(np.subtract(BODIES[n][0](t / (T - 1)), c)))
    return out


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A session folder whose tracks were stored as ``reconstruct`` stores them (classes and
    the components' summaries), the frames and the tracks."""
    from workbench.capture.camera import Camera, CameraSequence
    from workbench.session import create_session

    frames = _frames()
    tr = track_components(frames, RATE)
    cams = [CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * T)]
    path = tmp_path_factory.mktemp("classes") / "s"
    s = create_session(path, cams, rate_hz=RATE)
    classes = classify_tracks(tr, component_tops(tr, frames))
    save_tracks(s, tr, frames, classes=classes_to_json(classes, ClassParams()))
    s.put_json("cvh_frames", [{"t": t, "components": [c.as_dict() for c in f]} for t, f in enumerate(frames)])
    return path, frames, tr


@pytest.fixture
def session(made, tmp_path):
    from workbench.session import open_session

    shutil.copytree(made[0], tmp_path / "s")
    return open_session(tmp_path / "s")


def test_players_stewards_phantoms_and_fragments_are_told_apart(made):
    _, frames, tr = made
    names = _names(tr)
    assert sorted(names.values()) == sorted(BODIES)
    classes = classify_tracks(tr, component_tops(tr, frames))
    assert {names[i]: c.category for i, c in classes.items()} == EXPECTED
    why = {names[i]: c.reason for i, c in classes.items()}
    assert "steward" in why["steward"] and "too low for" in why["low phantom"] and "fragment" in why["fragment"]
    assert "too low to be standing" in why["still phantom"]
    f = track_features(tr, component_tops(tr, frames))
    by = {names[i]: x for i, x in f.items()}
    assert by["runner"].speed_m_s == pytest.approx(5 / 1.16, rel=0.1)
    assert by["standing player"].speed_m_s < 0.05 and by["standing player"].off_pitch_m == 0.0
    assert by["steward"].off_pitch_m == pytest.approx(1.6, abs=0.05)
    assert by["low phantom"].height_m == pytest.approx(0.8, abs=V)
    # without the components' tops the height rule cannot apply; the others still do
    blind = {names[i]: c.category for i, c in classify_tracks(tr).items()}
    assert blind == {**EXPECTED, "low phantom": "player", "still phantom": "player"}
    # the stored classes are the same, and matching takes the player columns only
    assert {names[i]: c.category for i, c in load_track_classes(_open(made)).items()} == EXPECTED
    cols = player_columns(tr, classes)
    assert sorted(names[int(tr.ids[p])] for p in cols) == ["runner", "standing player"]


def _open(made):
    from workbench.session import open_session

    return open_session(made[0])


def test_an_override_survives_reclassification_and_corrections_and_undo_restores(session):
    names = {v: k for k, v in _names(track_voxels(session).tracks).items()}
    steward, phantom = names["steward"], names["low phantom"]
    before = session.file("tracks").read_bytes()
    r = set_track_class(session, steward, "player")
    assert r.kind == "class" and r.changed == [steward] and r.rematch == [steward]
    assert "classifier: clutter" in r.description
    c = classify_session(session, ClassParams(still_speed_m_s=0.1))   # thresholds change: the override stays
    assert c[steward].category == "player" and c[steward].auto == "clutter" and c[steward].override == "player"
    assert load_track_classes(session)[steward].category == "player"
    # a correction of the tracks keeps the overrides of the identities that remain
    correct_tracks(session, "delete", phantom)
    assert load_track_classes(session)[steward].override == "player"
    assert [e["kind"] for e in corrections(session)] == ["class", "delete"]
    undo_correction(session)
    u = undo_correction(session)
    assert u.changed == [steward] and u.rematch == []
    got = load_track_classes(session)
    assert got[steward].category == "clutter" and got[steward].override is None
    # the document is as it was before the override, but for the re-classification's
    # thresholds (kept: it is not a correction) and the reasons that quote them
    doc, was = session.json("tracks"), json.loads(before)
    assert doc["classes"]["params"]["still_speed_m_s"] == 0.1 and "< 0.1" in doc["classes"]["reason"][str(steward)]
    for k in ("params", "reason"):
        doc["classes"][k] = was["classes"][k]
    assert doc == was
    with pytest.raises(ValueError, match="unknown class"):
        set_track_class(session, steward, "referee")
    with pytest.raises(KeyError):
        set_track_class(session, 999, "clutter")
    assert corrections(session) == []


def test_cli_classifies_sets_and_undoes(session, capsys):
    names = {v: k for k, v in _names(track_voxels(session).tracks).items()}
    steward = names["steward"]
    assert main(["tracks", str(session.path), "classify", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["counts"] == {"player": 2, "ball": 0, "clutter": 4} and out["set"] == [] and out["truth"] is None
    row = next(r for r in out["classes"] if r["id"] == steward)
    assert row["class"] == "clutter" and row["override"] is None and row["features"]["off_pitch_m"] > 1
    assert main(["tracks", str(session.path), "classify", "--set", f"{steward}=player", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["counts"]["player"] == 3 and out["set"][0]["kind"] == "class" and out["set"][0]["changed"] == [steward]
    assert main(["tracks", str(session.path), "classify"]) == 0
    text = capsys.readouterr().out
    assert f"{steward:4d} player*  clutter" in text and "analyst's class" in text
    assert main(["tracks", str(session.path), "list", "--json"]) == 0
    listed = {r["id"]: r["class"] for r in json.loads(capsys.readouterr().out)["tracks"]}
    assert listed[steward] == "player" and sorted(listed.values()).count("clutter") == 3
    assert main(["tracks", str(session.path), "undo"]) == 0
    capsys.readouterr()
    from workbench.session import open_session

    assert load_track_classes(open_session(session.path))[steward].category == "clutter"
    before = open_session(session.path).file("tracks").read_bytes()
    assert main(["tracks", str(session.path), "classify", "--set", "999=clutter"]) == 2
    assert "no track 999" in capsys.readouterr().err
    assert main(["tracks", str(session.path), "classify", "--set", f"{steward}=referee"]) == 2
    assert "ID=CLASS" in capsys.readouterr().err
    assert open_session(session.path).file("tracks").read_bytes() == before


def test_renders_dim_clutter_and_do_not_label_it(made):
    from workbench.render.hull_view import cvh_meshes, label_points
    from workbench.render.style import CLUTTER_COLOUR, PALETTE, track_colour

    s = _open(made)
    names = _names(made[2])
    comps = cvh_meshes(s, 5, meshes=False)
    kinds = {names[d["track_id"]]: d["kind"] for d in comps}
    assert kinds == EXPECTED
    assert track_colour(3, "clutter") == CLUTTER_COLOUR and CLUTTER_COLOUR not in PALETTE
    labelled = {names[tid] for tid, _, _ in label_points(s, 5, None, comps, made[2])}
    assert labelled == {"runner", "standing player"}


def test_scored_against_the_truth_of_a_tiny_synthetic_session_with_a_steward_and_a_phantom(tiny_session, capsys):
    """A tiny synthetic session (tests/conftest.py) whose hull is the true bodies plus a
    steward standing on the run-off and a phantom volume drifting near the play, both
    recorded in its meta as the generator records its phantoms: the classes match what
    the tracks truly follow, and ``classify --json`` scores them so."""
    from workbench.reconstruct.track_truth import evaluate_track_classes, true_track_roles
    from workbench.session import open_session
    from workbench.session.truth import SessionTruth
    from workbench.synth.generate import SynthParams
    from workbench.synth.noise import NoiseParams
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    n = 12
    path = tiny_session(params=SynthParams(scene=SceneParams(n_players=2, n_frames=n, seed=3),
                                           rig=RigParams(n_cameras=2, image_size=(160, 90), seed=3),
                                           noise=NoiseParams(seed=3, unusable_rate=0.0, phantoms=0),
                                           rgb=False, workers=1), copy=True)
    s = open_session(path)
    truth = SessionTruth(s)
    centre = truth.truth.root[0, :, :2].mean(0)
    steward = np.array([centre[0], 35.5])
    ghost0, ghost1 = centre + [6.0, 4.0], centre + [6.1, 4.1]
    frames = []
    for t in range(n):
        parts = [truth.body_voxels(t, a, V) for a in range(len(truth.actors))]
        g = ghost0 + (ghost1 - ghost0) * t / (n - 1)
        parts += [cylinder(*steward, 0.25, 1.8), cylinder(*g, 0.35, 1.0)]
        idx = np.unique(np.concatenate(parts), axis=0)
        frames.append(connected_components(Hull(V, idx), frame=t))
    tr = track_components(frames, s.rate_hz)
    s.meta["phantoms"] = [{"kind": "steward", "start": [*steward, 0.0], "end": [*steward, 0.0]},
                          {"kind": "ghost", "start": [*ghost0, 0.0], "end": [*ghost1, 0.0]}]
    save_tracks(s, tr, frames)
    s.put_json("cvh_frames", [{"t": t, "components": [c.as_dict() for c in f]} for t, f in enumerate(frames)])
    s.save()
    roles = true_track_roles(tr, truth.truth.root, [a.role for a in truth.actors], s.meta["phantoms"])
    assert sorted(roles.values()) == sorted([a.role for a in truth.actors] + ["steward", "ghost"])
    classes = classify_session(s)
    score = evaluate_track_classes(classes, roles)
    assert score["accuracy"] == 1.0, score["wrong"]
    assert {roles[i]: c.category for i, c in classes.items() if roles[i] in ("steward", "ghost")} == \
        {"steward": "clutter", "ghost": "clutter"}
    capsys.readouterr()
    assert main(["tracks", str(path), "classify", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["truth"]["accuracy"] == 1.0 and out["counts"]["clutter"] == 2
    assert out["truth"]["per_role"]["steward"] == {"n": 1, "correct": 1, "classes": {"clutter": 1}}
