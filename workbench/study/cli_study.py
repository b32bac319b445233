"""The ``workbench study`` command: the paper's claims as studies (registered by :mod:`workbench.cli`).

::

    workbench study measures SESSION... [--out DIR] [--json]   section 4.3 on CVH noise, the model swept
    workbench study boost SESSION... [--out DIR] [--json]      Table 1 under conditions, readings of eq. 13
    workbench study conditions OUT [--bvh FILE] [--conditions A,B] [--seed S] [--players P] [--frames F]
                                   [--workers N] [--json]     make the condition sessions, then ``boost`` them

SESSION: reconstructed (``measures``) or matched (``boost``) synthetic sessions. ``--out``
gets a markdown report (``measures.md`` / ``boost.md``) and its figures; ``--json`` prints
the result as one JSON object, last. ``conditions`` synthesises the condition sessions of
:mod:`workbench.evaluate.conditions` from one base scene under ``OUT/sessions`` (reusing
those already made from the same parameters), runs the pipeline on each and writes the
``boost`` study of them to ``OUT/report``. A session without its tracks, matches or truth is
refused with one line naming its ``session.json`` and the missing field (status 2).
"""

from __future__ import annotations

import json

__all__ = ["add_study_command"]


def _sessions(paths: list, need: str) -> list:
    from workbench.errors import DataError
    from workbench.session import open_session

    out = []
    for p in paths:
        s = open_session(p)
        for what in (need, "truth_root"):
            if not s.has(what):
                hint = (f"run `workbench {'reconstruct' if need == 'tracks' else 'run'} {s.path}` first"
                        if what == need else "the studies need a synthetic session (its ground truth)")
                raise DataError(s.session_file, f"the session has no {what!r} (field 'products.{what}'); {hint}")
        out.append(s)
    return out


def _print_auc(d: dict) -> None:
    from workbench.shape.distances import MEASURES

    a, c = d["auc"]["section43"], d["auc"]["cvh"]
    print(f"{'measure':<14}{'section 4.3':>12}{'CVH':>8}")
    for X in MEASURES:
        print(f"{X:<14}{a[X]:12.3f}{c[X]:8.3f}")
    print(f"best: section 4.3 {d['best']['section43']}, CVH {d['best']['cvh']} "
          f"({d['cvh']['n']} in-library CVH player-frames)")


CONDITIONS_OPTIONS = ("conditions", "bvh", "players", "frames", "seed", "workers")
"""The options of ``study conditions``, refused by ``measures`` and ``boost``."""


def _cmd_study(args) -> int:
    from workbench.executor import get_executor

    log = None if args.json else print
    given = [f"--{k}" for k in CONDITIONS_OPTIONS if getattr(args, k) is not None]
    if args.study != "conditions" and given:
        raise ValueError(f"{', '.join(given)}: options of `study conditions` only, not of `study {args.study}`")
    if args.study == "conditions" and args.out is not None:
        raise ValueError("--out: `study conditions` writes its report to OUT/report (OUT is its one argument)")
    if args.study == "measures":
        from workbench.study.measures import run_study_measures

        d = run_study_measures(_sessions(args.sessions, "tracks"), out=args.out, executor=get_executor("local"),
                               log=log)
        if args.json:
            print(json.dumps(d))
        else:
            _print_auc(d)
    elif args.study == "conditions":
        return _cmd_conditions(args, log)
    else:
        from workbench.study.boost import run_study_boost
        from workbench.study.report import conditions_table

        d = run_study_boost(_sessions(args.sessions, "matches"), out=args.out, executor=get_executor("local"), log=log)
        print(json.dumps(d) if args.json else conditions_table(d))
    if args.out and not args.json:
        print(f"report: {d['files']['report']}")
    return 0


