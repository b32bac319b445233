"""Keying (workbench.capture.keying): chroma key + difference keying against the synthetic truth.

Thresholds were set from measured values (small 960 x 540 session, 6 frames at 5 Hz,
seeds 0-2): operator cameras keyed IoU 0.59-0.67 (motion-blurred frames skipped), static
wide shots 0.40-0.41 (players there are 10-16 px tall, so one pixel of boundary error
costs a lot), the degraded truth mattes 0.11-0.32. At 1920 x 1080 the keyed figures are
much higher; see the issue note. The static-camera tests of the plate repair and the
unmixing (players standing still, a floor that is not grass, a given plate) state their
measured values in their docstrings.
"""

import cv2
import numpy as np
import pytest

from workbench.capture.keying import (
    KeyingParams,
    boundary_error_px,
    chroma_key,
    evaluate_keying,
    fit_pitch_colour_model,
    key_frame,
    key_session,
    matte_iou,
    unusable_frames,
)
from workbench.capture.keying.checks import check_frame
from workbench.capture.keying.cleaning import clean_matte
from workbench.capture.keying.colour import GRASS, PAINT, _rgb_index
from workbench.capture.keying.difference import difference_key
from workbench.capture.keying.geometry import ground_region, marking_mask
from workbench.capture.keying.plates import background_plate, temporal_median
from workbench.capture.keying.registration import WarpedPlate, register_homography, warped_background
from workbench.errors import DataError
from workbench.pipeline import record
from workbench.session import open_session
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams

GRASS_LIGHT = (82, 146, 62)
GRASS_DARK = (66, 124, 50)
LINE = (238, 240, 232)
KIT = {"red": (200, 30, 40), "white": (235, 235, 240), "navy": (25, 35, 90), "black": (22, 22, 22),
       "yellow": (240, 205, 30), "skin": (205, 160, 125), "hivis": (215, 235, 40)}


