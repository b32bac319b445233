"""Shape histograms, the seven measures, similarity matrices and the library build."""

import dataclasses
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.library.build import LibraryParams, ShapeLibrary, build_library, cache_dir, clip_histograms
from workbench.library.clips import load_clip
from workbench.library.mocap import mirror, resample
from workbench.shape import distances as D
from workbench.shape.evaluate import dominant_period, self_similarity
from workbench.shape.histogram import BINS, heading_from_path, mesh_occupancy, mirror_histogram, shape_histogram


@pytest.fixture(scope="module")
def walk25():
    return resample(load_clip("walk"), 25.0)


@pytest.fixture(scope="module")
def walk_hists(walk25):
    return clip_histograms(walk25)


def test_histogram_shape_and_sum(walk_hists):
    assert walk_hists.shape == (32, 360) and walk_hists.dtype == np.float32
    assert np.allclose(walk_hists.sum(1), 1.0, atol=1e-6)
    assert shape_histogram(np.zeros((0, 3)), [1, 0, 0]).sum() == 0.0


def test_histogram_bins_follow_the_canonical_frame():
    # one point straight ahead (+forward), one above: azimuth 0 sits in bin 6, theta 0 in bin 0
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    h = shape_histogram(pts + [5.0, 2.0, 0.0], forward=[1.0, 0.0, 0.0])
    assert h.shape == BINS
    assert h[4, 3, 6] == pytest.approx(0.25)    # ahead: r = 1, theta = 90 deg, phi = 0
    assert h[4, 3, 0] == pytest.approx(0.25)    # behind: phi = -pi


def test_rotation_about_vertical_gives_the_same_histogram(walk25, walk_hists):
    adjacent = np.median([D.kld(walk_hists[i], walk_hists[i + 1]) for i in range(len(walk_hists) - 1)])
    for yaw in (17.0, 133.0):
        Rz = Rotation.from_euler("z", yaw, degrees=True)
        rot = walk25.rotations.copy()
        rot[:, 0] = (Rz * Rotation.from_quat(rot[:, 0])).as_quat()
        turned = dataclasses.replace(walk25, root_position=Rz.apply(walk25.root_position), rotations=rot,
                                     cycle_displacement=Rz.apply(walk25.cycle_displacement), _frames=None)
        H = clip_histograms(turned)
        d = np.array([D.kld(a, b) for a, b in zip(H, walk_hists)])
        # only voxel-lattice noise remains: well below the change between adjacent frames
        assert np.median(d) < 0.35 * adjacent and d.max() < 0.1


def test_mirror_of_histogram_is_histogram_of_mirror():
    kick = resample(load_clip("kick"), 25.0)
    H, Hm = clip_histograms(kick), clip_histograms(mirror(kick))
    d = np.array([D.kld(mirror_histogram(a), b) for a, b in zip(H, Hm)])
    far = np.array([D.kld(a, b) for a, b in zip(H, Hm)])
    assert d.max() < 0.05 and np.median(far) > 1.0
    h = H[3].reshape(BINS)
    assert np.array_equal(mirror_histogram(mirror_histogram(h)), h)
    assert np.array_equal(mirror_histogram(H[:2]), mirror_histogram(H[:2].reshape(2, *BINS)).reshape(2, -1))


def test_histogram_from_mesh_matches_voxels(walk25):
    from workbench.library.body import body_mesh, voxelize_body

    fr = walk25.link_frames()
    m = body_mesh(walk25.skeleton, fr, 4, resolution=0.01)
    a = shape_histogram(mesh_occupancy(m, 0.02).points(), [1, 0, 0])
    b = shape_histogram(voxelize_body(walk25.skeleton, fr, 0.02, 4).points(), [1, 0, 0])
    assert D.kld(a, b) < 0.05


def test_heading_holds_when_still():
    c = np.zeros((20, 3))
    c[:10, 0] = np.arange(10) * 0.1       # 2.5 m/s along +X at 25 Hz
    c[10:, 0] = 0.9                        # then stands still
    f = heading_from_path(c, 25.0)
    assert np.allclose(f[:8], [1, 0, 0]) and np.allclose(f[15:], [1, 0, 0])
    c2 = c[:, [1, 0, 2]]                   # the same along +Y
    assert np.allclose(heading_from_path(c2, 25.0)[-1], [0, 1, 0])
    assert np.allclose(heading_from_path(np.zeros((5, 3)), 25.0), [1, 0, 0])


# --- the seven measures ------------------------------------------------------------------


@pytest.fixture(scope="module")
def hists():
    rng = np.random.default_rng(0)
    return rng.dirichlet(np.full(360, 0.2), size=12)


_M_INV = {}


