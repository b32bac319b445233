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


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"image size must look like 1920x1080, got {text!r}") from None
    if w < 32 or h < 32:
        raise argparse.ArgumentTypeError(f"image size {text!r} is too small")
    return w, h


def _cmd_synth(args) -> int:
    import resource
    import time

    from workbench.synth.generate import SynthParams, synthesize_session
    from workbench.synth.noise import NoiseParams
    from workbench.synth.preview import contact_sheet, summary
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    size = (640, 360) if args.small else args.size
    params = SynthParams(
        scene=SceneParams(n_players=args.players, n_frames=args.frames, rate_hz=args.rate, seed=args.seed,
                          out_of_library=args.out_of_library),
        rig=RigParams(n_cameras=args.cameras, image_size=size, seed=args.seed),
        noise=NoiseParams(seed=args.seed, calib_rms_px=tuple(args.calib_rms)),
        rgb=not args.no_rgb, workers=args.workers)
    t0 = time.perf_counter()
    session, timings = synthesize_session(args.out, params, progress=not args.json, overwrite=args.overwrite)
    info = summary(session)
    if args.preview:
        png = contact_sheet(session, Path(args.preview) / f"{session.name}_contact_sheet.png")
        info["preview"] = str(png)
    peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    info["timings_s"] = {k: round(v, 2) for k, v in timings.items()}
    info["timings_s"]["wall"] = round(time.perf_counter() - t0, 2)
    info["peak_rss_mb"] = round(peak / 1024, 1)
    if args.json:
        print(json.dumps(info))
    else:
        _print_info(info)
        if args.preview:
            print(f"contact sheet: {info['preview']}")
        print(f"synthesised in {info['timings_s']['wall']:.1f} s, peak memory {info['peak_rss_mb']:.0f} MB "
              "(largest process)")
    return 0


def _print_info(info: dict) -> None:
    print(f"session {info['name']} at {info['path']}")
    print(f"  {info['frames']} frames at {info['rate_hz']:g} Hz ({info['duration_s']:.1f} s), "
          f"{info['cameras']} cameras {info['camera_kinds']}, images {info['image_size']}")
    if info.get("players") is not None:
        print(f"  {info['players']} players, {info['referees']} referee(s)")
    if "reprojection_rms_px" in info:
        per = ", ".join(f"{x:.2f}" for x in info["reprojection_rms_px_per_camera"])
        print(f"  calibration given to the pipeline: reprojection RMS {info['reprojection_rms_px']:.2f} px "
              f"(per camera: {per})")
    if "actions" in info:
        acts = ", ".join(f"{k} {v * 100:.0f}%" for k, v in info["actions"].items())
        print(f"  actions (player-frames): {acts}; in the matching library: {info['in_library_fraction'] * 100:.0f}%")
    if "views_per_actor" in info:
        v = info["views_per_actor"]
        print(f"  cameras seeing each actor: min {v['min']}, mean {v['mean']}")
    if "noise" in info:
        n = info["noise"]
        print(f"  mattes: boundary +-{n['boundary_px']} px, shot noise {n['shot_noise']:g}, "
              f"{n['clutter_per_image']:g} clutter blobs/image, {n['phantoms']} phantom volumes")
    if info.get("unusable_windows"):
        for w in info["unusable_windows"]:
            print(f"  unusable: camera {w['camera']} frames {w['start']}-{w['stop'] - 1} ({w['kind']})")
    print(f"  arrays: {', '.join(info['arrays'])}")
    if info.get("products"):
        print(f"  products: {', '.join(info['products'])}")
    if info.get("stages"):
        print(f"  stages run: {', '.join(info['stages'])}")


def _cmd_info(args) -> int:
    from workbench.session.store import open_session
    from workbench.synth.preview import summary

    info = summary(open_session(args.session))
    if args.json:
        print(json.dumps(info))
    else:
        _print_info(info)
    return 0


def _cmd_reconstruct(args) -> int:
    from workbench.reconstruct.cvh import CVHParams
    from workbench.reconstruct.run import ReconstructParams, reconstruct_session
    from workbench.session.store import open_session

    session = open_session(args.session)
    mattes = "keyed" if args.keying else ("true" if args.true_mattes else "degraded")
    params = ReconstructParams(
        cvh=CVHParams(voxel=args.voxel, tolerance_px=args.tolerance, min_views=args.min_views,
                      max_rejections=args.max_rejections, exclude_cameras=not args.keep_all_cameras),
        mattes=mattes, eval_every=args.eval_every)
    report = reconstruct_session(session, params, progress=not args.json, workers=args.workers)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"reconstructed {report['frames']} frames of {report['session']} from the {mattes} mattes "
          f"in {report['timings_s']['total_s']:.1f} s ({report['timings_s']['cvh_per_frame_s']:.2f} s a frame)")
    for kind in ("conservative", "classic"):
        if kind in report:
            r = report[kind]
            print(f"  {kind:12s} hull: {r['truth_volume_kept'] * 100:5.1f}% of the true body volume kept "
                  f"(median body {r['truth_volume_kept_median_body'] * 100:.1f}%, worst {r['truth_volume_kept_min_body'] * 100:.1f}%), "
                  f"excess {r['excess_volume_ratio']:.2f}x the true volume, over {r['frames']} frames")
    tr = report["tracks"]
    line = f"  tracks: {tr.get('players', tr.get('n_tracks'))} player tracks"
    for k, label in (("id_switches", "identity switches"), ("fragmented", "fragmented"),
                     ("merged_frames", "merged player-frames")):
        if k in tr:
            line += f", {tr[k]} {label}"
    print(line)
    ce = tr.get("centroid_error_cm")
    if isinstance(ce, dict) and "all" in ce:
        a = ce["all"]
        print(f"  centroid error (track vs true volume centroid): median {a['3d']['median']:.1f} cm 3-D, "
              f"{a['horizontal']['median']:.1f} cm on the ground; 95th percentile {a['3d']['p95']:.1f} cm")
    if report.get("excluded_camera_frames"):
        print(f"  cameras left out as inconsistent: {report['excluded_camera_frames']} camera-frames")
    return 0


