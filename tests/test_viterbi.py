"""The library Markov model (equations 11-13) and its structured Viterbi."""

import numpy as np
import pytest

from workbench.library.build import LibraryParams, build_library, clip_histograms
from workbench.library.clips import load_clip
from workbench.library.mocap import resample
from workbench.matching.keypose import detect_keyposes
from workbench.matching.markov import (
    MarkovModel,
    build_markov_model,
    dense_log_transitions,
    library_kld,
    log_emission,
    markov_model_from_kld,
    near_scissor_states,
    scissor_boost_mask,
)
from workbench.matching.viterbi import (
    backpointer_dtype,
    path_log_prob,
    shape_only_path,
    smooth_path,
    viterbi,
    viterbi_dense,
)


def _logsumexp(x, axis):
    m = np.max(x, axis=axis, keepdims=True)
    return (m + np.log(np.exp(x - m).sum(axis=axis, keepdims=True))).squeeze(axis)


def _random_model(rng, top_k, normalise, per_clip=3) -> MarkovModel:
    sizes = rng.integers(1, 8, size=rng.integers(1, 6))
    start = np.r_[0, np.cumsum(sizes)]
    loops = rng.choice(["wrap", "none"], size=len(sizes))
    S = int(start[-1])
    X = rng.random((S, 4))
    K = ((X[:, None] - X[None]) ** 2).sum(-1) * rng.uniform(0.5, 5.0)
    side = rng.choice([0, 0, 1, 2], size=S)
    rho = rng.dirichlet(np.ones(3))
    return markov_model_from_kld(K, start, loops, side, alpha=rng.uniform(0.01, 1.0), rho=rho, top_k=top_k,
                                 per_clip=per_clip, normalise=normalise)


@pytest.mark.parametrize("seed", range(40))
def test_structured_equals_dense_reference(seed):
    rng = np.random.default_rng(seed)
    model = _random_model(rng, top_k=[0, 1, 3, None, 8][seed % 5], normalise=["kept", "full"][seed % 2],
                          per_clip=[None, 1, 3][seed % 3])
    S = model.n_states
    T = int(rng.integers(1, 40))
    log_E = rng.normal(0, 2, (T, S))
    log_start = None if seed % 3 else np.log(rng.dirichlet(np.ones(S)))
    L = dense_log_transitions(model)
    p2, lp2 = viterbi_dense(L, log_E, log_start)
    for store in ("scores", "backpointers"):
        p1, lp1 = viterbi(model, log_E, log_start, store=store)
        np.testing.assert_array_equal(p1, p2)
        assert abs(lp1 - lp2) <= 1e-9
    assert abs(path_log_prob(model, p1, log_E, log_start) - lp1) <= 1e-9
    assert abs(path_log_prob(L, p1, log_E, log_start) - lp1) <= 1e-9


def test_rows_normalised_and_structure():
    rng = np.random.default_rng(7)
    for _ in range(10):
        kept = _random_model(np.random.default_rng(rng.integers(1 << 30)), top_k=3, normalise="kept")
        L = dense_log_transitions(kept)
        np.testing.assert_allclose(np.exp(_logsumexp(L, 1)), 1.0, rtol=1e-12)
        assert np.all(kept.dropped_mass == 0)
    seed = int(rng.integers(1 << 30))
    full = _random_model(np.random.default_rng(seed), top_k=2, normalise="full")
    L = dense_log_transitions(full)
    np.testing.assert_allclose(np.exp(_logsumexp(L, 1)) + full.dropped_mass, 1.0, rtol=1e-12)
    # with every cross entry kept, the two normalisations are the same model
    a = _random_model(np.random.default_rng(seed), top_k=None, normalise="full")
    b = _random_model(np.random.default_rng(seed), top_k=None, normalise="kept")
    np.testing.assert_allclose(dense_log_transitions(a), dense_log_transitions(b))


