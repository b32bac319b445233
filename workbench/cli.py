"""The ``workbench`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from workbench.errors import DataError

__all__ = ["main"]


def _cmd_library(args) -> int:
    from workbench.library.mocap import catalog

    rows = catalog(args.clips or None)
    if args.selfsim:
        written = _write_selfsim(args.selfsim, Path(args.out), args.rate, args.cycles, args.voxel)
    else:
        written = []
    if args.json:
        print(json.dumps(rows if not written else {"clips": rows, "selfsim": written}))
        return 0
    print(f"{'clip':16s} {'frames':>6s} {'rate':>6s} {'secs':>5s} {'loop':5s} {'speed':>6s} {'kind':8s} scissors (frame side)")
    for r in rows:
        kind = "derived" if r["derived"] else "mocap"
        sc = ", ".join(f"{s['frame']} {s['side']}" for s in r["scissors"]) or "-"
        print(f"{r['name']:16s} {r['frames']:6d} {r['rate_hz']:6.1f} {r['seconds']:5.2f} {r['loop']:5s} "
              f"{r['speed_mps']:5.2f}  {kind:8s} {sc}")
    print(f"{len(rows)} clips from the installed pybullet_data (+ derived). Wrap clips list their unique frames "
          "(the file's duplicate last frame is dropped).")
    for w in written:
        print(f"wrote {w['png']}  ({w['clip']}: {w['frames']} frames at {w['rate_hz']:g} Hz, "
              f"dominant period {w['period_frames']} frames)")
    return 0


def _write_selfsim(clips, out: Path, rate: float, cycles: float, voxel: float) -> list[dict]:
    from workbench.library.build import clip_histograms
    from workbench.library.mocap import load_clip, resample
    from workbench.plots import save_matrix_png
    from workbench.shape.evaluate import dominant_period, self_similarity

    written = []
    for name in clips:
        c = load_clip(name)
        dur = cycles * c.duration if c.loop == "wrap" else None
        seq = resample(c, rate, duration=dur)
        H = clip_histograms(seq, voxel=voxel)
        S = self_similarity(H, "kld")
        period = dominant_period(S) if c.loop == "wrap" else -1
        marks = [(f"dominant period {period} frames", [period, -period])] if period > 0 else None
        png = save_matrix_png(
            out / f"selfsim_{name}.png", S,
            title=f"{name}: symmetric KLD self-similarity ({seq.n_frames} frames at {rate:g} Hz, "
                  f"{voxel * 100:g} cm voxels)",
            xlabel="frame", ylabel="frame", colorbar="symmetric KLD (nats)", marks=marks)
        written.append({"clip": name, "png": str(png), "frames": seq.n_frames, "rate_hz": rate,
                        "period_frames": period})
    return written


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="workbench", description="3D action matching workbench "
                                "(Kilner, Guillemaut & Hilton 2009).")
    sub = p.add_subparsers(dest="command", required=True)

    lib = sub.add_parser("library", help="list the motion library; write self-similarity figures")
    lib.add_argument("clips", nargs="*", help="clips to list (default: all)")
    lib.add_argument("--json", action="store_true", help="print a JSON list of clips")
    lib.add_argument("--selfsim", nargs="+", metavar="CLIP", help="write KLD self-similarity PNGs of these clips")
    lib.add_argument("--out", default="out/library", help="folder for the PNGs (default out/library)")
    lib.add_argument("--rate", type=float, default=30.0, help="frame rate for --selfsim, Hz (default 30)")
    lib.add_argument("--cycles", type=float, default=3.0, help="cycles of a cyclic clip for --selfsim (default 3)")
    lib.add_argument("--voxel", type=float, default=0.02, help="voxel edge, metres (default 0.02)")
    lib.set_defaults(func=_cmd_library)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except DataError as e:
        print(f"workbench: error: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(f"workbench: error: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
