"""Section 4.3: the noise model, ROC curves and AUC, Figures 3 and 4 (small L and S)."""

import json

import numpy as np
import pytest
from scipy import ndimage

from workbench.library.body import body_mesh
from workbench.library.build import LibraryParams, build_library
from workbench.shape import measures as M
from workbench.shape.distances import MEASURES
from workbench.shape.evaluate import classify, roc_auc, roc_curve
from workbench.shape.histogram import mesh_occupancy

SMALL = LibraryParams(clips=("walk", "run"), rate_hz=25.0)   # 104 states


def _average_ranks(v):
    """1-based ranks of v ascending, ties given their mean rank."""
    from scipy.stats import rankdata

    return rankdata(v, method="average")


@pytest.fixture(scope="module")
def small_library():
    return build_library(SMALL)


@pytest.fixture(scope="module")
def noisy_report(small_library):
    return M.measure_evaluation(M.MeasureParams(library=SMALL, sequence=("run",)), seed=0, library=small_library)


@pytest.fixture(scope="module")
def clean_report(small_library):
    p = M.MeasureParams(library=SMALL, sequence=("run",), offset_m=0.0, shot_fraction=0.0)
    return M.measure_evaluation(p, seed=0, library=small_library)


@pytest.fixture(scope="module")
def run_clip():
    return M._library_clip("run", 25.0)


@pytest.fixture(scope="module")
def run_mesh(run_clip):
    return body_mesh(run_clip.skeleton, run_clip.link_frames(), 5, 0.015)


# ---------------------------------------------------------------------------------------
# ROC machinery


def test_roc_curve_of_known_cases():
    truth = np.array([[True, False, False], [False, True, False]])
    perfect = np.where(truth, 0.1, 0.9)
    fpr, tpr, kappa = roc_curve(perfect, truth)
    assert roc_auc(fpr, tpr) == pytest.approx(1.0)
    assert (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0, 0, 1, 1)
    assert kappa[0] == -np.inf and kappa[1] == pytest.approx(0.1) and kappa[-1] == pytest.approx(0.9)
    assert roc_auc(*roc_curve(1.0 - perfect, truth)[:2]) == pytest.approx(0.0)
    # all tied: one step from (0, 0) to (1, 1), the chance line
    assert roc_auc(*roc_curve(np.ones((2, 3)), truth)[:2]) == pytest.approx(0.5)
    # kappa at each distinct value is C(psi, kappa) scored against G
    psi = np.array([[0.2, 0.5, 0.1], [0.4, 0.3, 0.6]])
    fpr, tpr, kappa = roc_curve(psi, truth)
    for f, t, k in zip(fpr[1:], tpr[1:], kappa[1:]):
        F = classify(psi, k)
        assert t == pytest.approx((F & truth).sum() / truth.sum())
        assert f == pytest.approx((F & ~truth).sum() / (~truth).sum())


def test_roc_curves_monotone_from_origin_to_one(noisy_report):
    rep = noisy_report
    assert set(rep.roc) == set(MEASURES) == set(rep.auc)
    for X in MEASURES:
        fpr, tpr, kappa = rep.roc[X]
        assert (fpr[0], tpr[0]) == (0.0, 0.0) and (fpr[-1], tpr[-1]) == (1.0, 1.0)
        assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
        assert np.all(np.diff(kappa) > 0)
        assert kappa[1] == pytest.approx(rep.psi_nl[X].min()) and kappa[-1] == pytest.approx(rep.psi_nl[X].max())
        # the area is the Mann-Whitney statistic: P(a true pair is nearer than a false one), ties half
        v, g = rep.psi_nl[X].astype(np.float64).ravel(), rep.truth.ravel()
        ranks = _average_ranks(v)
        n1, n0 = int(g.sum()), int((~g).sum())
        u = (n1 * n0 + n1 * (n1 + 1) / 2 - ranks[g].sum()) / (n1 * n0)
        assert rep.auc[X] == pytest.approx(u, abs=1e-9)


def test_report_shapes_and_ground_truth(noisy_report, small_library):
    rep = noisy_report
    n, m = 20, small_library.n_states
    assert rep.clean.shape == rep.noisy.shape == (n, 360)
    assert np.allclose(rep.noisy.sum(1), 1.0, atol=1e-5)
    assert np.array_equal(rep.clean, small_library.histograms[rep.sequence_states])
    assert rep.sequence_labels[0] == "run:0" and rep.clip_bounds == [("run", 0, n)]
    assert rep.psi_ss.shape == (n, n) and rep.psi_sl.shape == rep.truth.shape == (n, m)
    assert all(rep.psi_sn[X].shape == (n, n) and rep.psi_nl[X].shape == (n, m) for X in MEASURES)
    assert rep.tau == pytest.approx(0.2 * np.std(rep.psi_sl.astype(np.float64)), rel=1e-6)
    assert rep.truth[np.arange(n), rep.sequence_states].all()        # S is part of L
    assert rep.truth.sum() < 0.2 * rep.truth.size


