"""The truth-volume scoring of a hull (``reconstruct.run.truth_volume_kept``)."""

import numpy as np

from workbench.reconstruct.hull import Hull
from workbench.reconstruct.run import truth_volume_kept


def test_truth_volume_kept_counts_the_bodies_voxels_in_the_hull():
    rng = np.random.default_rng(0)
    hull = np.unique(rng.integers(-40, 40, (20000, 3)), axis=0)
    # three bodies: one wholly inside, one half inside, one outside; two overlap
    inside = hull[:300]
    outside = rng.integers(100, 140, (200, 3))
    half = np.concatenate([hull[300:400], rng.integers(200, 240, (100, 3))])
    bodies = [inside, half, outside, hull[:50]]
    out = truth_volume_kept(Hull(0.02, hull), bodies)
    keys = lambda a: {tuple(r) for r in a}  # noqa: E731
    hk = keys(hull)
    per = [np.mean([tuple(r) in hk for r in b]) for b in bodies]
    assert np.allclose(out["kept_per_body"], per) and out["kept_min"] == min(per)
    truth = keys(np.concatenate(bodies))
    n_in = len(truth & hk)
    assert out["kept"] == n_in / len(truth)
    assert out["excess"] == (len(hk) - n_in) / len(truth)
    assert np.isclose(out["truth_m3"], len(truth) * 0.02 ** 3)
    empty = truth_volume_kept(Hull(0.02, np.zeros((0, 3), np.int32)), bodies)
    assert empty["kept"] == 0.0 and empty["kept_per_body"] == [0.0] * 4
