"""Rig calibration files (one file, every camera): the markerless-mocap TOML (Pose2Sim, anipose,
FreeMoCap, Caliscope) and Qualisys's .qca.txt, read against cameras of known parameters."""

import cv2
import numpy as np
import pytest
from rig_files import easymocap_pair, pose2sim_toml, qca_text

from workbench.capture.camera import Camera, CameraSequence
from workbench.errors import DataError
from workbench.session.rig_calibration import (
    is_rig_file,
    read_rig_calibration,
    read_rig_file,
    write_rig_toml,
)

SIZE = (640, 360)


def _camera(name, centre, f=520.0, dist=(-0.08, 0.012, 0.0007, -0.0004, 0.0)):
    cam = Camera.look_at(centre, [0.3, -0.2, 0.9], f, SIZE, name=name)
    cam = Camera(cam.K + np.array([[0, 0, 3.25], [0, 0, -2.5], [0, 0, 0]]), np.array(dist, float), cam.R, cam.t,
                 SIZE, name)
    return CameraSequence.from_cameras([cam])


RIG = [_camera("cam01", [6.0, -5.0, 3.0]), _camera("cam02", [-6.5, -4.0, 2.5]), _camera("cam03", [0.5, 7.0, 4.0])]


def _project(cam: CameraSequence, X):
    """Pixels of world points by OpenCV from the raw parameters (the reference)."""
    rvec = cv2.Rodrigues(cam.R[0])[0]
    return cv2.projectPoints(np.asarray(X, float), rvec, cam.t[0], cam.K[0], cam.dist[0])[0].reshape(-1, 2)


POINTS = np.array([[0.3, -0.2, 0.9], [1.5, 0.5, 0.0], [-1.0, 1.2, 1.8], [0.0, 0.0, 0.0]])


def test_a_written_rig_toml_reads_back_and_projects_the_same(tmp_path):
    path = write_rig_toml(tmp_path / "Calib.toml", RIG)
    assert is_rig_file(path) and is_rig_file("x/Calib.QCA.txt") and not is_rig_file("c.yml")
    entries = read_rig_file(path)
    assert [e.name for e in entries] == ["cam01", "cam02", "cam03"] and all(e.size == SIZE for e in entries)
    for ref in RIG:
        back = read_rig_calibration(path, ref.name, n_frames=4)
        assert len(back) == 4 and back.kind == "static" and tuple(back.size) == SIZE
        for k in ("K", "dist", "R", "t"):
            assert np.allclose(getattr(back, k), getattr(ref, k)[:1], atol=1e-12, rtol=0), k
        assert np.allclose(_project(back, POINTS), _project(ref, POINTS), atol=1e-9)
        assert back.meta["calibration_name"] == ref.name and "units" not in back.meta
    moving = CameraSequence.from_cameras([RIG[0].at(0), RIG[1].at(0)])
    with pytest.raises(ValueError, match="moves"):
        write_rig_toml(tmp_path / "moving.toml", [moving])


def test_pose2sim_and_anipose_files_as_their_tools_write_them(tmp_path):
    p = tmp_path / "Calib_scene.toml"
    p.write_text(pose2sim_toml(RIG, ["cam01", "cam02", "cam03"]))
    cam = read_rig_calibration(p, "cam02")
    assert np.allclose(_project(cam, POINTS), _project(RIG[1], POINTS), atol=1e-9)
    # anipose: tables cam_0, cam_1, ... with the cameras' own names inside
    a = tmp_path / "calibration.toml"
    a.write_text(pose2sim_toml(RIG, ["cam_0", "cam_1", "cam_2"], ["A", "B", "C"], size_float=False))
    assert np.allclose(read_rig_calibration(a, "B").t, RIG[1].t[0], atol=1e-12)
    assert np.allclose(read_rig_calibration(a, "cam_2").t, RIG[2].t[0], atol=1e-12)     # by table key
    # names up to case, separators and leading zeros: video cam1.mp4 is table [cam_01]
    b = tmp_path / "zeros.toml"
    b.write_text(pose2sim_toml(RIG, ["cam_01", "cam_02", "cam_03"]))
    assert np.allclose(read_rig_calibration(b, "Cam3").R, RIG[2].R[0], atol=1e-12)
    assert read_rig_calibration(b, "cam-2", entry="cam_02").name == "cam-2"
    with pytest.raises(DataError, match=r"zeros.toml: camera 'cam4' is not among its cameras \(cam_01, cam_02, "
                                        r"cam_03\); name its entry with calibration_name"):
        read_rig_calibration(b, "cam4")
    with pytest.raises(DataError, match=r"camera 'cam1': field 'calibration_name' 'cam_9' is not among its cameras"):
        read_rig_calibration(b, "cam1", entry="cam_9")
    both = tmp_path / "both.toml"
    both.write_text(pose2sim_toml(RIG[:2], ["cam1", "cam01"]))
    assert read_rig_calibration(both, "cam01").meta["calibration_name"] == "cam01"        # exact first
    with pytest.raises(DataError, match=r"camera 'Cam_1': 2 of its cameras fit"):
        read_rig_calibration(both, "Cam_1")


