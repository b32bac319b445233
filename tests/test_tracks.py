"""The tracks document (workbench.reconstruct.tracks): JSON, voxel accessor, corrections, undo, CLI."""

import hashlib
import json
import shutil

import numpy as np
import pytest
from voxel_shapes import cylinder

from workbench.cli import main
from workbench.errors import DataError
from workbench.reconstruct.hull import Hull
from workbench.reconstruct.mesh import connected_components
from workbench.reconstruct.tracking import track_components
from workbench.reconstruct.tracks import (
    MERGED,
    Tracks,
    changed_track_ids,
    correct_tracks,
    corrections,
    load_component_voxels,
    load_tracks,
    save_tracks,
    track_voxels,
    undo_correction,
)

V = 0.05
RATE = 25.0
T = 24


def _frames():
    """Two players crossing (merged around frame 12), a third walking with a gap (frames 6-9)."""
    out = []
    for t in range(T):
        s = t / (T - 1)
        pos = [(-2.5 + 5 * s, 0.0), (2.5 - 5 * s, 0.2)]
        if not 6 <= t <= 9:
            pos.append((6.0, -3 + 2 * s))
        idx = np.unique(np.concatenate([cylinder(x, y) for x, y in pos]), axis=0)
        out.append(connected_components(Hull(V, idx), frame=t))
    return out


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A session folder with tracks and voxels (and matches recorded from them), and the frames."""
    from workbench.capture.camera import Camera, CameraSequence
    from workbench.session import create_session

    frames = _frames()
    tr = track_components(frames, RATE)
    assert tr.n_tracks == 3 and np.any(tr.flags & MERGED)
    cams = [CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * T)]
    path = tmp_path_factory.mktemp("tracks") / "s"
    s = create_session(path, cams, rate_hz=RATE)
    save_tracks(s, tr, frames)
    s.record_stage("reconstruct", {}, outputs=["tracks", "tracks_voxels"])
    s.put_json("matches", {"tracks": [int(i) for i in tr.ids], "tracks_version": s.version("tracks")})
    s.record_stage("match", {}, inputs=["tracks"], outputs=["matches"])
    return path, frames


@pytest.fixture
def session(made, tmp_path):
    from workbench.session import open_session

    shutil.copytree(made[0], tmp_path / "s")
    return open_session(tmp_path / "s")


def _snapshot(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".session.lock"}


# ----------------------------------------------------------------------------- the type and its JSON


def test_json_round_trip_is_exact(session):
    doc = session.json("tracks")
    tr = Tracks.from_json(json.loads(json.dumps(doc)))
    again = tr.to_json()
    for k, v in again.items():
        assert json.dumps(v) == json.dumps(doc[k]), k
    back = load_tracks(session)
    np.testing.assert_array_equal(back.label, tr.label)
    np.testing.assert_array_equal(back.centroid, tr.centroid)
    back.label[:] = -7                                  # the caller's copy: nothing stored changes
    assert (load_tracks(session).label != -7).all()


def test_a_cut_short_document_names_its_field():
    doc = json.loads(json.dumps(Tracks(RATE, [0, 1], ["player", "player"], np.zeros((4, 2)), np.zeros((4, 2, 3)),
                                       np.ones((4, 2)), np.ones((4, 2)), np.zeros((4, 2, 3)),
                                       np.ones((4, 2))).to_json()))
    cut = dict(doc, label=doc["label"][:3])
    with pytest.raises(DataError, match=r"tracks.v7.json: field 'label' does not hold 4 x 2 values"):
        Tracks.from_json(cut, "tracks.v7.json")
    with pytest.raises(DataError, match="field 'component_volume' is missing"):
        Tracks.from_json({k: v for k, v in doc.items() if k != "component_volume"}, "x")
    with pytest.raises(DataError, match="field 'schema'"):
        Tracks.from_json({"schema": "other"}, "x")


def test_tracks_that_use_no_component_are_stored_and_read_back(made, tmp_path):
    """A scene whose tracker kept no track (a tiny scene, or clutter only) once wrote
    ``voxels.voxel: null`` and then failed to read its own document (float(None))."""
    from workbench.capture.camera import Camera, CameraSequence
    from workbench.session import create_session, open_session

    frames = made[1]
    none = Tracks(RATE, [], [], np.zeros((T, 0), np.int32), np.zeros((T, 0, 3)), np.zeros((T, 0)),
                  np.zeros((T, 0), np.int32), np.zeros((T, 0, 3)), np.zeros((T, 0)))
    cams = [CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * T)]
    s = create_session(tmp_path / "empty", cams, rate_hz=RATE)
    save_tracks(s, none, frames)
    s.save()
    acc = track_voxels(open_session(tmp_path / "empty"))
    assert acc.tracks.n_tracks == 0 and acc.voxel == V and acc.frame(0) == {}
    bad = dict(s.json("tracks"))
    bad["voxels"] = dict(bad["voxels"], voxel=None, index=[[0, 0, 0, 1]])
    s.put_json("tracks", bad)
    with pytest.raises(DataError, match=r"tracks.*field 'voxels'.*'voxel' is null but the index has rows"):
        track_voxels(s)


# ----------------------------------------------------------------------------- the voxel accessor


def _old_load_component_voxels(session, t, p, name="tracks"):
    """The function this accessor replaces (workbench.reconstruct.tracking before issue 19)."""
    doc = session.json(name)
    lab = doc["label"][t][p]
    vox = doc.get("voxels")
    if lab < 0 or vox is None:
        return np.zeros((0, 3), np.int32)
    for ft, fl, s, e in vox["index"]:
        if ft == t and fl == lab:
            return np.asarray(session.array(vox["array"])[s:e], np.int32)
    raise KeyError(f"frame {t} component {lab} not stored")


def test_voxel_accessor_gives_the_old_functions_voxels(session, made):
    frames = made[1]
    acc = track_voxels(session)
    assert track_voxels(session) is acc                # the index is built once per stored version
    assert acc.voxel == V and acc.has_voxels
    n = 0
    for t in range(T):
        whole = acc.frame(t)
        for p in range(acc.tracks.n_tracks):
            old = _old_load_component_voxels(session, t, p)
            new = load_component_voxels(session, t, p)
            assert new.dtype == old.dtype == np.int32
            np.testing.assert_array_equal(new, old)
            np.testing.assert_array_equal(acc.track(t, p), old)
            lab = int(acc.tracks.label[t, p])
            if lab >= 0:
                np.testing.assert_array_equal(whole[lab], old)
                np.testing.assert_array_equal(acc.component(t, lab), frames[t][lab].indices)
                n += 1
        assert sorted(whole) == sorted(acc.labels(t))
    assert n > 2 * T
    assert len(acc.component(0, 99)) == 0 and len(acc.component(0, -1)) == 0
    some = acc.labels(3)[:1]
    assert list(acc.frame(3, some)) == some


def test_shapes_are_stored_first_and_read_apart(made, tmp_path):
    """With ``shapes`` (each component's part the matching reads: a keyed hull's components
    without the voxels given back) :func:`save_tracks` stores each component whole, its
    shape first, and :meth:`TrackVoxels.frame` gives either; the index rows stay
    ``[frame, label, start, stop]``. Without shapes the document has no ``shape_stop`` and
    a shape is the whole component."""
    from workbench.capture.camera import Camera, CameraSequence
    from workbench.reconstruct.mesh import Component
    from workbench.session import create_session

    frames = made[1]
    tr = track_components(frames, RATE)
    # each component's shape: all but its top layer
    shapes = [[Component.from_indices(c.indices[c.indices[:, 2] < c.indices[:, 2].max()], c.voxel, c.frame, c.label)
               for c in f] for f in frames]
    cams = [CameraSequence.from_cameras([Camera.look_at([0, -30, 10], [0, 0, 0], 500, (64, 48), name="c0")] * T)]
    s = create_session(tmp_path / "s", cams, rate_hz=RATE)
    save_tracks(s, tr, frames, shapes=shapes)
    doc = s.json("tracks")
    assert len(doc["voxels"]["shape_stop"]) == len(doc["voxels"]["index"])
    assert all(len(row) == 4 for row in doc["voxels"]["index"])
    acc = track_voxels(s)
    key = lambda a: sorted(map(tuple, a.tolist()))  # noqa: E731
    for t in (0, 12, 23):
        whole, part = acc.frame(t), acc.frame(t, shape=True)
        assert sorted(whole) == sorted(part) and whole
        for lab in whole:
            assert key(whole[lab]) == key(frames[t][lab].indices)
            assert key(part[lab]) == key(shapes[t][lab].indices) and len(part[lab]) < len(whole[lab])
    save_tracks(s, tr, frames)
    assert "shape_stop" not in s.json("tracks")["voxels"]
    acc = track_voxels(s)
    assert key(acc.frame(5, shape=True)[acc.labels(5)[0]]) == key(acc.frame(5)[acc.labels(5)[0]])
    bad = [[Component.from_indices(c.indices + [0, 0, 1], c.voxel, c.frame, c.label) for c in f] for f in frames]
    with pytest.raises(ValueError, match="outside its component"):
        save_tracks(s, tr, frames, shapes=bad)


# ----------------------------------------------------------------------------- corrections


def _dashboard_correct(doc_old, kind, a, b=None, t=None):
    """How dashboard/shared.py built corrected tracks by hand before correct_tracks (its `correct`)."""
    old = Tracks.from_json(doc_old)
    pa = old.index(a)
    if kind == "merge":
        new = old.merge(pa, old.index(b))
    elif kind == "split":
        new = old.split(pa, int(t))
    elif kind == "swap":
        new = old.swap(pa, old.index(b), int(t))
    else:
        new = old.delete(pa)
    doc = new.to_json()
    if doc_old.get("voxels") is not None:
        doc["voxels"] = doc_old["voxels"]
    doc["corrections"] = list(doc_old.get("corrections", [])) + [
        {"kind": kind, "a": int(a), "b": None if b is None else int(b), "t": None if t is None else int(t)}]
    return doc


def _without_log_extras(doc):
    out = dict(doc)
    out["corrections"] = [{k: v for k, v in e.items() if k in ("kind", "a", "b", "t")}
                          for e in doc.get("corrections", [])]
    return json.dumps(out, sort_keys=True)


CASES = [("merge", 0, 2, None), ("split", 1, None, 15), ("swap", 0, 1, 14), ("delete", 0, None, None),
         ("delete", 2, None, None)]


@pytest.mark.parametrize("kind,a,b,t", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_each_correction_as_the_dashboard_made_it_and_undo_restores_the_document(session, kind, a, b, t):
    from workbench.session.staleness import stale_inputs

    before = session.json("tracks")
    v = session.version("tracks")
    acc = track_voxels(session)
    assert not stale_inputs(session, "matches")
    r = correct_tracks(session, kind, a, b, t)
    after = session.json("tracks")
    assert session.version("tracks") == v + 1
    assert _without_log_extras(after) == _without_log_extras(_dashboard_correct(before, kind, a, b, t))
    assert after["voxels"] == before["voxels"]
    np.testing.assert_array_equal(load_tracks(session).label, r.tracks.label)
    assert track_voxels(session) is not acc and track_voxels(session).tracks.n_tracks == r.tracks.n_tracks
    assert r.changed == changed_track_ids(Tracks.from_json(before), r.tracks) and r.changed
    assert set(r.rematch) <= set(r.changed) & {int(i) for i in r.tracks.ids}
    log = corrections(session)
    assert [e["kind"] for e in log] == [kind] and "undo" not in log[0] and log[0]["description"] == r.description
    why = stale_inputs(session, "matches")                 # as after a dashboard correction
    assert why and why[0][1] == "tracks"
    u = undo_correction(session)
    assert session.version("tracks") == v + 2
    assert json.dumps(session.json("tracks")) == json.dumps(before)          # exactly as it was
    assert u.description == "undid: " + r.description and sorted(u.changed) == sorted(r.changed)
    with pytest.raises(ValueError, match="nothing to undo"):
        undo_correction(session)


def test_corrections_stack_and_undo_in_order(session):
    docs = [json.dumps(session.json("tracks"))]
    r1 = correct_tracks(session, "split", 0, t=10)
    docs.append(json.dumps(session.json("tracks")))
    new = int(r1.tracks.ids[-1])
    assert new == 3 and "track 3" in r1.description
    correct_tracks(session, "swap", new, 1, 16)
    docs.append(json.dumps(session.json("tracks")))
    correct_tracks(session, "merge", 0, 2)
    assert [e["kind"] for e in corrections(session)] == ["split", "swap", "merge"]
    for want in reversed(docs):
        undo_correction(session)
        assert json.dumps(session.json("tracks")) == want
    assert corrections(session) == []


def test_corrections_that_do_not_apply_save_nothing(session):
    v = session.version("tracks")
    with pytest.raises(ValueError, match="unknown correction"):
        correct_tracks(session, "nope", 0)
    with pytest.raises(KeyError, match="no track with id 9"):
        correct_tracks(session, "delete", 9)
    with pytest.raises(ValueError, match="nothing to split"):
        correct_tracks(session, "split", 2, t=T + 5)
    with pytest.raises(ValueError, match="cannot swap a track with itself"):
        correct_tracks(session, "swap", 1, 1, 3)
    with pytest.raises(ValueError, match="merge needs two tracks"):
        correct_tracks(session, "merge", 1)
    with pytest.raises(ValueError, match="cannot merge a track with itself"):
        correct_tracks(session, "merge", 1, 1)
    assert session.version("tracks") == v and corrections(session) == []


# ----------------------------------------------------------------------------- the command line


def test_cli_corrects_lists_and_undoes(session, capsys):
    from workbench.session import open_session
    from workbench.session.staleness import stale_inputs

    path = session.path
    capsys.readouterr()
    assert main(["tracks", str(path), "merge", "0", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["kind"] == "merge" and out["ids"] == [0, 1] and out["stale"] == ["matches"]
    s = open_session(path)
    assert stale_inputs(s, "matches") and [e["kind"] for e in corrections(s)] == ["merge"]
    assert main(["tracks", str(path), "split", "1", "15"]) == 0
    said = capsys.readouterr().out
    assert "split track 1 at frame 15 (frames 15+ are now track 2)" in said and "workbench match" in said
    assert main(["tracks", str(path), "list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in listed["tracks"]] == [0, 1, 2] and len(listed["corrections"]) == 2
    assert main(["tracks", str(path), "undo"]) == 0 and main(["tracks", str(path), "undo"]) == 0
    assert "undid: merged track 2 into track 0" in capsys.readouterr().out
    s = open_session(path)
    assert [int(i) for i in load_tracks(s).ids] == [0, 1, 2] and corrections(s) == []


@pytest.mark.parametrize("argv,says", [
    (["merge", "0", "7"], ("tracks.v1.json", "field 'ids' has no track 7", "0, 1, 2")),
    (["swap", "0", "1", "99"], ("session.json", "frame 99 is outside", "0-23")),
    (["split", "2", "0"], ("nothing to split",)),
    (["undo"], ("nothing to undo",)),
    (["delete", "x"], ("must be an integer",)),
])
def test_cli_refuses_bad_input_and_changes_nothing(session, capsys, argv, says):
    path = session.path
    before = _snapshot(path)
    capsys.readouterr()
    assert main(["tracks", str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for piece in says:
        assert piece in err, err
    assert _snapshot(path) == before


def test_cli_on_a_truncated_tracks_document_names_the_file_and_loses_nothing(session, capsys):
    path = session.path
    f = session.file("tracks", verify=False)
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])          # a truncated file
    before = _snapshot(path)
    for argv in (["merge", "0", "2"], ["undo"], ["list"]):
        capsys.readouterr()
        assert main(["tracks", str(path), *argv]) == 2
        err = capsys.readouterr().err
        assert f.name in err and "Traceback" not in err, err
        assert _snapshot(path) == before


def test_cli_on_a_cut_short_document_names_the_field(session, capsys):
    doc = session.json("tracks")
    doc["label"] = doc["label"][:-4]                               # valid JSON, stored properly, but short
    session.put_json("tracks", doc)
    path = session.path
    before = _snapshot(path)
    capsys.readouterr()
    assert main(["tracks", str(path), "delete", "1"]) == 2
    err = capsys.readouterr().err
    assert "tracks.v2.json" in err and "field 'label' does not hold 24 x 3 values" in err, err
    assert _snapshot(path) == before


def test_a_damaged_voxel_index_names_the_field(session):
    doc = session.json("tracks")
    doc["voxels"]["index"][3] = doc["voxels"]["index"][3][:3]
    session.put_json("tracks", doc)
    with pytest.raises(DataError, match=r"tracks.v2.json: field 'voxels'"):
        track_voxels(session)
