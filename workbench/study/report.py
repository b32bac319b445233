"""The study reports: figures and a markdown page of tables for ``study measures`` and ``study boost``.

:func:`write_measures_report` writes ``measures.md`` and its figures (the CVH counterpart of
Figure 3, the CVH ROC, the sweep of the paper's model, the histogram's choices);
:func:`write_boost_report` writes ``boost.md`` and the conditions figure. Both take the JSON
the studies return, so a report can be written again from a saved result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.shape.distances import MEASURES

__all__ = ["auc_rows", "write_measures_report", "write_boost_report", "conditions_table", "gain_table"]


def _md_table(head: list, rows: list) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def auc_rows(auc: dict) -> list:
    """Rows (measure, AUC, rank) of an AUC dict, best first."""
    order = sorted(auc, key=lambda x: -auc[x])
    return [(x, f"{auc[x]:.3f}", order.index(x) + 1) for x in MEASURES if x in auc]


def _figure3_cvh(path: Path, psi_truth: np.ndarray, psi: dict, info: dict) -> Path:
    from workbench.plots import figure, save_figure
    from workbench.shape.measures import MEASURE_NAMES, _matrix_panel

    fig = figure(figsize=(13.0, 7.0), dpi=110)
    axes = fig.subplots(2, 4)
    n = len(psi_truth)
    b = [(f"player {info['actor']}", 0, n)]
    _matrix_panel(fig, axes[0, 0], psi_truth, "Ground truth  $\\Psi_{E,T,T}$", b, "true body frame", "true body frame")
    for ax, X in zip(axes.ravel()[1:], MEASURES):
        name, sym = MEASURE_NAMES[X]
        _matrix_panel(fig, ax, psi[X], f"{name}  $\\Psi_{{{sym},T,N}}$  diag {info['diagonal_rank'][X]:.2f}", b,
                      "CVH frame", "true body frame")
    fig.suptitle(f"Figure 3 on real reconstruction noise: the true body T against its CVH N, one player's "
                 f"{n} in-library frames {info['frames'][0]}-{info['frames'][1]} (diag: mean share of a row "
                 "below its diagonal; 0 keeps it, 0.5 chance)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return save_figure(fig, path)


def _roc_cvh(path: Path, N, L, G, auc: dict) -> Path:
    from workbench.plots import figure, save_figure
    from workbench.shape.evaluate import roc_curve, similarity_matrix
    from workbench.shape.measures import roc_panel

    fig = figure(figsize=(6.0, 6.0), dpi=110)
    roc = {X: roc_curve(similarity_matrix(X, N, L, library=L), G) for X in MEASURES}
    roc_panel(fig.add_subplot(111), roc, auc, f"ROC on CVH volumes: {N.shape[0]} in-library player-frames x "
              f"{L.shape[0]} states, {int(G.sum())} true matches", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _sweep_figure(path: Path, rows: list) -> Path:
    from workbench.plots import figure, save_figure
    from workbench.shape.measures import MEASURE_NAMES, MEASURE_STYLES

    readings = list(dict.fromkeys(r["reading"] for r in rows))
    offsets = sorted({r["offset_m"] for r in rows})
    fig = figure(figsize=(3.2 * len(offsets), 2.8 * len(readings)), dpi=100)
    axes = np.atleast_2d(fig.subplots(len(readings), len(offsets), sharex=True, sharey=True))
    for i, rd in enumerate(readings):
        for j, off in enumerate(offsets):
            ax = axes[i, j]
            sel = sorted((r for r in rows if r["reading"] == rd and r["offset_m"] == off), key=lambda r: r["density"])
            d = [r["density"] for r in sel]
            for X in MEASURES:
                c, ls = MEASURE_STYLES[X]
                ax.plot(d, [r["auc"][X] for r in sel], ls, marker="o", ms=3, color=c, lw=1.8 if X == "kld" else 1.1,
                        label=MEASURE_NAMES[X][0])
            ax.axhline(0.5, color="0.7", lw=0.6, ls=":")
            ax.set_ylim(0.3, 1.0)
            ax.grid(alpha=0.3)
            ax.set_title(f"{rd}, offset {100 * off:g} cm", fontsize=8)
            if i == len(readings) - 1:
                ax.set_xlabel("shot-noise density", fontsize=8)
            if j == 0:
                ax.set_ylabel("AUC", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, -1].legend(fontsize=6, loc="lower left")
    fig.suptitle("The paper's noise model swept: AUC of each measure (S = walk, jog, run states of L; "
                 "clean headings)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return save_figure(fig, path)


def _choices_figure(path: Path, result: dict) -> Path:
    from workbench.plots import figure, save_figure
    from workbench.shape.measures import MEASURE_NAMES, MEASURE_STYLES

    fig = figure(figsize=(13.0, 4.2), dpi=100)
    axs = fig.subplots(1, 3)
    for ax, (rows, title) in zip(axs[:2], ((result["choices"]["radial"], "CVH volumes"),
                                           (result["sweep_choices"], "paper's model, 10 cm, 0.4 impulse"))):
        labels = [f"{r['radial']}{' +lcp' if r['largest_part'] else ''}" for r in rows]
        x = np.arange(len(rows))
        w = 0.8 / len(MEASURES)
        for k, X in enumerate(MEASURES):
            ax.bar(x + (k - 3) * w, [r["auc"][X] for r in rows], w, color=MEASURE_STYLES[X][0], label=MEASURE_NAMES[X][0])
        ax.set_xticks(x, labels, fontsize=7, rotation=20)
        ax.set_ylim(0.3, 1.0)
        ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
        ax.set_ylabel("AUC", fontsize=8)
        ax.set_title(f"radial scale / largest connected part: {title}", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axs[0].legend(fontsize=6, loc="lower left", ncol=2)
    ax = axs[2]
    for rows, ls, name in ((result["choices"]["eps"], "-", "CVH"), (result["section43_eps"], "--", "section 4.3 model")):
        e = [r["eps"] for r in rows]
        for X in ("kld", "chi2_1"):
            ax.semilogx(e, [r["auc"][X] for r in rows], ls, marker="o", ms=3, color=MEASURE_STYLES[X][0],
                        label=f"{MEASURE_NAMES[X][0]} ({name})")
    ax.set_xlabel("eps (added to every bin)", fontsize=8)
    ax.set_ylabel("AUC", fontsize=8)
    ax.set_title("the bin floor eps of KLD and chi-square 1", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    return save_figure(fig, path)


def write_measures_report(result: dict, out: Path, psi_truth=None, psi=None, cvh_roc=None) -> dict:
    """``measures.md`` and the figures of a ``study measures`` result into ``out``.

    Parameters
    ----------
    result : dict
        :func:`workbench.study.measures.run_study_measures`' result.
    out : Path
    psi_truth, psi : ndarray (n, n) and dict of measure -> ndarray (n, n), optional
        The one player's Psi matrices (the Figure 3 counterpart; skipped without them).
    cvh_roc : (N, L, G), optional
        For the CVH ROC figure.

    Returns
    -------
    dict
        name -> path of everything written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    if psi is not None:
        files["figure3_cvh"] = str(_figure3_cvh(out / "figure3_cvh_psi.png", psi_truth, psi, result["figure3_cvh"]))
    if cvh_roc is not None:
        files["roc_cvh"] = str(_roc_cvh(out / "figure4_cvh_roc.png", *cvh_roc, result["auc"]["cvh"]))
    files["sweep"] = str(_sweep_figure(out / "sweep_auc.png", result["sweep"]))
    files["choices"] = str(_choices_figure(out / "histogram_choices.png", result))
    a43, acv = result["auc"]["section43"], result["auc"]["cvh"]
    order43 = sorted(a43, key=lambda x: -a43[x])
    ordercv = sorted(acv, key=lambda x: -acv[x])
    rows = [(X, f"{a43[X]:.3f}", order43.index(X) + 1, f"{acv[X]:.3f}", ordercv.index(X) + 1,
             f"{result['figure3_cvh']['diagonal_rank'][X]:.3f}") for X in MEASURES]
    c = result["cvh"]
    lines = ["# Study: which measure survives reconstruction noise (paper section 4.3)", "",
             f"Sessions: {', '.join('`' + s + '`' for s in result['sessions'])}.", "",
             "## AUC of the seven measures", "",
             "section 4.3 = the paper's synthetic model (10 cm along the normals, impulse shot noise of density "
             "0.4, heading from the noisy path); CVH = the conservative visual hulls of "
             f"{c['n']} in-library player-frames against the {c['m']} library states, G from the true bodies "
             f"({c['truth_matches']} true matches, tau = 0.2 sigma = {c['tau']:.4f}). diag = Figure 3's diagonal on "
             "CVH (mean share of a row's entries below its diagonal entry; 0 keeps it, 0.5 is chance).", "",
             _md_table(["measure", "AUC section 4.3", "rank", "AUC CVH", "rank", "diag CVH"], rows), "",
             f"Best: section 4.3 **{result['best']['section43']}**, CVH **{result['best']['cvh']}**.", ""]
    if "figure3_cvh" in files:
        lines += [f"![Figure 3 on CVH]({Path(files['figure3_cvh']).name})", ""]
    if "roc_cvh" in files:
        lines += [f"![ROC on CVH]({Path(files['roc_cvh']).name})", ""]
    lines += ["## The paper's model, swept", "",
              "AUC per measure; S = the walk, jog and run states of L "
              f"({result['sweep_sizes']['n']} frames), every frame's heading the clean sequence's.", ""]
    for rd in dict.fromkeys(r["reading"] for r in result["sweep"]):
        sel = [r for r in result["sweep"] if r["reading"] == rd]
        lines += [f"**{rd}**", "",
                  _md_table(["offset cm", "density"] + list(MEASURES) + ["best"],
                            [[f"{100 * r['offset_m']:g}", f"{r['density']:g}"] + [f"{r['auc'][X]:.3f}" for X in MEASURES]
                             + [max(r["auc"], key=r["auc"].get)] for r in sel]), ""]
    lines += [f"![sweep]({Path(files['sweep']).name})", "", "## The histogram's choices", "",
              "Radial scale (max = farthest voxel at 1, the paper's; p95 = 95th percentile of the radii; body = "
              "a fixed 1 m) and the largest connected part (+lcp). L is rebuilt with the same radial scale; G "
              "stays the default histograms'.", ""]
    for rows, title in ((result["choices"]["radial"], "CVH volumes"),
                        (result["sweep_choices"], "the paper's model at 10 cm, 0.4 impulse")):
        lines += [f"**{title}**", "",
                  _md_table(["radial", "largest part"] + list(MEASURES),
                            [[r["radial"], "yes" if r["largest_part"] else "no"] + [f"{r['auc'][X]:.3f}" for X in MEASURES]
                             for r in rows]), ""]
    lines += ["**eps** (added to every bin of KLD and chi-square 1, then renormalised; the default is 1e-6)", "",
              _md_table(["eps", "KLD CVH", "chi2_1 CVH", "KLD section 4.3", "chi2_1 section 4.3"],
                        [[f"{a['eps']:g}", f"{a['auc']['kld']:.3f}", f"{a['auc']['chi2_1']:.3f}",
                          f"{b['auc']['kld']:.3f}", f"{b['auc']['chi2_1']:.3f}"]
                         for a, b in zip(result["choices"]["eps"], result["section43_eps"])]), "",
              f"![choices]({Path(files['choices']).name})", ""]
    (out / "measures.md").write_text("\n".join(lines))
    files["report"] = str(out / "measures.md")
    return files


