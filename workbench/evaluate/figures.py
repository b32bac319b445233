"""Figures of the matching evaluation: lambda(t) with hits, emission crops with paths (Figure 6).

Both are drawn per player track from what :func:`~workbench.matching.match.match_session`
stored; on a synthetic session the truth's scissor poses are marked too, so a reader sees
at once whether a hit is where the feet really were furthest apart.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.plots import figure, save_figure

__all__ = ["plot_keypose_score", "plot_emission_paths", "write_match_figures", "PATH_STYLE"]

PATH_STYLE = {"shape": dict(color="#9be7ff", lw=0, marker=".", ms=2.5, alpha=0.8),
              "action": dict(color="#ff7f0e", lw=1.4),
              "action+pose": dict(color="#e6194b", lw=1.6),
              "action+pose+smooth": dict(color="#39ff14", lw=1.0, ls="--")}


def plot_keypose_score(lam, hits, title: str, path, truth_events=None, observed=None) -> Path:
    """lambda(t) of equation 10 with the detector hits (Figure 5).

    Parameters
    ----------
    lam : ndarray, shape (T,)
        Smoothed score, nats.
    hits : list of dict
        ``frame``, ``side``.
    truth_events : list of (int, int), optional
        True scissor poses (frame, side 1 left / 2 right).
    observed : ndarray of bool, shape (T,), optional
        Frames with a reconstructed volume (gaps shaded).
    """
    fig = figure(figsize=(8.0, 3.4), dpi=110)
    ax = fig.add_subplot(111)
    t = np.arange(len(lam))
    ax.plot(t, lam, color="#333333", lw=1.2, label="λ(t) smoothed")
    if observed is not None and (~np.asarray(observed)).any():
        gaps = ~np.asarray(observed)
        ax.fill_between(t, 0, 1, where=gaps, transform=ax.get_xaxis_transform(), color="#dddddd",
                        label="no volume", step="mid")
    col = {"left": "#1f77b4", "right": "#d62728"}
    for side in ("left", "right"):
        fr = [h["frame"] for h in hits if h["side"] == side]
        if fr:
            ax.plot(fr, np.asarray(lam)[fr], "v", color=col[side], ms=7, label=f"hit {side}")
    if truth_events:
        for side, name in ((1, "left"), (2, "right")):
            fr = [f for f, s in truth_events if s == side]
            for i, f in enumerate(fr):
                ax.axvline(f, color=col[name], lw=0.8, alpha=0.5, ls=":",
                           label=f"true {name} scissor" if i == 0 else None)
    ax.set_xlim(0, len(lam) - 1)
    ax.set_xlabel("frame")
    ax.set_ylabel("λ (nats)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    fig.tight_layout()
    return save_figure(fig, path)


def _crop_states(paths: dict, library, pad: int = 4) -> np.ndarray:
    """Library states shown in a crop: the clips the paths visit (whole clips)."""
    used = np.unique(np.concatenate([np.asarray(p) for p in paths.values()]))
    clips = np.unique(library.state_clip[used])
    return np.concatenate([np.arange(library.clip_start[c], library.clip_start[c + 1]) for c in clips])


def plot_emission_paths(log_E: dict, paths: dict, library, title: str, path, frames=None) -> Path:
    """Emission matrix crops with the Viterbi paths, without and with the boost (Figure 6).

    Parameters
    ----------
    log_E : dict
        'action' and 'action+pose' -> (T, S) row-normalised log emission.
    paths : dict
        method -> (T,) states.
    library : ShapeLibrary
    frames : slice, optional
        Track frames shown (default all).
    """
    frames = frames or slice(0, next(iter(log_E.values())).shape[0])
    states = _crop_states(paths, library)
    pos = {s: i for i, s in enumerate(states)}
    keys = [k for k in ("action", "action+pose") if k in log_E]
    fig = figure(figsize=(6.0 * len(keys), 5.6), dpi=110)
    t = np.arange(frames.start, frames.stop)
    for n, key in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), n + 1)
        E = np.asarray(log_E[key])[frames][:, states].T
        lo = np.percentile(E, 5)
        im = ax.imshow(np.maximum(E, lo), aspect="auto", origin="lower", cmap="magma",
                       extent=(t[0] - 0.5, t[-1] + 0.5, -0.5, len(states) - 0.5), interpolation="nearest")
        # clip boundaries and scissor states
        for c in np.unique(library.state_clip[states]):
            y0 = pos[library.clip_start[c]]
            ax.axhline(y0 - 0.5, color="white", lw=0.6, alpha=0.7)
            ax.text(t[0] + 1, y0 + 1, library.clip_labels[c], color="white", fontsize=7, va="bottom")
        sc = [pos[s] for s in states if library.state_side[s]]
        ax.plot(np.full(len(sc), t[-1] + 0.2), sc, "<", color="#00e5ff", ms=4, clip_on=False, label="scissor states")
        shown = ("shape", "action") if key == "action" else ("shape", "action+pose", "action+pose+smooth")
        for m in shown:
            if m not in paths:
                continue
            y = [pos.get(int(s), np.nan) for s in np.asarray(paths[m])[frames]]
            ax.plot(t, y, label=f"{m} path", **PATH_STYLE.get(m, {}))
        ax.set_title(f"{title}: log emission, {'with' if '+pose' in key else 'without'} key-pose boost", fontsize=9)
        ax.set_xlabel("track frame")
        ax.set_ylabel("library state (clips stacked)")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, frameon=False)
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02).set_label("log e (nats)")
    fig.tight_layout()
    return save_figure(fig, path)


def write_match_figures(session, out_dir, matches=None, tracks=None, track_ids=None) -> list[Path]:
    """Per player track: ``lambda_<id>.png`` and ``emission_<id>.png`` into ``out_dir``.

    Returns
    -------
    list of Path
    """
    from workbench.evaluate.judge import associate, truth_scissor_events
    from workbench.matching.match import load_matches

    m = load_matches(session, tracks) if matches is None else matches
    lib = m.library()
    out = Path(out_dir)
    written = []
    truth = None
    try:
        from workbench.session.truth import SessionTruth

        truth = SessionTruth(session)
    except KeyError:
        pass
    ids = list(m.track_ids) if track_ids is None else [int(i) for i in track_ids]
    for tid in ids:
        ev = None
        if truth is not None:
            # the true actor (player or referee) nearest the track most of the time
            col = m.tracks.index(tid)
            players = [a.index for a in truth.actors]
            votes = []
            for t in range(m.n_frames):
                r = associate(m.tracks.centroid[t, [col], :2], truth.truth.root[t, players, :2], 0.75)
                hit = np.flatnonzero(r == 0)
                if len(hit):
                    votes.append(players[hit[0]])
            if votes:
                a = max(set(votes), key=votes.count)
                ev = truth_scissor_events(truth, a, lib)
        written.append(plot_keypose_score(m.keypose_score(tid), m.hits(tid), f"track {tid}: key-pose score",
                                          out / f"lambda_{tid}.png", truth_events=ev, observed=m.observed(tid)))
        logE = {k: m.log_emission(k, tid) for k in ("action", "action+pose") if k in m.methods}
        paths = {k: m.state(k, tid) for k in m.methods}
        written.append(plot_emission_paths(logE, paths, lib, f"track {tid}", out / f"emission_{tid}.png"))
    return written
