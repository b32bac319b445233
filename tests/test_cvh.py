"""The conservative visual hull: spheres seen by exact and perturbed cameras."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from voxel_shapes import capsule, capsule_voxels

from workbench.capture.camera import Camera
from workbench.errors import DataError
from workbench.library.body import Shape, Skeleton
from workbench.reconstruct.cvh import (
    CVHParams,
    classic_visual_hull,
    conservative_visual_hull,
    distance_to_foreground,
    inconsistent_cameras,
    project_soa,
)
from workbench.synth.bodies import PosedBody
from workbench.synth.noise import _perturbed, reprojection_rms
from workbench.synth.render import render_matte

CENTRE = np.array([0.3, -0.2, 1.0])
RADIUS = 0.4
PARAMS = CVHParams(voxel=0.02, region=((-1.0, 1.5), (-1.5, 1.0), (0.0, 2.56)))


def _sphere_body():
    sk = Skeleton(("ball",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)),
                  (Shape(0, "sphere", np.zeros(3), np.eye(3), radius=RADIUS),), name="sphere")
    return PosedBody(sk, CENTRE[None], np.eye(3)[None])


def _ring(n=8):
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n
        pos = CENTRE + np.array([12 * np.cos(a), 12 * np.sin(a), 4.0 + 2.0 * (k % 2)])
        cams.append(Camera.look_at(pos, CENTRE, focal_px=900, size=(640, 480), dist=[-0.05, 0.01, 0, 0, 0],
                                   name=f"c{k}"))
    return cams


@pytest.fixture(scope="module")
def scene():
    cams = _ring()
    body = _sphere_body()
    return cams, [render_matte(c, [body]) for c in cams]


def _sphere_voxels(voxel=0.02):
    axes = [np.arange(np.floor((CENTRE[k] - RADIUS) / voxel), np.ceil((CENTRE[k] + RADIUS) / voxel)) for k in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(int)
    return g[np.linalg.norm((g + 0.5) * voxel - CENTRE, axis=1) <= RADIUS]


def _key(i):
    """One integer per lattice index (N, 3) of the tests' boxes."""
    return (i[:, 0].astype(np.int64) * 100003 + i[:, 1]) * 100019 + i[:, 2]


def _kept(hull, truth):
    return float(np.isin(_key(truth), _key(hull.indices)).mean())


def test_exact_cameras_carve_the_sphere_to_a_voxel(scene):
    cams, mattes = scene
    hull = classic_visual_hull(cams, mattes, PARAMS)
    truth = _sphere_voxels()
    assert _kept(hull, truth) > 0.985
    d = np.linalg.norm(hull.points() - CENTRE, axis=1)
    assert d.max() <= RADIUS + PARAMS.voxel
    assert len(hull) / len(truth) < 1.1


def test_calibration_error_conservative_keeps_classic_truncates(scene):
    cams, mattes = scene
    rng = np.random.default_rng(4)
    bad = []
    for c in cams:
        d = np.concatenate([rng.normal(0, 1e-3, 3), [0.0], rng.normal(0, 1.5, 2), [0, 0, 0]])
        pts = CENTRE + rng.normal(0, 0.3, (200, 3))
        # scale the perturbation to 2 px RMS on points around the sphere
        s = 1.0
        for _ in range(3):
            s *= 2.0 / reprojection_rms(c, _perturbed(c, d, s), pts)
        bad.append(_perturbed(c, d, s))
    truth = _sphere_voxels()
    cons = conservative_visual_hull(bad, mattes, PARAMS)
    classic = classic_visual_hull(bad, mattes, PARAMS)
    assert _kept(cons, truth) >= 0.99
    assert _kept(classic, truth) < 0.95  # the classic hull loses a visible part
    assert len(cons) > len(classic)


def test_min_views(scene):
    cams, mattes = scene
    two = conservative_visual_hull(cams[:2], mattes[:2], dataclasses.replace(PARAMS, min_views=3))
    assert len(two) == 0
    two = conservative_visual_hull(cams[:2], mattes[:2], dataclasses.replace(PARAMS, min_views=2))
    assert len(two) > 0


def test_empty_mattes_give_an_empty_hull(scene):
    cams, mattes = scene
    hull = conservative_visual_hull(cams, [np.zeros_like(m) for m in mattes], PARAMS)
    assert len(hull) == 0 and hull.volume() == 0.0
    assert np.isinf(distance_to_foreground(np.zeros((4, 5), bool))).all()