def test_noiseless_twin_scores_higher_than_noisy(clean_report, noisy_report):
    c, z = clean_report.auc, noisy_report.auc
    assert c["kld"] > 0.99 and z["kld"] < c["kld"] - 0.05
    # Mahalanobis is near chance even without noise (see the module report), so skip it
    for X in MEASURES:
        if X != "mahalanobis":
            assert c[X] > z[X], X
    assert np.mean(list(c.values())) > np.mean(list(z.values()))


# ---------------------------------------------------------------------------------------
# The noise model


def test_offset_occupancy_is_the_expanded_solid(run_mesh):
    import open3d as o3d

    base = mesh_occupancy(run_mesh, 0.02)
    same = M.offset_occupancy(run_mesh, 0.02, offset_m=0.0)
    assert abs(same.count() - base.count()) <= 0.02 * base.count()
    grown = M.offset_occupancy(run_mesh, 0.02, offset_m=0.10)
    assert np.array_equal(ndimage.binary_fill_holes(grown.occupied), grown.occupied)  # solid, no cavities
    assert ndimage.label(grown.occupied)[1] == 1
    assert 4.0 < grown.count() / base.count() < 15.0
    # every occupied voxel lies within the offset (plus a voxel) of the body surface, and
    # the original body is kept
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(run_mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(run_mesh.faces, np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(grown.points().astype(np.float32))).numpy()
    assert d.max() <= 0.10 + 0.02
    kept = {tuple(p) for p in np.floor(base.points() / 0.02).astype(int)}
    have = {tuple(p) for p in np.floor(grown.points() / 0.02).astype(int)}
    assert len(kept - have) == 0
    # ray parity alone loses the volume where the displaced surface folds over itself
    parity = mesh_occupancy(M.offset_mesh(run_mesh, 0.10), 0.02)
    assert parity.count() < 0.95 * grown.count()


def test_shot_noise_density():
    occ = np.zeros((60, 60, 60), dtype=bool)
    occ[:30] = True
    out = M.shot_noise(occ, 0.4, np.random.default_rng(1))
    assert (~out[:30]).mean() == pytest.approx(0.2, abs=0.01)     # holes in the body
    assert out[30:].mean() == pytest.approx(0.2, abs=0.01)        # stray voxels
    assert np.array_equal(M.shot_noise(occ, 0.0, np.random.default_rng(1)), occ)
    with pytest.raises(ValueError):
        M.shot_noise(occ, 1.5, np.random.default_rng(1))


def test_noise_is_deterministic_with_the_seed(run_mesh, run_clip):
    a = M.noisy_occupancy(run_mesh, 0.02, rng=7)
    b = M.noisy_occupancy(run_mesh, 0.02, rng=np.random.default_rng(7))
    c = M.noisy_occupancy(run_mesh, 0.02, rng=8)
    assert np.array_equal(a.occupied, b.occupied) and np.array_equal(a.origin, b.origin)
    assert not np.array_equal(a.occupied, c.occupied)
    def volumes(seed):
        seeds = np.random.SeedSequence(seed).spawn(run_clip.n_frames)
        return M.sequence_volumes(run_clip, 0.02, 0.10, 0.4, seeds, frames=[3, 4])

    p, q, r = volumes(0), volumes(0), volumes(1)
    assert all(np.array_equal(x, y) for x, y in zip(p, q))
    assert not np.array_equal(p[0], r[0])


# ---------------------------------------------------------------------------------------
# Figures, table and the CLI entry point


def _png_size(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path).shape


def test_table_run_measures_and_figures(noisy_report, tmp_path, monkeypatch):
    table = M.auc_table(noisy_report)
    assert all(X in table for X in MEASURES) and table.count("best") == 1
    monkeypatch.setattr(M, "measure_evaluation", lambda *a, **k: noisy_report)
    out = M.run_measures(tmp_path / "figs")
    assert list(out["auc"]) == list(MEASURES)
    assert out["best"] == max(out["auc"], key=out["auc"].get)
    json.dumps(out)
    assert M.auc_table(out) == M.auc_table({"auc": out["auc"]})
    assert "figure3" not in M.run_measures(None)
    h3, w3 = _png_size(out["figure3"])[:2]
    h4, w4 = _png_size(out["figure4"])[:2]
    assert out["figure3"].endswith("figure3_psi.png") and out["figure4"].endswith("figure4_roc.png")
    assert w3 > 1.5 * h3 and w3 >= 1200        # 2 x 4 panels
    assert abs(h4 - w4) < 0.2 * w4
