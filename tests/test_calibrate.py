"""Calibration from the pitch markings: the model asset, initialisation, refinement, tracking, CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from workbench.capture import calibrate as cb
from workbench.capture.camera import Camera
from workbench.capture.pitch import Pitch
from workbench.cli import main

W, H = 640, 360
# a wide shot from the south stand over the west half, with barrel distortion
TRUE = Camera.look_at([-20.0, -70.0, 20.0], [-30.0, 0.0, 0.0], 1450 * W / 1920, (W, H),
                      dist=[-0.05, 0.01, 0.0, 0.0, 0.0])
# pitch points an operator would click: corner, penalty-area corners, halfway ends, goal-area corner, centre
CLICKS = np.array([[-52.5, -34.0], [-36.0, -20.16], [-36.0, 20.16], [0.0, -34.0], [0.0, 34.0],
                   [-47.0, -9.16], [0.0, 0.0]])


@pytest.fixture(scope="module")
def texture():
    return Pitch().texture(resolution_m=0.05)


def _render(cam, texture):
    from workbench.synth.background import render_background

    return render_background(cam, texture)


@pytest.fixture(scope="module")
def frame(texture):
    return _render(TRUE, texture)


@pytest.fixture(scope="module")
def model():
    return cb.pitch_model()


def _error_px(true: Camera, est: Camera, model) -> tuple[float, float]:
    """Median and 95th percentile distance (px) between the model's points as the two cameras project them."""
    P, _ = model.samples(0.5)
    v = cb._visible(true, P)
    e = np.linalg.norm(true.project(P[v])[0] - est.project(P[v])[0], axis=1)
    return float(np.median(e)), float(np.percentile(e, 95))


def _clicks(cam, noise_px=0.0, seed=0):
    uv = cam.project(np.c_[CLICKS, np.zeros(len(CLICKS))])[0]
    return uv + np.random.default_rng(seed).normal(0.0, noise_px, uv.shape)


def test_asset_agrees_with_pitch():
    doc = json.loads(cb.PITCH_ASSET.read_text())
    made = Pitch().named_markings(arc_step=doc["arc_step"])
    assert set(doc["lines"]) == set(made)
    for name, pl in made.items():
        a = np.asarray(doc["lines"][name])
        assert a.shape == (len(pl), 3), name
        np.testing.assert_allclose(a[:, :2], pl, atol=1e-6, err_msg=name)
        assert np.all(a[:, 2] == 0.0)
    m = cb.pitch_model()
    assert "centre_spot" not in m.lines and "penalty_arc_east" in m.lines
    # another size comes from Pitch itself
    small = cb.pitch_model(100.0, 64.0)
    np.testing.assert_allclose(small.lines["touchline_south"], [[-50, -32], [50, -32]])


def test_initialisation_from_exact_points_is_the_camera():
    pin = Camera(TRUE.K, np.zeros(5), TRUE.R, TRUE.t, TRUE.size)
    cam, Hm = cb.initial_camera(_clicks(pin), CLICKS, (W, H))
    assert cam.K[0, 0] == pytest.approx(pin.K[0, 0], rel=1e-4)
    np.testing.assert_allclose(cam.centre, pin.centre, atol=1e-2)
    np.testing.assert_allclose(Hm, cb.camera_homography(pin), rtol=1e-4, atol=1e-6)


def test_known_camera_reestimated_from_its_own_lines(frame, model):
    lines = cb.line_pixels(frame)
    r = cb.refine_camera(TRUE, lines, model)
    assert r.ok
    med, _ = _error_px(TRUE, r.camera, model)
    assert med <= 0.5, med
    assert r.residual_px <= 0.5


def test_noisy_initialisation_converges(frame, model):
    cam0, _ = cb.initial_camera(_clicks(TRUE, noise_px=5.0, seed=1), CLICKS, (W, H))
    before, _ = _error_px(TRUE, cam0, model)
    r = cb.refine_camera(cam0, cb.line_pixels(frame), model)
    after, p95 = _error_px(TRUE, r.camera, model)
    assert before > 2.0                    # the clicks really were off
    assert after <= 1.0, (before, after)
    assert r.residual_px < r.initial_residual_px