def _pitch_frame(h=240, w=320, seed=0):
    """Striped grass with grain, a white line, a shadow band; RGB uint8."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.int16)
    img[:] = GRASS_LIGHT
    for x0 in range(0, w, 40):
        img[:, x0:x0 + 20] = GRASS_DARK
    img += rng.normal(0, 3, size=(h, w, 1)).astype(np.int16)          # grain, all channels
    img[:, 150:154] = LINE                                              # a touchline, 4 px
    img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def _shade(img, y0, y1, x0, x1, factor, soft=0.0):
    """Darken a box by ``factor``; ``soft``: a penumbra (Gaussian sigma, px), as sun shadows have."""
    f = np.ones(img.shape[:2], np.float32)
    f[max(y0, 0):y1, max(x0, 0):x1] = factor
    if soft > 0:
        f = cv2.GaussianBlur(f, (0, 0), soft)
    img[:] = np.clip(img.astype(np.float32) * f[..., None] + 0.5, 0, 255).astype(np.uint8)


def _jpeg(img, q=92):
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, q])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------------------------------
# Colour model and chroma key on synthetic arrays


def test_grass_model_keeps_stripes_and_shadows_and_keys_every_kit():
    img = _pitch_frame()
    _shade(img, 20, 60, 0, 320, 1 - 0.42)                               # sun shadow
    _shade(img, 40, 50, 0, 320, 1 - 0.35)                               # + contact shadow: 0.38
    patches = {}
    for i, (name, col) in enumerate(KIT.items()):
        y, x = 100 + 60 * (i // 4), 20 + 75 * (i % 4)
        img[y:y + 30, x:x + 12] = col
        patches[name] = (slice(y + 2, y + 28), slice(x + 2, x + 10))
    img = _jpeg(img)
    model = fit_pitch_colour_model(img)
    fg = chroma_key(img, model)
    code = model.classify(img)
    # lit and shadowed grass, both stripes, are grass (JPEG noise included)
    assert fg[20:60, 160:320].mean() < 0.005
    assert fg[0:20, :140].mean() < 0.005 and fg[62:95, :140].mean() < 0.005
    for name, (ys, xs) in patches.items():
        assert fg[ys, xs].mean() > 0.95, name
    # the line is not grass but paint (which the plate or the markings then remove)
    assert (code[100:200, 151:153] == PAINT).mean() > 0.9
    assert (code[patches["red"]] == PAINT).mean() == 0.0
    assert (code[patches["black"]] == PAINT).mean() == 0.0          # black is not paint
    # the model is a function of colour: mahalanobis agrees with the table
    d = model.mahalanobis(np.array([GRASS_DARK, KIT["red"]], np.uint8))
    assert d[0] < 2.0 < model.sigma < d[1]


def test_key_frame_with_plate_removes_lines_and_shadows():
    plate_img = _pitch_frame(seed=1)
    frames = []
    for k in range(7):                        # a red player walking across, a line under him
        f = plate_img.copy()
        x = 40 + 35 * k
        f[100:140, x:x + 10] = KIT["red"]
        _shade(f, 140, 150, x - 5, x + 25, 0.45, soft=1.0)            # his shadow, over the line too
        frames.append(_jpeg(f))
    model = fit_pitch_colour_model(frames[0])
    plate = background_plate(frames, model)
    # the plate has no player: every pixel the player covered in some frame is grass or line
    covered = np.zeros(plate_img.shape[:2], bool)
    for k in range(7):
        covered[100:140, 40 + 35 * k:50 + 35 * k] = True
    assert (model.classify(plate.image)[covered] == GRASS).mean() > 0.9
    assert not (model.classify(plate.image)[covered] == 0).any()
    t = 3                                      # x = 145..155: on the line
    m = key_frame(frames[t], model, plate=plate)
    truth = np.zeros_like(m)
    truth[100:140, 145:155] = True
    # JPEG's 4:2:0 chroma bleeds about a pixel round the hard-edged block: within 2 px
    assert matte_iou(m, truth) > 0.7 and m[truth].all()
    near = cv2.dilate(truth.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert not (m & ~near).any()               # neither the line nor the shadow keys


def test_chroma_only_uses_markings_and_grass_area():
    img = _pitch_frame(seed=2)
    img[60:90, 200:210] = KIT["navy"]
    img[0:20] = (30, 40, 120)                                           # "stands" across the top
    model = fit_pitch_colour_model(img[30:])
    marks = np.zeros(img.shape[:2], bool)
    marks[:, 148:156] = True
    m = key_frame(img, model, markings=marks)
    assert m[62:88, 202:208].all()
    assert not m[0:20].any()                   # the stands touch the border: not enclosed by grass
    assert not m[:, 150:154].any()             # paint on (trusted) markings


def test_bad_input_gives_data_errors():
    img = _pitch_frame()
    model = fit_pitch_colour_model(img)
    with pytest.raises(DataError, match="uint8"):
        key_frame(img.astype(np.float32), model)
    with pytest.raises(DataError, match="shape"):
        key_frame(img[..., 0], model)
    with pytest.raises(DataError, match="all black"):
        key_frame(np.zeros_like(img), model)
    with pytest.raises(DataError, match="expected 640x480"):
        check_frame(img, "cam00 frame 3", size=(640, 480))
    plate = background_plate([img, img, img], model)
    with pytest.raises(DataError, match="plate is 320x240"):
        key_frame(cv2.resize(img, (160, 120)), model, plate=plate)
    with pytest.raises(DataError, match="region"):
        key_frame(img, model, region=np.ones((10, 10), bool))
    with pytest.raises(DataError, match="no pitch"):
        fit_pitch_colour_model(np.full((100, 100, 3), (120, 40, 40), np.uint8), floor="grass")
    with pytest.raises(DataError, match="floor must be one of"):
        fit_pitch_colour_model(img, floor="carpet")
    with pytest.raises(DataError, match="frame 1"):
        background_plate([img, img[:100]], model)
    with pytest.raises(DataError, match="all black"):
        background_plate([img, np.zeros_like(img)], model)


def test_difference_key_tolerates_shadows_not_players():
    line = np.array([LINE] * 4, np.uint8)
    cur = np.array([(np.array(LINE) * 0.45).astype(np.uint8),          # shadow on the line
                    LINE, KIT["black"], KIT["red"]], np.uint8)
    assert difference_key(cur, line).tolist() == [False, False, True, True]


def test_register_homography_recovers_a_zoom_and_pan():
    rng = np.random.default_rng(0)
    big = cv2.resize(rng.integers(0, 255, (30, 40, 3), dtype=np.uint8), (800, 600), interpolation=cv2.INTER_CUBIC)
    big = cv2.GaussianBlur(big, (0, 0), 2)
    Ht = np.array([[1.03, 0.002, 6.0], [-0.001, 1.03, -4.0], [0.0, 0.0, 1.0]])
    T = np.array([[1.0, 0.0, 80.0], [0.0, 1.0, 60.0], [0.0, 0.0, 1.0]])
    base = big[60:540, 80:720]                 # crops of one view: no borders
    moved = cv2.warpPerspective(big, T @ Ht @ np.linalg.inv(T), (800, 600))[60:540, 80:720]
    Hm, cc = register_homography(base, moved)
    pts = np.array([[[100.0, 100.0]], [[500.0, 380.0]], [[320.0, 240.0]]])
    err = cv2.perspectiveTransform(pts, Hm) - cv2.perspectiveTransform(pts, Ht)
    assert cc > 0.95 and np.abs(err).max() < 0.5
    # the keying's looser ECC stop (fewer iterations) lands within a few hundredths of a pixel
    Hl, ccl = register_homography(base, moved, eps=KeyingParams().register_eps)
    assert ccl > 0.95
    assert np.abs(cv2.perspectiveTransform(pts, Hl) - cv2.perspectiveTransform(pts, Hm)).max() < 0.05


def test_metrics_on_disks():
    a = np.zeros((100, 100), np.uint8)
    b = np.zeros((100, 100), np.uint8)
    cv2.circle(a, (50, 50), 20, 1, -1)
    cv2.circle(b, (50, 50), 22, 1, -1)
    a, b = a.astype(bool), b.astype(bool)
    assert matte_iou(a, b) == pytest.approx(a.sum() / b.sum())
    assert boundary_error_px(a, b) == pytest.approx(2.0, abs=0.4)
    assert boundary_error_px(a, a) == 0.0 and matte_iou(a, a) == 1.0
    assert boundary_error_px(a, np.zeros_like(a)) == float("inf")
    empty = np.zeros_like(a)
    assert matte_iou(empty, empty) == 1.0 and boundary_error_px(empty, empty) == 0.0


def test_clean_matte_removes_specks_and_fills_holes():
    m = np.zeros((200, 300), bool)
    m[50:90, 50:70] = True
    m[60:62, 58:60] = False                    # a 4 px hole
    m[150, 250] = True                         # a speck
    m[0:30, 0:30] = True
    m[0:5, 10:12] = False                      # a notch at the image border: not a hole
    out = clean_matte(m, min_area_px=10, max_hole_px=10)
    assert out[60:62, 58:60].all() and not out[150, 250] and not out[0:5, 10:12].any()
    assert out.sum() == m.sum() + 4 - 1


# ---------------------------------------------------------------------------------------
# A synthetic session


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("keying") / "s"
    params = SynthParams(scene=SceneParams(n_players=4, n_frames=6, rate_hz=5.0),
                         rig=RigParams(n_cameras=4, image_size=(960, 540)), workers=1)
    synthesize_session(out, params, progress=False)
    return open_session(out)


@pytest.fixture(scope="module")
def keyed(session):
    """The session keyed by the keying stage's own function (no unsure band by default: the
    matte only) and recorded as the pipeline records that stage."""
    from workbench.capture.keying_stage import key_footage
    from workbench.executor import SerialExecutor

    rep = key_footage(session, executor=SerialExecutor(), progress=False)
    record(session, "keying")
    return np.asarray(session.array("mattes_keyed")), rep


def test_key_session_beats_degraded_truth(session, keyed):
    arr, rep = keyed
    assert arr.shape == (6, 4, 540, 960) and session.version("mattes_keyed") == 1
    assert session.stages["keying"]["outputs"] == {"mattes_keyed": 1} and not session.has("mattes_keyed_wide")
    assert rep["camera_frames"] == 24
    ev = evaluate_keying(session, "mattes_keyed")
    deg = evaluate_keying(session, "mattes")
    s, d = ev["summary"], deg["summary"]
    assert s["operator"]["no_stewards"]["iou"] >= 0.5
    assert s["static"]["no_stewards"]["iou"] >= 0.3
    for kind in ("static", "operator"):
        assert s[kind]["iou"] > d[kind]["iou"] + 0.1
        assert s[kind]["no_stewards"]["boundary_px"] < d[kind]["no_stewards"]["boundary_px"]
    for name, r in ev["cameras"].items():
        assert r["kind"] in ("static", "operator")
        if r["frames"]:
            assert r["recall"] > 0.4, name


def test_keyed_session_has_no_lines_or_shadows(session, keyed):
    """Keyed pixels away from the players, on the painted lines or in the players' shadows."""
    arr, _ = keyed
    far_on_lines, lines, shadow_fp, shadow = 0, 0, 0, 0
    for c in range(session.n_cameras):
        bad = unusable_frames(session, c)
        for t in range(session.n_frames):
            if t in bad:
                continue
            truth = session.matte(t, c, true=True).astype(np.uint8)
            away = cv2.dilate(truth, np.ones((9, 9), np.uint8)) == 0
            cam = session.camera(c, t, true=True)
            marks = marking_mask(cam, tolerance_px=0.5)
            k = np.asarray(arr[t, c])
            far_on_lines += int((k & marks & away).sum())
            lines += int((marks & away).sum())
            # shadows: grass darker than the plate-free frame average, near the players' feet
            f = session.frame(t, c).astype(np.float32)
            near = (cv2.dilate(truth, np.ones((25, 25), np.uint8)) > 0) & away
            dark = near & (f.sum(axis=2) < 0.8 * np.median(f[near].sum(axis=1))) if near.any() else near
            shadow_fp += int((k & dark).sum())
            shadow += int(dark.sum())
    assert lines > 1000 and far_on_lines / lines < 0.01
    assert shadow > 100 and shadow_fp / shadow < 0.05