def test_wrongly_framed_camera_is_left_out(scene):
    cams, mattes = scene
    c = cams[3]
    off = dataclasses.replace(c, R=Rotation.from_euler("x", 4, degrees=True).as_matrix() @ c.R)
    off.t = -off.R @ c.centre
    cams2 = cams[:3] + [off] + cams[4:]
    from workbench.reconstruct.cvh import distance_to_foreground as dtf
    assert inconsistent_cameras(cams2, [dtf(m) for m in mattes], PARAMS) == [3]
    stats = {}
    hull = conservative_visual_hull(cams2, mattes, PARAMS, stats=stats)
    assert stats["excluded_cameras"] == [3]
    assert _kept(hull, _sphere_voxels()) > 0.99
    strict = conservative_visual_hull(cams2, mattes, dataclasses.replace(PARAMS, exclude_cameras=False))
    assert _kept(strict, _sphere_voxels()) < 0.5


def test_bad_input(scene):
    cams, mattes = scene
    with pytest.raises(DataError, match="matte shape"):
        conservative_visual_hull(cams, [m[:-1] for m in mattes], PARAMS)
    nan = dataclasses.replace(cams[0], t=np.array([np.nan, 0, 0]))
    with pytest.raises(DataError, match="field 't' holds a NaN"):
        conservative_visual_hull([nan] + cams[1:], mattes, PARAMS)
    with pytest.raises(DataError, match="8 cameras but 7 mattes"):
        conservative_visual_hull(cams, mattes[:7], PARAMS)


def test_project_soa_is_camera_project_bit_for_bit():
    rng = np.random.default_rng(0)
    X = (rng.uniform(-30, 30, (20_000, 3)) + [0, 0, 1]).astype(np.float32)
    for dist in ([-0.05, 0.01, 0.001, -0.0005, 0.002], [-0.05, 0.01, 0, 0, 0], [0, 0, 0, 0, 0]):
        cam = Camera.look_at([5, -60, 20], [0, 0, 1], focal_px=2500, size=(1920, 1080), dist=dist)
        uv, z = cam.project(X)
        u, v, d = project_soa(cam, X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy())
        assert u.dtype == np.float32
        np.testing.assert_array_equal(u, uv[:, 0])
        np.testing.assert_array_equal(v, uv[:, 1])
        np.testing.assert_array_equal(d, z)


def _dense_rule(cams, mattes, params, lo, shape):
    """The finest rule on every voxel of a box (lattice indices lo .. lo + shape): bool occupancy."""
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3) + lo
    X = ((ijk + 0.5) * params.voxel).astype(np.float32)
    seen = np.zeros(len(X), int)
    veto = np.zeros(len(X), bool)
    R = params.voxel / 2 * np.sqrt(3)
    for cam, m in zip(cams, mattes):
        D = distance_to_foreground(m)
        uv, z = cam.project(X)
        inside = cam.in_image(uv, z)
        iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, cam.width - 1)
        iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, cam.height - 1)
        r = max(cam.K[0, 0], cam.K[1, 1]) * R / np.maximum(z, 1e-9) if params.radius else 0.0
        seen += inside
        veto |= inside & (D[iv, iu] > params.tolerance_px + r)
    return ijk[(seen >= params.min_views) & ~veto]


def _assert_dense_rule(hull, cams, mattes, params, lo, shape):
    """The hull lies in the box (lattice indices lo .. lo + shape) and is the finest rule's
    voxels there (:func:`_dense_rule`), more than a thousand of them."""
    assert np.all((hull.indices >= lo) & (hull.indices < lo + shape))
    dense = _dense_rule(cams, mattes, params, lo, shape)
    assert len(hull) == len(dense) > 1000
    assert np.isin(_key(hull.indices), _key(dense)).all()


@pytest.mark.parametrize("skip", [True, False])
def test_decided_cameras_keep_the_dense_rule(scene, skip):
    # per-voxel camera decisions (interior skipping, pruning) change the work, not the hull
    cams, mattes = scene
    rng = np.random.default_rng(7)
    bad = [dataclasses.replace(c, K=c.K + np.diag([rng.normal(0, 9), rng.normal(0, 9), 0])) for c in cams]
    for params in (dataclasses.replace(PARAMS, skip_interior=skip, exclude_cameras=False, consensus=False),
                   dataclasses.replace(PARAMS, skip_interior=skip, exclude_cameras=False).classic()):
        hull = conservative_visual_hull(bad, mattes, params)
        _assert_dense_rule(hull, bad, mattes, params, np.floor((CENTRE - 0.7) / params.voxel).astype(int), (70, 70, 70))


