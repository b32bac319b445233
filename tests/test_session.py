"""The session model, its on-disk format, OpenCV calibration files and PNG matte import."""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError
from workbench.session import create_session, open_session
from workbench.session import store as session_store
from workbench.session.calibration_io import (
    export_session_calibrations,
    read_opencv_calibration,
    read_opencv_calibrations,
    write_opencv_calibrations,
)
from workbench.session.matte_import import import_mattes

W, H, T, C = 64, 48, 6, 3
REPO = Path(__file__).resolve().parents[1]


def make_cameras(n=C, frames=T, size=(W, H), offset=0.0):
    """n cameras around the origin; the last one pans and zooms (an operator camera)."""
    cams = []
    for i in range(n):
        pos = [30 * np.cos(i), -30 * np.sin(i) - 5, 10.0 + offset]
        if i == n - 1:
            seq = [Camera.look_at(pos, [0.5 * f, 0, 0], 400 + 10 * f, size, dist=[-0.01, 0.001, 0, 0, 0],
                                  name=f"c{i}") for f in range(frames)]
            cams.append(CameraSequence.from_cameras(seq, kind="operator"))
        else:
            cams.append(CameraSequence.from_cameras([Camera.look_at(pos, [0, 0, 0], 500, size, name=f"c{i}")] * frames))
    return cams


def mattes_data(seed=0, frames=T, n=C):
    rng = np.random.default_rng(seed)
    m = np.zeros((frames, n, H, W), np.uint8)
    for t in range(frames):
        for c in range(n):
            y, x = rng.integers(5, H - 15), rng.integers(5, W - 15)
            m[t, c, y:y + 10, x:x + 6] = 255
    return m


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    s = create_session(tmp_path_factory.mktemp("template") / "s1", make_cameras(),
                       cameras_true=make_cameras(offset=0.01), rate_hz=25.0,
                       meta={"scene": {"players": 2}, "noise": {"px": 1.5}})
    s.put_array("mattes", mattes_data(0))
    s.put_array("mattes_true", mattes_data(1) > 0)
    s.put_array("histograms", np.random.default_rng(2).random((T, 2, 360), dtype=np.float32),
                attrs={"bins": [5, 6, 12]})
    s.put_json("tracks", {"players": [{"id": 0, "centroid": np.arange(3.0)}]})
    s.record_stage("cvh", {"tolerance_px": 3, "min_views": 3}, inputs=["mattes"], outputs=["histograms"])
    return s


@pytest.fixture
def session(template, tmp_path):
    """A fresh copy of a session with mattes, true mattes, histograms, tracks and a stage record."""
    shutil.copytree(template.path, tmp_path / "s1")
    return open_session(tmp_path / "s1")


