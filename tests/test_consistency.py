"""The camera check by silhouette consistency on a small rig (workbench.reconstruct.consistency).

A 6-camera rig over 4 players 4-9 m apart, as an analyst's own recording may be: 3 wide
cameras and 3 tighter ones. The veto-share check this replaced left a sound camera out
first when two were wrongly framed at once (on an exported 6-camera recording the hull
then kept 0.48 of the bodies); the consistency check finds both: every pair of this rig's
6 cameras panned 1.9 and 1.6, or 1.2 and 2.2 degrees off, 30 cases
(:func:`test_every_pair_of_wrong_cameras_is_found`; the veto-share check, run on the same
cases at 1da6782, found 24 of them).
"""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from voxel_shapes import capsule, capsule_voxels

from workbench.capture.camera import Camera
from workbench.reconstruct.consistency import SilhouetteCoverage, camera_harm
from workbench.reconstruct.cvh import (
    CVHParams,
    _camera_vetoes,
    camera_agreement,
    consensus_probe,
    conservative_visual_hull,
    distance_to_foreground,
)
from workbench.reconstruct.hull import Hull
from workbench.synth.render import render_matte

PLAYERS = [np.array(p, float) for p in ([-6.0, 2.0, 0.0], [-1.0, -3.0, 0.0], [3.0, 4.0, 0.0], [7.0, -1.0, 0.0])]
PARAMS = CVHParams(voxel=0.04, region=((-10.0, 10.0), (-8.0, 8.0), (0.0, 2.56)))
BAD = {1: ("pan", 1.9), 4: ("pan", 1.6)}   # a wide camera and the tight one facing it, panned


def _capsule(centre):
    return capsule(centre, radius=0.25)


def _capsule_voxels(centre, voxel):
    return capsule_voxels(centre, voxel, radius=0.25)


def _kept(hull, voxels):
    key = lambda i: (i[:, 0].astype(np.int64) * 100003 + i[:, 1]) * 100019 + i[:, 2]  # noqa: E731
    return float(np.isin(key(np.concatenate(voxels)), key(hull.indices)).mean())


def _rig():
    cams = []
    for k in range(6):
        a = 2 * np.pi * k / 6 + 0.2
        wide = k % 2 == 1
        pos = np.array([30 * np.cos(a), 22 * np.sin(a), 12.0 if wide else 7.0])
        target = np.array([0.0, 0.0, 1.0]) if wide else np.array([0.5 * np.cos(a), 0.5 * np.sin(a), 1.0])
        cams.append(Camera.look_at(pos, target, focal_px=700 if wide else 1100, size=(960, 540), name=f"cam{k}"))
    return cams


def _framed_off(cam, how, degrees):
    """The camera turned by ``degrees`` the calibration did not follow (about its axis: a roll)."""
    axis = {"roll": [0.1, 0.05, 1.0], "pan": [0.1, 1.0, 0.2]}[how]
    axis = np.asarray(axis) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(np.deg2rad(degrees) * axis).as_matrix() @ cam.R
    return dataclasses.replace(cam, R=R, t=-R @ cam.centre)


@pytest.fixture(scope="module")
def rig():
    cams = _rig()
    mattes = [render_matte(c, [_capsule(p) for p in PLAYERS]) for c in cams]
    for m in mattes:
        assert m.sum() > 1000          # every camera sees the four players (1592-7097 px)
    calibrated = [_framed_off(c, *BAD[i]) if i in BAD else c for i, c in enumerate(cams)]
    return cams, calibrated, mattes


def test_two_wrongly_framed_cameras_of_six_are_both_found(rig):
    cams, calibrated, mattes = rig
    D = [distance_to_foreground(m) for m in mattes]
    found, scores, _ = camera_agreement(calibrated, D, PARAMS)
    assert sorted(found) == sorted(BAD)
    assert all(scores[c] > 1 for c in BAD)                                # judged on the hull of the rest
    assert all(scores[c] < 0.5 for c in range(6) if c not in BAD), scores
    # left out, the hull keeps the players; with them in, it cuts them apart
    truth = [_capsule_voxels(p, PARAMS.voxel) for p in PLAYERS]
    st: dict = {}
    hull = conservative_visual_hull(calibrated, mattes, PARAMS, stats=st)
    assert sorted(st["excluded_cameras"]) == sorted(BAD)
    assert _kept(hull, truth) >= 0.99
    plain = conservative_visual_hull(calibrated, mattes, dataclasses.replace(PARAMS, exclude_cameras=False))
    assert _kept(plain, truth) < 0.8


