"""The scissor key-pose detector (equation 10) on clean tracks made from library clips."""

import numpy as np
import pytest

from workbench.library.build import LibraryParams, build_library, clip_histograms
from workbench.library.clips import load_clip
from workbench.library.mocap import library_scissors, resample, scissor_poses
from workbench.matching.keypose import (
    Hit,
    detect_keyposes,
    keypose_distances,
    keypose_score,
    scissor_hits,
    side_distances,
    smooth,
)


@pytest.fixture(scope="module")
def lib():
    return build_library(LibraryParams(clips=("stand", "walk", "jog", "run"), rate_hz=25.0))


def _track(name, speed, seconds):
    clip = resample(load_clip(name), 25.0, duration=seconds, speed=speed)
    return clip, clip_histograms(clip)


def _match(hits, truth, n_frames, edge=3):
    """Each truth scissor (away from the track's ends) has one hit within a frame, same side."""
    inner = [s for s in truth if edge <= s.frame < n_frames - edge]
    assert inner
    for s in inner:
        near = [h for h in hits if abs(h.frame - s.frame) <= 1]
        assert len(near) == 1, (s, [(h.frame, h.side) for h in hits])
        assert near[0].side == s.side, (s, near[0])
    # and no hit far from any truth scissor
    for h in hits:
        assert min(abs(h.frame - s.frame) for s in truth) <= 1 or not (edge <= h.frame < n_frames - edge), h


def test_walk_scissors_found_within_one_frame(lib):
    clip, H = _track("walk", 1.0, 5.0)  # ~4 cycles at 25 Hz
    truth = scissor_poses(clip)
    # the track's scissors are the library clip's labels, repeated every cycle
    cyc = resample(load_clip("walk"), 25.0)
    lab = library_scissors(cyc)
    assert [s.side for s in lab] == [s.side for s in truth[:2]]
    assert all(abs(a.frame - b.frame) <= 1 for a, b in zip(lab, truth[:2]))
    hits, lam = detect_keyposes(H, lib)
    assert lam.shape == (len(H),)
    _match(hits, truth, len(H))
    assert len(hits) >= 7


@pytest.mark.parametrize("name,speed", [("walk", 0.8), ("walk", 1.2), ("jog", 1.0), ("run", 1.2)])
def test_gaits_and_speeds(lib, name, speed):
    clip, H = _track(name, speed, 3.0)
    hits, _ = detect_keyposes(H, lib)
    _match(hits, scissor_poses(clip), len(H))


def test_score_is_equation_10(lib):
    clip, H = _track("walk", 1.0, 1.0)
    K = keypose_distances(H, lib)
    assert K.shape == (len(H), 3)
    lam = keypose_score(H, lib)
    np.testing.assert_allclose(lam, 2 * K[:, 0] - K[:, 1] - K[:, 2])
    kl, kr = side_distances(H, lib)
    np.testing.assert_array_equal(kl, K[:, 1])
    # the side rule: left where K(D, l) < K(D, r), at the hit frame
    hits = scissor_hits(smooth(lam), kl, kr, side_sigma=0)
    for h in hits:
        assert h.side == ("left" if kl[h.frame] < kr[h.frame] else "right")
        assert isinstance(h, Hit) and h.side_code in (1, 2)


def test_standing_gives_no_hits(lib):
    clip, H = _track("stand", 1.0, 2.0)
    hits, lam = detect_keyposes(H, lib)
    assert hits == []


def test_library_without_scissors_gives_nan_and_no_hits(lib):
    no_scissors = (lib.mean, np.full_like(lib.mean, np.nan), np.full_like(lib.mean, np.nan))
    H = lib.histograms[:20]
    assert np.isnan(keypose_score(H, no_scissors)).all()
    hits, _ = detect_keyposes(H, no_scissors)
    assert hits == []


def test_parameters_change_the_result(lib):
    clip, H = _track("walk", 1.0, 2.0)
    lam = smooth(keypose_score(H, lib), 2.0)
    kl, kr = side_distances(H, lib)
    assert len(scissor_hits(lam, kl, kr, prominence=100.0)) == 0
    few = scissor_hits(lam, kl, kr, min_separation=40)
    assert 0 < len(few) < len(scissor_hits(lam, kl, kr))