def test_a_qualisys_calibration(tmp_path):
    p = tmp_path / "Calib.qca.txt"
    p.write_text(qca_text(RIG, left=16, top=8))
    assert [(e.name, e.size, e.units) for e in read_rig_file(p)] == [(c.name, SIZE, "mm") for c in RIG]
    for ref in RIG:
        cam = read_rig_calibration(p, ref.name)
        assert cam.meta["units"] == "mm"
        assert np.allclose(cam.K, ref.K, atol=1e-9) and np.allclose(cam.dist, ref.dist, atol=1e-12)
        assert np.allclose(cam.R, ref.R, atol=1e-12) and np.allclose(cam.t, ref.t * 1000.0, atol=1e-8)
        assert np.allclose(cam.at(0).centre / 1000.0, ref.at(0).centre, atol=1e-12)
    # the footage a macroblock short of the video window: the window cut at the right
    cut = read_rig_calibration(p, "cam01", size=(SIZE[0] - 8, SIZE[1]))
    assert cut.size == (SIZE[0] - 8, SIZE[1]) and np.allclose(cut.K, RIG[0].K, atol=1e-9)
    assert "element <fov_video> (width) says 640" in cut.meta["size_note"]


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("translation = [ ", "translatio = [ ", 1),
     r"Calib.toml: table \[cam01\]: field 'translation' is missing"),
    (lambda s: s.replace("matrix = [ [ ", "matrix = [ [ nan, ", 1),
     r"table \[cam01\]: field 'matrix' must be 3 x 3 numbers"),
    (lambda s: s.replace("0.0, 1.0]]", "0.0, nan]]", 1), r"table \[cam01\]: field 'matrix' holds a NaN"),
    (lambda s: s.replace("fisheye = false", 'fisheye = "yes"', 1), r"table \[cam01\]: field 'fisheye' must be true or "
                                                                   r"false"),
    (lambda s: s.replace("fisheye = false", "fisheye = true", 1).replace("distortions = [ ", "distortions = [ 0.0, ", 1),
     r"table \[cam01\]: field 'distortions' has 5 numbers; a fisheye camera \(OpenCV's cv2.fisheye model\) has 4"),
    (lambda s: s.replace("distortions = [ ", "distortions = [ 0.0, 0.0, ", 1),
     r"table \[cam01\]: field 'distortions' has 6 numbers; expected 4, 5, 8, 12 or 14"),
    (lambda s: s.replace("rotation = [ ", "rotation = [ 0.0, ", 1),
     r"table \[cam01\]: field 'rotation' must be 3 numbers \(Rodrigues\) or 3 x 3"),
    (lambda s: s.replace("size = [ 640.0, 360.0]", 'size = [ 640.0, "360"]', 1),
     r"table \[cam01\]: field 'size' must be 2 numbers"),
    (lambda s: s.replace("[metadata]", "[metadata", 1), r"Calib.toml: not valid TOML"),
    (lambda s: s.replace('name = "cam02"', 'name = "cam01"', 1), r"table \[cam02\]: camera name 'cam01' is also "
                                                                 r"table \[cam01\]'s"),
])
def test_bad_toml_names_the_file_table_and_field(tmp_path, edit, message):
    p = tmp_path / "Calib.toml"
    p.write_text(edit(pose2sim_toml(RIG, ["cam01", "cam02", "cam03"])))
    with pytest.raises(DataError, match=message):
        read_rig_calibration(p, "cam01", size=SIZE)