def test_static_plate_has_no_players(session):
    c = 1
    frames = [session.frame(t, c) for t in range(session.n_frames)]
    region = ground_region(session.cameras[c].at(0))
    model = fit_pitch_colour_model(frames, region=region)
    plate = background_plate(frames, model)
    players = np.zeros(frames[0].shape[:2], bool)
    for t in range(session.n_frames):
        players |= session.matte(t, c, true=True)
    code = model.classify(plate.image)
    # where players were, the plate shows grass or line paint, rarely a player
    assert (code[players] == 0).mean() < 0.25
    # and the median is the footage without them: away from players (and their shadows)
    # it equals a frame (frame 3: the first frame of a Motion-JPEG video is compressed a
    # little differently from the others)
    away = cv2.dilate(players.astype(np.uint8), np.ones((15, 15), np.uint8)) == 0
    diff = np.abs(plate.image.astype(int) - frames[3].astype(int)).max(axis=2)
    assert np.percentile(diff[away], 99.9) <= 4


def test_ground_region_covers_players_and_not_the_sky(session):
    for c in range(session.n_cameras):
        cam = session.cameras[c].at(2)
        region = ground_region(cam, margin_px=10)
        truth = session.matte(2, c, true=True)
        assert region[truth].mean() > 0.98
        assert not region[:5].all()