def _cmd_conditions(args, log) -> int:
    from pathlib import Path

    from workbench.evaluate.conditions import BASE, CONDITIONS, condition_params, make_conditions
    from workbench.executor import get_executor
    from workbench.session import open_session
    from workbench.study.boost import run_study_boost
    from workbench.study.report import conditions_table

    if len(args.sessions) != 1:
        raise ValueError("study conditions takes one output folder OUT (its sessions go under OUT/sessions)")
    out = Path(args.sessions[0])
    names = list(CONDITIONS) if args.conditions is None else [n.strip() for n in args.conditions.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--conditions: no condition named in {args.conditions!r}; one or more of "
                         f"{', '.join(CONDITIONS)}")
    bad = [n for n in names if n not in CONDITIONS]
    if bad:
        raise ValueError(f"--conditions: unknown {', '.join(map(repr, bad))}; one of {', '.join(CONDITIONS)}")
    if args.bvh is None and any("motion" in CONDITIONS[n] for n in names):
        raise ValueError("--bvh FILE is needed for the 'BVH motion' condition (e.g. bvhtoolbox 0.1.3's "
                       "test_freebvh.bvh, which scripts/setup.sh --test puts under .cache/bvh), "
                       "or leave it out with --conditions")
    if args.bvh is not None and not Path(args.bvh).is_file():
        raise ValueError(f"--bvh: {args.bvh}: no such file")
    base = {**BASE, **{k: v for k, v in (("players", args.players), ("frames", args.frames), ("seed", args.seed))
                       if v is not None}}
    for n in names:                     # every condition's recipe is checked before anything is written
        condition_params(n, bvh=args.bvh, **base)
    made = make_conditions(out / "sessions", names, base=base, bvh=args.bvh, workers=args.workers, log=log)
    d = run_study_boost([open_session(m["session"]) for m in made], out=None,
                        executor=get_executor("local", args.workers), log=log)
    d["base"] = {k: list(v) if isinstance(v, tuple) else v for k, v in base.items()}
    d["made"] = made
    d["notes"] = {n: _condition_note(n, base) for n in names}
    from workbench.study.report import write_boost_report

    d["files"] = write_boost_report(d, out / "report")
    if args.json:
        print(json.dumps(d, default=str))
    else:
        print(conditions_table(d))
        print(f"report: {d['files']['report']}")
    return 0


def _condition_note(name: str, base: dict) -> str:
    from workbench.evaluate.conditions import CONDITIONS

    c = CONDITIONS[name]
    w, h = base["size"]
    scene = (f"{base['players']} players, {base['frames']} frames at 25 Hz, {base['cameras']} cameras at {w} x {h}, "
             f"seed {base['seed']}, degraded mattes")
    if not c:
        return scene
    parts = []
    if "exclude" in c:
        parts.append(f"{base['cameras'] - len(c['exclude'])} cameras (left out: {', '.join(c['exclude'])})")
    if "size" in c:
        parts.append(f"images {c['size'][0]} x {c['size'][1]}")
    if "noise" in c:
        parts.append("matte noise " + ", ".join(f"{k} {v}" for k, v in c["noise"].items()))
    if "rate_hz" in c:
        parts.append(f"{c['rate_hz']:g} Hz ({int(round(base['frames'] * c['rate_hz'] / 25.0))} frames, the same seconds)")
    if "motion" in c:
        parts.append(f"every player walks the BVH file (labelled {c['motion']!r})")
    return "the base (" + scene + ") with " + "; ".join(parts)


def add_study_command(sub) -> None:
    """Register ``workbench study measures|boost`` on the command line's sub-parsers."""
    from workbench.cli_args import nonnegative_int, output_folder, positive_int

    st = sub.add_parser("study", help="the paper's claims as studies: measures (section 4.3), boost (Table 1)",
                        description="measures: the seven histogram measures on real CVH noise, the paper's noise "
                                    "model swept, the histogram's choices. boost: Table 1 of shape / action / "
                                    "action+pose per session (a condition each) and under readings of equation 13.")
    st.add_argument("study", choices=("measures", "boost", "conditions"))
    st.add_argument("sessions", nargs="+", metavar="SESSION", help="sessions (measures, boost) or the output folder "
                    "OUT (conditions)")
    st.add_argument("--out", type=output_folder, default=None, help="folder for the report (markdown) and its figures")
    st.add_argument("--json", action="store_true", help="print the result as one JSON object, last")
    g = st.add_argument_group("conditions")
    g.add_argument("--conditions", default=None, help="comma-separated condition names (default all: "
                   "base, 6 cameras, 8 cameras, 1280x720, heavier matte noise, 12.5 Hz, BVH motion)")
    g.add_argument("--bvh", default=None, help="the BVH file the players act in the 'BVH motion' condition")
    g.add_argument("--players", type=positive_int, default=None, help="players of the base scene (default 2)")
    g.add_argument("--frames", type=positive_int, default=None, help="frames of the base scene at 25 Hz (default 60)")
    g.add_argument("--seed", type=nonnegative_int, default=None, help="seed of the base scene (default 4)")
    g.add_argument("--workers", type=positive_int, default=None, help="processes (default: the cores)")
    st.set_defaults(func=_cmd_study)
