"""The ``workbench study`` command: the paper's claims as studies (registered by :mod:`workbench.cli`).

::

    workbench study measures SESSION... [--out DIR] [--json]   section 4.3 on CVH noise, the model swept
    workbench study boost SESSION... [--out DIR] [--json]      Table 1 under conditions, readings of eq. 13

SESSION: reconstructed (``measures``) or matched (``boost``) synthetic sessions. ``--out``
gets a markdown report (``measures.md`` / ``boost.md``) and its figures; ``--json`` prints
the result as one JSON object, last. A session without its tracks, matches or truth is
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


def _cmd_study(args) -> int:
    from workbench.executor import get_executor

    log = None if args.json else print
    if args.study == "measures":
        from workbench.study.measures import run_study_measures

        d = run_study_measures(_sessions(args.sessions, "tracks"), out=args.out, executor=get_executor("local"),
                               log=log)
        if args.json:
            print(json.dumps(d))
        else:
            _print_auc(d)
    else:
        from workbench.study.boost import run_study_boost
        from workbench.study.report import conditions_table

        d = run_study_boost(_sessions(args.sessions, "matches"), out=args.out, executor=get_executor("local"), log=log)
        print(json.dumps(d) if args.json else conditions_table(d))
    if args.out and not args.json:
        print(f"report: {d['files']['report']}")
    return 0


def add_study_command(sub) -> None:
    """Register ``workbench study measures|boost`` on the command line's sub-parsers."""
    from workbench.cli_args import output_folder

    st = sub.add_parser("study", help="the paper's claims as studies: measures (section 4.3), boost (Table 1)",
                        description="measures: the seven histogram measures on real CVH noise, the paper's noise "
                                    "model swept, the histogram's choices. boost: Table 1 of shape / action / "
                                    "action+pose per session (a condition each) and under readings of equation 13.")
    st.add_argument("study", choices=("measures", "boost"))
    st.add_argument("sessions", nargs="+", metavar="SESSION")
    st.add_argument("--out", type=output_folder, default=None, help="folder for the report (markdown) and its figures")
    st.add_argument("--json", action="store_true", help="print the result as one JSON object, last")
    st.set_defaults(func=_cmd_study)