def test_a_patch_of_the_crowd_is_dropped_and_no_player(session):
    """A red patch painted above the far boards of a static camera (inside the ground
    region, whose 2.5 m reach the heads of far players need, but more than 12 px from the image of the
    grass below 0.6 m: farther than the reach of 5 px) keys against the plate and stands on nothing: ``support`` drops it
    (:func:`keep_supported`) and nothing else; every true matte of every camera and frame of
    the session keeps all its pixels under the same test."""
    from workbench.capture.keying.cleaning import keep_supported
    from workbench.capture.keying.session import _region_for
    from workbench.session.recording import session_plate

    p = KeyingParams()
    for c in range(session.n_cameras):
        for t in range(session.n_frames):
            cam = session.cameras[c].at(t)
            truth = np.asarray(session.matte(t, c, true=True)).astype(bool)
            assert np.array_equal(keep_supported(truth, _region_for(cam, p)[1], p.support_reach_px(960)), truth)
    cam = session.cameras[0].at(2)
    region, support = _region_for(cam, p)
    far = region & (cv2.distanceTransform((~support).astype(np.uint8), cv2.DIST_L2, 3) > 12)
    ys, xs = np.nonzero(cv2.erode(far.astype(np.uint8), np.ones((9, 9), np.uint8)))
    assert len(ys), "the static camera sees the crowd above the far boards inside its region"
    y, x = ys[len(ys) // 2], xs[len(xs) // 2]
    frame = np.array(session.frame(2, 0))
    frame[y - 4:y + 4, x - 4:x + 4] = KIT["red"]
    plate = session_plate(session, 0)
    model = fit_pitch_colour_model(plate, region=region)
    bp = background_plate([], model, [], image=plate)
    m0 = key_frame(frame, model, region, plate=bp, params=p)
    m1 = key_frame(frame, model, region, plate=bp, params=p, support=support)
    box = np.zeros_like(m0)
    box[y - 4:y + 4, x - 4:x + 4] = True
    assert m0[box].mean() > 0.9 and not m1[box].any()
    assert np.array_equal(m0 & ~box, m1), "only the patch goes"
    truth = np.asarray(session.matte(2, 0, true=True)).astype(bool)
    assert m1[truth].mean() > 0.5


# ---------------------------------------------------------------------------------------
# A floor that is not grass, players who stand still, parameters


def _floor_frame(h=200, w=280, seed=0):
    """An indoor floor: orange-brown boards with grain, a white and a blue line; RGB uint8."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.int16)
    img[:] = (178, 118, 70)
    for y0 in range(0, h, 24):                                          # boards, a shade apart
        img[y0:y0 + 12] = (168, 110, 64)
    img += rng.normal(0, 3, size=(h, w, 1)).astype(np.int16)
    img[:, 60:63] = (236, 236, 230)
    img[120:123, :] = (40, 70, 170)
    return np.clip(img, 0, 255).astype(np.uint8)


def _figure(img, x, y, kit, soft=0.6):
    """A 36 x 10 px figure (shirt, shorts, legs) at (x, y), edges mixed over ``soft`` px; its matte."""
    m = np.zeros(img.shape[:2], np.float32)
    m[y:y + 16, x:x + 10] = 1
    m[y + 16:y + 24, x + 1:x + 9] = 1
    m[y + 24:y + 36, x + 1:x + 4] = 1
    m[y + 24:y + 36, x + 6:x + 9] = 1
    layer = np.empty_like(img)
    layer[:] = kit
    layer[y + 16:y + 24] = KIT["navy"]
    layer[y + 24:y + 36] = KIT["skin"]
    a = cv2.GaussianBlur(m, (0, 0), soft)[..., None]
    img[:] = np.clip(img * (1 - a) + layer * a + 0.5, 0, 255).astype(np.uint8)
    return m > 0.5


def test_no_grass_floor_keys_from_the_plate():
    """A wooden floor (no green anywhere): the colour model is the floor's dominant colour, the
    plate's difference does the rest; lines and a soft shadow do not key."""
    plate = _jpeg(_floor_frame())
    with pytest.raises(DataError, match="no pitch"):
        fit_pitch_colour_model(plate, floor="grass")
    model = fit_pitch_colour_model(plate)                            # floor="auto" -> dominant
    code = model.classify(plate)
    assert (code == GRASS).mean() > 0.9                              # the boards are the floor
    assert (code[5:115, 61] != GRASS).all()                          # the white line is not
    bp = background_plate([], model, image=plate, repair_area_px=400)
    assert not bp.stood.any()
    ious = []
    for k, x in enumerate((30, 56, 120, 200)):                         # over the white line at x = 56
        f = _floor_frame()
        _shade(f, 128, 134, x - 4, x + 22, 0.5, soft=1.5)              # his shadow (a penumbra)
        truth = _figure(f, x, 94, KIT["red"] if k % 2 else KIT["white"])
        m = key_frame(_jpeg(f), model, plate=bp)
        ious.append(matte_iou(m, truth))
        # JPEG's half-resolution chroma smears his colours a few pixels into his shadow
        near = cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        assert not (m & ~near).any(), x                                # no line, no shadow
    assert min(ious) > 0.85, ious


def test_plate_paints_over_a_player_who_stood_still():
    """A player who stands on the same pixels in every frame is in the median; the plate
    repair paints him over from the floor around, and he keys."""
    frames, truths = [], []
    for k in range(9):
        f = _pitch_frame(seed=3)
        t_still = _figure(f, 200, 60, KIT["red"])                      # never moves
        t_walk = _figure(f, 20 + 20 * k, 150, KIT["yellow"])
        frames.append(_jpeg(f))
        truths.append(t_still | t_walk)
    model = fit_pitch_colour_model(frames[0])
    raw = temporal_median(frames)
    assert (model.classify(raw)[truths[0] & (np.arange(320) >= 190)] == 0).mean() > 0.9   # he is in the median
    bp = background_plate(frames, model, repair_area_px=1000)
    assert bp.stood[60:96, 200:210].mean() > 0.9 and not bp.stood[:, :150].any()
    assert (model.classify(bp.image)[60:96, 200:210] == GRASS).mean() > 0.9
    for k in (0, 4, 8):
        m = key_frame(frames[k], model, plate=bp)
        assert matte_iou(m, truths[k]) > 0.8, k                      # measured 0.88-0.91


def test_keying_params_are_checked():
    for bad, match in [(dict(floor="carpet"), "floor must be one of"), (dict(alpha_threshold=1.5), "alpha_threshold"),
                       (dict(roi_scale=0), "roi_scale"), (dict(core_diff=-1), "core_diff"),
                       (dict(unmix_chroma=float("nan")), "unmix_chroma"), (dict(plate_frames=0), "plate_frames"),
                       (dict(stood_area=-2), "stood_area")]:
        with pytest.raises(DataError, match=match):
            KeyingParams(**bad)
    assert temporal_median([np.full((4, 4, 3), v, np.uint8) for v in range(9)])[0, 0, 0] == 4
    assert temporal_median([np.full((4, 4, 3), v, np.uint8) for v in (5, 1, 9, 7)])[0, 0, 0] == 6


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
    """Four players who stand still for the whole (9-frame) sequence; one static camera with footage."""
    out = tmp_path_factory.mktemp("standing") / "s"
    params = SynthParams(scene=SceneParams(n_players=4, n_frames=9, rate_hz=5.0, seed=0, action_weights={"stand": 1.0},
                                           out_of_library=0.0, close_passes=0),
                         rig=RigParams(n_cameras=2, image_size=(960, 540), seed=0), rgb_cameras=(0,), workers=1)
    synthesize_session(out, params, progress=False)
    return open_session(out)


def test_static_camera_keys_players_who_stand_still(standing):
    """Players standing still all through the sequence (the temporal median holds them) key.

    Measured (960 x 540, players about 16 px tall, 9 frames at 5 Hz): seed 0 IoU 0.773 with
    the stewards left out and recall 0.887 of the pixels a player covers in every frame
    (0.724 and 0.848 before ``shadow_min_ratio`` 0.4 and ``core_diff`` 22; seed 1 then: 0.63
    and 0.80); the keyer before the plate repair and the unmixing had 0.52 and 0.82 (seed 1:
    0.50, 0.70). Floors: 0.73 and 0.85.
    """
    s = standing
    tm = {}
    k = key_session(s, cameras=[0], plate="median", timings=tm)       # the synthesised plate ignored
    assert tm["stood_px"]["cam00"] > 100                               # the plate held them, and was repaired
    ev = evaluate_keying(s, k, cameras=[0])
    assert ev["cameras"]["cam00"]["no_stewards"]["iou"] >= 0.73
    always = np.all([s.matte(t, 0, true=True) for t in range(s.n_frames)], axis=0)
    assert always.sum() > 50
    assert k[:, 0][:, always].mean() >= 0.85


def test_warped_background_pans_and_repairs():
    """An operator camera's plate: frames warped onto the keyed one, their median, with the
    view a pan brings in left to the frame itself (nothing keys there)."""
    base = _pitch_frame(h=240, w=400, seed=4)
    shifts = (0, 12, 24, 36)                   # a pan: frame k sees base[:, s_k : s_k + 320]
    frames, truths = [], []
    for k, sx in enumerate(shifts):
        f = np.ascontiguousarray(base[:, sx:sx + 320])
        truths.append(_figure(f, 100 + 30 * k - sx, 100, KIT["red"]))   # walking across the pitch
        frames.append(_jpeg(f))
    model = fit_pitch_colour_model(frames[0])
    t = 0
    homs = [np.array([[1.0, 0, -sx], [0, 1.0, 0], [0, 0, 1.0]]) for sx in shifts[1:]]  # frame 0 px -> frame k px
    wp = WarpedPlate(frames[1:], homs, [1, 2, 3])
    bp = warped_background(frames[t], wp, model, params=KeyingParams(), player_px=36.0)
    # the median has no player, and matches the view (JPEG aside)
    assert (model.classify(bp.image)[truths[t]] == GRASS).mean() > 0.9
    m = key_frame(frames[t], model, plate=bp)
    assert matte_iou(m, truths[t]) > 0.78                             # measured 0.85
    # pixels no warped frame reaches keep the frame's own colours
    wp_left = WarpedPlate(frames[1:], [np.array([[1.0, 0, -200.0], [0, 1.0, 0], [0, 0, 1.0]])] * 3, [1, 2, 3])
    bl = warped_background(frames[t], wp_left, model, player_px=0.0)
    assert np.array_equal(bl.image[:, :150], frames[t][:, :150])
    with pytest.raises(DataError, match="operator_key"):
        KeyingParams(operator_key="fast")


def test_the_synthesised_plate_is_used(standing):
    """The synthesiser writes each static camera's empty-scene plate (``plate_<camera>``, as
    ``workbench import`` stores one): the pitch with no one on it through the footage's
    codec, so away from the players it is the footage. Keying uses it: nothing painted over,
    players standing still all through key.

    Measured (the standing scene, 960 x 540, players about 16 px tall): IoU 0.765 with the
    plate, 0.773 with the temporal median and its repair (``plate="median"``); 0.722 and
    0.724 before ``shadow_min_ratio`` 0.4 and ``core_diff`` 22. At this size the one-pixel
    limbs, not the plate, limit both. Floors: 0.72, and within 0.03 of the median's.
    """
    from workbench.capture.pitch import Pitch
    from workbench.session.recording import session_plate
    from workbench.synth.generate import render_plate

    s = standing
    plate = session_plate(s, 0)
    assert plate is not None and plate.shape == (540, 960, 3)
    # the empty scene as the footage shows it: away from the players it matches a frame
    f = s.frame(4, 0)
    players = np.zeros((540, 960), bool)
    for t in range(s.n_frames):
        players |= s.matte(t, 0, true=True)
    away = cv2.dilate(players.astype(np.uint8), np.ones((15, 15), np.uint8)) == 0
    d = np.abs(plate.astype(int) - f.astype(int)).max(axis=2)[away]
    assert d.mean() < 0.1 and np.percentile(d, 99) <= 1                # (a render, JPEG'd alone: mean 4.8)
    # the same function renders it again, bit for bit (seeded)
    again = render_plate(s.camera(0, 0, true=True), Pitch().texture(), 0.0, [0, s.n_frames, 0, 2])
    assert np.array_equal(again, plate)
    tm = {}
    k = key_session(s, cameras=[0], timings=tm)
    assert tm["stood_px"]["cam00"] == 0                                # the empty scene: nothing painted over
    given = evaluate_keying(s, k, cameras=[0])["cameras"]["cam00"]["no_stewards"]["iou"]
    km = key_session(s, cameras=[0], plate="median")
    median = evaluate_keying(s, km, cameras=[0])["cameras"]["cam00"]["no_stewards"]["iou"]
    assert given >= 0.72 and given >= median - 0.03


def test_lazy_colour_table_is_the_full_table():
    """classify fills the table lazily, colour by colour; the codes are the full table's, bit for bit."""
    frame = _pitch_frame(h=240, w=400, seed=7)
    lazy = fit_pitch_colour_model(frame)
    full = fit_pitch_colour_model(frame)
    table = full.table                                                  # built whole
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)          # many new colours at once
    few = rng.integers(0, 256, (50, 3), dtype=np.uint8)                 # a few
    for x in (frame, noise, few, frame):
        assert np.array_equal(lazy.classify(x), table[_rgb_index(x)])
    assert not lazy._complete and np.array_equal(lazy.table, table) and lazy._complete