def test_a_fisheye_camera_reads_as_the_pinhole_camera_it_is_undistorted_to(tmp_path):
    """anipose writes fisheye = true for GoPro-like lenses: the camera is read as the pinhole
    camera of its undistortion (the pose the same, no distortion), the remap in its meta."""
    from workbench.session.fisheye import Undistort

    p = tmp_path / "calibration.toml"
    p.write_text(pose2sim_toml(RIG, ["cam_0", "cam_1", "cam_2"], ["A", "B", "C"]).replace("fisheye = false",
                                                                                          "fisheye = true"))
    cam = read_rig_calibration(p, "B")
    ud = cam.meta["fisheye"]
    assert isinstance(ud, Undistort) and np.allclose(ud.K_fisheye, RIG[1].K[0]) and np.allclose(ud.D, RIG[1].dist[0, :4])
    assert np.allclose(cam.K[0], ud.K) and not cam.dist.any() and np.allclose(cam.R, RIG[1].R)
    # a point seen by the pinhole camera at pixel p is where the undistortion takes the fisheye's pixel
    X = np.array([[0.4, -0.3, 6.0]])                          # camera frame
    p_pin = (cam.K[0] @ X[0])[:2] / X[0, 2]
    q = ud.project(X)[0]
    img = np.zeros((SIZE[1], SIZE[0]), np.float32)
    img[int(round(q[1])), int(round(q[0]))] = 1000.0
    out = ud.image(cv2.GaussianBlur(img, (0, 0), 1.5))
    y, x = np.unravel_index(np.argmax(out), out.shape)
    assert abs(x - p_pin[0]) <= 1.5 and abs(y - p_pin[1]) <= 1.5, ((x, y), p_pin)


def test_caliscope_nested_tables(tmp_path):
    """Caliscope's camera_array.toml: [cameras.0], [cameras.1] ... with a 3 x 3 rotation, extra
    fields, and ignore = true for a camera the calibration left out."""
    rows = []
    for i, cam in enumerate(RIG):
        K, d, R, t = (np.asarray(a, float).tolist() for a in (cam.K[0], cam.dist[0], cam.R[0], cam.t[0]))
        rows += [f"[cameras.{i}]", f"cam_id = {i}", "rotation_count = 0", "error = 0.3", "grid_count = 20",
                 f"ignore = {'true' if i == 2 else 'false'}", f"size = [{SIZE[0]}, {SIZE[1]}]", f"matrix = {K}",
                 f"distortions = {d}", f"translation = {t}", f"rotation = {R}",
                 "verified_resolutions = [[640, 480], [1280, 720]]", ""]
    p = tmp_path / "camera_array.toml"
    p.write_text("\n".join(rows))
    assert [(e.key, e.where) for e in read_rig_file(p, strict=False)] == [("0", "table [cameras.0]"),
                                                                          ("1", "table [cameras.1]"),
                                                                          ("2", "table [cameras.2]")]
    assert np.allclose(_project(read_rig_calibration(p, "1"), POINTS), _project(RIG[1], POINTS), atol=1e-9)
    with pytest.raises(DataError, match=r"table \[cameras.2\]: field 'ignore' is true"):
        read_rig_calibration(p, "2")


def test_an_uncalibrated_camera_does_not_stop_the_others(tmp_path):
    """Caliscope and anipose keep a table for a camera without extrinsics: the file still
    serves the calibrated cameras, and asking for that one names what it lacks."""
    p = tmp_path / "config.toml"
    text = pose2sim_toml(RIG, ["cam_0", "cam_1", "cam_2"])
    start = text.index("[cam_2]")
    text = text[:start] + text[start:].replace("translation = ", "# translation = ", 1)
    p.write_text(text)
    assert np.allclose(read_rig_calibration(p, "cam_0").t, RIG[0].t[0], atol=1e-12)
    with pytest.raises(DataError, match=r"config.toml: table \[cam_2\]: field 'translation' is missing"):
        read_rig_calibration(p, "cam_2")
    with pytest.raises(DataError, match=r"table \[cam_2\]: field 'translation' is missing"):
        read_rig_file(p)
    assert [e.error is None for e in read_rig_file(p, strict=False)] == [True, True, False]


