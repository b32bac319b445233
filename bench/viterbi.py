"""Benchmark of the structured Viterbi (``workbench.matching.viterbi``) against dense peers.

What is measured, all in one process on the same log-probabilities:

* **ours**: :func:`workbench.matching.viterbi.viterbi` on the banded + top-k
  :class:`~workbench.matching.markov.MarkovModel` (O(S (3 + k)) per frame, vectorised
  numpy), over all T frames.
* **hmmlearn**: ``hmmlearn._hmmc.viterbi(startprob, transmat, log_frameprob)`` (C++, dense
  O(S^2) per frame) on the dense equivalent of the same model. It takes LINEAR start and
  transition probabilities and logs them itself (RECIPES.md), so it is given
  ``exp(log_start)`` and ``exp(dense_log_transitions(model))``; the conversion is not timed.
* **numpy dense**: :func:`workbench.matching.viterbi.viterbi_dense`, the plain numpy
  reference (column-blocked max-plus), on the dense log_T.

The dense peers cost O(S^2) per frame (hmmlearn about 17 s for S = 3000, T = 300 here), so
by default they run on the first ``--hmmlearn-frames`` / ``--dense-frames`` frames (30) and
their time is scaled linearly to T: every frame of a Viterbi costs the same, so the scaling
is exact up to the start-up and the back-tracking; ``--hmmlearn-frames 300`` runs it in full.

The states: every bundled clip (DeepMimic and derived) and its mirror, resampled at 25 Hz
and at 50 Hz (real library histograms, distinct states, so no ties from tiling), taken in
that order up to ``--states`` (5000; the clip cut there becomes a 'none' clip). The
libraries come from ``build_library`` and its cache (the first run voxelises about 5800
frames: a minute or two). The track: T frames (300) of walk at 0.9x, jog at 1.1x and run
at 1.0x, 25 Hz, with multiplicative log-normal bin noise and a Dirichlet clutter mix
(``--noise``), through the key-pose detector and the boosted emission (tau auto).

Checks, same run: our path against hmmlearn's and numpy's on the prefix they ran (path
equality and log-probability difference), and our log-probability against
``path_log_prob`` of our path. ``--topk-loss`` also builds the model with every cross entry
kept (k = all, dense) and reports how far the top-k path is from the dense model's optimum
(frames that agree, log-prob loss in nats under the dense model); it takes a few minutes.

The box is small and shared (2 vCPUs with neighbours): repeats are interleaved (ours,
hmmlearn, ours, numpy, ...), each speed-up is the median of the per-repeat ratios of a peer
to the run of ours next to it, and times are medians.

    python bench/viterbi.py [--json] [--repeats 3] [--states 5000] [--frames 300] [--top-k 20]
                            [--hmmlearn-frames 30] [--dense-frames 30] [--topk-loss] [--seed 0]

``--json`` prints exactly one JSON object as the last line of stdout.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.library.build import LibraryParams, ShapeLibrary, build_library, clip_histograms  # noqa: E402
from workbench.library.clips import load_clip  # noqa: E402
from workbench.library.mocap import DEEPMIMIC_CLIPS, resample  # noqa: E402
from workbench.matching.keypose import detect_keyposes  # noqa: E402
from workbench.matching.markov import (  # noqa: E402
    build_markov_model,
    dense_log_transitions,
    library_kld,
    log_emission,
    uniform_log_start,
)
from workbench.matching.viterbi import path_log_prob, viterbi, viterbi_dense  # noqa: E402

ALL_CLIPS = DEEPMIMIC_CLIPS + ("stand", "jog")


def big_library(n_states: int, rates=(25.0, 50.0), progress=None) -> ShapeLibrary:
    """Libraries of every bundled clip (+ mirrors) at each rate, concatenated, cut at n_states."""
    H, labels, loops, sclip, sframe, sside = [], [], [], [], [], []
    total = 0
    for rate in rates:
        lib = build_library(LibraryParams(clips=ALL_CLIPS, rate_hz=rate), progress=progress)
        for c, lab in enumerate(lib.clip_labels):
            if total >= n_states:
                break
            a, b = int(lib.clip_start[c]), int(lib.clip_start[c + 1])
            b = min(b, a + n_states - total)
            cut = b < int(lib.clip_start[c + 1])
            H.append(lib.histograms[a:b])
            labels.append(f"{lab}@{rate:g}Hz")
            loops.append("none" if cut else lib.clip_loop[c])
            sclip.append(np.full(b - a, len(labels) - 1))
            sframe.append(lib.state_frame[a:b])
            sside.append(lib.state_side[a:b])
            total += b - a
    if total < n_states:
        raise SystemExit(f"only {total} library states available; ask for fewer --states")
    counts = [len(h) for h in H]
    return ShapeLibrary(params=LibraryParams(clips=ALL_CLIPS, rate_hz=rates[0]),
                        histograms=np.concatenate(H).astype(np.float32), clip_labels=labels,
                        clip_start=np.r_[0, np.cumsum(counts)].astype(np.int64), clip_loop=loops,
                        state_clip=np.concatenate(sclip).astype(np.int64),
                        state_frame=np.concatenate(sframe).astype(np.int64),
                        state_side=np.concatenate(sside).astype(np.int8))


def make_track(n_frames: int, noise: float, seed: int) -> np.ndarray:
    """Walk 0.9x, jog 1.1x, run 1.0x at 25 Hz, noisy histograms, shape (n_frames, 360)."""
    parts = []
    per = n_frames / 3 / 25.0
    for name, speed in (("walk", 0.9), ("jog", 1.1), ("run", 1.0)):
        parts.append(clip_histograms(resample(load_clip(name), 25.0, duration=per, speed=speed)))
    H = np.concatenate(parts)[:n_frames].astype(np.float64)
    if noise > 0:
        rng = np.random.default_rng(seed)
        H = H * np.exp(rng.normal(0.0, noise, H.shape)) + 0.3 * noise * rng.dirichlet(np.full(H.shape[1], 0.5), len(H))
        H /= H.sum(1, keepdims=True)
    return H


def timed(f, *a):
    t0 = time.perf_counter()
    out = f(*a)
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--states", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--top-k", type=int, default=20)
    ap.add_argument("--hmmlearn-frames", type=int, default=30, help="frames hmmlearn runs on (scaled to T)")
    ap.add_argument("--dense-frames", type=int, default=30, help="frames numpy dense runs on (scaled to T)")
    ap.add_argument("--noise", type=float, default=0.7, help="log-normal bin noise sigma on the track")
    ap.add_argument("--topk-loss", action="store_true", help="also compare with the k = all (dense) model")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import hmmlearn
    from hmmlearn import _hmmc

    S, T = args.states, args.frames
    Th, Td = min(args.hmmlearn_frames, T), min(args.dense_frames, T)
    say = print

    t_lib, lib = timed(big_library, S)
    t_track, H = timed(make_track, T, args.noise, args.seed)
    t_model, model = timed(lambda: build_markov_model(lib, top_k=args.top_k))
    t_emis, logE = timed(lambda: log_emission(library_kld(H, lib), hits=detect_keyposes(H, lib)[0], model=model))
    log_start = uniform_log_start(S)
    t_dense_build, L = timed(dense_log_transitions, model)
    transmat, startprob = np.exp(L), np.exp(log_start)
    say(f"S = {S} states ({len(lib.clip_labels)} clips), T = {T} frames, top-k = {model.top_k}, "
        f"{model.n_cross_edges} cross edges; library {t_lib:.1f} s, track {t_track:.1f} s, model {t_model:.2f} s, "
        f"emission {t_emis:.2f} s, dense log_T {t_dense_build:.2f} s ({L.nbytes / 1e6:.0f} MB)")
    say(f"hmmlearn {hmmlearn.__version__} on {Th} frames, numpy dense on {Td} frames, both scaled x T / frames; "
        f"numpy {np.__version__}, python {platform.python_version()}")

    # warm-up (untimed): also the correctness checks on the prefixes
    path, logp = viterbi(model, logE, log_start)
    p_h_ours, lp_h_ours = viterbi(model, logE[:Th], log_start)
    lp_h, p_h = _hmmc.viterbi(startprob, transmat, logE[:Th])
    p_d_ours, lp_d_ours = viterbi(model, logE[:Td], log_start)
    p_d, lp_d = viterbi_dense(L, logE[:Td], log_start)
    check = {
        "hmmlearn_path_equal": bool(np.array_equal(p_h, p_h_ours)),
        "hmmlearn_logprob_diff": float(abs(lp_h - lp_h_ours)),
        "numpy_dense_path_equal": bool(np.array_equal(p_d, p_d_ours)),
        "numpy_dense_logprob_diff": float(abs(lp_d - lp_d_ours)),
        "path_log_prob_diff": float(abs(path_log_prob(model, path, logE, log_start) - logp)),
    }
    paths_agree = check["hmmlearn_path_equal"] and check["numpy_dense_path_equal"]

    ours, hml, npd, r_h, r_d = [], [], [], [], []
    for r in range(args.repeats):
        t_o1, _ = timed(viterbi, model, logE, log_start)
        t_h, _ = timed(_hmmc.viterbi, startprob, transmat, logE[:Th])
        t_o2, _ = timed(viterbi, model, logE, log_start)
        t_d, _ = timed(viterbi_dense, L, logE[:Td], log_start)
        t_h *= T / Th
        t_d *= T / Td
        ours += [t_o1, t_o2]
        hml.append(t_h)
        npd.append(t_d)
        r_h.append(t_h / t_o1)
        r_d.append(t_d / t_o2)
        say(f"repeat {r + 1}: ours {t_o1:.3f} s / {t_o2:.3f} s, hmmlearn {t_h:.2f} s (x{t_h / t_o1:.0f}), "
            f"numpy dense {t_d:.2f} s (x{t_d / t_o2:.0f})")
    med = statistics.median
    res = {
        "bench": "viterbi",
        "S": S, "T": T, "top_k": model.top_k, "per_clip": model.params["per_clip"], "cross_edges": model.n_cross_edges,
        "time_s": {"ours": med(ours), "hmmlearn": med(hml), "numpy_dense": med(npd)},
        "time_s_per_frame": {"ours": med(ours) / T, "hmmlearn": med(hml) / T, "numpy_dense": med(npd) / T},
        "speedup_vs": {"hmmlearn": med(r_h), "numpy_dense": med(r_d)},
        "peer_frames": {"hmmlearn": Th, "numpy_dense": Td, "scaled_linearly_to_T": Th < T or Td < T},
        "paths_agree": paths_agree,
        "checks": check,
        "repeats": args.repeats,
        "build_s": {"library": t_lib, "track": t_track, "model": t_model, "emission": t_emis},
        "versions": {"numpy": np.__version__, "hmmlearn": hmmlearn.__version__, "python": platform.python_version()},
    }
    say(f"ours {med(ours):.3f} s for T = {T} ({1e3 * med(ours) / T:.2f} ms/frame); "
        f"hmmlearn {med(hml):.1f} s, numpy dense {med(npd):.1f} s (medians, scaled to T)")
    say(f"speed-up (median of paired ratios): x{med(r_h):.0f} vs hmmlearn, x{med(r_d):.0f} vs numpy dense")
    say(f"paths: hmmlearn equal on {Th} frames: {check['hmmlearn_path_equal']} "
        f"(|dlogp| {check['hmmlearn_logprob_diff']:.1e}), numpy dense equal on {Td} frames: "
        f"{check['numpy_dense_path_equal']} (|dlogp| {check['numpy_dense_logprob_diff']:.1e})")

    if args.topk_loss:
        del transmat
        t_full, full = timed(lambda: build_markov_model(lib, top_k=None))
        Lf = dense_log_transitions(full)
        del full
        t_fd, (pf, lpf) = timed(viterbi_dense, Lf, logE, log_start)
        # the same top-k truncation normalised by the untruncated row sums: every kept entry
        # equals the dense model's, so this isolates the cost of dropping entries
        trunc = build_markov_model(lib, top_k=args.top_k, normalise="full")  # per_clip as the default
        pt, _ = viterbi(trunc, logE, log_start)
        motion = np.array([lab.split("@")[0] for lab in lib.clip_labels])
        res["topk_loss"] = {"dense_model_logprob": float(lpf),
                            "time_s": {"build_dense_model": t_full, "dense_viterbi_full_T": t_fd}}
        for key, pk, what in (("kept", path, "top-k rows renormalised (the default model)"),
                              ("full", pt, "top-k entries of the dense model (normalise='full')")):
            loss = lpf - path_log_prob(Lf, pk, logE, log_start)
            r = {"frames_same_state": float(np.mean(pf == pk)),
                 "frames_same_clip": float(np.mean(lib.state_clip[pf] == lib.state_clip[pk])),
                 "frames_same_motion": float(np.mean(motion[lib.state_clip[pf]] == motion[lib.state_clip[pk]])),
                 "loss_nats": float(loss), "loss_nats_per_frame": float(loss / T)}
            res["topk_loss"][key] = r
            say(f"top-k ({what}) vs the dense k = all model: {100 * r['frames_same_state']:.1f} % frames same "
                f"state, {100 * r['frames_same_clip']:.1f} % same clip, {100 * r['frames_same_motion']:.1f} % same "
                f"motion (any rate); loss {loss:.3f} nats under the dense model ({loss / T:.2e} per frame)")
        say(f"dense (k = all) model: build {t_full:.1f} s, numpy dense Viterbi over all T {t_fd:.1f} s")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