def test_band_wraps_and_clip_ends():
    K = np.ones((9, 9)) - np.eye(9)
    m = markov_model_from_kld(K, [0, 4, 8, 9], ["wrap", "none", "wrap"], top_k=2)
    L = dense_log_transitions(m)
    fin = np.isfinite(L)
    # cyclic clip 0..3: 3 -> 3, 0, 1
    assert fin[3, [3, 0, 1]].all() and not fin[3, 2]
    # 'none' clip 4..7: 7 only repeats inside its clip; 6 repeats or steps
    assert fin[7, 7] and not fin[7, 4:7].any()
    assert fin[6, [6, 7]].all() and not fin[6, [4, 5]].any()
    assert L[4, 5] > L[4, 4] and L[4, 5] > L[4, 6]  # rho favours the next frame
    # a one-state cyclic clip keeps all of rho on itself
    assert np.isclose(L[8, 8], np.log(1.0 / (1.0 + 0.1 * np.exp(-1.0 / 1.0) * 2)))
    # cross edges only to other clips
    for i in range(9):
        t = m.cross_index[i][m.cross_index[i] >= 0]
        assert np.all(m.state_clip[t] != m.state_clip[i])


def test_per_clip_cap():
    rng = np.random.default_rng(11)
    S, start = 40, [0, 10, 20, 30, 40]
    X = rng.random((S, 3))
    K = ((X[:, None] - X[None]) ** 2).sum(-1)
    loops = ["wrap"] * 4
    capped = markov_model_from_kld(K, start, loops, top_k=6, per_clip=2)
    plain = markov_model_from_kld(K, start, loops, top_k=6, per_clip=None)
    for i in range(S):
        clips = capped.state_clip[capped.cross_index[i]]
        assert np.bincount(clips, minlength=4).max() <= 2 and len(set(clips)) == 3
        # plain top-k: the 6 nearest states of other clips
        other = np.nonzero(capped.state_clip != capped.state_clip[i])[0]
        nearest = other[np.argsort(K[i, other], kind="stable")[:6]]
        assert set(plain.cross_index[i]) == set(nearest)
        assert np.all(np.diff(K[i, plain.cross_index[i]]) >= 0)  # most similar first


def test_backpointer_dtype():
    assert backpointer_dtype(5000) == np.int16
    assert backpointer_dtype(32767) == np.int16
    assert backpointer_dtype(40000) == np.int32


def test_hmmlearn_agrees_on_linear_probabilities():
    hmmc = pytest.importorskip("hmmlearn._hmmc")
    rng = np.random.default_rng(3)
    model = _random_model(rng, top_k=3, normalise="kept")
    S = model.n_states
    log_E = rng.normal(0, 2, (30, S))
    log_start = np.log(rng.dirichlet(np.ones(S)))
    p, lp = viterbi(model, log_E, log_start)
    # hmmlearn takes LINEAR start and transition probabilities and logs them itself
    lp_h, p_h = hmmc.viterbi(np.exp(log_start), np.exp(dense_log_transitions(model)), log_E)
    np.testing.assert_array_equal(p, p_h)
    assert abs(lp - lp_h) < 1e-9


# ---------------------------------------------------------------------------------------
# On the real library


@pytest.fixture(scope="module")
def lib():
    return build_library(LibraryParams(clips=("stand", "walk", "jog", "run"), rate_hz=25.0))


@pytest.fixture(scope="module")
def model(lib):
    return build_markov_model(lib)


def test_library_model(lib, model):
    assert model.n_states == lib.n_states
    assert model.top_k == 20
    K = library_kld(lib.histograms, lib)
    assert np.isclose(model.params["sigma"], np.median(K[np.triu_indices(lib.n_states, 1)]), rtol=1e-3)
    # the walk's scissor states and their clip neighbours
    left = near_scissor_states(model, 1)
    s = lib.clip_states("walk")
    f = np.nonzero(lib.state_side[s] == 1)[0][0] + s.start
    assert left[[f - 1, f, f + 1]].all() and not left[f + 3]


