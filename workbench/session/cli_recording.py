"""The ``workbench import`` and ``workbench export-recording`` commands (registered by :mod:`workbench.cli`).

::

    workbench import SOURCE SESSION [--units m|cm|mm] [--up AXIS] [--ground G] [--volume X0 X1 Y0 Y1 Z1]
                     [--rate HZ] [--min-views N] [--image-size WxH] [--frames N] [--dry-run] [--overwrite]
                     [--json]
    workbench export-recording SESSION OUT [--layout workbench|pose2sim] [--mattes] [--overwrite] [--json]

What ``import`` infers (up axis, units, ground, volume, frame rate) is said on stderr, one
line each (``warning:`` first when it may well be wrong); ``--json`` prints
``{"cameras", "frames", "image_size", "units", "up", "volume", ...}`` as the last line of
stdout. Bad input prints one line naming the file and field and exits with status 2;
nothing is written then.
"""

from __future__ import annotations

import json
import sys
import time

__all__ = ["add_recording_commands"]

_IMPORT_HELP = """\
SOURCE is a folder with a cameras.toml manifest; or one subfolder per camera holding one
footage video (or numbered images), an optional plate (background.* or plate.*) and one
OpenCV calibration file (XML, YAML or JSON; or a calibration/ folder of per-frame files);
or a Pose2Sim-style project: videos/ with one video per camera (or images/<camera>/ of
numbered images), one rig calibration in calibration/ or the folder (Pose2Sim / anipose /
FreeMoCap TOML, EasyMocap's intri.yml + extri.yml, or a Qualisys .qca.txt) whose cameras are
the videos' names, and optionally plates/<camera>.png and mattes/<camera>/*.png (or mask/).

cameras.toml:
  units = "mm"                      # optional (m, cm, mm); else inferred and said
  up = "-z"                         # optional: the calibration axis that points up
  rate_hz = 50                      # optional; else the videos'
  ground = 0.0                      # optional: the floor on the up axis, calibration units
  volume = [-5, 5, -4, 4, 2.5]      # optional: X0 X1 Y0 Y1 Z1, world metres; else inferred
  min_views = 3                     # optional: cameras that must see the inferred volume
  image_size = [1920, 1080]         # optional: the session's (default the smallest; others scaled, cropped)
  frames = 300                      # optional: the session's length (default: the frames all cameras have)
  calibration = "Calib.toml"        # optional: a rig file for the cameras that name none
  [[camera]]
  name = "cam1"
  footage = "cam1/video.avi"        # a video, a glob of numbered images, or their folder
  plate = "cam1/background.avi"     # optional: the empty scene (video or image)
  calibration = "cam1/config.xml"   # one file, a glob of one file per frame, or a rig file
  calibration_name = "cam_0"        # optional: the camera's name in the rig file
  mattes = "cam1/mattes/*.png"      # optional: mattes instead of keying (all cameras or none)
  kind = "operator"                 # optional: static or operator (default from the calibration)
  start = 12                        # optional: its footage frame that is the session's frame 0 (sync)
"""


def _cmd_import(args) -> int:
    from workbench.session.recording import import_recording

    t0 = time.perf_counter()
    _, report = import_recording(args.source, args.session, units=args.units, up=args.up, ground=args.ground,
                                 volume=args.volume, rate_hz=args.rate, min_views=args.min_views,
                                 image_size=args.image_size, frames=args.frames, overwrite=args.overwrite,
                                 log=lambda line: print(line, file=sys.stderr), dry_run=args.dry_run)
    report["seconds"] = round(time.perf_counter() - t0, 2)
    if args.json:
        print(json.dumps(report))
        return 0
    (x0, x1), (y0, y1), (_, z1) = report["volume"]
    into = "(dry run: nothing written)" if report["dry_run"] else f"into {report['session']}"
    print(f"{'would import' if report['dry_run'] else 'imported'} {len(report['cameras'])} cameras x "
          f"{report['frames']} frames ({report['image_size'][0]}x{report['image_size'][1]}, {report['rate_hz']:g} Hz) "
          f"{into} in {report['seconds']:.1f} s")
    print(f"  calibration in {report['units']}, up {report['up']}; capture volume ({report['volume_source']}) "
          f"x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}, z 0..{z1:.2f} m")
    if report["plates"]:
        print(f"  plates: {', '.join(report['plates'])}")
    if report["starts"]:
        print(f"  in step from footage frames: {', '.join(f'{n} {s}' for n, s in report['starts'].items())}")
    if report["dry_run"]:
        for n, how in report["footage"].items():
            print(f"  {n}: footage {how.replace('copied', 'to be copied').replace('re-encoded', 'to be re-encoded')}")
    if report["mattes"]:
        print("  mattes imported (reconstruct carves them; --keying keys the footage instead)")
    return 0


