"""``study boost``: Table 1's three methods under harder conditions, and readings of equation 13.

Each matched synthetic session given is one condition (fewer cameras, smaller images,
heavier matte noise, a lower frame rate, motion from another mocap source:
:data:`workbench.evaluate.conditions.CONDITIONS` and
:func:`~workbench.evaluate.conditions.condition_params` make them from one base scene). On each,
the stored tracks' Psi (``match_kld``), detector hits and emission temperature are matched
again under every variant of the key-pose boost (:data:`VARIANTS`), and the automatic
judge (:mod:`workbench.evaluate.judge`) scores them:

- ``b=B``: equation 13 as the pipeline reads it, the emission of the states within one
  frame of a scissor state of the hit's side multiplied by B at the frames within one frame
  of a hit (B = 1.0 is the 'action' method; 1.2 the paper's and the pipeline's default);
- ``window``: the same with b = 1.2 on a wider window, the states within 3 frames of the
  scissor state and the frames within 2 of the hit;
- ``transition``: b = 1.2 on the *transition into* the scissor state instead of its
  emission: at the frames within one frame of a hit, ``T(i, j)`` times b for j a scissor
  state of the hit's side and i a state outside that scissor state's one-frame window, so a
  path is rewarded for arriving at the scissor pose at the hit, not for staying near it.
  (A factor on every transition into j would equal an emission factor at j.) It needs a
  time-varying transition matrix, so it runs a dense Viterbi (:func:`viterbi_bonus`).

The 'shape' and 'action' columns of a variant row are the stored ones; 'action+pose' is the
variant. Hit rates are given over all judged player-frames (the paper's) and over the
in-library ones, where the ordering claim shape < action < action+pose is read (an
out-of-library frame can at best be 'near', and per-frame shape matching gets there more
often than a Markov path that follows library clips forward).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STUDY_EVERY", "VARIANTS", "viterbi_bonus", "transition_bonus", "variant_paths",
           "VariantMatches", "boost_session", "run_study_boost"]

STUDY_EVERY = 1
"""The study judges every frame (the paper every tenth): a small condition session has
5 players x 50 frames, 25 player-frames at every tenth, too few to tell methods apart."""

VARIANTS = {
    "b=1.0": {"boost": 1.0},
    "b=1.2": {"boost": 1.2},
    "b=1.5": {"boost": 1.5},
    "b=2.0": {"boost": 2.0},
    "window": {"boost": 1.2, "hit_window": 2, "state_window": 3},
    "window b=2.0": {"boost": 2.0, "hit_window": 2, "state_window": 3},
    "transition": {"boost": 1.2, "transition": True},
    "transition b=2.0": {"boost": 2.0, "transition": True},
}
"""Readings of equation 13 matched on every condition (module notes)."""

# ---------------------------------------------------------------------------------------
# The transition reading


def transition_bonus(hits, n_frames: int, model, boost: float, hit_window: int = 1) -> list:
    """Per frame, the (from-mask, to-mask, log b) of the transition reading, or None.

    Returns
    -------
    list of length n_frames
        ``None`` or ``(src, dst, log_b)`` with src, dst bool arrays (S,): at frame t the
        transitions from src into dst get ``+ log_b``.
    """
    from workbench.matching.markov import near_scissor_states

    out = [None] * n_frames
    sides = {}
    for f, side in hits:
        code = {"left": 1, "right": 2}.get(side, side)
        for t in range(max(0, int(f) - hit_window), min(n_frames, int(f) + hit_window + 1)):
            sides.setdefault(t, set()).add(int(code))
    masks = {s: (near_scissor_states(model, s, 0), near_scissor_states(model, s, 1)) for s in (1, 2)}
    for t, ss in sides.items():
        dst = np.zeros(model.n_states, bool)
        src = np.zeros(model.n_states, bool)
        for s in ss:
            d, w = masks[s]
            dst |= d
            src |= ~w
        out[t] = (src, dst, float(np.log(boost)))
    return out


def viterbi_bonus(log_T: np.ndarray, log_E: np.ndarray, bonus=None) -> tuple[np.ndarray, float]:
    """Dense Viterbi with a time-varying bonus on some transitions.

    Parameters
    ----------
    log_T : ndarray, shape (S, S)
        ``log T(i, j)``, -inf where impossible (:func:`~workbench.matching.markov.dense_log_transitions`).
    log_E : ndarray, shape (T, S)
    bonus : list of length T, optional
        :func:`transition_bonus`: at frame t (the transition from t - 1 into t) ``log_b`` is
        added to ``log T(i, j)`` for i in src and j in dst.

    Returns
    -------
    path : ndarray of int64, shape (T,)
    log_prob : float
        Of the path under the bonus, nats (uniform start).
    """
    log_E = np.asarray(log_E, np.float64)
    T, S = log_E.shape
    delta = -np.log(S) + log_E[0]
    back = np.zeros((T, S), np.int64)
    for t in range(1, T):
        M = delta[:, None] + log_T
        if bonus is not None and bonus[t] is not None:
            src, dst, lb = bonus[t]
            M[np.ix_(src, dst)] += lb
        back[t] = np.argmax(M, axis=0)
        delta = M[back[t], np.arange(S)] + log_E[t]
    path = np.zeros(T, np.int64)
    path[-1] = int(np.argmax(delta))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, float(delta.max())


# ---------------------------------------------------------------------------------------
# Matching again under the variants


def variant_paths(matches, variants=VARIANTS) -> dict:
    """The state path of every track under every variant.

    Parameters
    ----------
    matches : Matches
        A session's stored matches (its Psi, hits and tau are used again).
    variants : dict
        name -> options (:data:`VARIANTS`).

    Returns
    -------
    dict
        variant -> {track id: ndarray (T,) int}.
    """
    from workbench.matching.markov import build_markov_model, dense_log_transitions, log_emission
    from workbench.matching.viterbi import viterbi

    lib = matches.library()
    p = matches.params
    model = build_markov_model(lib, alpha=p.alpha, top_k=p.top_k)
    logT = None
    out = {v: {} for v in variants}
    for tid in matches.track_ids:
        tid = int(tid)
        K = matches.kld(tid).astype(np.float64)
        tau = matches.tau(tid)
        hits = [(h["frame"], h["side"]) for h in matches.hits(tid)]
        for name, o in variants.items():
            if o.get("transition"):
                if logT is None:
                    logT = dense_log_transitions(model)
                E = log_emission(K, tau=tau)
                st, _ = viterbi_bonus(logT, E, transition_bonus(hits, len(K), model, o["boost"],
                                                                o.get("hit_window", 1)))
            else:
                E = log_emission(K, tau=tau, hits=hits, model=model, boost=o["boost"],
                                 hit_window=o.get("hit_window", 1), state_window=o.get("state_window", 1))
                st, _ = viterbi(model, E)
            out[name][tid] = st
    return out


class VariantMatches:
    """Stored matches with extra methods whose paths are given (duck-types
    :class:`~workbench.matching.match.Matches` for the judge)."""

    def __init__(self, matches, paths: dict):
        self._m = matches
        self._paths = paths
        self._lib = matches.library()
        self.methods = tuple(matches.methods) + tuple(paths)

    def __getattr__(self, name):
        return getattr(self._m, name)

    def library(self):
        return self._lib

    def state(self, method: str, track_id: int) -> np.ndarray:
        if method in self._paths:
            return np.asarray(self._paths[method][int(track_id)], int)
        return self._m.state(method, track_id)

    def frame(self, method: str, track_id: int) -> np.ndarray:
        if method in self._paths:
            st = self.state(method, track_id)
            return (st - self._lib.clip_start[self._lib.state_clip[st]]).astype(float)
        return self._m.frame(method, track_id)


def _row(t: dict) -> dict:
    keep = ("hit_rate", "in_library_hit_rate", "hits", "exact", "near", "mirror", "misses", "judged",
            "judged_in_library", "in_library", "out_of_library", "out_of_library_hit_rate", "sync_error_frames_median")
    return {k: t[k] for k in keep if k in t}


def boost_session(session, variants=VARIANTS, judge=None, name: str | None = None) -> list:
    """The conditions rows of one session: its stored Table 1 and one row per variant.

    Returns
    -------
    list of dict
        ``{"name", "session", "variant", "judged", "judged_in_library", "methods": {"shape",
        "action", "action+pose": {hit_rate, in_library_hit_rate, ...}}}``.
    """
    from workbench.evaluate.judge import JudgeParams, judge_method
    from workbench.evaluate.table import table_one
    from workbench.matching.match import load_matches
    from workbench.session.truth import SessionTruth

    judge = judge or JudgeParams(every=STUDY_EVERY)
    name = name or session.meta.get("study_condition") or session.name
    m = load_matches(session)
    paths = variant_paths(m, variants)
    vm = VariantMatches(m, paths)
    truth = SessionTruth(session)
    judged = {"every": judge.every, "methods": {}, "sync": {}}
    for meth in ("shape", "action", "action+pose") + tuple(paths):
        r = judge_method(session, vm, meth, truth, judge)
        judged["methods"][meth], judged["sync"][meth] = r["rows"], r["sync"]
    tab = table_one(judged)["methods"]
    base = {k: _row(tab[k]) for k in ("shape", "action", "action+pose")}
    any_row = tab["shape"]
    rows = [{"name": name, "session": str(session.path), "variant": f"stored (b={m.params.boost:g})",
             "judged": any_row["judged"], "judged_in_library": any_row["judged_in_library"], "methods": base}]
    for v in paths:
        rows.append({"name": f"{name}, {v}", "session": str(session.path), "variant": v,
                     "judged": any_row["judged"], "judged_in_library": any_row["judged_in_library"],
                     "methods": {"shape": base["shape"], "action": base["action"], "action+pose": _row(tab[v])}})
    return rows


def _one(job: tuple[str, str]) -> list:
    from workbench.session import open_session

    path, name = job
    return boost_session(open_session(path), name=name)


def condition_names(sessions) -> list[str]:
    """Each session's condition name (``meta['study_condition']``, else its folder's name),
    made unique: two sessions of one name (the same condition of two seeds, say) are told
    apart by their folders' paths, so the report's tables keep a row for each.

    Parameters
    ----------
    sessions : list of Session

    Returns
    -------
    list of str
        One name per session, in order, no two equal.
    """
    names = [s.meta.get("study_condition") or s.name for s in sessions]
    counts = {n: names.count(n) for n in names}
    out = [n if counts[n] == 1 else f"{n} ({s.path})" for n, s in zip(names, sessions, strict=True)]
    seen: dict[str, int] = {}
    for i, n in enumerate(out):           # the same path given twice: numbered
        seen[n] = seen.get(n, 0) + 1
        if seen[n] > 1:
            out[i] = f"{n} #{seen[n]}"
    return out


def run_study_boost(sessions, out=None, executor=None, log=None) -> dict:
    """The whole ``study boost`` over matched synthetic sessions (one condition each).

    Returns
    -------
    dict
        JSON-ready ``{"conditions": [...], "every": STUDY_EVERY, "variants", "files"}`` (:func:`boost_session`
        rows; the 'shape' and 'action' columns of a variant row are the stored ones).
    """
    from workbench.executor import SerialExecutor

    log = log or (lambda *a: None)
    for s in sessions:
        for what in ("matches", "truth_root"):
            if not s.has(what):
                from workbench.errors import DataError

                raise DataError(s.session_file, f"the session has no {what!r} (field 'products.{what}'); "
                                + ("run `workbench run SESSION` first" if what == "matches" else
                                   "study boost needs a synthetic session (its truth)"))
    ex = executor or SerialExecutor()
    rows = []
    jobs = list(zip([str(s.path) for s in sessions], condition_names(sessions), strict=True))
    for r in ex.map(_one, jobs, desc="boost", unit="session", progress=False):
        rows.extend(r)
    result = {"conditions": rows, "every": STUDY_EVERY, "variants": {k: dict(v) for k, v in VARIANTS.items()}}
    if out is not None:
        from workbench.study.report import write_boost_report

        result["files"] = write_boost_report(result, out)
    return result