def test_operator_boundary_is_refined_by_unmixing():
    """An operator camera's matte (rules against warped samples) with its boundary pixels
    unmixed against the warped plate (:func:`refine_boundary`): only pixels next to the
    boundary change, and the boundary moves to where half the pixel is covered.

    Measured (a pan of 12 px a frame, two 36 x 10 px figures with soft edges, JPEG 92): IoU
    0.724 by the rules, 0.884 refined (150 pixels changed, all next to the boundary).
    Floors: 0.84, and 0.1 better.
    """
    import dataclasses

    from workbench.capture.keying.frame import refine_boundary

    base = _pitch_frame(h=240, w=400, seed=4)
    shifts = (0, 12, 24, 36, 48)
    frames, truths = [], []
    for k, sx in enumerate(shifts):
        f = np.ascontiguousarray(base[:, sx:sx + 320])
        truths.append(_figure(f, 60 + 30 * k - sx, 100, KIT["red"]) | _figure(f, 200 + 20 * k - sx, 60, KIT["yellow"]))
        frames.append(_jpeg(f))
    model = fit_pitch_colour_model(frames[0])
    homs = [np.array([[1.0, 0, -sx], [0, 1.0, 0], [0, 0, 1.0]]) for sx in shifts[1:]]
    wp = WarpedPlate(frames[1:], homs, [1, 2, 3, 4])
    rules = key_frame(frames[0], model, plate=wp, params=dataclasses.replace(KeyingParams(), refine_px=0))
    refined = key_frame(frames[0], model, plate=wp)
    assert np.array_equal(refine_boundary(frames[0], rules, wp), refined)
    assert matte_iou(refined, truths[0]) > 0.84
    assert matte_iou(refined, truths[0]) > matte_iou(rules, truths[0]) + 0.1
    m8 = rules.astype(np.uint8)
    band = cv2.dilate(m8, np.ones((3, 3), np.uint8)) > cv2.erode(m8, np.ones((3, 3), np.uint8))
    changed = rules != refined
    assert changed.any() and not (changed & ~band).any()
    with pytest.raises(DataError, match="refine_px"):
        KeyingParams(refine_px=-1)


