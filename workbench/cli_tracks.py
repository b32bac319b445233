"""The ``workbench tracks`` command: list and correct a session's tracks (registered by :mod:`workbench.cli`).

::

    workbench tracks SESSION list                 the tracks and the corrections log
    workbench tracks SESSION merge A B            track B is the same person as A (A takes B's frames)
    workbench tracks SESSION split A T            track A is two people: frames T on become a new track
    workbench tracks SESSION swap A B T           A and B exchange identities from frame T on
    workbench tracks SESSION delete A             track A is spurious
    workbench tracks SESSION undo                 undo the last correction
    workbench tracks SESSION classify [--set ID=CLASS ...]
                                                  classify the tracks as player, ball or clutter
                                                  (CLASS: player, ball, clutter, or auto to clear)
    ... [--json]

A, B are track identities (as ``list`` and the dashboard show them), T a frame. Each
correction is :func:`workbench.reconstruct.tracks.correct_tracks`, the dashboard's own: the
tracks are saved at once as a new version (the voxels kept), the correction is logged in
the tracks document with what undoes it, and the matches made from the old tracks become
stale (``workbench match SESSION`` brings them up to date; renders and ``evaluate``
refuse them until then). Bad input (no such track, a frame outside the session, a damaged
or cut-short tracks document) prints one line naming the file and field and exits with
status 2, leaving the session untouched.

``classify`` classifies every track again (:func:`workbench.reconstruct.tracks.classify_session`,
the analyst's overrides kept) and shows each track's class, the classifier's and why;
``--set ID=CLASS`` is the analyst's override of one track
(:func:`~workbench.reconstruct.tracks.set_track_class`), a correction like the others
(logged, undone by ``undo``). Only ``player`` tracks are matched: clutter gets no proxy. On
a synthetic session the output also scores the classifier against the truth.
"""

from __future__ import annotations

import json

from workbench.cli_args import nonnegative_int

__all__ = ["add_tracks_command"]

_OPS = ("list", "merge", "split", "swap", "delete", "undo", "classify")


def _class_setting(text: str) -> tuple[int, str | None]:
    """``ID=CLASS`` of ``--set``: (track id, class or None for ``auto``)."""
    import argparse

    from workbench.reconstruct.track_class import CATEGORIES

    tid, eq, cls = text.partition("=")
    if not eq or not tid.strip().isdigit() or cls.strip() not in (*CATEGORIES, "auto"):
        raise argparse.ArgumentTypeError(f"{text!r} is not ID=CLASS with CLASS one of {', '.join(CATEGORIES)} or auto")
    cls = cls.strip()
    return int(tid), None if cls == "auto" else cls


def _check_args(session, args) -> None:
    """Track identities and the frame against the session, before anything is written."""
    from workbench.errors import DataError
    from workbench.reconstruct.tracks import track_voxels

    if not session.has("tracks"):
        raise DataError(session.session_file, "the session has no tracks (field 'products.tracks'); "
                                              f"run `workbench reconstruct {session.path}` first")
    tracks = track_voxels(session).tracks          # a damaged or cut-short document fails here, naming its file
    ids = [int(i) for i in tracks.ids]
    where = session.file("tracks", verify=False)
    for flag in ("a", "b"):
        tid = getattr(args, flag, None)
        if tid is not None and tid not in ids:
            raise DataError(where, f"field 'ids' has no track {tid} (track {flag.upper()} of `tracks {args.op}`); "
                                   f"the tracks are {', '.join(map(str, ids)) or 'none'}")
    t = getattr(args, "t", None)
    if t is not None and not 0 <= t < session.n_frames:
        raise DataError(session.session_file, f"frame {t} is outside the session's frames 0-{session.n_frames - 1} "
                                              "(field 'n_frames')")


def _stale_note(session) -> tuple[list, str]:
    from workbench.session.staleness import stale_inputs

    stale = [p for p in ("matches",) if session.has(p) and stale_inputs(session, p)]
    note = f"; the matches are now stale: run `workbench match {session.path}`" if stale else ""
    return stale, note


def _list(session, as_json: bool) -> int:
    from workbench.reconstruct.tracks import corrections, track_voxels

    if not session.has("tracks"):
        from workbench.errors import DataError

        raise DataError(session.session_file, "the session has no tracks (field 'products.tracks'); "
                                              f"run `workbench reconstruct {session.path}` first")
    from workbench.reconstruct.tracks import load_track_classes

    tracks = track_voxels(session).tracks
    log = corrections(session)
    summary = tracks.summary()
    classes = load_track_classes(session)
    for r in summary["tracks"]:
        r["class"] = classes[r["id"]].category
    if as_json:
        print(json.dumps({"session": str(session.path), "tracks_version": session.version("tracks"), **summary,
                          "corrections": log}))
        return 0
    print(f"{summary['n_tracks']} tracks over {summary['n_frames']} frames in {session.name} "
          f"(tracks v{session.version('tracks')})")
    print(f"{'id':>4s} {'kind':6s} {'observed':>8s} {'bridged':>7s} {'held':>5s} {'merged':>6s}  class")
    for r in summary["tracks"]:
        print(f"{r['id']:4d} {r['kind']:6s} {r['observed']:8d} {r['bridged']:7d} {r['held']:5d} {r['merged']:6d}  "
              f"{r['class']}")
    if log:
        print(f"{len(log)} correction(s):")
        for e in log:
            print(f"  {e.get('time', '')}  {e.get('description') or e['kind']}")
    return 0