def _pair(name, a, b, lib):
    if name == "mahalanobis":
        key = id(lib)
        if key not in _M_INV:  # one pseudo-inverse per library, not per pair
            _M_INV[key] = D.mahalanobis_form_matrix(lib)
        return D.mahalanobis(a, b, _M_INV[key])
    return getattr(D, name)(a, b)


@pytest.mark.parametrize("name", D.MEASURES)
def test_measure_zero_on_identical_and_symmetric(name, hists):
    a, b = hists[0], hists[1]
    assert _pair(name, a, a, hists) == pytest.approx(0.0, abs=1e-6)
    assert _pair(name, a, b, hists) == pytest.approx(_pair(name, b, a, hists), rel=1e-9)
    assert _pair(name, a, b, hists) > 0
    M = D.distance_matrix(name, hists[:5], hists, library=hists)
    assert M.shape == (5, 12) and M.dtype == np.float32
    assert np.allclose(np.diag(M[:, :5]), 0.0, atol=1e-3)
    assert np.allclose(M[:, :5], D.distance_matrix(name, hists[:5], hists[:5], library=hists).T, rtol=1e-4, atol=1e-4)
    want = [_pair(name, hists[i], hists[j], hists) for i in range(5) for j in range(12)]
    assert np.allclose(M.ravel(), want, rtol=1e-4, atol=1e-4)


def test_kld_matrix_equals_naive_sum(hists):
    rng = np.random.default_rng(1)
    A = rng.dirichlet(np.full(360, 0.3), size=40)
    B = rng.dirichlet(np.full(360, 0.3), size=300)
    fast = D.kld_matrix(A, B)
    ref = D.kld_matrix_naive(A, B)
    assert np.max(np.abs(fast - ref) / ref) < 1e-5
    assert np.allclose(D.kld_matrix(A, B, dtype=np.float64), ref, rtol=1e-12)
    idx = D.KLDIndex.build(B)
    assert np.array_equal(idx.query(A), fast) and len(idx) == 300


def test_quadratic_form_matrix():
    Q = D.quadratic_form_matrix()
    assert Q.shape == (360, 360) and np.allclose(np.diag(Q), 1.0) and Q.min() == pytest.approx(0.0)


def test_unknown_measure():
    with pytest.raises(KeyError, match="unknown measure"):
        D.distance_matrix("cosine", np.ones((1, 3)), np.ones((1, 3)))


# --- similarity matrices and the library -----------------------------------------------


def test_walk_self_similarity_period_is_38_frames_at_30hz():
    walk = load_clip("walk")
    seq = resample(walk, 30.0, duration=3 * walk.period)
    S = self_similarity(clip_histograms(seq))
    assert dominant_period(S) == 38
    run = load_clip("run")
    S = self_similarity(clip_histograms(resample(run, 30.0, duration=3 * run.period)))
    assert dominant_period(S) == 24


def test_library_build_states_means_and_cache():
    params = LibraryParams(clips=("walk", "run", "kick"), rate_hz=25.0)
    t0 = time.perf_counter()
    lib = build_library(params)
    t_build = time.perf_counter() - t0
    assert lib.clip_labels == ["walk", "walk~m", "run", "run~m", "kick", "kick~m"]
    assert lib.n_states == 2 * (32 + 20 + 39)
    assert lib.clip_loop == ["wrap", "wrap", "wrap", "wrap", "none", "none"]
    assert np.allclose(lib.histograms.sum(1), 1.0, atol=1e-5)
    sides = lib.state_side[lib.clip_states("walk")]
    assert np.flatnonzero(sides).tolist() == [15, 31] and sides[15] == 1 and sides[31] == 2
    for v in (lib.mean, lib.left, lib.right):
        assert v.shape == (360,) and v.sum() == pytest.approx(1.0, abs=1e-5)
    assert D.kld(lib.left, lib.right) > 0.5
    assert lib.state_label(int(lib.clip_start[1])) == "walk~m:0"
    files = list((cache_dir() / "library").glob(f"{params.key()}.npz"))
    assert len(files) == 1
    t0 = time.perf_counter()
    again = build_library(params)
    assert time.perf_counter() - t0 < t_build / 5
    assert np.array_equal(again.histograms, lib.histograms) and again.clip_labels == lib.clip_labels
    other = LibraryParams(clips=("walk", "run", "kick"), rate_hz=30.0)
    assert other.key() != params.key()


def test_damaged_library_cache_is_rebuilt():
    params = LibraryParams(clips=("walk",), rate_hz=25.0, mirrored=False)
    lib = build_library(params)
    path = cache_dir() / "library" / f"{params.key()}.npz"
    path.write_bytes(b"not a zip")
    with pytest.raises(Exception, match="not a readable shape library"):
        ShapeLibrary.load(path)
    again = build_library(params)
    assert np.array_equal(again.histograms, lib.histograms)