def _cmd_measures(args) -> int:
    from workbench.shape.measures import auc_table, run_measures

    d = run_measures(args.out, seed=args.seed)
    if args.json:
        print(json.dumps(d))
    else:
        print(auc_table(d))
        for k in ("figure3", "figure4"):
            if d.get(k):
                print(f"wrote {d[k]}")
    return 0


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

    sy = sub.add_parser("synth", help="synthesise a broadcast session with ground truth")
    sy.add_argument("out", help="session folder to create")
    sy.add_argument("--players", type=int, default=12, help="players (default 12; the paper's rugby scene had 29)")
    sy.add_argument("--cameras", type=int, default=12, help="cameras (default 12: half static, half operator)")
    sy.add_argument("--frames", type=int, default=150, help="frames (default 150)")
    sy.add_argument("--rate", type=float, default=25.0, help="frame rate, Hz (default 25)")
    sy.add_argument("--seed", type=int, default=0)
    sy.add_argument("--size", type=_parse_size, default=(1920, 1080), help="image size WxH (default 1920x1080)")
    sy.add_argument("--small", action="store_true", help="640x360 images, for fast tests")
    sy.add_argument("--out-of-library", type=float, default=0.25, dest="out_of_library",
                    help="fraction of players with actions outside the matching library (default 0.25)")
    sy.add_argument("--calib-rms", type=float, nargs=2, default=(1.0, 2.0), metavar=("LO", "HI"), dest="calib_rms",
                    help="reprojection RMS range of the given calibration, px (default 1 2)")
    sy.add_argument("--no-rgb", action="store_true", help="mattes only, no RGB frames")
    sy.add_argument("--workers", type=int, default=None, help="render processes (default: the cores)")
    sy.add_argument("--preview", metavar="DIR", help="write a contact sheet PNG into DIR")
    sy.add_argument("--overwrite", action="store_true", help="replace an existing session")
    sy.add_argument("--json", action="store_true", help="print the session summary as JSON")
    sy.set_defaults(func=_cmd_synth)

    rc = sub.add_parser("reconstruct", help="keying, conservative visual hull, meshes and tracks over a session")
    rc.add_argument("session")
    rc.add_argument("--tolerance", type=float, default=3.0, help="CVH tolerance, px (default 3; 0 = classic)")
    rc.add_argument("--voxel", type=float, default=0.02, help="voxel edge, metres (default 0.02)")
    rc.add_argument("--min-views", type=int, default=3, dest="min_views", help="cameras that must see a voxel")
    rc.add_argument("--max-rejections", type=int, default=0, dest="max_rejections",
                    help="cameras allowed to veto a voxel without removing it (default 0, the paper's rule)")
    rc.add_argument("--keep-all-cameras", action="store_true", dest="keep_all_cameras",
                    help="do not leave out inconsistent (wrongly framed) cameras")
    rc.add_argument("--keying", action="store_true", help="key mattes from the footage first and carve those")
    rc.add_argument("--true-mattes", action="store_true", dest="true_mattes", help="carve the exact mattes (synthetic)")
    rc.add_argument("--eval-every", type=int, default=10, dest="eval_every", help="frames between truth evaluations")
    rc.add_argument("--workers", type=int, default=None)
    rc.add_argument("--json", action="store_true", help="print the measured figures as one JSON object")
    rc.set_defaults(func=_cmd_reconstruct)

    me = sub.add_parser("measures", help="paper section 4.3: the seven measures against the ground truth (ROC, AUC)")
    me.add_argument("--out", default=None, help="folder for Figure 3 (Psi matrices) and Figure 4 (ROC) PNGs")
    me.add_argument("--seed", type=int, default=0)
    me.add_argument("--json", action="store_true", help='print {"auc": {...}, ...} as one JSON object')
    me.set_defaults(func=_cmd_measures)

    inf = sub.add_parser("info", help="summarise a session")
    inf.add_argument("session")
    inf.add_argument("--json", action="store_true")
    inf.set_defaults(func=_cmd_info)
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