def _cmd_export_recording(args) -> int:
    from workbench.session.model import open_session
    from workbench.session.recording import export_recording

    info = export_recording(open_session(args.session), args.out, mattes=args.mattes, overwrite=args.overwrite,
                            layout=args.layout)
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"wrote {len(info['cameras'])} cameras x {info['frames']} frames to {info['folder']} "
          f"({info['bytes'] / 1e6:.1f} MB: footage, calibrations, {'mattes, ' if info['mattes'] else ''}manifest)")
    if info["skipped"]:
        print(f"  left out: {'; '.join(f'{n} ({w})' for n, w in info['skipped_why'].items())}")
    return 0


def add_recording_commands(sub) -> None:
    """Add ``import`` and ``export-recording`` to the ``workbench`` sub-command parser ``sub``."""
    import argparse

    from workbench.cli_args import parse_size, positive_float, positive_int
    from workbench.session.world import AXES, UNITS

    im = sub.add_parser("import", help="make a session from a recording: footage, plates, OpenCV or rig calibrations",
                        description=_IMPORT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    im.add_argument("source", help="the recording folder")
    im.add_argument("session", help="the session folder to create")
    im.add_argument("--units", choices=list(UNITS), default=None,
                    help="units of the calibration (default: the manifest's, else inferred from the rig's size)")
    im.add_argument("--up", choices=list(AXES), default=None,
                    help="calibration axis that points up, e.g. --up=-z (default: inferred from the cameras)")
    im.add_argument("--ground", type=float, default=None,
                    help="the floor's coordinate on the up axis, calibration units (default 0: the calibration plane)")
    im.add_argument("--volume", type=float, nargs=5, default=None, metavar=("X0", "X1", "Y0", "Y1", "Z1"),
                    help="capture volume in world metres (default: the ground seen by --min-views cameras, to 2.5 m)")
    im.add_argument("--rate", type=positive_float, default=None, help="frame rate, Hz (default: the manifest's, the videos')")
    im.add_argument("--min-views", type=positive_int, default=None, dest="min_views",
                    help="cameras that must see the inferred volume (default 3)")
    im.add_argument("--image-size", type=parse_size, default=None, dest="image_size", metavar="WxH",
                    help="the session's image size (default: the manifest's, else the cameras' smallest width and "
                         "height); cameras of another size are scaled and centre-cropped to it, intrinsics included")
    im.add_argument("--frames", type=positive_int, default=None,
                    help="the session's length, frames (default: the manifest's, else as long as every camera has "
                         "footage from its start)")
    im.add_argument("--overwrite", action="store_true", help="replace an existing session")
    im.add_argument("--dry-run", action="store_true", dest="dry_run",
                    help="check every file and say what would be imported and inferred; write nothing")
    im.add_argument("--json", action="store_true", help="print the import summary as JSON (last line)")
    im.set_defaults(func=_cmd_import)

    ex = sub.add_parser("export-recording", help="write a session as a recording folder (footage, plates, "
                                                 "calibrations, manifest; no truth)")
    ex.add_argument("session")
    ex.add_argument("out", help="folder to create")
    ex.add_argument("--layout", choices=("workbench", "pose2sim"), default="workbench",
                    help="workbench: cameras.toml and a folder per camera; pose2sim: videos/, calibration/Calib.toml "
                         "(static cameras only), plates/, mattes/ as Pose2Sim, anipose and FreeMoCap lay a project out")
    ex.add_argument("--mattes", action="store_true", help="also write the session's mattes (PNG per frame)")
    ex.add_argument("--overwrite", action="store_true", help="replace a previous export")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(func=_cmd_export_recording)