def test_bad_rig_files_and_sizes(tmp_path):
    p = tmp_path / "Calib.toml"
    p.write_text(pose2sim_toml(RIG, ["cam01", "cam02", "cam03"]))
    with pytest.raises(DataError, match=r"table \[cam01\]: field 'size' \(width\) is 640 but the footage is 600x360"):
        read_rig_calibration(p, "cam01", size=(600, 360))
    empty = tmp_path / "Config.toml"
    empty.write_text('[project]\nframe_rate = 60\n')
    with pytest.raises(DataError, match=r"Config.toml: holds no camera"):
        read_rig_file(empty)
    with pytest.raises(DataError, match=r"missing.toml: calibration file does not exist"):
        read_rig_file(tmp_path / "missing.toml")
    q = tmp_path / "Calib.qca.txt"
    q.write_text(qca_text(RIG).replace('focalLengthV="', 'focalLengthW="', 1))
    with pytest.raises(DataError, match=r"Calib.qca.txt: camera 'cam01': attribute 'focalLengthV' of <intrinsic> "
                                        r"is missing"):
        read_rig_file(q)
    q.write_text(qca_text(RIG).replace('x="', 'x="nan', 1))
    with pytest.raises(DataError, match=r"camera 'cam01': attribute 'x' of <transform> 'nan.*' is not a number"):
        read_rig_file(q)
    q.write_text(qca_text(RIG).replace("</cameras>", "", 1))
    with pytest.raises(DataError, match=r"Calib.qca.txt: not a readable Qualisys calibration \(XML"):
        read_rig_file(q)
    q.write_text(qca_text(RIG).replace('r11="', 'r11="2', 1))
    with pytest.raises(DataError, match=r"Calib.qca.txt: camera 'cam01': element <transform> \(r11 ... r33\) is not "
                                        r"a rotation matrix"):
        read_rig_calibration(q, "cam01")


def test_easymocap_intri_and_extri(tmp_path):
    """ZJU-MoCap / EasyMocap's pair: cameras named 1, 2, 3, either file names the pair."""
    intri, extri = easymocap_pair(tmp_path, RIG, names=["1", "2", "3"])
    assert is_rig_file(intri) and is_rig_file(extri)
    for path in (intri, extri):
        assert [e.name for e in read_rig_file(path)] == ["1", "2", "3"]
    for ref, n, entry in zip(RIG, ["01", "2", "cam3"], [None, None, "3"]):   # cam3 is not 3: by calibration_name
        back = read_rig_calibration(extri, n, entry=entry)
        assert np.allclose(_project(back, POINTS), _project(ref, POINTS), atol=1e-9) and back.size == SIZE
    # Rodrigues only, no image size (then the footage's): the same cameras
    sub = tmp_path / "rvec"
    sub.mkdir()
    easymocap_pair(sub, RIG, names=["a", "b", "c"], sizes=False, rodrigues=True)
    cam = read_rig_calibration(sub / "extri.yml", "b", size=SIZE)
    assert np.allclose(cam.R, RIG[1].R, atol=1e-12) and np.allclose(cam.t, RIG[1].t, atol=1e-12)
    with pytest.raises(DataError, match=r"extri.yml: camera 'b': no image size \(intri.yml nodes 'W_b' / 'H_b'\)"):
        read_rig_calibration(sub / "extri.yml", "b")
    # a node missing, a file missing: named
    text = (sub / "intri.yml").read_text().replace("K_b:", "Kb:")
    (sub / "intri.yml").write_text(text)
    with pytest.raises(DataError, match=r"intri.yml: camera 'b': node 'K_b' is missing"):
        read_rig_file(sub / "extri.yml")
    (sub / "intri.yml").unlink()
    with pytest.raises(DataError, match=r"intri.yml: calibration file does not exist \(EasyMocap's intri.yml and "
                                        r"extri.yml go together\)"):
        read_rig_file(sub / "extri.yml")
