"""Benchmark of the symmetric-KLD distance matrix (``workbench.shape.distances``).

What is measured, all in one process on the same random data:

* **ours, query**: ``KLDIndex.query(A)`` against an index of B built once beforehand (the
  library side is prepared once per session in practice). One fused float32 GEMM,
  ``[A, log A, H_a, 1] . 0.5 [-log B, -B, 1, H_b]^T`` with inner dimension k = 2 d + 2,
  plus the query side's smoothing, logarithms, float32 cast and the clamp at 0.
* **ours, build + query**: ``kld_matrix(A, B)``, the index built inside the timed call.
* **GEMM**: a plain float32 ``L @ R.T`` with ``L`` (n, k) and ``R`` (m, k), the same shapes,
  dtype and memory layout as our fused product: the hardware reference. GFLOP/s is
  ``2 n m k / t`` for it and, with the same flop count, for our query;
  ``fraction_of_gemm`` is the GEMM time over our query time (1.0 = nothing but the GEMM).
* **naive**: ``kld_matrix_naive`` (chunked broadcasting, float64), timed on the first
  ``--naive-rows`` rows of A and scaled linearly to n rows.
* **cdist**: ``scipy.spatial.distance.cdist(A, B, metric=kld)`` with the library's pair form
  ``kld(h, e)`` (same EPS smoothing, a Python callable per pair), timed on the first
  ``--cdist-rows`` rows of A against all of B and scaled linearly to n rows.

The box is small and shared (2 vCPUs with neighbours, see /work/shared/RECIPES.md), so the
GEMM and both of our forms are interleaved inside one repeat loop (GEMM and query swap order
every other repeat), so noise hits them alike;
``fraction_of_gemm`` is the median of the per-repeat ratios GEMM / query (paired samples).
The slow forms get ``min(--repeats, 3)`` repeats, each preceded by a query timed right
before it; the speed-ups are medians of those paired ratios (scaled slow time / query
time). Every form gets one untimed warm-up call first.

Correctness is checked in the same run: our query (float32) against the naive float64
reference on the naive row slice; the maximum relative error is taken over entries whose
reference value is at least ``--rel-floor`` nats (the float32 GEMM's error is absolute,
about 1e-6 times the size of the summed terms, so relative error on near-zero distances is
meaningless); the maximum absolute error over all entries is printed too.

Histograms are Dirichlet draws around one shared, peaked profile, so most bins are nearly
empty as in 5 x 6 x 12 = 360-bin shape histograms (the fraction below 1e-4 is printed).

    python bench/kld.py [--json] [--repeats N] [--n 300] [--m 5000] [--bins 360] [--seed 0]
                        [--threads T] [--breakdown]

``--json`` prints exactly one JSON object as the last line of stdout. ``--breakdown`` also
times the stages of ``KLDIndex.query`` one by one (re-implemented here, step for step, each
repeat next to the reference GEMM) to show where the time between our query and the bare
GEMM goes. ``--threads`` caps the BLAS threads (threadpoolctl) for a 1- vs 2-thread run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from contextlib import nullcontext

import numpy as np
import scipy
from scipy.spatial.distance import cdist

from workbench.shape.distances import EPS, KLDIndex, kld, kld_matrix, kld_matrix_naive

try:
    import threadpoolctl
except ImportError:  # optional: only for reporting / limiting BLAS threads
    threadpoolctl = None


def histograms(rng: np.random.Generator, n: int, m: int, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """A (n, bins) and B (m, bins), float64, rows summing to 1, most bins nearly empty.

    Each row is Dirichlet around one peaked profile (itself Dirichlet(0.3)), concentration 40:
    a few occupied bins carry the mass, the rest are at 1e-4 or (far) below.
    """
    profile = rng.dirichlet(np.full(bins, 0.3))
    alpha = 40.0 * profile + 1e-3
    return rng.dirichlet(alpha, size=n), rng.dirichlet(alpha, size=m)


def timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def blas_info() -> list[dict]:
    if threadpoolctl is not None:
        keep = ("user_api", "internal_api", "version", "num_threads", "threading_layer", "architecture")
        return [{k: d.get(k) for k in keep} for d in threadpoolctl.threadpool_info()]
    try:  # numpy >= 1.25
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        return [{"user_api": "blas", "internal_api": blas.get("name"), "version": blas.get("version")}]
    except Exception:
        return []


def query_breakdown(index: KLDIndex, A: np.ndarray, gemm, repeats: int) -> tuple[dict[str, float], float]:
    """Median time of each stage of ``KLDIndex.query`` (same steps as distances.py).

    Each repeat runs the reference ``gemm`` and then the stages in order, so the matmul
    stage and the GEMM see the same noise; also returns their paired median time ratio.
    """
    st: dict[str, np.ndarray] = {}

    def smooth():
        h = A.astype(np.float64) + EPS
        st["A"] = h / h.sum(axis=-1, keepdims=True)

    def log():
        st["logA"] = np.log(st["A"])

    def concat():
        a, la = st["A"], st["logA"]
        st["left"] = np.concatenate([a, la, (a * la).sum(1, keepdims=True), np.ones((len(a), 1))], axis=1)

    def cast():
        st["left32"] = st["left"].astype(index.dtype)

    def matmul():
        st["out"] = st["left32"] @ index.right.T

    def clamp():
        np.maximum(st["out"], 0.0, out=st["out"])

    stages = {"smooth_f64": smooth, "log": log, "concat_entropy": concat,
              "cast_f32": cast, "matmul": matmul, "clamp": clamp}
    samples: dict[str, list[float]] = {name: [] for name in ("gemm", *stages)}
    gemm()
    for f in stages.values():  # warm-up
        f()
    for _ in range(repeats):
        samples["gemm"].append(timed(gemm))
        for name, f in stages.items():
            samples[name].append(timed(f))
    out = {name: statistics.median(v) for name, v in samples.items() if name != "gemm"}
    return out, statistics.median(m / g for m, g in zip(samples["matmul"], samples["gemm"]))


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    n, m, d = args.n, args.m, args.bins
    k = 2 * d + 2
    A, B = histograms(rng, n, m, d)
    flops = 2.0 * n * m * k

    # --- ours vs plain GEMM, interleaved ---------------------------------------------------
    index = KLDIndex.build(B)
    L = rng.standard_normal((n, k)).astype(np.float32)
    R = rng.standard_normal((m, k)).astype(np.float32)  # same (m, k) C layout as index.right

    def f_gemm():
        return L @ R.T

    def f_query():
        return index.query(A)

    def f_full():
        return kld_matrix(A, B)

    for f in (f_gemm, f_query, f_full):
        f()
    t_gemm, t_query, t_full = [], [], []
    for i in range(args.repeats):  # alternate which of GEMM / query goes first
        pair = ((t_gemm, f_gemm), (t_query, f_query))
        for times, f in pair if i % 2 == 0 else pair[::-1]:
            times.append(timed(f))
        t_full.append(timed(f_full))
    fraction = statistics.median(g / q for g, q in zip(t_gemm, t_query))
    tg, tq, tf = (statistics.median(t) for t in (t_gemm, t_query, t_full))

    # --- naive and cdist (row slices, scaled linearly), each paired with a query -----------
    nr, cr = min(args.naive_rows, n), min(args.cdist_rows, n)
    slow_repeats = max(1, min(args.repeats, 3))

    def f_naive():
        return kld_matrix_naive(A[:nr], B)

    def f_cdist():
        return cdist(A[:cr], B, metric=kld)

    ref, cd = f_naive(), f_cdist()  # warm-up, and the references for the checks below
    naive_s, cdist_s, sp_naive, sp_cdist = [], [], [], []
    for _ in range(slow_repeats):
        q = timed(f_query)
        naive_s.append(timed(f_naive) * n / nr)
        sp_naive.append(naive_s[-1] / q)
        q = timed(f_query)
        cdist_s.append(timed(f_cdist) * n / cr)
        sp_cdist.append(cdist_s[-1] / q)
    t_naive, t_cdist = statistics.median(naive_s), statistics.median(cdist_s)

    # --- correctness: ours (float32) vs the float64 reference on the naive slice ------------
    ours = index.query(A[:nr]).astype(np.float64)
    mask = ref >= args.rel_floor
    max_rel = float(np.max(np.abs(ours[mask] - ref[mask]) / ref[mask])) if mask.any() else float("nan")
    max_abs = float(np.max(np.abs(ours - ref)))
    cdist_err = float(np.max(np.abs(cd - ref[:cr]) / np.maximum(ref[:cr], args.rel_floor)))

    out = {
        "shape": [n, m, d],
        "inner_dim": k,
        "repeats": args.repeats,
        "slow_repeats": slow_repeats,
        "near_empty_bin_fraction": float((A < 1e-4).mean()),
        "times_s": {
            "query": tq,
            "build_plus_query": tf,
            "gemm": tg,
            "naive": t_naive,
            "cdist": t_cdist,
        },
        "slices": {"naive_rows": nr, "cdist_rows": cr},
        "gflops": {"gemm": flops / tg / 1e9, "query": flops / tq / 1e9, "build_plus_query": flops / tf / 1e9},
        "fraction_of_gemm": fraction,
        "fraction_of_gemm_ratio_of_medians": tg / tq,
        "speedup_vs": {"cdist": statistics.median(sp_cdist), "naive": statistics.median(sp_naive)},
        "speedup_build_plus_query_vs": {"cdist": t_cdist / tf, "naive": t_naive / tf},
        "max_rel_err": max_rel,
        "max_abs_err": max_abs,
        "rel_floor": args.rel_floor,
        "cdist_max_rel_err_vs_naive": cdist_err,
        "samples_s": {"gemm": t_gemm, "query": t_query, "build_plus_query": t_full,
                      "naive": naive_s, "cdist": cdist_s},
        "nproc": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "blas": blas_info(),
        "threads_limit": args.threads,
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__},
    }
    if args.breakdown:
        out["query_breakdown_s"], out["breakdown_matmul_vs_gemm"] = query_breakdown(index, A, f_gemm, args.repeats)
    return out


def report(r: dict) -> None:
    n, m, d = r["shape"]
    t, g = r["times_s"], r["gflops"]
    sl = r["slices"]
    print(f"symmetric KLD, A {n} x {d}, B {m} x {d} (float64 in), fused inner dim k = {r['inner_dim']}; "
          f"{r['near_empty_bin_fraction']:.0%} of bins < 1e-4")
    print(f"nproc {r['nproc']} (affinity {r['affinity']}), BLAS: "
          + "; ".join(f"{b.get('internal_api')} {b.get('version')} threads={b.get('num_threads')}" for b in r["blas"]))
    print(f"repeats: {r['repeats']} (GEMM and ours interleaved), {r['slow_repeats']} for naive and cdist\n")
    rows = [
        ("GEMM f32 (n,k)@(k,m)", t["gemm"], f"{g['gemm']:.1f}", "", "hardware reference"),
        ("ours: KLDIndex.query", t["query"], f"{g['query']:.1f}", "1", "index prebuilt"),
        ("ours: kld_matrix", t["build_plus_query"], f"{g['build_plus_query']:.1f}",
         f"{t['build_plus_query'] / t['query']:.2f}", "build + query"),
        ("naive (numpy, f64)", t["naive"], "", f"{r['speedup_vs']['naive']:.0f}",
         f"scaled from {sl['naive_rows']} rows"),
        ("cdist(metric=kld)", t["cdist"], "", f"{r['speedup_vs']['cdist']:.0f}",
         f"scaled from {sl['cdist_rows']} x {m}"),
    ]
    print(f"{'method':<24}{'time':>12}{'GFLOP/s':>10}{'x query':>10}  note (x query: paired median for naive, cdist)")
    for name, s, gf, ratio, note in rows:
        print(f"{name:<24}{s * 1e3:>9.2f} ms{gf:>10}{ratio:>10}  {note}")
    print()
    print(f"fraction_of_gemm (median of paired GEMM/query): {r['fraction_of_gemm']:.3f}  "
          f"(ratio of medians {r['fraction_of_gemm_ratio_of_medians']:.3f}; target >= 0.8)")
    print(f"speed-up of query vs cdist: {r['speedup_vs']['cdist']:.0f}x (target >= 200x), "
          f"vs naive: {r['speedup_vs']['naive']:.1f}x")
    ok = r["max_rel_err"] < 1e-5
    print(f"correctness vs naive on {sl['naive_rows']} x {m}: max rel err {r['max_rel_err']:.2e} "
          f"(entries >= {r['rel_floor']:g} nats) {'OK' if ok else 'ABOVE 1e-5'}, max abs err {r['max_abs_err']:.2e}; "
          f"cdist vs naive {r['cdist_max_rel_err_vs_naive']:.1e}")
    if "query_breakdown_s" in r:
        bd = r["query_breakdown_s"]
        total = sum(bd.values())
        print(f"\nKLDIndex.query stages (median, interleaved with the GEMM; sum {total * 1e3:.2f} ms):")
        for name, s in bd.items():
            print(f"  {name:<16}{s * 1e3:>8.3f} ms  {s / total:>6.1%}")
        print(f"  time of matmul stage / reference GEMM (paired median): {r['breakdown_matmul_vs_gemm']:.3f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats of the fast forms (default 5)")
    p.add_argument("--n", type=int, default=300, help="query histograms (rows of A)")
    p.add_argument("--m", type=int, default=5000, help="library histograms (rows of B)")
    p.add_argument("--bins", type=int, default=360, help="bins per histogram (5 x 6 x 12 = 360)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--naive-rows", type=int, default=32, help="rows of A the naive form is timed on")
    p.add_argument("--cdist-rows", type=int, default=4, help="rows of A the cdist callable is timed on")
    p.add_argument("--rel-floor", type=float, default=1e-2, help="min reference value (nats) for rel. error")
    p.add_argument("--threads", type=int, default=None, help="limit BLAS threads (threadpoolctl)")
    p.add_argument("--breakdown", action="store_true", help="also time the stages of KLDIndex.query")
    args = p.parse_args(argv)

    if args.threads is not None and threadpoolctl is None:
        p.error("--threads needs threadpoolctl")
    limit = threadpoolctl.threadpool_limits(args.threads, user_api="blas") if args.threads else nullcontext()
    with limit:
        r = run(args)
    report(r)
    if args.json:
        sys.stdout.flush()
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