def test_sound_cameras_are_all_kept(rig):
    cams, _, mattes = rig
    D = [distance_to_foreground(m) for m in mattes]
    found, scores, _ = camera_agreement(cams, D, PARAMS)
    assert found == []
    assert np.nanmax(scores) < 0.5, scores


@pytest.mark.slow
def test_every_pair_of_wrong_cameras_is_found(rig):
    import itertools

    cams, _, mattes = rig
    D = [distance_to_foreground(m) for m in mattes]
    for a, b in itertools.combinations(range(6), 2):
        for da, db in ((1.9, 1.6), (1.2, 2.2)):
            bad = [_framed_off(c, "pan", da if i == a else db) if i in (a, b) else c for i, c in enumerate(cams)]
            assert sorted(camera_agreement(bad, D, PARAMS)[0]) == [a, b], (a, b, da, db)


def test_one_camera_wrong_is_found_alone(rig):
    cams, calibrated, mattes = rig
    D = [distance_to_foreground(m) for m in mattes]
    for bad in BAD:
        one = [calibrated[i] if i == bad else c for i, c in enumerate(cams)]
        assert camera_agreement(one, D, PARAMS)[0] == [bad]


def _probe_cover(cams, mattes):
    D = [distance_to_foreground(m) for m in mattes]
    probe = consensus_probe(cams, D, PARAMS)
    X = Hull(probe.voxel, probe.indices).points()
    _, seen, veto = _camera_vetoes(cams, D, X, probe.voxel, PARAMS.tolerance_px)
    return probe, SilhouetteCoverage(cams, D, X, probe.voxel, seen), veto


def test_the_hull_of_sound_cameras_covers_their_silhouettes(rig):
    cams, _, mattes = rig
    probe, cover, _ = _probe_cover(cams, mattes)
    hull = probe.veto.sum(axis=0) == 0
    for c in range(6):
        assert cover.total[c] > 0.95 * mattes[c].sum()     # every player pixel is near the probe
        assert cover.coverage(c, cover.draw(c, hull)) > 0.99


def test_gained_is_the_drawn_union_less_the_hull(rig):
    """``gained`` (a k-d tree of the added voxels' images) counts the pixels a drawing of the
    union adds to the hull's (a dilation by the same disc), within a pixel's rounding."""
    cams, calibrated, mattes = rig
    probe, cover, veto = _probe_cover(calibrated, mattes)
    n_veto = probe.veto.sum(axis=0)
    hull = n_veto == 0
    for x in BAD:
        add = (n_veto == 1) & probe.veto[x]
        assert add.any()
        for c in (c for c in range(6) if c != x):
            drawn = cover.draw(c, hull)
            union = cover.coverage(c, drawn | cover.draw(c, add)) - cover.coverage(c, drawn)
            assert cover.gained(c, drawn, add) == pytest.approx(union, abs=0.01)
    harm, _ = camera_harm(cover, probe.veto, probe.seen, list(range(6)), veto, PARAMS.min_views)
    assert max(BAD, key=lambda c: harm[c]) == int(np.nanargmax(harm))   # the worse of the two first


def test_a_roll_that_cuts_little_is_not_a_fault(rig):
    """A wide camera rolled 1.9 degrees about its axis moves its players' images a few
    pixels (they stand near its centre): the hull with it keeps 0.98 of them (measured
    0.981), its vetoes uncover nothing the others need, and it stays in."""
    cams, _, mattes = rig
    rolled = [_framed_off(c, "roll", 1.9) if i == 1 else c for i, c in enumerate(cams)]
    D = [distance_to_foreground(m) for m in mattes]
    found, scores, _ = camera_agreement(rolled, D, PARAMS)
    assert found == [] and np.nanmax(scores) < 0.5
    plain = conservative_visual_hull(rolled, mattes, dataclasses.replace(PARAMS, exclude_cameras=False))
    assert _kept(plain, [_capsule_voxels(p, PARAMS.voxel) for p in PLAYERS]) > 0.97