def _truth_score(session, classes: dict) -> dict | None:
    """The classifier against the truth of a synthetic session (None on a recording)."""
    from workbench.reconstruct.track_truth import evaluate_track_classes, true_track_roles
    from workbench.reconstruct.tracks import track_voxels
    from workbench.session.truth import SessionTruth

    try:
        truth = SessionTruth(session)
    except KeyError:
        return None
    roles = true_track_roles(track_voxels(session).tracks, truth.truth.root, [a.role for a in truth.actors],
                             session.meta.get("phantoms", []), getattr(truth.truth, "ball", None))
    return {"roles": {str(k): v for k, v in roles.items()}, **evaluate_track_classes(classes, roles)}


def _classify(session, args) -> int:
    from workbench.errors import DataError
    from workbench.reconstruct.tracks import classify_session, load_track_classes, set_track_class

    _check_args(session, args)
    ids = [int(i) for i in load_track_classes(session)]
    for tid, _ in args.set or []:
        if tid not in ids:
            raise DataError(session.file("tracks", verify=False),
                            f"field 'ids' has no track {tid} (`tracks classify --set {tid}=...`); "
                            f"the tracks are {', '.join(map(str, ids)) or 'none'}")
    done = []
    if args.set:
        for tid, cls in args.set:
            done.append(set_track_class(session, tid, cls))
        classes = load_track_classes(session)
    else:
        classes = classify_session(session)
    stale, note = _stale_note(session)
    score = _truth_score(session, classes)
    counts = {c: sum(k.category == c for k in classes.values()) for c in ("player", "ball", "clutter")}
    if args.json:
        print(json.dumps({"session": str(session.path), "tracks_version": session.version("tracks"), "counts": counts,
                          "classes": [c.as_dict() for c in classes.values()],
                          "set": [r.as_dict() for r in done], "stale": stale, "truth": score}))
        return 0
    for r in done:
        print(r.description)
    print(f"{len(classes)} tracks in {session.name}: {counts['player']} player, {counts['ball']} ball, "
          f"{counts['clutter']} clutter (tracks v{session.version('tracks')}){note}")
    print(f"{'id':>4s} {'class':8s} {'auto':8s} reason")
    for c in classes.values():
        shown = c.category + ("*" if c.override is not None else "")
        print(f"{c.track_id:4d} {shown:8s} {c.auto:8s} {c.reason}")
    if any(c.override is not None for c in classes.values()):
        print("* the analyst's class (`--set ID=auto` gives the track back to the classifier)")
    if score is not None:
        wrong = ", ".join(f"{w['id']} ({w['role']}: {w['class']})" for w in score["wrong"]) or "none"
        print(f"against the truth: {score['correct']}/{score['n']} tracks classed as expected; wrong: {wrong}")
    return 0


def _cmd_tracks(args) -> int:
    from workbench.reconstruct.tracks import correct_tracks, undo_correction
    from workbench.session import open_session
    from workbench.session.store import check_writable

    session = open_session(args.session)
    if args.op == "list":
        return _list(session, args.json)
    check_writable(session.path)
    if args.op == "classify":
        return _classify(session, args)
    if args.op == "undo":
        if session.has("tracks"):
            _check_args(session, args)
        r = undo_correction(session)
    else:
        _check_args(session, args)
        r = correct_tracks(session, args.op, args.a, getattr(args, "b", None), getattr(args, "t", None))
    stale, note = _stale_note(session)
    if args.json:
        print(json.dumps({"session": str(session.path), **r.as_dict(), "tracks_version": session.version("tracks"),
                          "stale": stale}))
    else:
        print(f"{r.description}; saved as tracks v{session.version('tracks')}{note}")
    return 0


def add_tracks_command(sub) -> None:
    """Register ``workbench tracks`` on the command line's sub-parsers."""
    import argparse

    tr = sub.add_parser("tracks", help="list, correct and classify the tracks (merge, split, swap, delete, undo, classify)",
                        description="List a session's tracks, or correct them as the dashboard does: the tracks are saved "
                                    "at once (the correction logged, undoable) and the matches made from the old "
                                    "ones become stale until `workbench match`. A and B are track ids (see `list`), "
                                    "T a frame.")
    tr.add_argument("session")
    tr.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ops = tr.add_subparsers(dest="op", metavar="{" + ",".join(_OPS) + "}", required=True)
    track = dict(type=nonnegative_int)
    frame = dict(type=nonnegative_int)
    spec = {"list": ("the tracks and the corrections log", []),
            "merge": ("track B is the same person as A: A takes B's frames, B goes",
                      [("a", track, "the track that stays"), ("b", track, "the track merged into A")]),
            "split": ("track A is two people: frames T on become a new track",
                      [("a", track, "the track to split"), ("t", frame, "first frame of the new track")]),
            "swap": ("A and B exchange identities from frame T on",
                     [("a", track, "a track"), ("b", track, "the other track"), ("t", frame, "first frame swapped")]),
            "delete": ("track A is spurious (a phantom, a steward, a duplicate)", [("a", track, "the track")]),
            "undo": ("undo the last correction", []),
            "classify": ("classify the tracks as player, ball or clutter (only players are matched); "
                         "--set ID=CLASS is the analyst's class of a track", [])}
    for op in _OPS:
        help_, positionals = spec[op]
        p = ops.add_parser(op, help=help_, description=help_)
        for name, kw, h in positionals:
            p.add_argument(name, help=h, metavar=name.upper(), **kw)
        if op == "classify":
            p.add_argument("--set", action="append", type=_class_setting, metavar="ID=CLASS",
                           help="the analyst's class of track ID: player, ball, clutter, or auto (the classifier's); "
                                "repeatable, each one a correction that `undo` takes back")
        p.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                       help="print the result as one JSON object")
    tr.set_defaults(func=_cmd_tracks)