def snapshot(root: Path, folder_times: bool = True) -> dict:
    """Every path under root with its size and modification time (folders' too, by default)."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            if folder_times or p.is_file() else None for p in sorted(root.rglob("*"))}


def edit_doc(path: Path, fn):
    doc = json.loads((path / "session.json").read_text())
    fn(doc)
    (path / "session.json").write_text(json.dumps(doc))


# --------------------------------------------------------------------------- round trip, laziness

def test_round_trip(session):
    s = open_session(session.path)
    assert (s.name, s.rate_hz, s.n_frames, s.camera_names) == ("s1", 25.0, T, ["c0", "c1", "c2"])
    for a, b in zip(s.cameras + s.cameras_true, session.cameras + session.cameras_true):
        assert a.name == b.name and a.kind == b.kind and tuple(a.size) == tuple(b.size)
        for k in ("K", "dist", "R", "t"):
            assert np.array_equal(getattr(a, k), getattr(b, k))          # exact, not approximate
    assert s.cameras[2].kind == "operator" and not np.array_equal(s.cameras[2].K[0], s.cameras[2].K[5])
    assert np.array_equal(s.mattes[...], mattes_data(0)) and s.mattes.dtype == np.uint8
    assert s.mattes.chunks == (1, 1, H, W) and s.mattes.shape == (T, C, H, W)
    assert np.array_equal(s.mattes_true[...], mattes_data(1) > 0) and s.mattes_true.dtype == bool
    assert np.array_equal(s.matte(4, "c1"), mattes_data(0)[4, 1])
    assert np.array_equal(s.mattes[-1, ::2, 5:9], mattes_data(0)[-1, ::2, 5:9])
    assert np.array_equal(s.mattes[[1, 4], 0], mattes_data(0)[[1, 4], 0])
    assert np.array_equal(np.asarray(s.mattes_true), mattes_data(1) > 0)
    assert np.array_equal(s.matte(4, 1, true=True), mattes_data(1)[4, 1] > 0)
    assert np.array_equal(s.array("histograms")[2:4, 1, 10:20], session.array("histograms")[2:4, 1, 10:20])
    assert s.array("histograms").attrs == {"bins": [5, 6, 12]} and s.array("histograms").dtype == np.float32
    assert s.json("tracks") == {"players": [{"id": 0, "centroid": [0.0, 1.0, 2.0]}]}
    assert s.meta == {"scene": {"players": 2}, "noise": {"px": 1.5}}
    assert s.stages["cvh"]["inputs"] == {"mattes": 1} and s.stages["cvh"]["params"]["tolerance_px"] == 3
    assert s.frames is None and s.has("tracks") and not s.has("matches")
    assert s.camera("c2", 3).K[0, 0] == 430.0
    with pytest.raises(KeyError, match="no array or product 'matches'"):
        s.array("matches")


def test_new_versions_replace_old_and_stage_records_track_them(session):
    assert session.stage_current("cvh", {"tolerance_px": 3, "min_views": 3})
    assert not session.stage_current("cvh", {"tolerance_px": 2, "min_views": 3})
    session.put_array("mattes", mattes_data(5))
    assert session.version("mattes") == 2
    assert not session.stage_current("cvh", {"tolerance_px": 3, "min_views": 3})     # input changed
    assert sorted(os.listdir(session.path / "arrays.zarr")) == ["histograms.v1", "mattes.v2", "mattes_true.v1",
                                                                  "zarr.json"]
    session.put_json("tracks", [1, 2])
    assert os.listdir(session.path / "products") == ["tracks.v2.json"]
    s = open_session(session.path)
    assert np.array_equal(s.mattes[...], mattes_data(5)) and s.json("tracks") == [1, 2]
    s.delete("histograms")
    assert not open_session(session.path).has("histograms")
    assert "histograms.v1" not in os.listdir(session.path / "arrays.zarr")


def test_open_reads_no_chunk_data(session, monkeypatch):
    from zarr.storage import LocalStore

    keys = []
    original = LocalStore.get

    async def counting_get(self, key, *args, **kwargs):
        keys.append(key)
        return await original(self, key, *args, **kwargs)

    monkeypatch.setattr(LocalStore, "get", counting_get)
    # damage every chunk's content: a lazy open does not notice, a read does
    for p in (session.path / "arrays.zarr" / "mattes.v1" / "c").rglob("*"):
        if p.is_file():
            p.write_bytes(p.read_bytes()[::-1])
    s = open_session(session.path)
    assert keys == []
    with pytest.raises(DataError, match=r"chunk \(2, 1, 0, 0\) \(frame 2, camera 1\) cannot be decoded"):
        s.matte(2, 1)
    keys.clear()
    s.array("histograms")[3]
    assert [k for k in keys if k.startswith("c/")] == ["c/0/0/0"]          # one chunk (all 6 frames: 17 KB)


def test_damaged_chunk_content_names_array_chunk_and_file(session):
    chunk = session.path / "arrays.zarr" / "mattes.v1" / "c" / "3" / "2" / "0" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    s = open_session(session.path)                                        # the size is fine: opens
    assert np.array_equal(s.matte(3, 1), mattes_data(0)[3, 1])          # other chunks read
    with pytest.raises(DataError) as e:
        s.matte(3, 2)
    assert e.value.source == str(chunk) and "array 'mattes'" in str(e.value) and "checksum" in str(e.value)


# --------------------------------------------------------------------------- damaged sessions

def _truncate_json(p):
    text = (p / "session.json").read_text()
    (p / "session.json").write_text(text[: len(text) // 2])


def _garble_json(p):
    lines = (p / "session.json").read_text().splitlines()
    lines[3] = lines[3].replace(":", "", 1)
    (p / "session.json").write_text("\n".join(lines))


def _delete_chunk(p):
    (p / "arrays.zarr/mattes.v1/c/3/2/0/0").unlink()


def _empty_chunk(p):
    (p / "arrays.zarr/mattes_true.v1/c/5/0/0/0").write_bytes(b"")


def _wrong_matte_size(p):
    def fn(doc):
        for cams in (doc["cameras"], doc["cameras_true"]):
            for c in cams:
                c["size"] = [80, 60]
    edit_doc(p, fn)


def _nan_camera(p):
    edit_doc(p, lambda d: d["cameras"][1]["t"][4].__setitem__(2, float("nan")))


def _missing_camera(p):
    def fn(doc):
        del doc["cameras"][2], doc["cameras_true"][2]
    edit_doc(p, fn)


def _frame_count(p):
    edit_doc(p, lambda d: d.__setitem__("n_frames", T + 1))


def _short_camera(p):
    edit_doc(p, lambda d: d["cameras"][0]["K"].pop())


def _newer_schema(p):
    edit_doc(p, lambda d: d.__setitem__("schema", 2))


def _no_cameras_field(p):
    edit_doc(p, lambda d: d.pop("cameras"))


def _duplicate_camera(p):
    edit_doc(p, lambda d: d["cameras"][1].__setitem__("name", "c0"))


def _not_rotation(p):
    edit_doc(p, lambda d: d["cameras"][2]["R"][3][0].__setitem__(0, 2.0))


def _zarr_shape(p):
    zj = p / "arrays.zarr/histograms.v1/zarr.json"
    meta = json.loads(zj.read_text())
    meta["shape"] = [T, 3, 360]
    zj.write_text(json.dumps(meta))


def _array_folder_gone(p):
    shutil.rmtree(p / "arrays.zarr/histograms.v1")


def _product_truncated(p):
    f = p / "products/tracks.v1.json"
    f.write_bytes(f.read_bytes()[:-3])


DAMAGES = [
    (_truncate_json, r"session\.json: not valid JSON at line \d+ column \d+: .*\(the file is truncated\)"),
    (_garble_json, r"session\.json: not valid JSON at line 4 column \d+: Expecting ':' delimiter"),
    (_delete_chunk, r"mattes\.v1/c/3/2/0/0: array 'mattes': chunk \(3, 2, 0, 0\) \(frame 3, camera 2\) is missing"),
    (_empty_chunk, r"array 'mattes_true': chunk \(5, 0, 0, 0\) \(frame 5, camera 0\) is missing or empty"),
    (_wrong_matte_size, r"session\.json: field 'arrays\.mattes': image array 'mattes' holds 64x48 images but "
                        r"camera 'c0' \(field 'cameras\[0\]\.size'\) is 80x60"),
    (_nan_camera, r"session\.json: field 'cameras\[1\]\.t' \(camera 'c1'\) holds a NaN.* at frame 4"),
    (_missing_camera, r"field 'arrays\.mattes': image array 'mattes' has 3 cameras along axis 1 .* but field "
                      r"'cameras' lists 2 \(a camera is missing\)"),
    (_frame_count, r"field 'cameras\[0\]\.K' \(camera 'c0'\) has 6 frames but the session has n_frames = 7"),
    (_short_camera, r"field 'cameras\[0\]\.K' \(camera 'c0'\) has 5 frames but the session has n_frames = 6"),
    (_newer_schema, r"field 'schema' is 2: written by a newer workbench"),
    (_no_cameras_field, r"field 'cameras' is missing"),
    (_duplicate_camera, r"field 'cameras\[1\]\.name': camera name 'c0' repeats cameras\[0\]"),
    (_not_rotation, r"session\.json: cameras\[2\]: camera 'c2' frame 3: field 'R' is not a rotation matrix"),
    (_zarr_shape, r"histograms\.v1/zarr\.json: array 'histograms': shape is \[6, 3, 360\] but session\.json "
                  r"field 'arrays\.histograms\.shape' says \[6, 2, 360\]"),
    (_array_folder_gone, r"array 'histograms' \(session\.json field 'arrays\.histograms\.path'\) does not exist"),
    (_product_truncated, r"tracks\.v1\.json: product 'tracks' is \d+ bytes but session\.json field "
                         r"'products\.tracks\.bytes' says \d+"),
]


@pytest.mark.parametrize("damage, message", DAMAGES, ids=[d[0].__name__.strip("_") for d in DAMAGES])
def test_damaged_session_fails_clearly_and_writes_nothing(session, damage, message):
    damage(session.path)
    before = snapshot(session.path)
    with pytest.raises(DataError, match=message):
        open_session(session.path)
    assert snapshot(session.path) == before


def test_successful_open_writes_nothing(session):
    before = snapshot(session.path)
    s = open_session(session.path)
    s.mattes[...]
    s.json("tracks")
    assert snapshot(session.path) == before


def test_not_a_session(tmp_path):
    with pytest.raises(DataError, match="session.json: does not exist: not a session folder"):
        open_session(tmp_path)
    (tmp_path / "session.json").write_text("")
    with pytest.raises(DataError, match="session.json: file is empty"):
        open_session(tmp_path)


def test_damaged_json_product_is_detected_on_read(session):
    f = session.path / "products/tracks.v1.json"
    f.write_bytes(f.read_bytes().replace(b"0", b"7"))       # same size: opens, fails the checksum
    s = open_session(session.path)
    with pytest.raises(DataError, match=r"tracks\.v1\.json: product 'tracks': content does not match"):
        s.json("tracks")


def test_deleted_chunk_after_open_is_an_error_not_zeros(session):
    s = open_session(session.path)
    (session.path / "arrays.zarr/mattes.v1/c/1/0/0/0").unlink()
    with pytest.raises(DataError, match=r"chunk \(1, 0, 0, 0\) \(frame 1, camera 0\) is missing"):
        s.mattes[:, 0]


# --------------------------------------------------------------------------- writes that fail

def test_bad_shapes_are_refused_before_writing(session):
    before = snapshot(session.path)
    with pytest.raises(DataError, match=r"holds 60x40 images but camera 'c0'"):
        session.put_array("mattes", np.zeros((T, C, 40, 60), np.uint8))
    with pytest.raises(DataError, match=r"has 2 cameras along axis 1"):
        session.put_array("mattes", np.zeros((T, 2, H, W), np.uint8))
    with pytest.raises(DataError, match=r"has 5 frames along axis 0 but the session has n_frames = 6"):
        session.put_array("volumes", np.zeros((T - 1, 4), np.float32))
    assert snapshot(session.path) == before
    session.put_array("library_distances", np.zeros((5, 7), np.float32), layout="free")   # free layout: any shape


def test_save_refuses_a_state_that_would_not_open(session):
    before = snapshot(session.path)
    session.cameras[0].t[2, 1] = np.nan
    with pytest.raises(DataError, match=r"not saved\): field 'cameras\[0\]\.t' \(camera 'c0'\) holds a NaN.* frame 2"):
        session.save()
    with pytest.raises(DataError, match="NaN"):
        session.put_json("matches", [])
    assert snapshot(session.path) == before
    assert not session.has("matches")


def test_exception_inside_writer_leaves_the_old_version(session):
    before = snapshot(session.path, folder_times=False)   # the aborted version's folder came and went
    with pytest.raises(RuntimeError, match="stage crashed"):
        with session.writer("mattes", (T, C, H, W), np.uint8) as w:
            w[0] = np.full((C, H, W), 7, np.uint8)
            raise RuntimeError("stage crashed")
    assert snapshot(session.path, folder_times=False) == before
    assert np.array_equal(open_session(session.path).mattes[...], mattes_data(0))


def test_writer_with_frames_missing_commits_nothing(session):
    before = snapshot(session.path, folder_times=False)
    with pytest.raises(DataError, match=r"writer ended with 3 chunk\(s\) unwritten, first chunk \(5, 0, 0, 0\)"):
        with session.writer("mattes", (T, C, H, W), np.uint8) as w:
            for t in range(T - 1):
                w[t] = np.ones((C, H, W), np.uint8)
    assert snapshot(session.path, folder_times=False) == before
    with session.writer("mask", (T, 4), bool, fill_missing=True) as w:
        w[2] = [True, False, True, True]
    assert open_session(session.path).array("mask")[...].sum() == 3


def test_streaming_writer(session):
    with session.writer("mattes", (T, C, H, W), np.uint8) as w:
        assert w.shape == (T, C, H, W) and w.chunks == (1, 1, H, W)
        for t in range(T):
            w[t] = mattes_data(9)[t]
    assert session.version("mattes") == 2
    assert np.array_equal(open_session(session.path).mattes[...], mattes_data(9))


KILL_SCRIPT = textwrap.dedent("""
    import os, signal, shutil, sys
    import numpy as np
    from workbench.session import open_session
    path, mode = sys.argv[1], sys.argv[2]
    s = open_session(path)
    new = np.full(s.mattes.shape, 9, np.uint8)
    if mode == "midway":                       # killed while the chunks are being written
        with s.writer("mattes", new.shape, np.uint8) as w:
            for t in range(len(new)):
                w[t] = new[t]
                if t == 2:
                    os.kill(os.getpid(), signal.SIGKILL)
    elif mode == "replace":                    # killed with the new session.json written, not yet renamed
        real = os.replace
        def killing_replace(a, b):
            if str(b).endswith("session.json"):
                os.kill(os.getpid(), signal.SIGKILL)
            real(a, b)
        os.replace = killing_replace
        s.put_array("mattes", new)
    elif mode == "cleanup":                    # killed after the commit, before the old version is deleted
        shutil.rmtree = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
        s.put_array("mattes", new)