def _dark_blob(img, x, y, colour, w=14, h=30, soft=0.6):
    """A w x h px box of ``colour`` at (x, y), edges mixed over ``soft`` px; its matte."""
    m = np.zeros(img.shape[:2], np.float32)
    m[y:y + h, x:x + w] = 1
    a = cv2.GaussianBlur(m, (0, 0), soft)[..., None]
    img[:] = np.clip(img * (1 - a) + np.array(colour, np.float32) * a + 0.5, 0, 255).astype(np.uint8)
    return m > 0.5


def _pan_scene(draw, shifts=(0, 12, 24, 36, 48)):
    """An operator camera panning over the striped pitch: frames of 320 x 240 cut from a 400 px
    wide pitch at ``shifts``, ``draw(frame, k, shift)`` painting the k-th frame in place and
    returning its matte, each JPEG 92. Returns the first frame, its colour model, the others
    as its warped plate (the exact shifts as homographies) and the first frame's matte."""
    base = _pitch_frame(h=240, w=400, seed=4)
    frames, truth = [], None
    for k, sx in enumerate(shifts):
        f = np.ascontiguousarray(base[:, sx:sx + 320])
        t = draw(f, k, sx)
        truth = t if truth is None else truth
        frames.append(_jpeg(f))
    homs = [np.array([[1.0, 0, -sx], [0, 1.0, 0], [0, 0, 1.0]]) for sx in shifts[1:]]
    return (frames[0], fit_pitch_colour_model(frames[0]), WarpedPlate(frames[1:], homs, list(range(1, len(shifts)))),
            truth)


def test_dark_edges_are_refined_as_mixes(monkeypatch):
    """The edge of something dark (hair, boots) is a mix of a colour near black and the grass.
    The unmixing with the background's share free (:func:`unmix_alpha`) can read it as
    shadowed grass; :func:`refine_boundary` takes the larger alpha of that fit and of the pure
    mix (:func:`mixing_alpha`).

    Measured (the pan of test_operator_boundary_is_refined_by_unmixing, two 30 x 14 px
    boxes, JPEG 92): black (22, 22, 22) IoU 0.798 by the rules, 0.758 refined with beta free,
    0.952 with the larger alpha; dark brown (40, 30, 25) 0.761 / 0.855 / 0.910. Floors 0.93
    and 0.89, and better than beta free by 0.1 and 0.03. Session 15: :func:`darker_than_shadow`
    keys the boxes' inner edge, the refined band then reaches the grass outside them, where
    the free fit read 0.5-1.3 (the block's chroma half black); with the pure mix's alpha for
    an inner colour darker than ``dark_ratio`` of the plate: 1.000 and 0.990.
    """
    import workbench.capture.keying.frame as frame_mod
    from workbench.capture.keying.difference import mixing_alpha, unmix_alpha

    # the two fits on one mixed pixel: a dark colour of the grass's own hue, half covering
    yc = lambda rgb: ((cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2YCrCb).reshape(3).astype(np.float32)  # noqa: E731
                       - (0, 128, 128)) * (1, 0.3, 0.3)).astype(np.float32)[None]
    g, p = np.array((50, 90, 40.0)), np.array(GRASS_LIGHT, float)
    f = np.round(0.5 * g + 0.5 * p)
    thr = KeyingParams().alpha_threshold
    assert unmix_alpha(yc(f), yc(g), yc(p))[0] < thr           # beta free: shadowed grass (0.41)
    assert abs(mixing_alpha(yc(f), yc(g), yc(p))[0] - 0.5) < 0.03 and 0.5 > thr
    assert mixing_alpha(yc(p), yc(p), yc(p))[0] == 0.0            # g = p: finite, no foreground

    def scene(colour):
        return _pan_scene(lambda f, k, sx: _dark_blob(f, 60 + 30 * k - sx, 100, colour)
                          | _dark_blob(f, 200 + 20 * k - sx, 60, colour))

    for colour, floor, gain in (((22, 22, 22), 0.93, 0.1), ((40, 30, 25), 0.89, 0.03)):
        frame, model, wp, truth = scene(colour)
        larger = matte_iou(key_frame(frame, model, plate=wp), truth)
        with monkeypatch.context() as mp:
            mp.setattr(frame_mod, "mixing_alpha", lambda fv, gv, pv: np.full(len(fv), -np.inf, np.float32))
            free = matte_iou(key_frame(frame, model, plate=wp), truth)
        assert larger > floor and larger > free + gain, (colour, larger, free)