def test_library_clip_itself_is_returned_in_phase(lib, model):
    s = lib.clip_states("run")
    n = s.stop - s.start
    frames = (np.arange(3 * n) + 5) % n  # three cycles starting at phase 5
    H = lib.histograms[s.start + frames]
    K = library_kld(H, lib)
    hits, _ = detect_keyposes(H, lib)
    for h in (None, hits):
        path, _ = viterbi(model, log_emission(K, hits=h, model=model))
        np.testing.assert_array_equal(path, s.start + frames)


def _advance(lib, path):
    """Library frames advanced per track frame, within one clip (wrap-aware), and the clips used."""
    clip = lib.state_clip[path]
    n = np.diff(lib.clip_start)[clip]
    d = (np.diff(lib.state_frame[path]) % n[1:])
    same = clip[1:] == clip[:-1]
    return d[same], {lib.clip_labels[c] for c in clip}


@pytest.mark.parametrize("speed", [0.8, 1.2])
def test_time_warped_walk_is_followed_with_repeats_and_skips(lib, model, speed):
    clip = resample(load_clip("walk"), 25.0, duration=4.0, speed=speed)
    H = clip_histograms(clip)
    K = library_kld(H, lib)
    hits, _ = detect_keyposes(H, lib)
    path, logp = viterbi(model, log_emission(K, hits=hits, model=model))
    d, clips = _advance(lib, path)
    assert clips <= {"walk", "walk~m"}
    assert len(d) >= len(path) - 3  # at most a couple of clip switches
    assert abs(d.mean() - speed) < 0.05, d.mean()
    if speed < 1:
        assert (d == 0).sum() >= 0.15 * len(d) and not (d == 2).any()
    else:
        assert (d == 2).sum() >= 0.15 * len(d) and not (d == 0).any()
    # the paper's post-smoothing: even playback, about `speed` frames a frame
    sm = smooth_path(path, model, sigma=3.0)
    n = np.diff(lib.clip_start)[sm.clip[0]]
    step = np.diff(sm.frame)
    step = np.where(step < -n / 2, step + n, step)[np.diff(sm.clip) == 0]
    assert np.all(step > 0) and abs(np.median(step) - speed) < 0.1
    assert np.all(lib.state_clip[sm.state] == sm.clip)


def test_emission_rows_and_boost(lib, model):
    clip = resample(load_clip("walk"), 25.0, duration=1.5)
    H = clip_histograms(clip)
    K = library_kld(H, lib)
    hits, _ = detect_keyposes(H, lib)
    assert hits
    plain = log_emission(K, model=model)
    boosted = log_emission(K, hits=hits, model=model)
    np.testing.assert_allclose(np.exp(_logsumexp(plain, 1)), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.exp(_logsumexp(boosted, 1)), 1.0, rtol=1e-12)
    mask = scissor_boost_mask(hits, len(H), model)
    h = hits[0]
    assert mask[h.frame - 1:h.frame + 2].any(1).all() and not mask[h.frame + 3].any()
    same = (np.asarray(lib.state_side) == h.side_code)
    assert mask[h.frame][same].all() and not mask[h.frame][(lib.state_side > 0) & ~same].any()
    # within a boosted row, boosted cells gain exactly log 1.2 against the others
    r = h.frame
    diff = boosted[r] - plain[r]
    np.testing.assert_allclose(diff[mask[r]] - diff[~mask[r]].mean(), np.log(1.2), atol=1e-9)
    # shape only = nearest state
    np.testing.assert_array_equal(shape_only_path(K), K.argmin(1))


def test_match_sequence_methods(lib, model):
    from workbench.matching.viterbi import METHODS, match_sequence

    s = lib.clip_states("walk")
    n = s.stop - s.start
    frames = np.arange(2 * n) % n
    H = lib.histograms[s.start + frames]
    for method in METHODS:
        m = match_sequence(H, lib, method=method, model=model)
        assert m.state.shape == (2 * n,) and m.method == method
        assert set(lib.clip_labels[c] for c in m.clip) == {"walk"}
        np.testing.assert_allclose(m.frame, frames, atol=0.5 if method.endswith("smooth") else 0)
        assert (len(m.hits) > 0) == ("+pose" in method)
    with pytest.raises(ValueError):
        match_sequence(H, lib, method="nope", model=model)