def conditions_table(result: dict, stored_only: bool = False) -> str:
    """The conditions of ``study boost`` as a markdown table (hit rates over all frames and
    in-library, per method; ``stored_only``: one row per condition, its stored Table 1)."""
    head = ["condition", "judged (in-lib)"]
    methods = ("shape", "action", "action+pose")
    for m in methods:
        head += [f"{m} all %", f"{m} in-lib %"]
    head += ["out-lib % shape / action / a+p", "boost pays (in-lib, points)"]
    rows = []
    for c in result["conditions"]:
        if stored_only and not str(c.get("variant", "stored")).startswith("stored"):
            continue
        r = [c["name"], f"{c.get('judged', '-')} ({c.get('judged_in_library', '-')})"]
        for m in methods:
            d = c["methods"].get(m, {})
            r += ["-" if d.get("hit_rate") is None else f"{100 * d['hit_rate']:.1f}",
                  "-" if d.get("in_library_hit_rate") is None else f"{100 * d['in_library_hit_rate']:.1f}"]
        ool = [c["methods"].get(m, {}).get("out_of_library_hit_rate") for m in methods]
        r.append(" / ".join("-" if v is None else f"{100 * v:.0f}" for v in ool))
        r.append(_gain_text(c))
        rows.append(r)
    return _md_table(head, rows)


