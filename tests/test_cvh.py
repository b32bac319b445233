"""The conservative visual hull: spheres seen by exact and perturbed cameras."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.capture.camera import Camera
from workbench.errors import DataError
from workbench.library.body import Shape, Skeleton
from workbench.reconstruct.cvh import (
    CVHParams, classic_visual_hull, conservative_visual_hull, distance_to_foreground, inconsistent_cameras)
from workbench.synth.noise import _perturbed, reprojection_rms
from workbench.synth.render import PosedBody, render_matte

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


def _kept(hull, truth):
    key = lambda i: (i[:, 0].astype(np.int64) * 100003 + i[:, 1]) * 100019 + i[:, 2]  # noqa: E731
    return float(np.isin(key(truth), key(hull.indices)).mean())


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
