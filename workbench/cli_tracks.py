"""The ``workbench tracks`` command: list and correct a session's tracks (registered by :mod:`workbench.cli`).

::

    workbench tracks SESSION list                 the tracks and the corrections log
    workbench tracks SESSION merge A B            track B is the same person as A (A takes B's frames)
    workbench tracks SESSION split A T            track A is two people: frames T on become a new track
    workbench tracks SESSION swap A B T           A and B exchange identities from frame T on
    workbench tracks SESSION delete A             track A is spurious
    workbench tracks SESSION undo                 undo the last correction
    ... [--json]

A, B are track identities (as ``list`` and the dashboard show them), T a frame. Each
correction is :func:`workbench.reconstruct.tracks.correct_tracks`, the dashboard's own: the
tracks are saved at once as a new version (the voxels kept), the correction is logged in
the tracks document with what undoes it, and the matches made from the old tracks become
stale (``workbench match SESSION`` brings them up to date; renders and ``evaluate``
refuse them until then). Bad input (no such track, a frame outside the session, a damaged
or cut-short tracks document) prints one line naming the file and field and exits with
status 2, leaving the session untouched.
"""

from __future__ import annotations

import json

from workbench.cli_args import nonnegative_int

__all__ = ["add_tracks_command"]

_OPS = ("list", "merge", "split", "swap", "delete", "undo")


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
    tracks = track_voxels(session).tracks
    log = corrections(session)
    summary = tracks.summary()
    if as_json:
        print(json.dumps({"session": str(session.path), "tracks_version": session.version("tracks"), **summary,
                          "corrections": log}))
        return 0
    print(f"{summary['n_tracks']} tracks over {summary['n_frames']} frames in {session.name} "
          f"(tracks v{session.version('tracks')})")
    print(f"{'id':>4s} {'kind':6s} {'observed':>8s} {'bridged':>7s} {'held':>5s} {'merged':>6s}")
    for r in summary["tracks"]:
        print(f"{r['id']:4d} {r['kind']:6s} {r['observed']:8d} {r['bridged']:7d} {r['held']:5d} {r['merged']:6d}")
    if log:
        print(f"{len(log)} correction(s):")
        for e in log:
            print(f"  {e.get('time', '')}  {e.get('description') or e['kind']}")
    return 0


def _cmd_tracks(args) -> int:
    from workbench.reconstruct.tracks import correct_tracks, undo_correction
    from workbench.session import open_session
    from workbench.session.store import check_writable

    session = open_session(args.session)
    if args.op == "list":
        return _list(session, args.json)
    check_writable(session.path)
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

    tr = sub.add_parser("tracks", help="list and correct the tracks (merge, split, swap, delete, undo)",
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
            "undo": ("undo the last correction", [])}
    for op in _OPS:
        help_, positionals = spec[op]
        p = ops.add_parser(op, help=help_, description=help_)
        for name, kw, h in positionals:
            p.add_argument(name, help=h, metavar=name.upper(), **kw)
        p.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                       help="print the result as one JSON object")
    tr.set_defaults(func=_cmd_tracks)
