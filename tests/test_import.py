"""`workbench import` / `workbench export-recording`: a user's own recording in, by round trips
on a small synthetic session (footage, calibrations, plates, mattes; no truth)."""

import dataclasses
import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from rig_files import easymocap_pair, pose2sim_toml, qca_text

from workbench.capture.camera import Camera, CameraSequence
from workbench.cli import main
from workbench.errors import DataError
from workbench.session import open_session
from workbench.session.calibration_io import read_opencv_calibration, write_opencv_calibration
from workbench.session.recording import export_recording, import_recording, plate_product, session_plate
from workbench.session.rig_calibration import write_rig_toml
from workbench.session.world import WorldTransform, capture_volume
from workbench.synth.noise import apply_framing_errors

T = 3


@pytest.fixture(scope="module")
def synth(tiny_session, tmp_path_factory):
    """A synthetic session (6 cameras: 3 static, 3 operator, all with footage) and its export."""
    root = tmp_path_factory.mktemp("imp")
    # read only: the tests export it and change the exported copy
    session = open_session(tiny_session(players=2, cameras=6, frames=T, size=(320, 180), seed=3, footage=True,
                                        plates=False))  # plates added below
    rec = root / "rec"
    info = export_recording(session, rec, mattes=True)
    assert info["cameras"] == session.camera_names and info["skipped"] == []
    return session, rec


@pytest.fixture()
def rec(synth, tmp_path):
    """A fresh copy of the exported recording, to change."""
    out = tmp_path / "rec"
    shutil.copytree(synth[1], out)
    return out


def _same_cameras(a, b, atol=1e-9):
    for x, y in zip(a, b, strict=True):
        assert x.name == y.name and tuple(x.size) == tuple(y.size) and len(x) == len(y)
        for k in ("K", "dist", "R", "t"):
            assert np.allclose(getattr(x, k), getattr(y, k), atol=atol, rtol=0), (x.name, k)


def _nothing_written(target: Path):
    assert not target.exists()
    assert not [p for p in target.parent.iterdir() if p.name.startswith(f".{target.name}.")]


def _drop_manifest_keys(rec: Path, *keys):
    text = (rec / "cameras.toml").read_text()
    for k in keys:
        text = re.sub(rf"^{k} = .*\n", "", text, flags=re.M)
    (rec / "cameras.toml").write_text(text)


# ----------------------------------------------------------------------------- the round trip

def test_round_trip(synth, rec, tmp_path, capsys):
    session, _ = synth
    # a plate for one camera: the exported folder names it in its manifest
    plate = np.full((180, 320, 3), (30, 140, 40), np.uint8)
    cv2.imwrite(str(rec / "cam00" / "plate.png"), plate[..., ::-1])
    text = (rec / "cameras.toml").read_text().replace('name = "cam00"\n', 'name = "cam00"\nplate = "cam00/plate.png"\n')
    (rec / "cameras.toml").write_text(text)
    target = tmp_path / "imported"
    assert main(["import", str(rec), str(target), "--json"]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out.strip().splitlines()[-1])
    assert {"cameras", "frames", "image_size", "units", "up", "volume"} <= set(rep)
    assert rep["cameras"] == session.camera_names and rep["frames"] == T and rep["image_size"] == [320, 180]
    assert rep["units"] == "m" and rep["up"] == "z" and rep["warnings"] == []
    assert "volume inferred" in out.err
    bare = [c.name for c in session.cameras if c.kind == "static" and c.name != "cam00"]
    (note,) = [n for n in rep["inferred"] if n["what"] == "plate"]
    assert bare and note["value"] == bare and f"static cameras {', '.join(bare)} without a plate" in out.err
    s = open_session(target)
    assert s.rate_hz == session.rate_hz and s.n_frames == T
    _same_cameras(s.cameras, session.cameras)
    w = s.meta["world"]
    assert np.allclose(w["rotation"], np.eye(3)) and np.allclose(w["translation"], 0) and w["scale"] == 1.0
    assert s.cameras_true is None and not any(n.startswith("truth") for n in s.array_names)
    for c in s.camera_names:                       # footage: the same decoded frames
        for t in range(T):
            assert np.array_equal(s.frame(t, c), session.frame(t, c))
    assert np.array_equal(s.mattes[...] != 0, session.mattes[...] != 0)   # bool in, 0/255 PNGs out and in
    assert np.array_equal(session_plate(s, "cam00"), plate) and session_plate(s, "cam01") is None
    # the volume holds the players, and the kinds of the cameras come back
    region = s.meta["capture_volume"]["region"]
    root = session.array("truth_root")[...]
    assert np.all((root[..., 0] > region[0][0]) & (root[..., 0] < region[0][1])
                  & (root[..., 1] > region[1][0]) & (root[..., 1] < region[1][1]))
    assert [c.kind for c in s.cameras] == [c.kind for c in session.cameras]
    # a plate given as a video is the median of its frames; footage given as numbered images
    # is re-encoded (Motion-JPEG: within a few grey levels)
    frames_dir = rec / "cam02" / "frames"
    frames_dir.mkdir()
    for t in range(T):
        cv2.imwrite(str(frames_dir / f"img_{t + 1:03d}.png"), session.frame(t, "cam02")[..., ::-1])
    text = (rec / "cameras.toml").read_text()
    text = text.replace('footage = "cam02/video.avi"', 'footage = "cam02/frames/*.png"')
    text = text.replace('name = "cam01"\n', 'name = "cam01"\nplate = "cam01/video.avi"\n')
    (rec / "cameras.toml").write_text(text)
    s2, rep2 = import_recording(rec, tmp_path / "images", rate_hz=25.0)
    assert rep2["footage"]["cam02"] == "re-encoded as Motion-JPEG" and rep2["plates"] == ["cam00", "cam01"]
    diff = [np.abs(s2.frame(t, "cam02").astype(int) - session.frame(t, "cam02")).mean() for t in range(T)]
    assert max(diff) < 3.0, diff
    median = np.median(np.stack([session.frame(t, "cam01") for t in range(T)]), axis=0)
    plate1 = cv2.imread(str(s2.file(plate_product("cam01"))))[..., ::-1]
    assert np.abs(plate1.astype(float) - median).max() <= 1.0
    # and out again: the plate goes with it
    again = export_recording(s, tmp_path / "again")
    assert (tmp_path / "again" / "cam00" / "plate.png").is_file() and again["mattes"] is False