@pytest.mark.parametrize("points, message", [
    (CLICKS[:3], "has 3 correspondences; a homography needs at least 4"),
    (np.array([[-52.5, -34.0], [-20.0, -34.0], [0.0, -34.0], [30.0, -34.0], [52.5, -34.0]]), "collinear"),
    (np.array([[-52.5, -34.0], [0.0, -34.0], [52.5, -34.0], [0.0, 0.0]]), "three of the four pitch points"),
])
def test_too_few_or_collinear_points_are_refused(points, message):
    uv = TRUE.project(np.c_[points, np.zeros(len(points))])[0]
    with pytest.raises(cb.CalibrationError, match=message):
        cb.initial_camera(uv, points, (W, H), where="init.json")


def test_correspondence_file_errors_name_the_field(tmp_path):
    p = tmp_path / "init.json"
    p.write_text(json.dumps({"points": [{"image": [1, 2], "pitch": [3]}]}))
    with pytest.raises(cb.DataError, match=r"points\[0\]\.pitch"):
        cb.read_correspondences(p)
    p.write_text("{")
    with pytest.raises(cb.DataError, match="is not JSON"):
        cb.read_correspondences(p)


def test_no_markings_keeps_the_camera(texture, model):
    # zoomed on the grass between the penalty area and the halfway line: no line in view
    cam = Camera.look_at([-20.0, -45.0, 25.0], [-20.0, -15.0, 0.0], 4000 * W / 1920, (W, H))
    rgb = _render(cam, texture)
    r = cb.refine_camera(cam, cb.line_pixels(rgb), model)
    assert not r.ok and "no markings" in r.reason
    assert r.camera is cam