def _gain(c: dict):
    a = c["methods"].get("action", {}).get("in_library_hit_rate")
    b = c["methods"].get("action+pose", {}).get("in_library_hit_rate")
    return None if a is None or b is None else 100 * (b - a)


def _gain_text(c: dict) -> str:
    g = _gain(c)
    if g is None:
        return "-"
    n = c.get("judged_in_library") or 0
    hits = "" if not n else f" ({g * n / 100:+.0f} of {n})"
    return f"{g:+.1f}{hits}"


def _split(conds: list) -> tuple[list, list, dict]:
    """(condition names in order, variant names in order, {(condition, variant): row})."""
    names, variants, cell = [], [], {}
    for c in conds:
        v = str(c.get("variant", "stored"))
        base = c["name"][: -len(", " + v)] if c["name"].endswith(", " + v) else c["name"]
        v = "stored" if v.startswith("stored") else v
        if base not in names:
            names.append(base)
        if v not in variants:
            variants.append(v)
        cell[base, v] = c
    return names, variants, cell


def gain_table(result: dict) -> str:
    """action+pose minus action, in-library hit-rate points, per condition (rows) and reading
    of equation 13 (columns)."""
    names, variants, cell = _split(result["conditions"])
    rows = []
    for n in names:
        r = [n, str(cell.get((n, "stored"), {}).get("judged_in_library", "-"))]
        for v in variants:
            g = _gain(cell[n, v]) if (n, v) in cell else None
            r.append("-" if g is None else f"{g:+.1f}")
        rows.append(r)
    return _md_table(["condition", "in-lib judged"] + variants, rows)