def test_calibration_aliases(tmp_path):
    import itertools

    cam = Camera.look_at([3.0, -8.0, 2.5], [0, 0, 1], 500, (64, 48), dist=[-0.1, 0.01, 0.001, -0.002, 0.0])
    rvec = cv2.Rodrigues(cam.R)[0]
    Ks = ("camera_matrix", "CameraMatrix", "K", "M")
    Ds = ("distortion_coefficients", "DistortionCoeffs", "D", "dist_coeffs")
    Rs = (("rvec", rvec), ("RotationVector", rvec), ("R", cam.R), ("RotationMatrix", cam.R))
    Ts = ("tvec", "TranslationVector", "T")
    terms = (4, 5, 8, 12)
    exts = (".yml", ".xml", ".json")
    for i, (k, d, (r, rv), tk, n, ext) in enumerate(zip(itertools.cycle(Ks), itertools.cycle(Ds), itertools.cycle(Rs),
                                                        itertools.cycle(Ts), itertools.cycle(terms),
                                                        itertools.cycle(exts))):
        if i == 12:
            break
        dist = np.zeros(n)
        dist[:min(n, 5)] = cam.dist[:min(n, 5)]
        p = tmp_path / f"c{i}{ext}"
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        if i % 2:                                   # image size from the file, or from the footage
            fs.write("image_width", 64)
            fs.write("image_height", 48)
        fs.write(k, cam.K)
        fs.write(d, dist.reshape(1, -1) if i % 3 else dist.reshape(-1, 1))
        fs.write(r, rv)
        fs.write(tk, cam.t.reshape(3, 1))
        fs.release()
        got = read_opencv_calibration(p, size=(64, 48)).at(0)
        want_dist = cam.dist.copy()
        if n == 4:
            want_dist[4] = 0
        for a, b in ((got.K, cam.K), (got.dist, want_dist), (got.R, cam.R), (got.t, cam.t)):
            assert np.allclose(a, b, atol=1e-9), (p.name, k, d, r, tk, n)
        assert tuple(got.size) == (64, 48)
    # a file without image_width and no footage size: the error names the node
    p = tmp_path / "nosize.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("K", cam.K), fs.write("D", np.zeros(5)), fs.write("rvec", rvec), fs.write("tvec", cam.t)
    fs.release()
    with pytest.raises(DataError, match=r"nosize\.yml: node 'image_width' is missing"):
        read_opencv_calibration(p)
    with pytest.raises(DataError, match=r"c1\.xml: node 'image_width' is 64 but the footage is 80x48"):
        read_opencv_calibration(tmp_path / "c1.xml", size=(80, 48))
    # a rational (8-term) model close to a five-term one is fitted, to 0.25 px
    fs = cv2.FileStorage(str(tmp_path / "rational.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("M", cam.K), fs.write("DistortionCoeffs", np.array([-0.1, 0.01, 0, 0, 0, 0.02, 0, 0]))
    fs.write("RotationMatrix", cam.R), fs.write("TranslationVector", cam.t)
    fs.release()
    fitted = read_opencv_calibration(tmp_path / "rational.yml", size=(64, 48)).at(0)
    assert abs(fitted.dist[0] - (-0.12)) < 0.01


def test_mm_and_minus_z(synth, rec, tmp_path, capsys):
    """A rig's calibrations in mm with -z up (the checkerboard convention), no units or up given."""
    session, _ = synth
    W = WorldTransform.from_axes(up="-z", units="mm")
    for c in session.cameras:
        write_opencv_calibration(rec / c.name / "calibration.yml", W.inverse_camera(c))
    _drop_manifest_keys(rec, "units", "up")
    target = tmp_path / "mm"
    assert main(["import", str(rec), str(target), "--json"]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out.strip().splitlines()[-1])
    assert rep["units"] == "mm" and rep["up"] == "-z"
    assert [w["what"] for w in rep["warnings"]] == ["units"]       # a mm rig without units: warned
    assert "warning: units inferred: mm" in out.err
    s = open_session(target)
    _same_cameras(s.cameras, session.cameras, atol=1e-6)
    assert s.meta["world"]["scale"] == 0.001
    # given explicitly: nothing about units is inferred; the wrong up is refused by the checks
    assert main(["import", str(rec), str(tmp_path / "mm2"), "--units", "mm", "--up=-z", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["warnings"] == [] and all(n["what"] != "units" for n in rep["inferred"])
    # the floor 750 mm from the calibration plane (a board on a table): --ground
    W = WorldTransform.from_axes(up="-z", units="mm", ground=750.0)
    for c in session.cameras:
        write_opencv_calibration(rec / c.name / "calibration.yml", W.inverse_camera(c))
    s, rep = import_recording(rec, tmp_path / "table", ground=750.0)
    assert rep["up"] == "-z" and rep["units"] == "mm" and all(n["what"] != "ground" for n in rep["inferred"])
    _same_cameras(s.cameras, session.cameras, atol=1e-6)
    assert main(["import", str(rec), str(tmp_path / "mm3"), "--units", "mm", "--up", "z"]) == 2
    assert "below the floor" in capsys.readouterr().err
    _nothing_written(tmp_path / "mm3")


def test_an_origin_far_from_the_players_keys_the_same(synth, rec, tmp_path):
    """A recording whose world origin is 200 m from its players (calibrated on a corner flag
    or a checkerboard off to one side): the keying's ground region and support stand on the
    imported capture volume, not on a pitch centred on the origin (before: the region was
    empty, and every matte). The static cameras key exactly as with the origin among the
    players. The operator cameras (3 frames: no plate frames, so colour decides) keep every
    pixel they keyed there and key the lines too: the pitch markings, which the rules use
    where they fit, are a pitch-centred frame's and do not fit this one (measured: 374 and
    3,497 pixels against 374 over frames 0-1)."""
    from workbench.capture.keying import KeyingParams, key_session
    from workbench.capture.keying.session import _ground_rect, _region_for
    from workbench.session.world import transform_camera

    session, _ = synth
    near, _ = import_recording(rec, tmp_path / "near")
    for c in session.cameras:
        write_opencv_calibration(rec / c.name / "calibration.yml",
                                 transform_camera(c, np.eye(3), np.array([200.0, 0.0, 0.0]), 1.0))
    far, _ = import_recording(rec, tmp_path / "far")
    (nx0, nx1), (fx0, fx1) = near.meta["capture_volume"]["region"][0], far.meta["capture_volume"]["region"][0]
    assert fx0 > 100 and abs((fx0 - nx0) - 200) < 1 and abs((fx1 - nx1) - 200) < 1
    cam, p = far.cameras[0].at(0), KeyingParams()
    assert not _region_for(cam, p)[0].any(), "the pitch centred on the origin misses the players"
    assert _region_for(cam, p, _ground_rect(far))[0].mean() > 0.3
    for c in range(far.n_cameras):         # the same images of the same volume, 200 m away
        r_near = _region_for(near.cameras[c].at(0), p, _ground_rect(near))
        r_far = _region_for(far.cameras[c].at(0), p, _ground_rect(far))
        assert all(np.array_equal(x, y) for x, y in zip(r_near, r_far, strict=True)) and r_far[1].any()
    a = key_session(near, frames=[0, 1])
    b = key_session(far, frames=[0, 1])
    static = [c for c in range(far.n_cameras) if far.cameras[c].kind == "static"]
    operator = [c for c in range(far.n_cameras) if far.cameras[c].kind != "static"]
    assert np.array_equal(a[:, static], b[:, static])
    assert a[:, operator].sum() > 100 and not (a[:, operator] & ~b[:, operator]).any()


def test_moving_camera_per_frame_files(synth, rec, tmp_path):
    session, _ = synth
    op = next(c for c in session.cameras if c.kind == "operator")
    assert not np.allclose(op.R[0], op.R[-1])                      # it does move
    (rec / op.name / "calibration.yml").unlink()
    (rec / op.name / "calibration").mkdir()
    for f in range(T):
        one = CameraSequence(op.name, "operator", op.K[f:f + 1], op.dist[f:f + 1], op.R[f:f + 1], op.t[f:f + 1],
                             op.size)
        write_opencv_calibration(rec / op.name / "calibration" / f"frame_{f:04d}.yml", one)
    (rec / "cameras.toml").unlink()                               # the folder layout, no manifest
    s, rep = import_recording(rec, tmp_path / "moving", units="m", rate_hz=session.rate_hz)
    _same_cameras(s.cameras, session.cameras)
    assert s.camera(op.name).kind == "operator" and rep["frames"] == T
    # one file short: the message names the folder and counts
    (rec / op.name / "calibration" / f"frame_{T - 1:04d}.yml").unlink()
    with pytest.raises(DataError, match=rf"{op.name}/calibration: {T - 1} per-frame calibration files but the "
                                        rf"footage has {T} frames"):
        import_recording(rec, tmp_path / "short", units="m")
    _nothing_written(tmp_path / "short")


def _reencode(src: Path, dst: Path, frames: int):
    cap = cv2.VideoCapture(str(src))
    ok, img = cap.read()
    w = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (img.shape[1], img.shape[0]))
    for _ in range(frames):
        w.write(img)
        ok, img = cap.read()
    w.release()
    cap.release()


def test_bad_inputs_name_the_file_and_write_nothing(rec, tmp_path):
    target = tmp_path / "bad"
    no_manifest = tmp_path / "plain"
    shutil.copytree(rec, no_manifest)
    (no_manifest / "cameras.toml").unlink()

    def fails(source, pattern, **kw):
        with pytest.raises(DataError, match=pattern):
            import_recording(source, target, units="m", **kw)
        _nothing_written(target)

    # a missing calibration: in the folder layout, and in a manifest
    (no_manifest / "cam01" / "calibration.yml").rename(tmp_path / "cam01.yml")
    fails(no_manifest, r"plain/cam01: camera 'cam01': calibration is missing")
    shutil.move(tmp_path / "cam01.yml", no_manifest / "cam01" / "calibration.yml")
    (rec / "cam01" / "calibration.yml").unlink()
    fails(rec, r"rec/cam01/calibration\.yml: calibration file does not exist \(camera 'cam01'")
    shutil.copy(no_manifest / "cam01" / "calibration.yml", rec / "cam01" / "calibration.yml")
    # a frame-count mismatch
    _reencode(no_manifest / "cam02" / "video.avi", tmp_path / "short.avi", T - 1)
    shutil.copy(tmp_path / "short.avi", rec / "cam02" / "video.avi")
    fails(rec, rf"rec/cam02/video\.avi: camera 'cam02' has {T - 1} frames but camera 'cam00' has {T} \(.*cam00/video"
               rf"\.avi\); the cameras must cover the same frames")
    shutil.copy(no_manifest / "cam02" / "video.avi", rec / "cam02" / "video.avi")
    # an unreadable video
    (rec / "cam04" / "video.avi").write_bytes(b"RIFF....AVI not really a video" * 10)
    fails(rec, r"rec/cam04/video\.avi: not a video OpenCV can read")
    shutil.copy(no_manifest / "cam04" / "video.avi", rec / "cam04" / "video.avi")
    # two candidate videos (folder layout): says to write a manifest
    shutil.copy(no_manifest / "cam03" / "video.avi", no_manifest / "cam03" / "take2.mp4")
    fails(no_manifest, r"plain/cam03: camera 'cam03': 2 candidate videos \(.*take2\.mp4.*video\.avi|"
                       r"plain/cam03: camera 'cam03': 2 candidate videos \(.*video\.avi.*take2\.mp4")
    with pytest.raises(DataError, match=r"write a cameras\.toml manifest"):
        import_recording(no_manifest, target)
    # a pose written camera-to-world (the camera's orientation and position) instead of x_cam = R X + T
    good = read_opencv_calibration(rec / "cam03" / "calibration.yml")
    bad = CameraSequence("cam03", good.kind, good.K, good.dist, np.transpose(good.R, (0, 2, 1)), good.centres,
                         good.size)
    write_opencv_calibration(rec / "cam03" / "calibration.yml", bad)
    fails(rec, r"rec/cam03/calibration\.yml: camera 'cam03' (\(frame 0\): the capture volume is behind the camera|"
               r"\(frame 0\): sees none of the capture volume|is .* below the floor)", up="z")
    # a camera upside down (rolled half a turn about its axis): imported, with a warning
    flip = np.diag([-1.0, -1.0, 1.0])
    rolled = CameraSequence("cam03", good.kind, good.K, good.dist, flip @ good.R, good.t @ flip, good.size)
    write_opencv_calibration(rec / "cam03" / "calibration.yml", rolled)
    _, rep = import_recording(rec, tmp_path / "rolled", units="m")
    assert [w["value"] for w in rep["warnings"] if w["what"] == "pose"] == ["cam03"]
    write_opencv_calibration(rec / "cam03" / "calibration.yml", good)
    # a typo in the manifest names the key
    (rec / "cameras.toml").write_text((rec / "cameras.toml").read_text().replace("footage =", "fotage =", 1))
    fails(rec, r"cameras\.toml: \[\[camera\]\] 1: unknown key\(s\) fotage")
    # the CLI: one line, status 2
    assert main(["import", str(no_manifest), str(target)]) == 2
    _nothing_written(target)


def test_capture_volume_room_and_pitch(monkeypatch):
    """A 6 x 5 m room seen by 4 corner cameras at 2.4 m: the volume is the room, not the world."""
    room = [Camera.look_at([x, y, 2.4], [0, 0, 0.8], 450, (640, 480), name=f"c{i}")
            for i, (x, y) in enumerate([(-3, -2.5), (3, -2.5), (3, 2.5), (-3, 2.5)])]
    cams = [CameraSequence.from_cameras([c], name=c.name) for c in room]
    (x0, x1), (y0, y1), (z0, z1) = capture_volume(cams, min_views=3)[0]
    assert -4.5 < x0 < -1.0 and 1.0 < x1 < 4.5 and -4.0 < y0 < -1.0 and 1.0 < y1 < 4.0 and (z0, z1) == (0.0, 2.5)
    # the same rig in a stadium's scale (x 20): the volume scales with it
    big = [CameraSequence.from_cameras([Camera.look_at(c.centre * [20, 20, 6], [0, 0, 0], 1800, (1920, 1080),
                                                       name=c.name)], name=c.name) for c in room]
    (X0, X1), (Y0, Y1), _ = capture_volume(big, min_views=3)[0]
    assert 20 < X1 - X0 < 200 and 20 < Y1 - Y0 < 200
    # a studio's cameras on one wall at 2.2 m, looking across the room nearly level (as a real
    # EasyMocap rig's six do): the floor they see runs to the horizon; the volume stops at
    # twice the rig's span (10 m at least) from the cameras
    wall = [CameraSequence.from_cameras([Camera.look_at([-2.6, y, 2.2], [4.0, y * 0.5, 0.9], 1600, (1920, 1080),
                                                        name=f"w{i}")], name=f"w{i}")
            for i, y in enumerate([-1.5, -0.5, 0.5, 1.5])]
    (x0, x1), (y0, y1), _ = capture_volume(wall, min_views=3)[0]
    info = capture_volume(wall, min_views=3)[1]
    assert info["reach_m"] == 10.0 and -3.0 < x0 and x1 < 8.0 and y1 - y0 < 20.0, ((x0, x1), (y0, y1))
    import workbench.session.world as world

    monkeypatch.setattr(world, "RIG_REACH_FACTOR", 1e6)     # without the rig's bound: to the horizon
    (_, X1), _, _ = capture_volume(wall, min_views=3)[0]
    assert X1 > 50.0, X1


def test_reconstruct_an_imported_session_without_truth(synth, tmp_path, capsys):
    session, rec = synth
    centre = session.array("truth_root")[...][..., :2].reshape(-1, 2).mean(axis=0)
    x, y = (float(v) for v in centre)
    target = tmp_path / "imported"
    assert main(["import", str(rec), str(target), "--volume", str(x - 6), str(x + 6), str(y - 6), str(y + 6), "2.2",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["volume"] == [[x - 6, x + 6], [y - 6, y + 6], [0.0, 2.2]] and rep["mattes"] == "imported"
    # the recording's own mattes (footage would be keyed by default; 3 frames make no static plate)
    assert main(["reconstruct", str(target), "--json", "--voxel", "0.08", "--workers", "1", "--mattes", "given"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["mattes"] == "given"
    assert out["params"]["cvh"]["region"] == [[x - 6, x + 6], [y - 6, y + 6], [0.0, 2.2]]
    assert "conservative" not in out                             # nothing to measure against
    s = open_session(target)
    assert s.has("tracks") and out["tracks"]["n_tracks"] >= 1
    assert s.stages["reconstruct"]["params"]["cvh"]["region"] != out["params"]["cvh"]["region"]  # caller's params


@pytest.fixture(scope="module")
def rig6(tiny_session, tmp_path_factory):
    """A 6-camera recording at 960 x 540 (3 players) exported with its mattes, no faults."""
    session = open_session(tiny_session(players=3, cameras=6, frames=T, size=(960, 540), seed=0, footage=True,
                                        plates=False, unusable_rate=0.0))
    rec = tmp_path_factory.mktemp("rig6") / "rec"
    export_recording(session, rec, mattes=True)
    return session, rec


def test_two_calibrations_off_of_six_are_left_out(rig6, tmp_path, capsys):
    """An analyst's recording whose calibrations of two cameras of six (a static one, an
    operator one) are 1.9 and 1.6 degrees off the footage: the camera check leaves both
    out of every frame, and no other (the veto-share check before session 14 left a
    sound camera out first on such a rig, and the hull failed). At 320 x 180 (players
    about 25 px tall) neither check tells the two from the sound cameras."""
    session, src = rig6
    rec = tmp_path / "rec"
    shutil.copytree(src, rec)
    off = {"cam00": 1.9, "cam03": 1.6}
    for name, degrees in off.items():
        path = rec / name / "calibration.yml"
        cam = read_opencv_calibration(path)
        (wrong,) = apply_framing_errors([cam], [{"camera": 0, "start": 0, "stop": len(cam), "kind": "wrong_framing",
                                                 "rotation_deg": degrees, "axis": [0.2, 1.0, 0.3]}])
        write_opencv_calibration(path, wrong)
    for case, bad in (("sound", {}), ("off", off)):
        target = tmp_path / case
        assert main(["import", str(src if not bad else rec), str(target)]) == 0     # the volume inferred
        capsys.readouterr()
        assert main(["reconstruct", str(target), "--json", "--voxel", "0.04", "--workers", "1", "--mattes",
                     "given"]) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        frames = open_session(target).json("cvh_frames")
        assert [sorted(f["excluded"]) for f in frames] == [sorted(bad)] * T, [f["cameras"] for f in frames]
        players = [t for t in out["tracks"]["tracks"] if t["class"] == "player"]
        assert len(players) >= 3 and all(1.4 < t["height_m_median"] < 2.1 for t in players), players


def test_an_inferred_volume_keys_the_floor_not_the_stands(tiny_session, tmp_path, monkeypatch):
    """An imported recording's capture volume is inferred as the box of the ground that enough
    cameras see (issue 11), and around a pitch that box takes in the stands: cameras looking
    across see far ground behind the far boards. The keying's regions stood on that box, so
    the crowd keyed. Limited to the floor the footage shows (its colour's enclosed area, and a
    person's height above it), the operator cameras key as they do in the synthetic session
    the recording was exported from.

    Measured (a 6-camera recording at 960 x 540, 12 frames, exported and imported with no
    volume given; the operator cameras' IoU against the source's truth): 0.262 on the box
    (41,813 false pixels), 0.532 limited (10,848), the source session 0.510; on session 14's 20-frame
    6-camera recording (2 cameras wrongly calibrated) the operator cameras went from 0.269 /
    0.712 / 0.392 to 0.556 / 0.706 / 0.553, the synthetic session itself 0.594 / 0.735 / 0.559.
    """
    import workbench.capture.keying.session as keying_session
    from workbench.capture.keying import iter_keyed

    session = open_session(tiny_session(players=3, cameras=6, frames=12, size=(960, 540), seed=0, footage=True,
                                        plates=False, unusable_rate=0.0))
    rec = tmp_path / "rec"
    export_recording(session, rec, mattes=False)
    imported, _ = import_recording(rec, tmp_path / "imp")
    assert imported.meta["capture_volume"]["source"] == "inferred"
    (x0, x1), (y0, y1) = imported.meta["capture_volume"]["region"][:2]
    assert (x1 - x0) * (y1 - y0) > 1.3 * 105 * 68, "the inferred box takes in more than the pitch"
    operator = [c for c in range(session.n_cameras) if session.cameras[c].kind != "static"]

    def scores(s):
        tp = fp = fn = 0
        for t, c, m in iter_keyed(s, operator):
            g = np.asarray(session.matte(t, c, true=True)).astype(bool)
            tp, fp, fn = tp + int((m & g).sum()), fp + int((m & ~g).sum()), fn + int((g & ~m).sum())
        return tp / (tp + fp + fn), tp, fp

    source, _, _ = scores(session)
    limited, lim_tp, lim_fp = scores(imported)
    with monkeypatch.context() as mp:
        mp.setattr(keying_session, "_floor_only", lambda s: False)
        boxed, box_tp, box_fp = scores(imported)
    assert limited > boxed + 0.15 and limited > source - 0.03, (source, limited, boxed)
    assert lim_fp < 0.5 * box_fp and lim_tp > 0.97 * box_tp, "the stands go, the players stay"
    assert not keying_session._floor_only(session), "a synthetic session keys over its pitch as before"


# ----------------------------------------------------------------------------- one image size

def _rewrite_video(path: Path, fn):
    """Re-encode a camera's exported video (Motion-JPEG) with ``fn`` applied to every RGB frame."""
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(fn(bgr[..., ::-1]))
    cap.release()
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (w, h))
    for f in frames:
        out.write(np.ascontiguousarray(f[..., ::-1]))
    out.release()


def test_a_rig_of_mixed_image_sizes_is_brought_to_one(synth, rec, tmp_path, capsys):
    """Cameras whose footage is of another size are scaled and centre-cropped to the rig's
    smallest, their intrinsics with them: one camera's footage, mattes and calibration at
    twice the size, another's padded by 8 columns each side (Pose2Sim's demo has 1080- and
    1088-wide cameras). The imported cameras are the source session's (to 1e-9), the mattes
    exactly, the footage within the re-encoding's few grey levels, and a reconstruction
    from the mattes finds the same tracks."""
    session, _ = synth
    up, pad = "cam01", "cam04"
    A2 = np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1]])           # u -> 2 (u + 1/2) - 1/2
    P8 = np.array([[1.0, 0, 8.0], [0, 1, 0], [0, 0, 1]])
    for name, A, fn in ((up, A2, lambda im: cv2.resize(im, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)),
                        (pad, P8, lambda im: cv2.copyMakeBorder(im, 0, 0, 8, 8, cv2.BORDER_REPLICATE))):
        _rewrite_video(rec / name / "video.avi", fn)
        for p in sorted((rec / name / "mattes").glob("*.png")):
            cv2.imwrite(str(p), fn(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)))
        cam = session.camera(name)
        W, H = cam.size
        big = CameraSequence(cam.name, cam.kind, A @ cam.K, cam.dist, cam.R, cam.t,
                             (2 * W, 2 * H) if name == up else (W + 16, H))
        write_opencv_calibration(rec / name / "calibration.yml", big)
    # a plate at the camera's own (doubled) size comes in at the session's
    plate = np.full((180, 320, 3), (30, 140, 40), np.uint8)
    plate[40:80, 100:160] = (200, 30, 40)
    cv2.imwrite(str(rec / up / "plate.png"), cv2.resize(plate, None, fx=2, fy=2,
                                                       interpolation=cv2.INTER_NEAREST)[..., ::-1])
    text = (rec / "cameras.toml").read_text().replace(f'name = "{up}"\n', f'name = "{up}"\nplate = "{up}/plate.png"\n')
    (rec / "cameras.toml").write_text(text)
    x, y = (float(v) for v in session.array("truth_root")[...][..., :2].reshape(-1, 2).mean(axis=0))
    volume = [x - 6, x + 6, y - 6, y + 6, 2.2]
    target = tmp_path / "mixed"
    assert main(["import", str(rec), str(target), "--json", "--volume", *map(str, volume)]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out.strip().splitlines()[-1])
    assert rep["image_size"] == [320, 180]
    assert rep["conformed"] == {up: {"from": [640, 360], "scale": [0.5, 0.5], "crop": [0, 0], "kept": 1.0},
                                pad: {"from": [336, 180], "scale": [1.0, 1.0], "crop": [8, 0], "kept": 320 / 336}}
    assert [w["value"] for w in rep["warnings"] if w["what"] == "image size"] == [up, pad]
    assert "camera 'cam04': its footage is 336x180 pixels and the session's 320x180: scaled by 1 x 1 and cropped at " \
           "(8, 0), 95.2% of its view kept" in out.err
    s = open_session(target)
    _same_cameras(s.cameras, session.cameras)
    assert s.meta["import"]["cameras"][pad]["conformed"] == rep["conformed"][pad]
    assert "conformed" not in s.meta["import"]["cameras"]["cam00"]
    assert np.array_equal(session_plate(s, up), plate)
    assert np.array_equal(s.mattes[...] != 0, session.mattes[...] != 0)
    for c in (up, pad):
        diff = [np.abs(s.frame(t, c).astype(int) - session.frame(t, c)).mean() for t in range(T)]
        assert max(diff) < 3.0, (c, diff)
    # the same hull and tracks as the recording at one size
    import_recording(synth[1], tmp_path / "same", volume=volume)
    figures = []
    for path in (target, tmp_path / "same"):
        assert main(["reconstruct", str(path), "--json", "--voxel", "0.08", "--workers", "1", "--mattes", "given"]) == 0
        figures.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["tracks"])
    assert figures[0] == figures[1] and figures[0]["n_tracks"] >= 1
    # a size asked for: every camera scaled to it, cam01 kept, cam04 doubled and cropped at 16
    assert main(["import", str(rec), str(tmp_path / "large"), "--image-size", "640x360", "--json"]) == 0
    rep2 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    s2 = open_session(tmp_path / "large")
    assert rep2["image_size"] == [640, 360] and tuple(s2.cameras[0].size) == (640, 360)
    assert set(rep2["conformed"]) == set(session.camera_names) - {up} and rep2["conformed"][pad]["crop"] == [16, 0]
    for c in session.camera_names:
        assert np.allclose(s2.camera(c).K, A2 @ session.camera(c).K, atol=1e-9), c
    with pytest.raises(DataError, match=r"--image-size \(image_size=\): field 'image_size' must be two positive "
                                        r"whole numbers \[width, height\], got \(640, 0\)"):
        import_recording(rec, tmp_path / "bad", image_size=(640, 0))
    (rec / "cameras.toml").write_text("image_size = [640.5, 360]\n" + (rec / "cameras.toml").read_text())
    with pytest.raises(DataError, match=r"rec/cameras\.toml: field 'image_size' must be two positive whole numbers"):
        import_recording(rec, tmp_path / "bad")
    _nothing_written(tmp_path / "bad")


def test_footage_a_macroblock_short_of_its_calibration(synth, rec, tmp_path):
    """Footage 8 px narrower than its calibration's image_width (1080 against 1088) is the
    calibrated image cut at the right: taken, warned, the intrinsics kept. 16 px is an error
    naming the file and node."""
    session, _ = synth
    cam = session.camera("cam00")
    for extra, ok in ((8, True), (16, False)):
        wide = CameraSequence(cam.name, cam.kind, cam.K, cam.dist, cam.R, cam.t, (cam.size[0] + extra, cam.size[1]))
        write_opencv_calibration(rec / "cam00" / "calibration.yml", wide)
        if ok:
            s, rep = import_recording(rec, tmp_path / "cut")
            _same_cameras(s.cameras, session.cameras)
            (w,) = [w for w in rep["warnings"] if w["what"] == "image size"]
            assert w["value"] == "cam00" and "footage is 320x180 pixels but node 'image_width' says 328: taken as " \
                                               "the calibrated image cut at the right and bottom" in w["why"]
        else:
            with pytest.raises(DataError, match=r"cam00/calibration\.yml: node 'image_width' is 336 but the footage "
                                                r"is 320x180 pixels"):
                import_recording(rec, tmp_path / "wide")
            _nothing_written(tmp_path / "wide")


def _without_calibration_lines(rec: Path, names) -> str:
    text = (rec / "cameras.toml").read_text()
    for n in names:
        text = text.replace(f'calibration = "{n}/calibration.yml"\n', "")
    return text


def test_one_rig_file_for_the_cameras(synth, rec, tmp_path):
    """A manifest's top-level rig TOML calibrates the cameras that give none, each found by its
    name (one by ``calibration_name``); the session's cameras come back to 1e-9."""
    session, _ = synth
    static = [c for c in session.cameras if c.kind == "static"]
    renamed = [dataclasses.replace(static[0], name="left")] + static[1:]
    write_rig_toml(rec / "Calib.toml", renamed)
    text = _without_calibration_lines(rec, [c.name for c in static])
    text = text.replace("[[camera]]", 'calibration = "Calib.toml"\n\n[[camera]]', 1)
    text = text.replace(f'name = "{static[0].name}"\n', f'name = "{static[0].name}"\ncalibration_name = "left"\n')
    (rec / "cameras.toml").write_text(text)
    s, rep = import_recording(rec, tmp_path / "rig")
    _same_cameras(s.cameras, session.cameras)
    assert rep["units"] == "m" and [c.kind for c in s.cameras] == [c.kind for c in session.cameras]
    assert s.meta["import"]["cameras"][static[0].name]["calibration"].endswith("Calib.toml")
    # without the calibration_name the rig has no camera of that name: an error listing its cameras
    (rec / "cameras.toml").write_text(text.replace('calibration_name = "left"\n', ""))
    with pytest.raises(DataError, match=rf"Calib\.toml: camera '{static[0].name}' is not among its cameras"
                                        rf" \(cam\d+, cam\d+, left\)"):
        import_recording(rec, tmp_path / "unnamed")
    _nothing_written(tmp_path / "unnamed")
    (rec / "cameras.toml").write_text(text.replace('calibration = "Calib.toml"', 'calibration = "cam00/calibration.yml"'))
    with pytest.raises(DataError, match=r"cameras\.toml: field 'calibration' \(top level\) must be one rig file"):
        import_recording(rec, tmp_path / "yml")


def _project(synth, root: Path, calibration: str) -> list:
    """A Pose2Sim-style project of the synthetic session's static cameras: videos/, one rig file
    in calibration/, a Config.toml that is not a calibration, a plate for the first camera."""
    session, rec = synth
    static = [c for c in session.cameras if c.kind == "static"]
    (root / "videos").mkdir(parents=True)
    (root / "calibration").mkdir()
    for c in static:
        shutil.copyfile(rec / c.name / "video.avi", root / "videos" / f"{c.name}.avi")
    (root / "calibration" / calibration).write_text(qca_text(static) if calibration.endswith(".qca.txt")
                                                    else pose2sim_toml(static, [c.name for c in static]))
    (root / "Config.toml").write_text('[project]\nframe_rate = 25\n[pose]\nmodel = "body"\n')
    (root / "plates").mkdir()
    cv2.imwrite(str(root / "plates" / f"{static[0].name}.png"), np.full((180, 320, 3), (40, 140, 30), np.uint8))
    return static


def test_a_pose2sim_project_imports_without_a_manifest(synth, tmp_path, capsys):
    """videos/ + calibration/Calib.qca.txt (Qualisys: mm, fixed by the format) or Calib.toml:
    one camera per video, the same cameras as the session's; two rig files are an error."""
    for calib, units in (("Calib.qca.txt", "mm"), ("Calib_scene.toml", "m")):
        root = tmp_path / calib
        static = _project(synth, root, calib)
        assert main(["import", str(root), str(tmp_path / f"s_{calib}"), "--json"]) == 0
        out = capsys.readouterr()
        rep = json.loads(out.out.strip().splitlines()[-1])
        assert rep["cameras"] == [c.name for c in static] and rep["units"] == units and rep["plates"] == [static[0].name]
        s = open_session(tmp_path / f"s_{calib}")
        _same_cameras(s.cameras, static, atol=1e-9)
        if units == "mm":
            assert "units inferred: mm (fixed by the calibration format" in out.err
            assert s.meta["world"]["scale"] == 0.001
    # a second rig file, or a video the rig file does not hold: errors naming the files, nothing written
    write_rig_toml(root / "calibration" / "Calib_old.toml", static)
    with pytest.raises(DataError, match=r"2 rig calibration files \(calibration/Calib_old\.toml, "
                                        r"calibration/Calib_scene\.toml\); write a cameras\.toml manifest"):
        import_recording(root, tmp_path / "two")
    _nothing_written(tmp_path / "two")
    (root / "calibration" / "Calib_old.toml").unlink()
    shutil.copyfile(root / "videos" / f"{static[0].name}.avi", root / "videos" / "cam99.avi")
    with pytest.raises(DataError, match=r"Calib_scene\.toml: camera 'cam99' is not among its cameras"):
        import_recording(root, tmp_path / "extra")
    _nothing_written(tmp_path / "extra")


def test_an_easymocap_dataset_imports_without_a_manifest(synth, tmp_path):
    """intri.yml + extri.yml and images/<camera>/000000.jpg ... (ZJU-MoCap, EasyMocap): the
    cameras found by name, numbered images as footage."""
    session, _ = synth
    static = [c for c in session.cameras if c.kind == "static"]
    root = tmp_path / "zju"
    for c in static:
        d = root / "images" / c.name.replace("cam", "")          # cameras named 00, 01, ...
        d.mkdir(parents=True)
        for t in range(T):
            cv2.imwrite(str(d / f"{t:06d}.png"), session.frame(t, c.name)[..., ::-1])
    easymocap_pair(root, static, names=[c.name.replace("cam", "") for c in static])
    s, rep = import_recording(root, tmp_path / "s", rate_hz=25.0)
    assert rep["cameras"] == [c.name.replace("cam", "") for c in static] and rep["frames"] == T
    for a, b in zip(s.cameras, static, strict=True):
        for k in ("K", "dist", "R", "t"):
            assert np.allclose(getattr(a, k), getattr(b, k), atol=1e-9, rtol=0), (a.name, k)
    assert max(np.abs(s.frame(t, 0).astype(int) - session.frame(t, static[0].name)).mean() for t in range(T)) < 3.0
    # its masks (0/1 PNGs, as ZJU-MoCap's) in mask/<camera>/: the session's mattes
    for c in static:
        d = root / "mask" / c.name.replace("cam", "")
        d.mkdir(parents=True)
        for t in range(T):
            cv2.imwrite(str(d / f"{t:06d}.png"), (session.matte(t, c.name) != 0).astype(np.uint8))
    s2, rep2 = import_recording(root, tmp_path / "masked", rate_hz=25.0)
    want = np.stack([[session.matte(t, c.name) != 0 for c in static] for t in range(T)])
    assert np.array_equal(s2.mattes[...] != 0, want) and want.any()
    shutil.rmtree(root / "mask" / static[1].name.replace("cam", ""))
    with pytest.raises(DataError, match=rf"mask: mattes \(PNG\) for camera '00' but not for camera "
                                        rf"'{static[1].name.replace('cam', '')}'"):
        import_recording(root, tmp_path / "half")
    _nothing_written(tmp_path / "half")


def test_cameras_that_did_not_start_together_are_brought_into_step(synth, rec, tmp_path, capsys):
    """A camera whose footage (and per-frame calibration) starts 2 frames early, given
    ``start = 2``, comes back as the source camera in step; ``frames`` trims the session; a
    start past the footage or a length longer than a camera has are errors naming them."""
    session, _ = synth
    op = next(c for c in session.cameras if c.kind == "operator")
    text = "\n".join(line for line in (rec / "cameras.toml").read_text().splitlines() if not line.startswith("mattes"))
    # two early frames (black) before the synchronised ones, and two calibration frames for them
    src = rec / op.name / "video.avi"
    frames = [np.zeros((180, 320, 3), np.uint8)] * 2 + [session.frame(t, op.name) for t in range(T)]
    w = cv2.VideoWriter(str(tmp_path / "early.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (320, 180))
    for f in frames:
        w.write(f[..., ::-1])
    w.release()
    shutil.copy(tmp_path / "early.avi", src)
    idx = np.r_[0, 0, np.arange(T)]
    early = CameraSequence(op.name, op.kind, op.K[idx], op.dist[idx], op.R[idx], op.t[idx], op.size)
    write_opencv_calibration(rec / op.name / "calibration.yml", early, per_frame=True)
    (rec / "cameras.toml").write_text(text)
    with pytest.raises(DataError, match=rf"camera '{op.name}' has {T + 2} frames but camera 'cam00' has {T} .*give each "
                                        rf"camera's 'start'"):
        import_recording(rec, tmp_path / "unsynced")
    synced = text.replace(f'name = "{op.name}"\n', f'name = "{op.name}"\nstart = 2\n')
    (rec / "cameras.toml").write_text(synced)
    s, rep = import_recording(rec, tmp_path / "synced")
    assert s.n_frames == T and rep["starts"] == {op.name: 2}
    assert s.meta["import"]["cameras"][op.name]["start"] == 2
    _same_cameras(s.cameras, session.cameras)
    for t in range(T):
        assert np.abs(s.frame(t, op.name).astype(int) - session.frame(t, op.name)).mean() < 3.0
    assert rep["footage"][op.name] == "re-encoded as Motion-JPEG, frames 2..4"
    assert main(["info", str(tmp_path / "synced")]) == 0
    assert f"    {op.name}: calibration calibration.yml; from footage frame 2; no plate" in capsys.readouterr().out
    # the session's length, by the manifest or the command line
    assert main(["import", str(rec), str(tmp_path / "two"), "--frames", "2", "--json"]) == 0
    rep2 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    s2 = open_session(tmp_path / "two")
    assert rep2["frames"] == 2 and s2.n_frames == 2 and rep2["footage"]["cam00"].startswith("re-encoded")
    assert np.allclose(s2.camera(op.name).R, op.R[:2])
    with pytest.raises(DataError, match=r"camera 'cam00' has 3 frames from its start \(0\) on, fewer than the "
                                        r"session's 4 \('frames'\)"):
        import_recording(rec, tmp_path / "long", frames=4)
    _nothing_written(tmp_path / "long")
    (rec / "cameras.toml").write_text(synced.replace("start = 2", "start = 5"))
    with pytest.raises(DataError, match=rf"video\.avi: camera '{op.name}': field 'start' is 5 but its footage has "
                                        rf"{T + 2} frames"):
        import_recording(rec, tmp_path / "late")
    (rec / "cameras.toml").write_text(synced.replace("start = 2", "start = -1"))
    with pytest.raises(DataError, match=rf"cameras\.toml: camera '{op.name}': field 'start' must be a frame number"):
        import_recording(rec, tmp_path / "negative")


def test_a_session_out_as_a_pose2sim_project_and_back(synth, tmp_path, capsys):
    """``export-recording --layout pose2sim``: videos/, calibration/Calib.toml, plates/, mattes/ of
    the static cameras (the operator cameras move: left out, said); imported again without a
    manifest, the same cameras, footage and mattes."""
    session, _ = synth
    static = [c.name for c in session.cameras if c.kind == "static"]
    out = tmp_path / "p2s"
    assert main(["export-recording", str(session.path), str(out), "--layout", "pose2sim", "--mattes", "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["cameras"] == static and info["layout"] == "pose2sim"
    assert set(info["skipped_why"]) == set(session.camera_names) - set(static)
    assert all("moves" in w for w in info["skipped_why"].values())
    assert sorted(p.name for p in (out / "videos").iterdir()) == [f"{n}.avi" for n in static]
    s, rep = import_recording(out, tmp_path / "back")
    assert rep["cameras"] == static and rep["mattes"] == "imported" and rep["units"] == "m"
    _same_cameras(s.cameras, [session.camera(n) for n in static])
    for n in static:
        for t in range(T):
            assert np.array_equal(s.frame(t, n), session.frame(t, n))
    want = np.stack([[session.matte(t, n) != 0 for n in static] for t in range(T)])
    assert np.array_equal(s.mattes[...] != 0, want)
    with pytest.raises(FileExistsError, match="exists and is not empty"):
        export_recording(session, out, layout="pose2sim")
    assert export_recording(session, out, layout="pose2sim", overwrite=True)["cameras"] == static


def test_a_fisheye_camera_is_undistorted_to_a_pinhole_one(synth, tmp_path, capsys):
    """A rig TOML with ``fisheye = true`` (anipose's GoPro cameras): the footage is made here by
    viewing the source camera's through a fisheye lens; imported, the session's pinhole camera
    and its undistorted footage agree with the source camera's view of the same rays."""
    session, _ = synth
    static = [session.camera(c.name) for c in session.cameras if c.kind == "static"][:3]
    D = np.array([-0.06, 0.01, 0.0, 0.0])
    root = tmp_path / "fish"
    (root / "videos").mkdir(parents=True)
    W, H = static[0].size

    def source_pixels_of(K_from, dist_from, fisheye, cam):
        """Pixels in the source camera of each pixel of an image of camera (K_from, dist)."""
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        px = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
        xy = (cv2.fisheye.undistortPoints(px, K_from, dist_from) if fisheye
              else cv2.undistortPoints(px, K_from, dist_from)).reshape(-1, 2)
        X = np.concatenate([xy, np.ones((len(xy), 1))], 1)
        p = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cam.K[0], cam.dist[0])[0].reshape(H, W, 2)
        return p[..., 0].astype(np.float32), p[..., 1].astype(np.float32)

    for cam in static:
        mx, my = source_pixels_of(cam.K[0], D.reshape(4, 1), True, cam)
        w = cv2.VideoWriter(str(root / "videos" / f"{cam.name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
        for t in range(T):
            w.write(cv2.remap(session.frame(t, cam.name), mx, my, cv2.INTER_LINEAR)[..., ::-1])
        w.release()
    text = pose2sim_toml(static, [c.name for c in static]).replace("fisheye = false", "fisheye = true")
    for cam in static:                              # the fisheye's own four coefficients
        d = cam.dist[0]
        text = text.replace(f"distortions = [ {float(d[0])!r}, {float(d[1])!r}, {float(d[2])!r}, {float(d[3])!r}]",
                            "distortions = [ " + ", ".join(repr(float(x)) for x in D) + "]", 1)
    (root / "calibration").mkdir()
    (root / "calibration" / "Calib.toml").write_text(text)
    s, rep = import_recording(root, tmp_path / "s")
    assert rep["footage"][static[0].name] == "re-encoded as Motion-JPEG, undistorted (fisheye)"
    assert [n["value"] for n in rep["inferred"] if n["what"] == "lens"] == [c.name for c in static]
    for cam in static:
        got = s.camera(cam.name)
        assert np.allclose(got.R, cam.R) and np.allclose(got.t, cam.t) and not got.dist.any()
        assert "fisheye" in s.meta["import"]["cameras"][cam.name]
        # the session's footage is the source camera's view through the session's pinhole camera
        mx, my = source_pixels_of(got.K[0], np.zeros(5), False, cam)
        want = cv2.remap(session.frame(1, cam.name), mx, my, cv2.INTER_LINEAR)
        inside = (mx > 2) & (mx < W - 3) & (my > 2) & (my < H - 3)
        diff = np.abs(s.frame(1, cam.name).astype(int) - want)[inside]
        # (the fisheye sees wider than the source: rays outside it are black in the footage made here)
        assert inside.mean() > 0.75 and diff.mean() < 4.0, (cam.name, inside.mean(), diff.mean())
    # `workbench info` says where the session came from and what the import did to each camera
    assert main(["info", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    assert f"imported from {root.resolve()} (its folders): calibration in m, up z" in text
    assert f"    {static[0].name}: calibration Calib.toml; fisheye, undistorted (focal {static[0].K[0, 0, 0]:.1f} -> " in text


def test_a_dry_run_checks_everything_and_writes_nothing(synth, rec, tmp_path, capsys):
    """``import --dry-run``: the same report as the import (cameras, frames, units, volume,
    what each camera's footage would go through), nothing written; a bad file fails it the same."""
    target = tmp_path / "never"
    assert main(["import", str(rec), str(target), "--dry-run", "--json"]) == 0
    out = capsys.readouterr()
    dry = json.loads(out.out.strip().splitlines()[-1])
    assert dry["dry_run"] is True and dry["session"] is None and not target.exists()
    assert "volume inferred" in out.err
    _, real = import_recording(rec, tmp_path / "real")
    assert real["dry_run"] is False
    for k in ("cameras", "frames", "image_size", "units", "up", "volume", "rate_hz", "footage", "plates", "mattes"):
        assert dry[k] == real[k], k
    assert main(["import", str(rec), str(target), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "would import 6 cameras x 3 frames" in text and "(dry run: nothing written)" in text
    assert "cam00: footage to be copied (Motion-JPEG)" in text and not target.exists()
    (rec / "cam01" / "calibration.yml").write_text("%YAML:1.0\ncamera_matrix: [1, 2\n")
    assert main(["import", str(rec), str(target), "--dry-run"]) == 2
    assert "cam01/calibration.yml" in capsys.readouterr().err and not target.exists()