""")


@pytest.mark.parametrize("mode", ["midway", "replace", "cleanup"])
def test_killed_write_leaves_a_loadable_session(session, tmp_path, mode):
    script = tmp_path / "kill.py"
    script.write_text(KILL_SCRIPT)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, str(script), str(session.path), mode], env=env, capture_output=True,
                       timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr.decode()
    s = open_session(session.path)
    expected = np.full((T, C, H, W), 9, np.uint8) if mode == "cleanup" else mattes_data(0)
    assert np.array_equal(s.mattes[...], expected)
    assert s.version("mattes") == (2 if mode == "cleanup" else 1)
    leftovers = {"midway": "arrays.zarr/mattes.v2", "replace": "arrays.zarr/mattes.v2",
                 "cleanup": "arrays.zarr/mattes.v1"}[mode]
    assert (session.path / leftovers).exists()
    if mode == "replace":
        assert any(p.name.startswith(".session.json.") for p in session.path.iterdir())
    s.put_json("annotations", {"note": "next good save"})            # sweeps what the killed write left
    assert not (session.path / leftovers).exists()
    assert not any(p.name.endswith(".tmp") for p in session.path.iterdir())
    s.put_array("mattes", mattes_data(3))                              # the version number is free again
    assert np.array_equal(open_session(session.path).mattes[...], mattes_data(3))


# --------------------------------------------------------------------------- OpenCV calibration files

def _equal_cameras(a, b):
    return (a.name == b.name and tuple(a.size) == tuple(b.size) and len(a) == len(b)
            and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("K", "dist", "R", "t")))


@pytest.mark.parametrize("ext", [".yml", ".json"])
def test_opencv_round_trip(tmp_path, ext):
    cams = make_cameras()
    paths = write_opencv_calibrations(tmp_path / "cal", cams, ext)
    assert [p.name for p in paths] == [f"c{i}{ext}" for i in range(C)]
    back = read_opencv_calibrations(tmp_path / "cal", n_frames=T)
    assert all(_equal_cameras(a, b) for a, b in zip(cams, back))
    assert [c.kind for c in back] == ["static", "static", "operator"]
    fs = cv2.FileStorage(str(paths[2]), cv2.FILE_STORAGE_READ)          # what an OpenCV user sees
    assert fs.getNode("frames").size() == T and fs.getNode("image_width").real() == W
    assert np.array_equal(fs.getNode("frames").at(3).getNode("camera_matrix").mat(), cams[2].K[3])
    fs.release()
    fs = cv2.FileStorage(str(paths[0]), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("camera_matrix").mat(), cams[0].K[0]) and fs.getNode("frames").empty()
    fs.release()


def test_export_session_calibrations(session, tmp_path):
    paths = export_session_calibrations(session, tmp_path / "true", ".json", true=True)
    back = [read_opencv_calibration(p, n_frames=T) for p in paths]
    assert all(_equal_cameras(a, b) for a, b in zip(session.cameras_true, back))


def test_read_file_written_by_opencv_in_the_sample_layout(tmp_path):
    cam = make_cameras(1)[0].at(0)
    rvec, _ = cv2.Rodrigues(cam.R)
    p = tmp_path / "left.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)               # as samples/cpp/calibration.cpp writes
    fs.write("calibration_time", "Thu Jan  1 00:00:00 2026")
    fs.write("nframes", 12)
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.write("board_width", 9)
    fs.write("board_height", 6)
    fs.write("square_size", 0.025)
    fs.write("flags", 0)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", np.array([[-0.1, 0.02, 0.001, -0.001, 0.0]]).T)
    fs.write("avg_reprojection_error", 0.31)
    fs.write("rvec", rvec)                                              # + the pose from cv2.solvePnP
    fs.write("tvec", cam.t.reshape(3, 1))
    fs.release()
    seq = read_opencv_calibration(p, n_frames=4)
    assert seq.name == "left" and seq.kind == "static" and len(seq) == 4 and seq.size == (W, H)
    assert np.allclose(seq.R[3], cam.R, atol=1e-12) and np.array_equal(seq.t[0], cam.t)
    assert np.array_equal(seq.dist[0], [-0.1, 0.02, 0.001, -0.001, 0.0]) and np.array_equal(seq.K[2], cam.K)
    uv, _ = seq.at(0).project(np.array([[1.0, 2.0, 0.5]]))
    ref, _ = cv2.projectPoints(np.array([[1.0, 2.0, 0.5]]), rvec, cam.t, cam.K, seq.dist[0])
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-9)

    # a moving camera: per-frame maps, top-level intrinsics shared, 4 distortion coefficients
    p2 = tmp_path / "pan.json"
    fs = cv2.FileStorage(str(p2), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", np.zeros((1, 4)))
    fs.startWriteStruct("frames", cv2.FileNode_SEQ)
    for f in range(3):
        fs.startWriteStruct("", cv2.FileNode_MAP)
        fs.write("rvec", rvec + 0.01 * f)
        fs.write("tvec", cam.t.reshape(3, 1))
        fs.endWriteStruct()
    fs.endWriteStruct()
    fs.release()
    seq = read_opencv_calibration(p2)
    assert len(seq) == 3 and seq.kind == "operator" and seq.dist.shape == (3, 5)
    assert np.allclose(seq.R[2], cv2.Rodrigues(rvec + 0.02)[0])
    with pytest.raises(DataError, match=r"pan\.json: node 'frames' has 3 entries but 5 frames are expected"):
        read_opencv_calibration(p2, n_frames=5)


def _fs_file(path, **nodes):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in nodes.items():
        fs.write(k, v)
    fs.release()
    return path


def test_opencv_file_errors_name_file_and_node(tmp_path):
    cam = make_cameras(1)[0].at(0)
    good = dict(image_width=W, image_height=H, camera_matrix=cam.K, distortion_coefficients=np.zeros((5, 1)),
                R=cam.R, T=cam.t.reshape(3, 1))
    cases = [
        ({"R": None}, r"a\.yml: node 'R', 'RotationMatrix', 'rvec' or 'RotationVector' is missing "
                      r"\(the workbench needs each camera's pose"),
        ({"image_height": None}, r"node 'image_height' is missing"),
        ({"camera_matrix": np.eye(3)[:2]}, r"node 'camera_matrix' has shape \(2, 3\), expected 3x3"),
        ({"R": cam.R * 2}, r"node 'R' is not a rotation matrix"),
        ({"T": np.array([[np.nan], [0.0], [1.0]])}, r"node 'T' holds a NaN"),
        ({"distortion_coefficients": np.array([[0, 0, 0, 0, 0, 0, 0, 0, 0.5, 0, 0.5, 0]])},
         r"node 'distortion_coefficients': its 12-term "
                                                                        r"distortion .* differs from the best five-term"),
    ]
    for change, message in cases:
        nodes = {k: v for k, v in {**good, **change}.items() if v is not None}
        with pytest.raises(DataError, match=message):
            read_opencv_calibration(_fs_file(tmp_path / "a.yml", **nodes))
    (tmp_path / "b.yml").write_text("%YAML:1.0\n---\nimage_width: 64\ncamera_matrix: [1, 2,\n")
    with pytest.raises(DataError, match=r"b\.yml: not a readable OpenCV FileStorage file \(parsing error at line"):
        read_opencv_calibration(tmp_path / "b.yml")
    with pytest.raises(DataError, match=r"c\.yml: calibration file does not exist"):
        read_opencv_calibration(tmp_path / "c.yml")


# --------------------------------------------------------------------------- PNG matte folders

def make_footage(root: Path, frames=range(8, 13), size=(W, H), n=C):
    cams = make_cameras(n, len(frames), size)
    write_opencv_calibrations(root / "calibration", cams, ".yml")
    truth = mattes_data(4, len(frames), n)
    for c in range(n):
        (root / f"c{c}").mkdir(parents=True)
        for i, f in enumerate(frames):
            assert cv2.imwrite(str(root / f"c{c}" / f"{f:04d}.png"), truth[i, c])
    return cams, truth


def test_import_mattes(tmp_path):
    cams, truth = make_footage(tmp_path / "footage", frames=range(8, 13))       # 8..12: numeric, not text order
    rgb = tmp_path / "rgb"
    for c in range(C):
        (rgb / f"c{c}").mkdir(parents=True)
        for f in range(8, 13):
            assert cv2.imwrite(str(rgb / f"c{c}" / f"img_{f}.jpg"), np.full((H, W, 3), 40 * c, np.uint8))
    s = import_mattes(tmp_path / "footage", tmp_path / "sessions" / "match", rate_hz=50.0, frames_folder=rgb)
    assert (s.n_frames, s.rate_hz, s.camera_names, s.mattes.shape) == (5, 50.0, ["c0", "c1", "c2"], (5, C, H, W))
    assert np.array_equal(s.mattes[...], truth)
    assert s.meta["import"]["first_frame"] == 8
    assert all(_equal_cameras(a, b) for a, b in zip(cams, s.cameras))
    assert s.frames.shape == (5, C, H, W, 3) and abs(int(s.frame(2, "c2")[0, 0, 0]) - 80) <= 2
    assert sorted(os.listdir(tmp_path / "sessions")) == ["match"]
    b = import_mattes(tmp_path / "footage", tmp_path / "sessions" / "bool", threshold=127)
    assert b.mattes.dtype == bool and np.array_equal(b.mattes[...], truth > 127)


def _rm_camera_folder(root):
    shutil.rmtree(root / "c1")


def _rm_frame(root):
    (root / "c2" / "0010.png").unlink()


def _wrong_size(root):
    cv2.imwrite(str(root / "c0" / "0009.png"), np.zeros((H + 2, W, ), np.uint8))


def _corrupt_png(root):
    p = root / "c1" / "0011.png"
    p.write_bytes(p.read_bytes()[:60])


def _garbage_png(root):
    (root / "c1" / "0012.png").write_bytes(b"not a png at all")


def _uncalibrated(root):
    (root / "calibration" / "c2.yml").unlink()


def _no_number(root):
    cv2.imwrite(str(root / "c0" / "last.png"), np.zeros((H, W), np.uint8))


MATTE_ERRORS = [
    (_rm_camera_folder, r"footage/c1: matte folder for camera 'c1' is missing"),
    (_rm_frame, r"footage/c2: camera 'c2': matte for frame 10 is missing \(no file 0010\.png"),
    (_wrong_size, r"c0/0009\.png: matte is 64x50 pixels but camera 'c0' is 64x48"),
    (_corrupt_png, r"c1/0011\.png: damaged or truncated PNG"),
    (_garbage_png, r"c1/0012\.png: not a readable PNG image"),
    (_uncalibrated, r"footage/c2: matte folder for camera 'c2', which has no calibration"),
    (_no_number, r"c0/last\.png: matte file name has no frame number"),
]


@pytest.mark.parametrize("damage, message", MATTE_ERRORS, ids=[d[0].__name__.strip("_") for d in MATTE_ERRORS])
def test_import_mattes_errors_name_the_file_and_leave_nothing(tmp_path, damage, message):
    make_footage(tmp_path / "footage")
    damage(tmp_path / "footage")
    (tmp_path / "sessions").mkdir()
    with pytest.raises(DataError, match=message):
        import_mattes(tmp_path / "footage", tmp_path / "sessions" / "match")
    assert os.listdir(tmp_path / "sessions") == []


def test_import_refuses_to_overwrite(tmp_path, session):
    make_footage(tmp_path / "footage")
    with pytest.raises(FileExistsError):
        import_mattes(tmp_path / "footage", session.path)
    s = import_mattes(tmp_path / "footage", session.path, overwrite=True)
    assert s.n_frames == 5 and not s.has("tracks")


def test_session_json_names_format_and_schema(session):
    doc = json.loads((session.path / "session.json").read_text())
    assert doc["schema"] == session_store.SCHEMA == 1
    assert doc["arrays"]["mattes"] == {**doc["arrays"]["mattes"], "path": "arrays.zarr/mattes.v1",
                                       "shape": [T, C, H, W], "dtype": "uint8", "chunks": [1, 1, H, W],
                                       "layout": "image", "version": 1}
    zmeta = json.loads((session.path / "arrays.zarr/mattes.v1/zarr.json").read_text())
    assert [c["name"] for c in zmeta["codecs"]] == ["bytes", "zstd", "crc32c"]


def test_two_writers_conflict_instead_of_losing_data(session):
    other = open_session(session.path)                       # e.g. a dashboard and a pipeline
    other.put_json("annotations", {"hit": [3]})
    before = snapshot(session.path, folder_times=False)
    with pytest.raises(session_store.SessionConflict, match="changed by another writer"):
        session.put_array("mattes", mattes_data(7))               # refused, and its new version removed
    assert snapshot(session.path, folder_times=False) == before
    s = open_session(session.path)
    assert s.json("annotations") == {"hit": [3]} and np.array_equal(s.mattes[...], mattes_data(0))
    old = s.mattes
    s.put_array("mattes", mattes_data(7))
    with pytest.raises(DataError, match="version 1 no longer exists"):
        old[0]
    assert np.array_equal(s.mattes[0], mattes_data(7)[0])


def test_file_products(session, tmp_path):
    ply = tmp_path / "mesh.ply"
    ply.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    p = session.put_file("mesh_0003", ply)
    assert p.name == "mesh_0003.v1.ply" and open_session(session.path).file("mesh_0003").read_bytes() == ply.read_bytes()
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 9\nend_header\n")
    with pytest.raises(DataError, match=r"mesh_0003\.v1\.ply: product 'mesh_0003': content does not match"):
        session.file("mesh_0003")