def test_a_shadow_next_to_a_bright_kit_stays_background():
    """The pure mix is used only where it explains the pixel (``mix_residual``): grass in a
    shadow (x 0.6) at a red player's feet is no mix of red and grass (residual 33), so the
    shadow-tolerant unmixing decides and the shadow stays background. Ungated, 28 of its
    pixels keyed at ``refine_px`` 1 (IoU 0.938, against 1.000; found by review). Measured
    gated: 0 shadow pixels keyed."""
    import dataclasses

    def draw(f, k, sx):
        x = 60 + 30 * k - sx
        _shade(f, 130, 136, x - 4, x + 24, 0.6)                       # his shadow, under his feet
        return _dark_blob(f, x, 100, KIT["red"])

    frame, model, wp, truth = _pan_scene(draw)
    shadow = np.zeros_like(truth)
    shadow[130:136, 56:84] = True
    shadow &= ~truth
    m = key_frame(frame, model, plate=wp)
    assert not (m & shadow).any() and matte_iou(m, truth) > 0.95
    ungated = key_frame(frame, model, plate=wp, params=dataclasses.replace(KeyingParams(), mix_residual=1e6))
    assert (ungated & shadow).sum() > 10, "the scene tests the gate"
    with pytest.raises(DataError, match="mix_residual"):
        KeyingParams(mix_residual=-1.0)


def test_operator_frame_of_grass_and_lines_keys_nothing():
    """Nothing but grass and a line in an operator frame and its plate: no candidate is left
    for the per-sample test, and the matte is empty (at 6121aea cv2.inRange failed on none)."""
    base = _pitch_frame(h=240, w=400, seed=4)
    frames = [_jpeg(np.ascontiguousarray(base[:, sx:sx + 320])) for sx in (0, 12, 24)]
    homs = [np.array([[1.0, 0, -sx], [0, 1.0, 0], [0, 0, 1.0]]) for sx in (12, 24)]
    m = key_frame(frames[0], fit_pitch_colour_model(frames[0]), plate=WarpedPlate(frames[1:], homs, [1, 2]))
    assert m.shape == (240, 320) and not m.any()


def test_smeared_plate_frames_are_left_out():
    """An operator camera's plate frames smeared by a fast pan show the touchline as a faint
    green band (a 4 px line in a 31 px horizontal blur, as a 14 px blur does to a far 1-2 px
    line): with four of them among six plate frames the line keys as foreground, and
    :func:`sharp_plate_frames` of their :func:`frame_sharpness` leaves them out.

    Measured (320 x 240, JPEG 92): sharpness of the smeared frames 0.03 of the sharp ones'
    (8.8 against 300.4); the line keyed over 960 pixels with all six, none with the two
    sharp ones; the player keyed exactly (IoU 1.0) either way. Floors: 500 pixels, 0.8.
    """
    from workbench.capture.keying.registration import _grey_small, frame_sharpness, sharp_plate_frames

    base = _pitch_frame(seed=5)
    cur = base.copy()
    cur[100:140, 60:70] = KIT["red"]
    truth = np.zeros(base.shape[:2], bool)
    truth[100:140, 60:70] = True
    kernel = np.full((1, 31), 1 / 31, np.float32)
    sharp = [_jpeg(base) for _ in range(2)]
    smeared = [_jpeg(cv2.filter2D(base, -1, np.roll(kernel, k, axis=1))) for k in range(4)]
    frames = smeared[:1] + sharp + smeared[1:]
    s = [frame_sharpness(_grey_small(f, 0.25)) for f in frames]
    keep = sharp_plate_frames(s, KeyingParams().plate_min_sharpness)
    assert keep == [1, 2]
    assert max(s[0], *s[3:]) < 0.2 * min(s[1], s[2])
    assert sharp_plate_frames(s, 0.0) == [0, 1, 2, 3, 4, 5] and sharp_plate_frames([], 0.5) == []
    assert sharp_plate_frames([s[0], s[3]], 0.5) == [0, 1]          # all smeared: all kept
    assert sharp_plate_frames([float("nan"), 1.0], 0.5) == [1] and sharp_plate_frames([1.0, float("nan")], 0.5) == [0]
    with pytest.raises(ValueError, match="min_fraction"):
        sharp_plate_frames(s, float("nan"))
    with pytest.raises(DataError, match="plate_min_sharpness"):
        KeyingParams(plate_min_sharpness=3.0)
    model = fit_pitch_colour_model(sharp[0])
    cur = _jpeg(cur)
    line = np.zeros_like(truth)
    line[:, 148:156] = True
    eye = [np.eye(3)] * 6
    everyone = key_frame(cur, model, plate=WarpedPlate(frames, eye, list(range(6))))
    chosen = key_frame(cur, model, plate=WarpedPlate([frames[i] for i in keep], [eye[i] for i in keep], keep))
    assert (everyone & line).sum() > 500
    assert not (chosen & line).any()
    assert matte_iou(chosen, truth) > 0.8 and matte_iou(everyone & ~line, truth) > 0.8
    with pytest.raises(DataError, match="plate_min_sharpness"):
        KeyingParams(plate_min_sharpness=-0.1)