def write_boost_report(result: dict, out: Path) -> dict:
    """``boost.md``, ``boost_conditions.png`` (the three methods per condition) and
    ``boost_gain.png`` (the boost's gain per condition and reading) of a ``study boost``
    result into ``out``."""
    from workbench.plots import figure, save_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names, variants, cell = _split(result["conditions"])
    fig = figure(figsize=(max(6.0, 1.1 * len(names) + 2), 4.5), dpi=100)
    ax = fig.add_subplot(111)
    x = np.arange(len(names))
    for k, (m, col) in enumerate((("shape", "tab:gray"), ("action", "tab:blue"), ("action+pose", "tab:red"))):
        v = [np.nan if cell.get((n, "stored"), {}).get("methods", {}).get(m, {}).get("in_library_hit_rate") is None
             else 100 * cell[n, "stored"]["methods"][m]["in_library_hit_rate"] for n in names]
        ax.bar(x + (k - 1) * 0.27, v, 0.27, color=col, label=m)
        for xi, vi in zip(x, v):
            if np.isfinite(vi):
                ax.text(xi + (k - 1) * 0.27, vi + 1, f"{vi:.0f}", ha="center", fontsize=6)
    ax.set_xticks(x, [f"{n}\n({cell.get((n, 'stored'), {}).get('judged_in_library', '?')} frames)" for n in names],
                  rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("in-library hit rate, %")
    ax.set_ylim(0, 112)
    ax.set_yticks(range(0, 101, 20))
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="upper center", ncol=3, frameon=False)
    ax.set_title("Table 1's methods under each condition (stored matching, in-library player-frames)", fontsize=9)
    fig.tight_layout()
    png = save_figure(fig, out / "boost_conditions.png")
    G = np.array([[np.nan if (n, v) not in cell or _gain(cell[n, v]) is None else _gain(cell[n, v])
                   for v in variants] for n in names], float).reshape(len(names), len(variants))
    fig = figure(figsize=(1.0 * len(variants) + 3, 0.45 * len(names) + 2), dpi=100)
    ax = fig.add_subplot(111)
    lim = max(5.0, float(np.nanmax(np.abs(G))) if np.isfinite(G).any() else 5.0)
    im = ax.imshow(G, cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
    for i in range(G.shape[0]):
        for j in range(G.shape[1]):
            if np.isfinite(G[i, j]):
                ax.text(j, i, f"{G[i, j]:+.1f}", ha="center", va="center", fontsize=7,
                        color="white" if abs(G[i, j]) > 0.6 * lim else "black")
    ax.set_xticks(range(len(variants)), variants, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    fig.colorbar(im, ax=ax, label="action+pose - action, in-library points")
    ax.set_title("Where the key-pose boost pays: gain over 'action' per condition and reading of eq. 13", fontsize=8)
    fig.tight_layout()
    gain_png = save_figure(fig, out / "boost_gain.png")
    every = result.get("every", 10)
    lines = ["# Study: when does the key-pose boost pay (paper Table 1, equation 13)", "",
             "Hit rates of the automatic judge (exact + near + mirror over judged player-frames, "
             + ("every frame" if every == 1 else f"every {every}th frame")
             + "). The ordering claim (shape < action < action+pose) is read on "
             "the in-library frames; the paper's hit rate over all frames is shown beside it. Consecutive "
             "frames of one player are far from independent: a cell's noise is nearer that of its "
             "players x seconds than of its frame count.", "",
             "## Table 1 per condition (the stored matching, b = the pipeline's)", "",
             conditions_table(result, stored_only=True), "", "![conditions](boost_conditions.png)", "",
             "## The boost's gain per reading of equation 13", "",
             "action+pose minus action, in-library hit-rate points ('stored' is the pipeline's b; 'b=1.0' is "
             "'action' itself, so 0 by construction).", "", gain_table(result), "", "![gain](boost_gain.png)", "",
             "## Every row", "", conditions_table(result), ""]
    if result.get("notes"):
        lines += ["## Conditions", ""] + [f"- **{k}**: {v}" for k, v in result["notes"].items()] + [""]
    (out / "boost.md").write_text("\n".join(lines))
    return {"report": str(out / "boost.md"), "figure": str(png), "gain_figure": str(gain_png)}