def test_cli_image(tmp_path, frame, capsys):
    img = tmp_path / "frame.png"
    cv2.imwrite(str(img), frame[..., ::-1])
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"points": [{"image": u.tolist(), "pitch": x.tolist()}
                                           for u, x in zip(_clicks(TRUE, 3.0, 2), CLICKS)]}))
    out = tmp_path / "overlay.png"
    assert main(["calibrate", "--image", str(img), "--init", str(init), "--json", "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["line_residual_px"] < doc["initial_line_residual_px"]
    assert doc["line_residual_px"] <= 0.5
    K, R, t = (np.array(doc["camera"][k]) for k in "KRt")
    Hm = np.array(doc["homography"])
    est = Camera(K, np.array(doc["camera"]["dist"]), R, t, (W, H))
    assert _error_px(TRUE, est, cb.pitch_model())[0] <= 1.0
    np.testing.assert_allclose(Hm @ [0, 0, 1] / (Hm @ [0, 0, 1])[2], np.r_[est.project(np.zeros((1, 3)))[0][0], 1],
                               atol=2.0)      # the centre spot, up to the lens distortion there
    overlay = cv2.imread(str(out))
    assert overlay.shape == (H, W, 3) and not np.array_equal(overlay, cv2.imread(str(img)))
    # too few points: one line naming the file and field, status 2
    init.write_text(json.dumps({"points": [{"image": [1, 2], "pitch": [0, 0]}] * 3}))
    assert main(["calibrate", "--image", str(img), "--init", str(init)]) == 2
    err = capsys.readouterr().err
    assert "init.json" in err and "'points'" in err and "at least 4" in err


def test_tracking_pans_and_keeps_the_camera_without_markings(texture, model):
    from workbench.capture.calibrate_track import _rotated, track_camera

    true = [_rotated(TRUE, np.deg2rad(0.4) * t, np.deg2rad(-0.2) * t, 1.0 + 0.01 * t) for t in range(4)]
    grass = _render(Camera.look_at([-20.0, -45.0, 25.0], [-20.0, -15.0, 0.0], 4000 * W / 1920, (W, H)), texture)
    images = [_render(c, texture) for c in true[:2]] + [grass] + [_render(true[3], texture)]
    start = _rotated(TRUE, np.deg2rad(0.3), np.deg2rad(0.2), 0.98)       # about 5 px off
    tr = track_camera(lambda t: (images[t], None), start, model, kind="operator", n_frames=4)
    status = [f.status for f in tr.frames]
    assert status == ["refined", "refined", "kept", "refined"], [f.as_dict() for f in tr.frames]
    assert "no markings" in tr.frames[2].note
    np.testing.assert_array_equal(tr.cameras.R[2], tr.cameras.R[1])      # kept: the previous camera
    for t in (0, 1, 3):
        assert _error_px(true[t], tr.cameras.at(t), model)[0] <= 1.0, t


def test_cli_session(tiny_session, capsys):
    from workbench.session import open_session

    # the session test_import builds (shared in a full run), copied to write into
    path = tiny_session(players=2, cameras=6, frames=3, size=(320, 180), seed=3, footage=True, plates=False,
                        copy=True)
    given = open_session(path).cameras
    assert main(["calibrate", str(path), "--cameras", "cam00,cam03", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["cameras"]) == {"cam00", "cam03"}
    for name, r in doc["cameras"].items():
        assert r["median_px"] <= 1.0 and r["median_px"] < r["given_median_px"], (name, r)
        assert r["p95_px"] >= r["median_px"] and r["reinitialisations"] == 0
    s = open_session(path)
    assert s.has("calibration_given") and s.has("calibration") and "calibrate" in s.stages
    assert s.stages["calibrate"]["params"]["cameras"] == ["cam00", "cam03"]
    from workbench.pipeline import PipelineParams, resolve, stage

    assert "calibration" in stage("reconstruct").inputs(s, resolve(s, PipelineParams()))  # the hull is due
    assert not np.array_equal(s.cameras[0].R, given[0].R)                # the estimate is what the pipeline uses
    np.testing.assert_array_equal(s.cameras[1].R, given[1].R)            # cam01 was not asked for
    assert s.json("calibration")["cameras"]["cam03"]["frames"][0]["status"] == "refined"
    # bad input: an unknown camera in the init file, naming the file and field
    bad = path.parent / "init.json"
    bad.write_text(json.dumps({"cameras": {"camX": {"points": []}}}))
    assert main(["calibrate", str(path), "--init", str(bad)]) == 2
    assert "cameras.camX" in capsys.readouterr().err


def test_lost_track_is_reinitialised(texture, model):
    from workbench.capture.calibrate_track import _rotated, track_camera

    # a whip pan of 7 degrees (about 60 px) between two frames: the frame-to-frame fit loses it
    true = [TRUE, _rotated(TRUE, np.deg2rad(7.0), np.deg2rad(1.0), 1.05)]
    images = [_render(c, texture) for c in true]
    tr = track_camera(lambda t: (images[t], None), TRUE, model, kind="operator", n_frames=2)
    assert [f.status for f in tr.frames] == ["refined", "reinitialised"], [f.as_dict() for f in tr.frames]
    assert tr.reinitialisations == 1 and "track lost" in tr.frames[1].note
    assert _error_px(true[1], tr.cameras.at(1), model)[0] <= 1.0


def _motion_blur(img, length, angle):
    """``img`` smeared along a ``length`` px line at ``angle`` rad (a panning camera's blur)."""
    n = int(length) + 3
    k = np.zeros((n, n), np.float32)
    c, d = (n - 1) / 2, length / 2 * np.array([np.cos(angle), np.sin(angle)])
    cv2.line(k, tuple(int(round(v)) for v in (c - d[0], c - d[1])), tuple(int(round(v)) for v in (c + d[0], c + d[1])),
             1.0, 1)
    return cv2.filter2D(img, -1, k / k.sum())


@pytest.mark.parametrize("blur_px, status", [(8.0, "refined"), (25.0, "interpolated")])
def test_a_blurred_window_neither_loses_nor_reinitialises_the_camera(texture, model, blur_px, status):
    from workbench.capture.calibrate_track import _rotated, track_camera

    # the camera pans on through frames 2-6, which are motion blurred: a light blur leaves the
    # lines along it (a weak fit is kept), a heavy one leaves none (the window is interpolated)
    true = [_rotated(TRUE, np.deg2rad(0.3) * t, np.deg2rad(-0.1) * t, 1.0 + 0.004 * t) for t in range(9)]
    rng = np.random.default_rng(0)
    images = [np.clip(_render(c, texture) + rng.normal(0.0, 3.0, (H, W, 3)), 0, 255).astype(np.uint8) for c in true]
    images = [_motion_blur(im, blur_px, 2.0) if 2 <= t < 7 else im for t, im in enumerate(images)]
    tr = track_camera(lambda t: (images[t], None), TRUE, model, kind="operator", n_frames=9)
    frames = [f.as_dict() for f in tr.frames]
    # before: 'lost' at frames 2-3 (a weak fit is no fit), held through the window (13 px off at frame 6)
    assert [f.status for f in tr.frames] == ["refined"] * 2 + [status] * 5 + ["refined"] * 2, frames
    assert tr.reinitialisations == 0
    assert all("motion blur" in f.note for f in tr.frames[2:7]), frames
    err = [_error_px(true[t], tr.cameras.at(t), model)[0] for t in range(9)]
    assert max(err) <= 3.0 and max(err[7:]) <= 0.5, err


def _turned_and_darker(texture):
    """(turned camera, the true camera's sharp frame, the turned camera's frame at 60 % light):
    a whip pan of 7 degrees followed by a change of light, whose sharpness reads as blurred."""
    from workbench.capture.calibrate_track import _rotated

    turned = _rotated(TRUE, np.deg2rad(7.0), np.deg2rad(1.0), 1.05)
    rng = np.random.default_rng(1)
    sharp, dark = (np.clip(_render(c, texture) + rng.normal(0.0, 3.0, (H, W, 3)), 0, 255).astype(np.uint8)
                   for c in (TRUE, turned))
    return turned, sharp, (dark * 0.6).astype(np.uint8)


def test_a_camera_lost_as_its_sharpness_drops_for_good_is_found_again(texture, model):
    from workbench.capture.calibrate_track import track_camera

    # frame 2 on: the camera has turned 7 degrees (a whip pan) and its picture is darker to the
    # end (a change of light: the gradients, so the sharpness, fall to 35 %), so every frame
    # from 2 reads as blurred. It is held through `max_blur_hold` of them (no wide search in a
    # blur), then that sharpness is its new reference and the wide search finds it again.
    # Before the cap it was held to the end, 62 px off.
    hold = 3
    turned, sharp, dark = _turned_and_darker(texture)
    images = [sharp, sharp] + [dark] * (hold + 4)
    tr = track_camera(lambda t: (images[t], None), TRUE, model, kind="operator", n_frames=len(images),
                      max_blur_hold=hold)
    status = [f.status for f in tr.frames]
    frames = [f.as_dict() for f in tr.frames]
    assert status == ["refined"] * 2 + ["interpolated"] * hold + ["reinitialised"] + ["refined"] * 3, frames
    assert all("motion blur" in f.note for f in tr.frames[2:2 + hold]), frames
    assert "new reference" in tr.frames[2 + hold].note, frames
    for t in range(2 + hold, len(images)):
        assert _error_px(turned, tr.cameras.at(t), model)[0] <= 0.5, (t, frames)


def test_the_blur_hold_counts_blurred_frames_in_a_row(texture, model):
    from workbench.capture.calibrate_track import track_camera

    # as above, but a frame of bare grass (no line pixels: not blurred, nothing to fit) splits
    # the blurred frames 2-3 from 5-10: the hold of 3 counts from frame 5, so the sharpness is
    # re-based at frame 8, not at frame 6 (the count once ran on across the grass frame)
    hold = 3
    turned, sharp, dark = _turned_and_darker(texture)
    grass = np.full_like(sharp, np.median(sharp.reshape(-1, 3), axis=0).astype(np.uint8))
    images = [sharp, sharp, dark, dark, grass] + [dark] * 6
    tr = track_camera(lambda t: (images[t], None), TRUE, model, kind="operator", n_frames=len(images),
                      max_blur_hold=hold)
    frames = [f.as_dict() for f in tr.frames]
    rebased = [f.frame for f in tr.frames if "new reference" in f.note]
    assert rebased == [8], frames


def test_a_reinitialisation_must_explain_the_line_pixels(frame, model):
    from workbench.capture.calibrate_track import EXPLAINED_RATIO, _rotated, explained

    # a wrong re-initialisation fits the few lines it sees and leaves the rest unexplained
    lines = cb.line_pixels(frame)
    right = explained(TRUE, lines, model)
    wrong = explained(_rotated(TRUE, np.deg2rad(12.0), np.deg2rad(4.0), 1.6), lines, model)
    assert right >= 0.8 and wrong < EXPLAINED_RATIO * right, (right, wrong)