def test_the_coarse_disc_bounds_the_voxel_image_off_axis_too():
    # a coarse verdict takes every descendant to project within r_px of the centre's
    # projection; off the axis the image of a sphere is wider than f R / (z - R)
    from workbench.reconstruct.cvh import _coarse_projection

    cam = Camera.look_at([0.0, -40.0, 12.0], [0.0, 0.0, 1.0], focal_px=700, size=(1920, 1080))
    rng = np.random.default_rng(5)
    R = 2.2                                          # a 2.56 m block's bounding sphere
    c = rng.uniform([-40, -15, 0], [40, 25, 2.5], (400, 3)).astype(np.float32)
    inside, _, k, _, _, rk, _, _ = _coarse_projection(cam, np.zeros((1080, 1920), np.float32), *c.T.copy(), R, 1.0)
    assert len(k) > 100
    uv0, _ = cam.project(c[k].astype(np.float64))
    d = rng.normal(size=(2000, 3))
    d *= R / np.linalg.norm(d, axis=1, keepdims=True)
    reach = np.array([np.linalg.norm(cam.project(p + d)[0] - u0, axis=1).max() for p, u0 in zip(c[k], uv0)])
    assert np.all(reach <= rk)
    z = (c[k] @ cam.R.T + cam.t)[:, 2]
    assert np.any(reach > 700 * R / (z - R))        # the on-axis bound alone would not hold


def test_a_camera_inside_a_coarse_block_still_counts_as_seeing_it():
    # the carving starts on blocks metres wide (cvh._PRE_LEVELS); a camera a metre from the
    # body sits inside one, where no disc bounds the block's image: it must still count
    # as seeing the block, or with min_views cameras in all the block would go
    body = _sphere_body()
    far = _ring()[:2]
    near = Camera.look_at(CENTRE + [-1.0, 0.0, 0.2], CENTRE, focal_px=500, size=(640, 480), name="near")
    cams = far + [near]
    mattes = [render_matte(c, [body]) for c in cams]
    params = dataclasses.replace(PARAMS, min_views=3, exclude_cameras=False, consensus=False, blur=False)
    hull = conservative_visual_hull(cams, mattes, params)
    _assert_dense_rule(hull, cams, mattes, params, np.floor((CENTRE - 1.2) / params.voxel).astype(int), (120, 120, 100))


def test_carving_on_several_threads_gives_what_one_thread_gives(scene, monkeypatch):
    # voxel ranges carved side by side, and each camera's maps made side by side: the
    # same voxels in the same order, the same camera check
    import workbench.reconstruct.cvh as cvh

    cams, mattes = scene
    rng = np.random.default_rng(3)
    cams = [dataclasses.replace(c, K=c.K + np.diag([rng.normal(0, 9), rng.normal(0, 9), 0])) for c in cams]
    out = {}
    for threads in (1, 3):
        monkeypatch.setattr(cvh, "_carve_threads", lambda n=threads: n)
        monkeypatch.setattr(cvh, "_MIN_RANGE", 64)
        st = {}
        hull = conservative_visual_hull(cams, mattes, PARAMS, stats=st)
        out[threads] = (hull.indices, st["camera_scores"], st["projections_per_level"], st["excluded_cameras"])
    assert len(out[1][0]) > 1000
    assert np.array_equal(out[1][0], out[3][0])
    assert out[1][1:] == out[3][1:]


# ---------------------------------------------------------------------------------------
# Per-region consensus: one camera rolled by 2 degrees

OFFSET = np.array([1.2, 0.9, 0.0])


def _ball(centre, radius=0.2):
    sk = Skeleton(("ball",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)),
                  (Shape(0, "sphere", np.zeros(3), np.eye(3), radius=radius),), name="sphere")
    return PosedBody(sk, np.asarray(centre, float)[None], np.eye(3)[None])


