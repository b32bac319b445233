"""``workbench library add FILE.bvh``: a user's BVH clip into the library folder.

Registered from :func:`workbench.cli.main` (``library add`` is dispatched here before the
``library`` listing's own arguments are parsed); this module does not import the CLI, whose
error path (:func:`workbench.cli_errors.explain`) reports what :func:`run_add` raises.
"""

from __future__ import annotations

import argparse
import json

__all__ = ["add_parser", "run_add", "print_rows"]


def add_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="workbench library add",
                                description="add a BVH clip to the user's motion library "
                                            "($WORKBENCH_LIBRARY, default ~/.local/share/workbench/library)")
    p.add_argument("file", help="the .bvh file")
    p.add_argument("--name", default=None, help="clip name (default: the file name)")
    p.add_argument("--label", default=None, help="the action it shows, for the judge (default: the name)")
    p.add_argument("--range", default=None, dest="frames", metavar="A:B",
                   help="frames of the file to keep, B exclusive (default all)")
    p.add_argument("--units", default=None, help="m, cm, mm, in, cmu or metres per unit (default: from the height)")
    p.add_argument("--up", default=None, choices=("y", "z"), help="the file's up axis (default: from the rest pose)")
    p.add_argument("--json", action="store_true", help="print the clip's catalogue row as JSON")
    return p


def print_rows(rows: list) -> None:
    """The BVH clips of a catalogue, one line each."""
    for r in rows:
        sc = ", ".join(f"{s['frame']} {s['side']}" for s in r["scissors"]) or "-"
        print(f"{r['name']:16s} {r['frames']:6d} {r['rate_hz']:6.1f} {r['seconds']:5.2f} {r['loop']:5s} "
              f"{r['speed_mps']:5.2f}  {'bvh':8s} {sc}   (label {r['label']!r}, {r['joints']} joints)")


def run_add(args) -> int:
    """Add the clip (``args`` from :func:`add_parser`); errors are raised as DataError."""
    from workbench.library.user import add_bvh

    row = add_bvh(args.file, name=args.name, label=args.label, frames=args.frames, units=args.units, up=args.up)
    if args.json:
        print(json.dumps(row))
        return 0
    sc = ", ".join(f"frame {s['frame']} {s['side']} foot forward ({abs(s['separation_m']):.2f} m)"
                   for s in row["scissors"]) or "none (not a gait)"
    print(f"{'replaced' if row['replaced'] else 'added'} {row['name']!r} (action {row['label']!r}) in "
          f"{row['file']}: {row['frames']} frames at {row['rate_hz']:g} Hz, {row['loop']}, "
          f"{row['speed_mps']:.2f} m/s; scissors: {sc}")
    print(f"  {row['notes']}")
    return 0
