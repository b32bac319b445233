"""The ``workbench render`` and ``workbench export`` commands (registered by :mod:`workbench.cli`).

::

    workbench render SESSION --camera C --frame T --out PNG [--kind split|cvh|proxies|overlay|virtual|original|matte]
                     [--method action+pose] [--layout diagonal|quadrants] [--crop players] [--size WxH]
                     [--azimuth DEG --elevation DEG --distance M] [--true-camera] [--json]
    workbench export SESSION --out DIR [--glb] [--ply] [--method action+pose] [--frames A:B]

``--camera`` takes a camera name or index, or ``best`` (the camera showing the players
best at that frame, :func:`workbench.render.split.pick_camera`); ``--kind virtual``
needs no camera. Errors (no such camera, a camera with a NaN, no matches, no GL library)
print one line naming what is wrong and exit with status 2 (bad input) or 3 (off-screen
rendering unavailable).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from workbench.cli_args import frame_range, nonnegative_int, output_folder, output_png, parse_size, positive_float

__all__ = ["add_render_commands"]


_NEEDS = {"cvh": "tracks", "original": None, "matte": None}   # kind -> product it reads (default: matches)


def _check_current(session, kind: str, command: str) -> None:
    """Refuse to draw products made from inputs that changed since (a re-match is due)."""
    from workbench.session.staleness import require_current

    name = _NEEDS.get(kind, "matches")
    if name is not None:
        require_current(session, name, command)


def _check_frame(session, frame: int) -> None:
    from workbench.errors import DataError

    if not 0 <= frame < session.n_frames:
        raise DataError(session.session_file, f"--frame {frame} is outside the session's frames 0-{session.n_frames - 1}")


def _offscreen_error(e) -> int:
    print(f"workbench: error: {e}", file=sys.stderr)
    return 3


def _cmd_render(args) -> int:
    from workbench.render.offscreen import OffscreenUnavailable
    from workbench.render.split import pick_camera, render_view
    from workbench.session import open_session

    session = open_session(args.session)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"{out}: exists; pass --overwrite to replace it")
    _check_frame(session, args.frame)
    _check_current(session, args.kind, "render")
    t0 = time.perf_counter()
    camera = args.camera
    if args.kind == "virtual":
        camera = None
    elif camera is None:
        print("workbench: error: --camera is needed for --kind " + args.kind, file=sys.stderr)
        return 2
    elif camera == "best":
        camera = pick_camera(session, args.frame, args.method)
    elif camera.isdigit() and camera not in session.camera_names:
        camera = int(camera)
    virtual = {k: v for k, v in (("azimuth_deg", args.azimuth), ("elevation_deg", args.elevation),
                                 ("distance", args.distance)) if v is not None}
    try:
        img = render_view(session, camera, args.frame, args.kind, method=args.method, size=args.size,
                          layout=args.layout, true_camera=args.true_camera, crop=args.crop, path=args.out,
                          **virtual)
    except OffscreenUnavailable as e:
        return _offscreen_error(e)
    sec = time.perf_counter() - t0
    info = {"png": str(args.out), "kind": args.kind, "frame": args.frame,
            "camera": session.camera_names[camera] if isinstance(camera, int) else camera,
            "size": [int(img.shape[1]), int(img.shape[0])], "seconds": round(sec, 2)}
    if args.json:
        print(json.dumps(info))
    else:
        cam = f" camera {info['camera']}" if info["camera"] is not None else ""
        print(f"wrote {args.out} ({args.kind},{cam} frame {args.frame}, {img.shape[1]}x{img.shape[0]}) "
              f"in {sec:.1f} s")
    return 0


def _cmd_export(args) -> int:
    from workbench.render.proxies import export_glb, export_ply, glb_animation_summary, session_proxies
    from workbench.session import open_session

    session = open_session(args.session)
    _check_current(session, "proxies", "export")
    glb, ply = args.glb, args.ply
    if not glb and not ply:
        glb = ply = True
    frames = None
    if args.frames is not None:
        a, b = args.frames
        if a >= session.n_frames:
            from workbench.errors import DataError

            raise DataError(session.session_file, f"--frames {a}:{b} starts after the session's last frame "
                                                  f"{session.n_frames - 1}")
        frames = range(max(a, 0), min(b, session.n_frames))
    t0 = time.perf_counter()
    prox = session_proxies(session, args.method, frames=frames)
    out = Path(args.out)
    info = {"session": session.name, "method": args.method, "players": [int(i) for i in prox.track_ids],
            "frames": int(prox.n_frames)}
    if glb:
        path = export_glb(prox, out / f"{session.name}_proxies.glb", name=f"{session.name} {args.method}")
        summ = glb_animation_summary(path)
        info["glb"] = {"path": str(path), "bytes": path.stat().st_size, "duration_s": round(summ["duration_s"], 4),
                       "channels": summ["channels"], "nodes": summ["nodes"]}
    if ply:
        paths = export_ply(prox, out / "ply")
        info["ply"] = {"folder": str(out / "ply"), "files": len(paths) - 1, "index": str(paths[-1])}
    info["seconds"] = round(time.perf_counter() - t0, 2)
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"proxies of {len(prox.track_ids)} players over {prox.n_frames} frames ({args.method})")
    if "glb" in info:
        g = info["glb"]
        print(f"  wrote {g['path']} ({g['bytes'] / 1e6:.1f} MB, {g['duration_s']:.2f} s animation, "
              f"{g['channels']} channels): File > Import > glTF 2.0 in Blender, or any glTF viewer")
    if "ply" in info:
        print(f"  wrote {info['ply']['files']} PLY meshes (one per frame, all players) in {info['ply']['folder']}, "
              f"index {info['ply']['index']}")
    print(f"  in {info['seconds']:.1f} s")
    return 0


def add_render_commands(sub) -> None:
    """Add ``render`` and ``export`` to the ``workbench`` sub-command parser ``sub``."""
    from workbench.render.split import KINDS, LAYOUTS

    rn = sub.add_parser("render", help="render a view of a frame off screen: split image, CVH, proxies, overlay, "
                                       "virtual view")
    rn.add_argument("session")
    rn.add_argument("--camera", default=None, help="camera name or index, or 'best' (not needed for --kind virtual)")
    rn.add_argument("--frame", type=nonnegative_int, required=True)
    rn.add_argument("--out", type=output_png, required=True, help="PNG to write")
    rn.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    rn.add_argument("--kind", choices=KINDS, default="split")
    rn.add_argument("--method", default="action+pose", help="matching method of the proxies (default action+pose)")
    rn.add_argument("--layout", choices=LAYOUTS, default="diagonal", help="split layout (default diagonal)")
    rn.add_argument("--crop", choices=["players"], default=None, help="zoom on the players in view")
    rn.add_argument("--size", type=parse_size, default=None, help="output WxH (default the camera's image size)")
    rn.add_argument("--azimuth", type=float, default=None,
                    help="virtual view: direction to the camera, degrees about +Z from +X (default -90)")
    rn.add_argument("--elevation", type=float, default=None, help="virtual view: degrees above the pitch (default 25)")
    rn.add_argument("--distance", type=positive_float, default=None, help="virtual view: metres (default: fit the players)")
    rn.add_argument("--true-camera", action="store_true", dest="true_camera",
                    help="render through the true calibration (synthetic sessions)")
    rn.add_argument("--json", action="store_true")
    rn.set_defaults(func=_cmd_render)

    ex = sub.add_parser("export", help="export the proxies: one animated glTF (GLB) and per-frame PLY meshes")
    ex.add_argument("session")
    ex.add_argument("--out", type=output_folder, required=True, help="folder")
    ex.add_argument("--glb", action="store_true", help="write <session>_proxies.glb")
    ex.add_argument("--ply", action="store_true", help="write ply/proxies_NNNN.ply and ply/proxies.json")
    ex.add_argument("--method", default="action+pose")
    ex.add_argument("--frames", type=frame_range, default=None, help="start:stop (default all)")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(func=_cmd_export)