def test_unsure_band_covers_what_the_key_missed(standing):
    """The unsure band (:func:`unsure_band`): pixels next to the matte that differ from the
    plate but were keyed background (one-pixel limbs mixed with grass read as shadow, dark
    boots). ``levels=True`` yields the matte (2) and its band (1); the matte is the one
    ``key_session`` gives, and the band adds true pixels the matte missed.

    Measured (the standing scene, 960 x 540, players about 16 px tall, 9 frames, the
    given plate, ``unsure_px`` 8): recall of the true pixels 0.854 by the matte, 0.969 by
    matte and band; the band is 1315 px over the 9 frames, 13 % of them true (the rest is
    shadow and the compressed halo; the other cameras carve them). Floors: 0.94, and 0.08
    better.
    """
    from workbench.capture.keying import iter_keyed
    from workbench.capture.keying.difference import unsure_band

    s = standing
    k = key_session(s, cameras=[0])
    p8 = KeyingParams(unsure_px=8)
    lv = np.stack([m for _, _, m in iter_keyed(s, cameras=[0], params=p8, levels=True)])
    assert lv.dtype == np.uint8 and set(np.unique(lv)) <= {0, 1, 2}
    assert np.array_equal(lv == 2, k[:, 0])
    truth = np.stack([s.matte(t, 0, true=True) for t in range(s.n_frames)])
    strict_recall = (k[:, 0] & truth).sum() / truth.sum()
    wide_recall = ((lv > 0) & truth).sum() / truth.sum()
    band = lv == 1
    precision = (band & truth).sum() / band.sum()
    assert wide_recall >= 0.94 and wide_recall >= strict_recall + 0.08
    assert 0.05 < precision < 1
    # within unsure_px steps of the matte
    r = p8.unsure_px
    near = np.stack([cv2.dilate((m == 2).view(np.uint8), np.ones((2 * r + 1,) * 2, np.uint8)) > 0 for m in lv])
    assert not (band & ~near).any()
    # no background colours: everything next to the matte is unsure; no matte: no band
    m = np.zeros((20, 30), bool)
    m[5:10, 5:10] = True
    f = np.zeros((20, 30, 3), np.uint8)
    nan = lambda ys, xs: np.full((len(ys), 3), np.nan)  # noqa: E731
    b = unsure_band(f, m, nan, KeyingParams(unsure_px=2))
    assert b.sum() == 9 * 9 - 25 and not (b & m).any()
    assert not unsure_band(f, np.zeros_like(m), nan).any()
    assert not unsure_band(f, m, nan, KeyingParams(unsure_px=0)).any()
    with pytest.raises(DataError, match="unsure_px"):
        KeyingParams(unsure_px=-1)


def test_dark_kit_the_colour_model_calls_grass_is_keyed():
    """Black shorts come out of 4:2:0 compression with a tint of the grass, and the colour
    model (whose chroma test widens in the dark so that shadowed grass stays grass) calls a
    dark green-tinted colour grass: an operator camera's rules never look at it. A pixel
    darker than any shadow of its warped plate's grass (``dark_ratio``,
    :func:`darker_than_shadow`) is foreground; the player's own shadow (x 0.58, as the
    synthetic sun's) beside his feet stays background.

    Measured (the pan of test_dark_edges_are_refined_as_mixes, a 14 x 30 px player, red above
    and (20, 40, 12) below, JPEG 92): IoU 1.000 and every dark pixel kept, against 0.533 and
    none with ``dark_ratio`` 0; 0 shadow pixels keyed either way.
    """
    import dataclasses

    from workbench.capture.keying.frame import darker_than_shadow

    dark = (20, 40, 12)

    def draw(f, k, sx):
        x = 60 + 30 * k - sx
        _shade(f, 130, 136, x + 14, x + 40, 0.58)                      # his shadow, beside his feet
        return _dark_blob(f, x, 100, KIT["red"], h=16) | _dark_blob(f, x, 116, dark, h=14)

    frame, model, wp, truth = _pan_scene(draw)
    assert model.classify(np.uint8([[dark]]))[0, 0] == GRASS, "the scene tests a dark colour called grass"
    lower = np.zeros_like(truth)
    lower[116:130] = True
    lower &= truth
    shadow = np.zeros_like(truth)
    shadow[130:136, 74:100] = True
    shadow &= ~truth
    m = key_frame(frame, model, plate=wp)
    assert matte_iou(m, truth) > 0.95 and (m & lower).sum() > 0.95 * lower.sum()
    assert not (m & shadow).any()
    off = key_frame(frame, model, plate=wp, params=dataclasses.replace(KeyingParams(), dark_ratio=0.0))
    assert (off & lower).sum() < 0.2 * lower.sum() and matte_iou(off, truth) < 0.7
    # the test itself: the dark part is darker than a shadow, the shadow is not
    ys, xs = np.nonzero(lower)
    assert darker_than_shadow(frame, ys, xs, wp, model, 0.45).mean() > 0.95
    ys, xs = np.nonzero(shadow)
    assert not darker_than_shadow(frame, ys, xs, wp, model, 0.45).any()
    with pytest.raises(DataError, match="dark_ratio"):
        KeyingParams(dark_ratio=1.0)


def test_sample_median_is_nanmedian_and_prefers_grass():
    """:func:`sample_median` is ``np.nanmedian`` of the valid samples, bit for bit; the plate
    colour of a band pixel is taken from the samples that are grass when there are any (a
    player who stood in most plate frames is not the background)."""
    from workbench.capture.keying.frame import _grass_samples, sample_median

    rng = np.random.default_rng(3)
    smp = rng.integers(0, 256, (7, 500, 3)).astype(np.uint8)
    val = rng.random((7, 500)) < 0.6
    val[0] = True
    ref = np.nanmedian(np.where(val[:, :, None], smp.astype(np.float32), np.nan), axis=0)
    assert np.array_equal(sample_median(smp, val), ref.astype(np.float32))
    frame = _jpeg(_pitch_frame())
    model = fit_pitch_colour_model(frame)
    grass, kit = frame[120, 160], np.uint8(KIT["red"])
    s = np.stack([kit, kit, grass, kit])[:, None].repeat(2, axis=1)     # 3 of 4 samples show a player
    v = np.ones((4, 2), bool)
    v[2, 1] = False                                                     # pixel 1: no grass sample
    use = _grass_samples(s, v, model)
    assert use[:, 0].tolist() == [False, False, True, False] and use[:, 1].tolist() == v[:, 1].tolist()
    assert np.array_equal(sample_median(s, use)[0], grass.astype(np.float32))
