"""Table 1 of the paper from judged rows: exact, near, mirror, hits, misses per method.

Beyond the paper's columns: the hit rate over all judged player-frames (the paper's) and
over the in-library ones, the out-of-library frames in their own columns (how many, how
many 'near': the best an out-of-library frame can get, see :mod:`~workbench.evaluate.judge`),
the pose error (median, cm) and the synchronisation error at the truth's scissor poses
(median and mean, frames; the share within 2 frames).

**The ordering claim** (shape < action < action+pose, paper section 6) is read on the
in-library frames (:func:`ordering_holds`). Over all frames, per-frame shape matching can
come out ahead: a walking-backwards or walking-sideways frame is 'near' when the matched
pose is a walking one, which a per-frame nearest state finds on almost every such frame,
while the Markov paths, following library clips forward, find it on fewer.
"""

from __future__ import annotations

import numpy as np

from workbench.evaluate.judge import LABELS

__all__ = ["table_one", "format_table_one", "ordering_holds", "TABLE_METHODS", "ORDER"]

TABLE_METHODS = ("shape", "action", "action+pose", "action+pose+smooth")
ORDER = ("shape", "action", "action+pose")
"""The paper's ordering claim, worst to best."""


def _counts(rows: list) -> dict:
    c = {k: sum(r["label"] == k for r in rows) for k in LABELS}
    hits = c["exact"] + c["near"] + c["mirror"]
    n = len(rows)
    return {"exact": c["exact"], "near": c["near"], "mirror": c["mirror"], "hits": hits, "misses": c["miss"],
            "hit_rate": round(hits / n, 4) if n else None}


def table_one(judged: dict) -> dict:
    """Table 1 rows from :func:`~workbench.evaluate.judge.judge_session` output.

    Parameters
    ----------
    judged : dict
        ``{"methods": {method: rows}, "sync": {method: [frames]}}``.

    Returns
    -------
    dict
        ``{"methods": {method: {"exact", "near", "mirror", "hits", "misses", "hit_rate",
        "in_library_hit_rate", "in_library": {...counts}, "out_of_library_hit_rate",
        "out_of_library": {"near", "hits", "misses"}, "judged", "judged_in_library",
        "judged_out_of_library", "pose_error_cm_median",
        "sync_error_frames_median", "sync_error_frames_mean", "sync_within_2", "scissor_events"}},
        "every": int, "tracks": {"n", "player", "ball", "clutter", "matched", "clutter_ids"}}``
        (``tracks`` when the judged rows carry it: the tracks by class)
    """
    out = {"every": judged.get("every"), "methods": {}}
    if judged.get("tracks") is not None:   # the tracks by class: only the players are matched and judged
        out["tracks"] = judged["tracks"]
    for m, rows in judged["methods"].items():
        row = _counts(rows)
        inl = [r for r in rows if r["in_library"]]
        ci = _counts(inl)
        row["in_library_hit_rate"] = ci["hit_rate"]
        row["in_library"] = {k: ci[k] for k in ("exact", "near", "mirror", "hits", "misses")}
        co = _counts([r for r in rows if not r["in_library"]])
        row["out_of_library_hit_rate"] = co["hit_rate"]
        row["out_of_library"] = {k: co[k] for k in ("near", "hits", "misses")}
        row["judged"] = len(rows)
        row["judged_in_library"] = len(inl)
        row["judged_out_of_library"] = len(rows) - len(inl)
        pe = [r["pose_error_cm"] for r in inl if r.get("pose_error_cm") is not None]
        row["pose_error_cm_median"] = round(float(np.median(pe)), 2) if pe else None
        sync = judged.get("sync", {}).get(m, [])
        row["scissor_events"] = len(sync)
        row["sync_error_frames_median"] = float(np.median(sync)) if sync else None
        row["sync_error_frames_mean"] = round(float(np.mean(sync)), 2) if sync else None
        row["sync_within_2"] = round(float(np.mean(np.asarray(sync) <= 2)), 4) if sync else None
        out["methods"][m] = row
    return out


def ordering_holds(table: dict, methods=ORDER, key: str = "in_library_hit_rate") -> bool | None:
    """Whether the hit rates keep the paper's order (each method at least the one before),
    on the in-library frames by default; None when a method or its rate is missing."""
    rates = [table["methods"].get(m, {}).get(key) for m in methods]
    if any(r is None for r in rates):
        return None
    return all(a <= b for a, b in zip(rates, rates[1:]))


def format_table_one(table: dict) -> str:
    """Table 1 as aligned text (the paper's columns, then ours: in-library, out-of-library)."""
    head = ["method", "exact", "near", "mirror", "hits", "misses", "hit %", "in-lib hit %", "out-lib near",
            "out-lib hit %", "pose cm", "sync fr"]
    lines = []
    for m in [m for m in TABLE_METHODS if m in table["methods"]] + [m for m in table["methods"] if m not in TABLE_METHODS]:
        r = table["methods"][m]

        def pct(x):
            return "-" if x is None else f"{100 * x:.1f}"

        lines.append([m, str(r["exact"]), str(r["near"]), str(r["mirror"]), str(r["hits"]), str(r["misses"]),
                      pct(r["hit_rate"]), pct(r["in_library_hit_rate"]),
                      "-" if "out_of_library" not in r else f"{r['out_of_library']['near']}/{r['judged_out_of_library']}",
                      pct(r.get("out_of_library_hit_rate")),
                      "-" if r["pose_error_cm_median"] is None else f"{r['pose_error_cm_median']:.1f}",
                      "-" if r["sync_error_frames_median"] is None else f"{r['sync_error_frames_median']:.1f}"])
    w = [max(len(head[i]), *(len(l[i]) for l in lines)) if lines else len(head[i]) for i in range(len(head))]
    fmt = lambda cells: "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(cells))  # noqa: E731
    out = [fmt(head), fmt(["-" * x for x in w])] + [fmt(l) for l in lines]
    n = next(iter(table["methods"].values()), {}).get("judged", 0)
    n_in = next(iter(table["methods"].values()), {}).get("judged_in_library", 0)
    out.append(f"judged: every {table.get('every')}th frame, {n} player-frames ({n_in} in-library); "
               "hits = exact + near + mirror; out-lib: an out-of-library frame is at best near; "
               "pose cm = median over in-library frames; sync fr = median frames to the matched scissor")
    tr = table.get("tracks")
    if tr:
        out.append(f"tracks: {tr['n']}, of which {tr['player']} player (matched: {tr['matched']}), "
                   f"{tr['clutter']} clutter (no proxy, not judged), {tr['ball']} ball")
    held = ordering_holds(table)
    if held is not None:
        out.append("ordering shape <= action <= action+pose on in-library frames (where the paper's claim is read): "
                   + ("holds" if held else "does not hold"))
    return "\n".join(out)