def _ball_voxels(centre, radius=0.2, voxel=0.02):
    axes = [np.arange(np.floor((centre[k] - radius) / voxel), np.ceil((centre[k] + radius) / voxel)) for k in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(int)
    return g[np.linalg.norm((g + 0.5) * voxel - centre, axis=1) <= radius]


@pytest.fixture(scope="module")
def two_balls():
    """Two 20 cm balls seen by 8 exact cameras; camera 0 frames them near its left edge."""
    centres = [CENTRE, CENTRE + OFFSET]
    cams = []
    for k in range(8):
        a = 2 * np.pi * k / 8
        pos = CENTRE + np.array([12 * np.cos(a), 12 * np.sin(a), 4.0 + 2.0 * (k % 2)])
        cams.append(Camera.look_at(pos, CENTRE + OFFSET / 2, focal_px=900, size=(640, 480),
                                   dist=[-0.05, 0.01, 0, 0, 0], name=f"c{k}"))
    c0 = cams[0]
    cams[0] = Camera.look_at(c0.centre, centres[1] + 3.6 * c0.R[0], focal_px=900, size=(640, 480),
                             dist=[-0.05, 0.01, 0, 0, 0], name="c0")
    uv, _ = cams[0].project(np.array([centres[1]]))
    assert uv[0, 0] < 60  # the second ball near the left edge of camera 0, 270 px off axis
    mattes = [render_matte(c, [_ball(x) for x in centres]) for c in cams]
    return cams, mattes, centres


def _rolled(cam, degrees):
    R = Rotation.from_euler("z", degrees, degrees=True).as_matrix() @ cam.R
    return dataclasses.replace(cam, R=R, t=-R @ cam.centre)


BALLS = CVHParams(voxel=0.02, region=((-1.5, 3.0), (-2.0, 2.0), (0.0, 2.56)), consensus=True, exclude_cameras=False)


def test_consensus_overrules_a_rolled_camera_where_it_cuts(two_balls):
    cams, mattes, centres = two_balls
    bad = [_rolled(cams[0], 2.0)] + cams[1:]
    truth = [_ball_voxels(c) for c in centres]
    plain = conservative_visual_hull(bad, mattes, dataclasses.replace(BALLS, consensus=False))
    stats = {}
    hull = conservative_visual_hull(bad, mattes, BALLS, stats=stats)
    # the camera check finds the rolled camera (shifting its image back helps it a lot) ...
    assert inconsistent_cameras(bad, [distance_to_foreground(m) for m in mattes], BALLS) == [0]
    # ... and without the check (as here), the consensus handles it region by region:
    assert stats["excluded_cameras"] == []
    # ... and cuts the ball far from its image centre without the consensus
    assert _kept(plain, truth[1]) < 0.95
    assert _kept(plain, truth[0]) > 0.99
    # with it, that camera is overruled in that ball's region only, and both balls are whole
    assert [o["camera"] for o in stats["consensus"]["overruled"]] == [0]
    assert _kept(hull, truth[0]) >= 0.99 and _kept(hull, truth[1]) >= 0.99
    assert _kept(hull, plain.indices) == 1.0  # the consensus only adds voxels
    exact = conservative_visual_hull(cams, mattes, BALLS)
    assert len(hull) < 1.1 * len(exact)  # and not much: the camera still carves, a little wider


def test_consensus_leaves_agreeing_cameras_alone(two_balls):
    cams, mattes, _ = two_balls
    stats = {}
    hull = conservative_visual_hull(cams, mattes, BALLS, stats=stats)
    plain = conservative_visual_hull(cams, mattes, dataclasses.replace(BALLS, consensus=False))
    assert stats["consensus"]["overruled"] == [] and stats["consensus"]["regions"] == 2
    assert len(hull) == len(plain) and _kept(hull, plain.indices) == 1.0


# ---------------------------------------------------------------------------------------
# Camera faults in a crowd: 25 close players, one camera framed 1.5 degrees off for 20 frames

CROWD_T, CROWD_BAD, CROWD_WINDOW = 26, 3, (3, 23)
CROWD = CVHParams(voxel=0.04, region=((-3.0, 5.0), (-3.0, 3.0), (0.0, 2.56)))


_capsule, _capsule_voxels = capsule, capsule_voxels


def _crowd(t):
    """25 players 0.75 m apart (a 3 m square), walking 3 cm a frame."""
    gx, gy = np.meshgrid(np.arange(5) * 0.75 - 1.5, np.arange(5) * 0.75 - 1.5)
    return [np.array([x + 0.03 * t, y + 0.1 * np.sin(0.2 * t + x), 0.0]) for x, y in zip(gx.ravel(), gy.ravel())]


def _crowd_cameras():
    cams = []
    for k in range(10):
        a = 2 * np.pi * k / 10 + 0.3
        pos = np.array([24 * np.cos(a), 24 * np.sin(a), 6.0 + 3.0 * (k % 3)])
        cams.append(Camera.look_at(pos, np.array([0.4, 0.0, 0.9]), focal_px=700 + 60 * k, size=(480, 270), name=f"c{k}"))
    return cams


def _wrongly_framed(cam, degrees):
    """The calibration of a camera reframed by ``degrees`` that the calibration did not follow."""
    axis = np.array([0.3, 1.0, 0.4]) / np.linalg.norm([0.3, 1.0, 0.4])  # camera frame: mostly a pan
    R = Rotation.from_rotvec(np.deg2rad(degrees) * axis).as_matrix() @ cam.R
    return dataclasses.replace(cam, R=R, t=-R @ cam.centre)


def _motion_blur(matte, length=14, angle=0.6):
    import cv2

    kern = np.zeros((length, length), np.float32)
    c = (length - 1) / 2
    cv2.line(kern, (int(c - c * np.cos(angle)), int(c - c * np.sin(angle))),
             (int(c + c * np.cos(angle)), int(c + c * np.sin(angle))), 1.0, 1)
    kern /= kern.sum()
    return cv2.filter2D(matte.astype(np.float32), -1, kern) > 0.3


@pytest.fixture(scope="module")
def crowd():
    cams = _crowd_cameras()
    frames = []
    for t in range(CROWD_T):
        bodies = [_capsule(p) for p in _crowd(t)]
        frames.append([render_matte(c, bodies) for c in cams])
    return cams, frames


def _crowd_run(cams, frames, bad_cams):
    """Each camera's score per frame (T, C) from the frame's camera check."""
    from workbench.reconstruct.cvh import camera_agreement

    return np.array([camera_agreement(bad_cams(t), [distance_to_foreground(m) for m in frames[t]], CROWD)[1]
                     for t in range(CROWD_T)])


@pytest.mark.slow
def test_a_wrongly_framed_camera_in_a_crowd_is_found_on_its_frames_only(crowd):
    from workbench.reconstruct.cvh import fault_windows
    from workbench.reconstruct.run import truth_volume_kept

    cams, frames = crowd
    a, b = CROWD_WINDOW
    bad = lambda t: [_wrongly_framed(c, 1.5) if (i == CROWD_BAD and a <= t < b) else c  # noqa: E731
                     for i, c in enumerate(cams)]
    shares = _crowd_run(cams, frames, bad)
    faulty = fault_windows(shares, CROWD)
    expected = np.zeros_like(faulty)
    expected[a:b, CROWD_BAD] = True
    assert (faulty == expected).all(), np.argwhere(faulty != expected)
    # with it left out, the hull keeps the crowd in those frames (and it cut it apart before)
    for t in (a, b - 1):
        truth = [_capsule_voxels(p, CROWD.voxel) for p in _crowd(t)]
        kept = truth_volume_kept(conservative_visual_hull(bad(t), frames[t], CROWD,
                                                          exclude=list(np.flatnonzero(faulty[t])), detect=False), truth)
        assert kept["kept"] >= 0.97
        plain = conservative_visual_hull(bad(t), frames[t], dataclasses.replace(CROWD, exclude_cameras=False))
        assert truth_volume_kept(plain, truth)["kept"] < 0.97


def test_a_blurred_camera_whose_mattes_cover_the_players_is_kept(crowd):
    from workbench.reconstruct.cvh import fault_windows

    cams, frames = crowd
    blurred = [[_motion_blur(m) if c == CROWD_BAD else m for c, m in enumerate(f)] for f in frames]
    # the blurred mattes still cover the players: of the true pixels, > 99 % still foreground
    # (0.998 measured), and the blur widens them (more foreground than the sharp mattes)
    for t in range(CROWD_T):
        sharp, blur = frames[t][CROWD_BAD], blurred[t][CROWD_BAD]
        assert blur[sharp].mean() > 0.99 and blur.sum() > sharp.sum()
    shares = _crowd_run(cams, blurred, lambda t: cams)
    assert not fault_windows(shares, CROWD).any()
    assert np.nanmax(shares[:, CROWD_BAD]) < 1.0
    # kept, it carves with the others, and the hull keeps the crowd
    from workbench.reconstruct.run import truth_volume_kept

    for t in (0, CROWD_T - 1):
        st: dict = {}
        hull = conservative_visual_hull(cams, blurred[t], CROWD, stats=st)
        assert CROWD_BAD not in st["excluded_cameras"]
        assert truth_volume_kept(hull, [_capsule_voxels(p, CROWD.voxel) for p in _crowd(t)])["kept"] >= 0.97


def test_fault_windows_need_a_window_not_a_frame():
    from workbench.reconstruct.cvh import fault_windows

    s = np.full((20, 2), 0.05)
    s[7, 0] = 3.0  # one frame: ignored
    s[10:16, 1] = 2.0
    s[13, 1] = np.nan  # not measured: left out of the median
    f = fault_windows(s, CVHParams(min_views=1))   # two cameras: one may be left out
    assert not f[:, 0].any()
    assert f[:, 1].tolist() == [10 <= t < 16 for t in range(20)]


def test_fault_windows_leave_min_views_cameras_in():
    """However many cameras score over 1, a frame keeps ``min_views`` of them: those of the
    lowest filtered scores (as the frame's own check stops at ``min_views``)."""
    from workbench.reconstruct.cvh import fault_windows

    s = np.full((12, 5), 0.1)
    s[:, 0] = 9.0
    s[:, 1] = 3.0
    s[:, 2] = 1.5
    s[4:8, 3] = 2.0
    f = fault_windows(s, CVHParams(min_views=3))
    assert f[:, 0].all() and f[:, 1].all()           # the two worst stay out throughout
    assert not f[:, 2:].any()                        # 5 - 3: no third one, however long its fault
    assert fault_windows(s, CVHParams(min_views=1))[:, 2].all()


def test_a_camera_over_the_line_every_other_frame_is_not_a_fault():
    """The demo's cam05 on its keyed mattes (frames 47-51, a sound camera): the running
    median passes one frame of it (1.02), which is no window; three frames are."""
    from workbench.reconstruct.cvh import fault_windows

    s = np.full((20, 6), 0.1)                         # 6 cameras: up to 3 may be left out
    s[7:12, 0] = [1.61, 0.11, 1.02, 0.11, 1.04]
    s[4:7, 1] = 2.0  # a fault of three frames, the shortest reported
    s[4:6, 2] = 2.0  # of two: the median of 5 passes neither frame
    f = fault_windows(s, CVHParams())
    assert not f[:, 0].any()
    assert f[:, 1].tolist() == [4 <= t < 7 for t in range(20)]
    assert not f[:, 2].any()
    # without the shortest-fault rule the filter did report the one frame
    assert fault_windows(s, CVHParams(fault_min_frames=1))[:, 0].tolist() == [t == 9 for t in range(20)]
    # a sequence shorter than the rule: a fault over all of it is still one
    assert fault_windows(np.full((2, 4), [2.0, 0, 0, 0]), CVHParams())[:, 0].all()


def test_parse_exclusion():
    from workbench.reconstruct.cvh import parse_exclusion

    assert parse_exclusion("cam03:10:40") == ("cam03", 10, 40)
    assert parse_exclusion("cam03") == ("cam03", 0, None)
    assert parse_exclusion("cam03:5", ["cam03"], 10) == ("cam03", 5, None)
    for bad in ("", "cam03:a:4", "cam03:9:4", "cam03:1:2:3", ":1:2"):
        with pytest.raises(DataError, match="reconstruct.exclude"):
            parse_exclusion(bad)
    with pytest.raises(DataError, match="no camera 'cam99'"):
        parse_exclusion("cam99:1:2", ["cam00", "cam01"], 10)
    with pytest.raises(DataError, match="past the last frame"):
        parse_exclusion("cam00:12:20", ["cam00"], 10)


# ---------------------------------------------------------------------------------------
# A motion-blurred camera among sharp ones: found from its matte, kept with a wider tolerance


@pytest.fixture(scope="module")
def blur_frame(tiny_session):
    """One 1080p frame of 20 players and 8 cameras, every matte degraded as the synthesiser
    degrades them, and camera BLUR_CAM's smeared 18 px along 2.8 rad (a whip pan)."""
    from workbench.session import open_session
    from workbench.session.truth import SessionTruth
    from workbench.synth.noise import NoiseParams, degrade_matte

    s = open_session(tiny_session(players=20, cameras=8, frames=1, size=(1920, 1080), seed=0))
    true = np.asarray(s.array("mattes_true")[0]) != 0
    cams = [s.camera(c, 0) for c in range(s.n_cameras)]
    sharp = [degrade_matte(m, np.random.default_rng([7, c]), NoiseParams()) for c, m in enumerate(true)]
    blurred = list(sharp)
    blurred[BLUR_CAM] = degrade_matte(true[BLUR_CAM], np.random.default_rng([7, BLUR_CAM]), NoiseParams(),
                                      blur=(18.0, 2.8))
    truth = SessionTruth(s)
    bodies = [truth.body_voxels(0, a, 0.02) for a in range(len(truth.actors))]
    return cams, true, sharp, blurred, bodies


BLUR_CAM = 5


@pytest.mark.slow
def test_a_blurred_camera_is_found_from_its_matte_and_widened_not_dropped(blur_frame):
    from workbench.reconstruct.blur import blurred_cameras
    from workbench.reconstruct.run import truth_volume_kept

    cams, true, sharp, blurred, bodies = blur_frame
    # its mattes still cover the players: most of their true pixels (0.78 measured: the smear
    # takes what is thin along it), and more foreground than the sharp matte ...
    assert blurred[BLUR_CAM][true[BLUR_CAM]].mean() > 0.75 and blurred[BLUR_CAM].sum() > sharp[BLUR_CAM].sum()
    # ... and it is the one camera found blurred, only when blurred
    assert blurred_cameras(cams, sharp, CVHParams()) == {}
    found = blurred_cameras(cams, blurred, CVHParams())
    assert list(found) == [BLUR_CAM] and 4 <= found[BLUR_CAM]["widen_px"] <= CVHParams().blur_max_widen_px
    assert abs(np.cos(found[BLUR_CAM]["direction_rad"] - 2.8)) > 0.9   # along the smear
    st: dict = {}
    hull = conservative_visual_hull(cams, blurred, CVHParams(), stats=st)
    assert BLUR_CAM not in st["excluded_cameras"] and list(st["blurred_cameras"]) == [BLUR_CAM]
    kept = truth_volume_kept(hull, bodies)
    # measured: 0.994 of the truth kept, worst body 0.953; the same hull not widened
    # (CVHParams(blur=False)) kept 0.958 and 0.676, so these floors fail without the widening
    # (that second carving is not repeated here: it doubled the test's time)
    assert kept["kept"] >= 0.97 and kept["kept_min"] >= 0.85, kept


def test_the_camera_check_reuses_verdicts_and_gets_what_fresh_probes_get(crowd):
    """camera_agreement looks each probe voxel's verdicts up once (_VerdictCache) across its
    rounds: the final probe and the scores are those of a probe carved and judged afresh."""
    from workbench.reconstruct.cvh import _scores, camera_agreement, consensus_probe

    cams, frames = crowd
    t = CROWD_WINDOW[0] + 2
    bad = [_wrongly_framed(c, 1.5) if i == CROWD_BAD else c for i, c in enumerate(cams)]
    D = [distance_to_foreground(m) for m in frames[t]]
    found, scores, probe = camera_agreement(bad, D, CROWD, exclude=[0])
    assert CROWD_BAD in found                       # a second round ran, on the cached verdicts
    use = [i for i in range(len(cams)) if i not in found and i != 0]
    fresh = consensus_probe([bad[i] for i in use], [D[i] for i in use], CROWD)
    for f in ("indices", "seen", "veto"):
        assert np.array_equal(getattr(probe, f), getattr(fresh, f)), f
    assert np.array_equal(probe.distance, fresh.distance, equal_nan=True)
    assert np.array_equal(scores, _scores(bad, D, fresh, CROWD, use), equal_nan=True)


def test_float32_limits_compare_as_the_float64_ones():
    # the shift search compares float32 distances with float32 limits rounded down from
    # float64: the same verdicts as the float64 comparison (rounding to nearest is not)
    from workbench.reconstruct.cvh import _float32_below

    rng = np.random.default_rng(2)
    d = (rng.random(20_000) * 40).astype(np.float32)
    # limits just below, at and just above float32 distances, and anywhere
    lim = np.concatenate([np.nextafter(d.astype(np.float64), -np.inf), d.astype(np.float64),
                          np.nextafter(d.astype(np.float64), np.inf), rng.random(20_000) * 40])
    dd = np.tile(d, 4)
    assert np.array_equal(dd > _float32_below(lim), dd > lim)
    assert not np.array_equal(dd > lim.astype(np.float32), dd > lim)


def test_the_shift_search_matches_a_plain_loop_near_the_image_border():
    """_alignment_gain's lookups skip the bounds tests for voxels inside the image at every
    shift; voxels near the border take the tested path. Against a plain loop over shifts."""
    from workbench.reconstruct.cvh import _alignment_gain

    cam = Camera.look_at(np.array([0.0, -20.0, 8.0]), np.array([0.0, 0.0, 1.0]), focal_px=600, size=(320, 180))
    rng = np.random.default_rng(1)
    pts = rng.uniform([-9, -4, 0], [9, 4, 2], (400, 3))         # many project near or off the border
    uv, z = cam.project(pts)
    pts = pts[cam.in_image(uv, z)]
    matte = np.zeros((180, 320), bool)
    u, v = np.rint(cam.project(pts)[0]).astype(int).T
    matte[np.clip(v + 7, 0, 179), np.clip(u - 12, 0, 319)] = True   # the image off by (-12, +7) px
    D = distance_to_foreground(matte)
    params = CVHParams(voxel=0.08)
    got = _alignment_gain(cam, D, pts, 0.08, params, max_points=10 ** 6)

    uv, z = cam.project(pts)
    lim = params.tolerance_px + 600 * 0.04 * np.sqrt(3) / z

    def share(dx, dy):
        iu, iv = np.rint(uv[:, 0] + dx).astype(int), np.rint(uv[:, 1] + dy).astype(int)
        ok = (iu >= 0) & (iu < 320) & (iv >= 0) & (iv < 180)
        if ok.sum() < 0.8 * len(pts):
            return 1.0
        return float((D[iv[ok], iu[ok]] > lim[ok]).sum() / ok.sum())

    s0 = share(0, 0)
    steps = np.arange(-48, 49, 6.0)
    grid = [(share(dx, dy), dx, dy) for dx in steps for dy in steps]
    best, bx, by = min(grid, key=lambda g: g[0])   # the first least in scan order
    arg = (bx, by) if best < s0 else (0.0, 0.0)
    best = min(min(best, s0), min(share(arg[0] + i, arg[1] + j) for i in range(-4, 5) for j in range(-4, 5)))
    want = s0 - best if best <= 0.35 * s0 else 0.0
    assert s0 > 0.5 and got > 0.4 and got == pytest.approx(want, abs=1e-12)


def test_blur_drop_m_leaves_a_blurred_camera_out_instead_of_widening_it(blur_frame):
    """blur_drop_m (0.26 by default): a blurred camera whose chord floor in metres is at
    least it is left out of the frame, and recorded as such; by default the same camera
    (0.235 m) is kept, widened. Here widening is the better choice: its mattes still cover the players
    (0.994 of the truth kept widened, 0.939 left out, measured: 8 cameras, and min_views)."""
    from workbench.reconstruct.blur import blurred_cameras
    from workbench.reconstruct.run import truth_volume_kept

    cams, true, sharp, blurred, bodies = blur_frame
    found = blurred_cameras(cams, blurred, CVHParams())
    assert list(found) == [BLUR_CAM] and found[BLUR_CAM]["left_out"] is False
    drop = CVHParams(blur_drop_m=0.2)                    # its floor: 0.235 m measured
    found = blurred_cameras(cams, blurred, drop)
    assert found[BLUR_CAM]["floor_m"] >= drop.blur_drop_m and found[BLUR_CAM]["left_out"] is True
    assert blurred_cameras(cams, blurred, CVHParams(blur_drop_m=0.3))[BLUR_CAM]["left_out"] is False
    st: dict = {}
    hull = conservative_visual_hull(cams, blurred, drop, stats=st)
    assert BLUR_CAM in st["excluded_cameras"] and st["blurred_cameras"][BLUR_CAM]["left_out"]
    st_w: dict = {}
    widened = conservative_visual_hull(cams, blurred, CVHParams(), stats=st_w)
    assert BLUR_CAM not in st_w["excluded_cameras"] and not st_w["blurred_cameras"][BLUR_CAM]["left_out"]
    assert truth_volume_kept(hull, bodies)["kept"] < truth_volume_kept(widened, bodies)["kept"]
