"""The ``workbench`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from workbench.cli_args import (
    executor_spec,
    fraction,
    int_in,
    nonnegative_float,
    nonnegative_int,
    output_folder,
    parse_size,
    port,
    positive_float,
    positive_int,
)
from workbench.errors import DataError

__all__ = ["main"]


def _cmd_library(args) -> int:
    from workbench.library.clips import catalog
    from workbench.library.user import bvh_catalog, user_specs

    user = {s.name: s for s in user_specs()}
    named = args.clips or None
    rows = catalog([c for c in named if c not in user] if named else None) if (not named or
                                                                                 set(named) - set(user)) else []
    bvh_rows = bvh_catalog([user[c] for c in named if c in user] if named else None)
    rows = [{**r, "source_file": r["source"], "source": "derived" if r["derived"] else "deepmimic"} for r in rows]
    if args.selfsim:
        written = _write_selfsim(args.selfsim, Path(args.out), args.rate, args.cycles, args.voxel)
    else:
        written = []
    if args.json:
        rows = rows + bvh_rows
        print(json.dumps(rows if not written else {"clips": rows, "selfsim": written}))
        return 0
    print(f"{'clip':16s} {'frames':>6s} {'rate':>6s} {'secs':>5s} {'loop':5s} {'speed':>6s} {'kind':8s} scissors (frame side)")
    for r in rows:
        kind = "derived" if r["derived"] else "mocap"
        sc = ", ".join(f"{s['frame']} {s['side']}" for s in r["scissors"]) or "-"
        print(f"{r['name']:16s} {r['frames']:6d} {r['rate_hz']:6.1f} {r['seconds']:5.2f} {r['loop']:5s} "
              f"{r['speed_mps']:5.2f}  {kind:8s} {sc}")
    from workbench.library.cli_library import print_rows

    print_rows(bvh_rows)
    print(f"{len(rows)} clips from the installed pybullet_data (+ derived), {len(bvh_rows)} BVH clips of the user's "
          "library. Wrap clips list their unique frames (the file's duplicate last frame is dropped).")
    for w in written:
        print(f"wrote {w['png']}  ({w['clip']}: {w['frames']} frames at {w['rate_hz']:g} Hz, "
              f"dominant period {w['period_frames']} frames)")
    return 0


def _write_selfsim(clips, out: Path, rate: float, cycles: float, voxel: float) -> list[dict]:
    from workbench.library.build import clip_histograms
    from workbench.library.clips import load_clip
    from workbench.library.mocap import resample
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


def _motion_specs(specs) -> tuple:
    """``--motion FILE.bvh[:START:END[:LABEL]]`` values as BvhSpecs (checked to load)."""
    from workbench.library.user import load_spec, parse_motion_spec

    out = tuple(parse_motion_spec(m) for m in specs or ())
    for s in out:
        load_spec(s)  # a file that does not parse or map fails here, before anything is written
    return out


def _cmd_synth(args) -> int:
    import resource
    import time

    from workbench.session.store import check_new_session
    from workbench.synth.generate import SynthParams, synthesize_session
    from workbench.synth.noise import NoiseParams
    from workbench.synth.preview import contact_sheet, summary
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    check_new_session(args.out, args.overwrite)        # before minutes of rendering
    size = (640, 360) if args.small else args.size
    params = SynthParams(
        scene=SceneParams(n_players=args.players, n_frames=args.frames, rate_hz=args.rate, seed=args.seed,
                          out_of_library=args.out_of_library, motions=_motion_specs(args.motion)),
        rig=RigParams(n_cameras=args.cameras, image_size=size, seed=args.seed),
        noise=NoiseParams(seed=args.seed, calib_rms_px=tuple(args.calib_rms), unusable_rate=args.unusable_rate),
        rgb=not args.no_rgb, workers=args.workers, footage_codec=args.footage_codec)
    t0 = time.perf_counter()
    session, timings = synthesize_session(args.out, params, progress=not args.json, overwrite=args.overwrite)
    from workbench.pipeline import record_synth

    record_synth(session, params)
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


def _print_import(imp: dict) -> None:
    """The lines of ``workbench info`` about an imported session's origin."""
    how = "its cameras.toml" if imp.get("manifest") else "its folders"
    print(f"  imported from {imp.get('source')} ({how}): calibration in {imp.get('units')}, up {imp.get('up')}")
    if imp.get("volume"):
        (x0, x1), (y0, y1), (z0, z1) = imp["volume"]
        print(f"  capture volume ({imp.get('volume_source')}): x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}, "
              f"z {z0:.2f}..{z1:.2f} m")
    for name, c in imp.get("cameras", {}).items():
        parts = [f"calibration {Path(str(c.get('calibration'))).name}"]
        if c.get("start"):
            parts.append(f"from footage frame {c['start']}")
        if c.get("conformed"):
            w, h = c["conformed"]["from"]
            parts.append(f"conformed from {w}x{h} ({c['conformed']['kept']:.1%} kept)")
        if c.get("fisheye"):
            parts.append(f"fisheye, undistorted (focal {c['fisheye']['K_fisheye'][0][0]:.1f} -> "
                         f"{c['fisheye']['K'][0][0]:.1f} px)")
        parts.append("plate" if c.get("plate") else "no plate")
        if c.get("mattes"):
            parts.append("mattes")
        print(f"    {name}: {'; '.join(parts)}")
    for w in imp.get("warnings", []):
        print(f"  import warning: {w}")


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
    if info.get("import"):
        _print_import(info["import"])
    print(f"  arrays: {', '.join(info['arrays'])}")
    if info.get("products"):
        print(f"  products: {', '.join(info['products'])}")
    if info.get("stages"):
        print(f"  stages run: {', '.join(info['stages'])}")


def _cmd_info(args) -> int:
    from workbench.session import open_session
    from workbench.synth.preview import summary

    info = summary(open_session(args.session))
    if args.json:
        print(json.dumps(info))
    else:
        _print_info(info)
    return 0


def _memory_limit(args) -> None:
    """``--max-memory GB``: the carving's memory limit, for this process and its workers."""
    import os

    if getattr(args, "max_memory", None) is not None:
        from workbench.reconstruct.budget import MEMORY_ENV

        os.environ[MEMORY_ENV] = repr(float(args.max_memory))


def _writable(session) -> None:
    """Refuse, before any work, a session this command could not commit into."""
    from workbench.session.store import check_writable

    check_writable(session.path)


def _cmd_reconstruct(args) -> int:
    from workbench.executor import get_executor
    from workbench.pipeline import PipelineParams, run_stage
    from workbench.reconstruct.cvh import CVHParams
    from workbench.reconstruct.run import ReconstructParams
    from workbench.session import open_session

    session = open_session(args.session)
    _writable(session)
    _memory_limit(args)
    params = ReconstructParams(
        cvh=CVHParams(voxel=args.voxel, tolerance_px=args.tolerance, min_views=args.min_views,
                      max_rejections=args.max_rejections, exclude_cameras=not args.keep_all_cameras),
        mattes=_mattes_arg(args), eval_every=args.eval_every, exclude=tuple(args.exclude or ()))
    report = run_stage(session, "reconstruct", PipelineParams(reconstruct=params), progress=not args.json,
                       executor=get_executor("local", args.workers))
    if args.json:
        print(json.dumps(report))
        return 0
    if "keying" in report:
        k = report["keying"]
        print(f"keyed {k['camera_frames']} camera-frames in {k['seconds']:.1f} s "
              f"({k['ms_per_camera_frame']:.0f} ms a camera-frame)")
    print(f"reconstructed {report['frames']} frames of {report['session']} from the {report['mattes']} mattes "
          f"in {report['timings_s']['total_s']:.1f} s ({report['timings_s']['cvh_per_frame_s']:.2f} s a frame)")
    for kind in ("conservative", "classic"):
        if kind in report:
            r = report[kind]
            print(f"  {kind:12s} hull: {r['truth_volume_kept'] * 100:5.1f}% of the true body volume kept "
                  f"(median body {r['truth_volume_kept_median_body'] * 100:.1f}%, "
                  f"worst body {r['truth_volume_kept_min_body'] * 100:.1f}%, "
                  f"worst frame {r['truth_volume_kept_min_frame'] * 100:.1f}% at t={r['truth_volume_kept_min_frame_t']}), "
                  f"excess {r['excess_volume_ratio']:.2f}x the true volume, over {r['frames']} frames")
    tr = report["tracks"]
    line = f"  tracks: {tr.get('players', tr.get('n_tracks'))} player tracks"
    for k, label in (("id_switches", "identity switches"), ("fragmented", "fragmented"),
                     ("merged_frames", "merged player-frames")):
        if k in tr:
            line += f", {tr[k]} {label}"
    print(line)
    ce = tr.get("centroid_error_cm")
    if isinstance(ce, dict) and "all" in ce and not (ce["all"].get("3d") or {}).get("n"):
        print("  centroid error: no track was matched to a true body")
    elif isinstance(ce, dict) and "all" in ce:
        a = ce["all"]
        print(f"  centroid error (track vs true volume centroid): median {a['3d']['median']:.1f} cm 3-D, "
              f"{a['horizontal']['median']:.1f} cm on the ground; 95th percentile {a['3d']['p95']:.1f} cm")
    if report.get("excluded_camera_frames"):
        print(f"  cameras left out: {report['excluded_camera_frames']} camera-frames")
    cf = report.get("camera_faults") or {}
    for w in cf.get("detected", []):
        print(f"  camera fault found: {w['camera']} frames {w['start']}-{w['stop'] - 1}")
    for w in cf.get("blurred", []):
        print(f"  motion blur, kept with a wider tolerance: {w['camera']} frames {w['start']}-{w['stop'] - 1}")
    if cf.get("precision") is not None or cf.get("recall") is not None:
        f = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
        print(f"  against the truth's wrong-framing windows: precision {f(cf['precision'])}, recall {f(cf['recall'])} "
              "per camera-frame")
    sized = [r for r in tr["tracks"] if r.get("volume_m3_median") is not None and r["kind"] == "player"]
    if sized:
        v = [r["volume_m3_median"] for r in sized]
        h = [r["height_m_median"] for r in sized]
        print(f"  player tracks' median volume {min(v):.3f}-{max(v):.3f} m3, median height {min(h):.2f}-{max(h):.2f} m "
              "(per track in --json)")
    return 0


def _mattes_arg(args) -> str:
    """The matte source of ``--mattes`` (``--keying`` and ``--true-mattes`` are its aliases)."""
    if getattr(args, "keying", False):
        return "keyed"
    if getattr(args, "true_mattes", False):
        return "true"
    return args.mattes


def _cmd_measures(args) -> int:
    from workbench.executor import get_executor
    from workbench.shape.measures import auc_table, run_measures

    d = run_measures(args.out, seed=args.seed, executor=get_executor("local"))
    if args.json:
        print(json.dumps(d))
    else:
        print(auc_table(d))
        for k in ("figure3", "figure4"):
            if d.get(k):
                print(f"wrote {d[k]}")
    return 0


def _match_params(args):
    from workbench.matching.match import MatchParams
    from workbench.matching.viterbi import METHODS

    methods = METHODS if args.method == "all" else tuple(dict.fromkeys(("shape", "action", "action+pose", args.method)))
    return MatchParams(methods=methods)


def _cmd_match(args) -> int:
    from workbench.pipeline import PipelineParams, run_stage
    from workbench.session import open_session

    session = open_session(args.session)
    _writable(session)
    r = run_stage(session, "match", PipelineParams(match=_match_params(args)), progress=not args.json)
    if args.json:
        print(json.dumps(r))
        return 0
    hits = sum(r["hits"].values())
    print(f"matched {r['tracks']} player tracks of {session.name} against {r['states']} library states "
          f"in {r['seconds']:.1f} s; {hits} key-pose hits; saved as 'matches'")
    return 0


def _cmd_evaluate(args) -> int:
    from workbench.evaluate.judge import JudgeParams, judge_session
    from workbench.evaluate.table import format_table_one, table_one
    from workbench.session import open_session
    from workbench.session.staleness import require_current

    session = open_session(args.session)
    _writable(session)
    if not session.has("matches") or args.rematch:
        from workbench.pipeline import PipelineParams, run_stage

        run_stage(session, "match", PipelineParams(match=_match_params(args)), progress=not args.json)
    require_current(session, "matches", "evaluate", hint=f"`workbench evaluate {args.session} --rematch`")
    judged = judge_session(session, params=JudgeParams(every=args.every))
    table = table_one(judged)
    written = []
    if args.out:
        from workbench.evaluate.figures import write_match_figures

        written = [str(p) for p in write_match_figures(session, args.out)]
        table["figures"] = written
    if args.json:
        print(json.dumps(table))
        return 0
    print(f"Table 1 on {session.name} (automatic judge against the synthetic truth)")
    print(format_table_one(table))
    if written:
        print(f"wrote {len(written)} PNGs into {args.out}")
    return 0


def _cmd_serve(args) -> int:
    from workbench.dashboard.server import serve

    if args.password is not None:
        raise DataError("--password", "a password on the command line is visible to every user in `ps`; give it in "
                                      "$WORKBENCH_DASHBOARD_PASSWORD, with --password-file FILE, or at the prompt")
    return serve(args.session, port=args.port, address=args.address, root=args.root, show=args.show,
                 allow_origin=args.allow_origin, password_file=args.password_file, user=args.user,
                 ssl_certfile=args.ssl_certfile, ssl_keyfile=args.ssl_keyfile, max_failures=args.login_attempts)


def _cmd_run(args) -> int:
    from workbench.executor import get_executor
    from workbench.pipeline import load_params, run_pipeline
    from workbench.session import open_session

    session = open_session(args.session)
    _writable(session)
    _memory_limit(args)
    over = {}
    if args.keying or args.mattes != "auto":
        over.setdefault("reconstruct", {})["mattes"] = _mattes_arg(args)
    if args.tolerance is not None:
        over.setdefault("reconstruct", {}).setdefault("cvh", {})["tolerance_px"] = args.tolerance
    params = load_params(args.params, over)
    log = None if args.json else print
    with get_executor(args.executor, args.workers) as ex:   # a dask client is closed on exit and Ctrl-C
        report = run_pipeline(session, params, from_stage=args.from_stage, out=args.out, executor=ex,
                              progress=not args.json, log=log)
    if args.json:
        print(json.dumps({**(report.get("table") or {"stages": report["stages"]}), "mattes": report["mattes"],
                          "timings_s": report["seconds"]}))
        return 0
    _print_run_summary(report)
    return 0


def _print_run_summary(report: dict) -> None:
    from workbench.evaluate.table import format_table_one

    print(f"mattes: {report.get('mattes')}")
    ran = [k for k, v in report["stages"].items() if v == "ran"]
    skipped = [k for k, v in report["stages"].items() if v.startswith("skipped")]
    print(f"stages run: {', '.join(ran) or 'none'}" + (f"; current, skipped: {', '.join(skipped)}" if skipped else ""))
    rec = report.get("reconstruct")
    if rec and "conservative" in rec:
        c, k = rec["conservative"], rec.get("classic", {})
        print(f"CVH keeps {c['truth_volume_kept'] * 100:.1f}% of the true body volume (classic hull "
              f"{k.get('truth_volume_kept', float('nan')) * 100:.1f}%); tracks: {rec['tracks'].get('id_switches')} "
              f"identity switches, {rec['tracks'].get('merged_frames')} merged frames")
    if report.get("table"):
        print("Table 1 (automatic judge against the synthetic truth):")
        print(format_table_one(report["table"]))
    figs = report.get("figures")
    if figs:
        print(f"figures: {figs.get('index')}")


def _cmd_demo(args) -> int:
    from workbench.demo import demo_synth_params, run_demo

    params = demo_synth_params(players=args.players, frames=args.frames, size=args.size, cameras=args.cameras,
                               seed=args.seed)
    report = run_demo(args.out, params, progress=not args.json, log=None if args.json else print, workers=args.workers,
                      mattes=args.mattes, judge_every=args.judge_every)
    if args.json:
        print(json.dumps({**(report.get("table") or {}), "mattes": report["mattes"], "timings_s": report["seconds"],
                          "peak_rss_mb": report["peak_rss_mb"]}))
        return 0
    _print_run_summary(report)
    sec = report["seconds"]
    print(f"demo finished in {sec['total']:.0f} s (" + ", ".join(f"{k} {v:.0f} s" for k, v in sec.items() if k != "total")
          + f"); peak memory {report['peak_rss_mb']:.0f} MB (largest process)")
    return 0


def _add_mattes_flags(parser) -> None:
    parser.add_argument("--mattes", default="auto", choices=("auto", "keyed", "given", "degraded", "true"),
                        help="mattes to carve (default auto: key the footage when the session has some, else its "
                             "given mattes); degraded / true: the synthetic truth's mattes, for experiments only")
    parser.add_argument("--keying", action="store_true", help="the same as --mattes keyed")


def build_parser() -> argparse.ArgumentParser:
    from workbench.session.video import CODECS

    p = argparse.ArgumentParser(prog="workbench", description="3D action matching workbench "
                                "(Kilner, Guillemaut & Hilton 2009).")
    sub = p.add_subparsers(dest="command", required=True)

    lib = sub.add_parser("library", help="list the motion library; write self-similarity figures; "
                                         "`library add FILE.bvh` adds a BVH clip")
    lib.add_argument("clips", nargs="*", help="clips to list (default: all)")
    lib.add_argument("--json", action="store_true", help="print a JSON list of clips")
    lib.add_argument("--selfsim", nargs="+", metavar="CLIP", help="write KLD self-similarity PNGs of these clips")
    lib.add_argument("--out", default="out/library", help="folder for the PNGs (default out/library)")
    lib.add_argument("--rate", type=positive_float, default=30.0, help="frame rate for --selfsim, Hz (default 30)")
    lib.add_argument("--cycles", type=positive_float, default=3.0, help="cycles of a cyclic clip for --selfsim (default 3)")
    lib.add_argument("--voxel", type=positive_float, default=0.02, help="voxel edge, metres (default 0.02)")
    lib.set_defaults(func=_cmd_library)

    from workbench.limits import MAX_CAMERAS, MAX_PLAYERS, MIN_CAMERAS

    sy = sub.add_parser("synth", help="synthesise a broadcast session with ground truth")
    sy.add_argument("out", help="session folder to create")
    sy.add_argument("--players", type=int_in(1, MAX_PLAYERS), default=12,
                    help="players (default 12; the paper's rugby scene had 29)")
    sy.add_argument("--cameras", type=int_in(MIN_CAMERAS, MAX_CAMERAS), default=12,
                    help="cameras (default 12: half static, half operator)")
    sy.add_argument("--frames", type=positive_int, default=150, help="frames (default 150)")
    sy.add_argument("--rate", type=positive_float, default=25.0, help="frame rate, Hz (default 25)")
    sy.add_argument("--seed", type=nonnegative_int, default=0)
    sy.add_argument("--size", type=parse_size, default=(1920, 1080), help="image size WxH (default 1920x1080)")
    sy.add_argument("--small", action="store_true", help="640x360 images, for fast tests")
    sy.add_argument("--out-of-library", type=fraction, default=0.25, dest="out_of_library",
                    help="fraction of players with actions outside the matching library (default 0.25)")
    sy.add_argument("--motion", action="append", default=None, metavar="FILE.bvh[:START:END[:LABEL]]",
                    help="players act this BVH segment instead of library clips (repeatable; END exclusive; "
                         "LABEL the action for the judge)")
    sy.add_argument("--calib-rms", type=nonnegative_float, nargs=2, default=(1.0, 2.0), metavar=("LO", "HI"), dest="calib_rms",
                    help="reprojection RMS range of the given calibration, px (default 1 2)")
    sy.add_argument("--unusable-rate", type=fraction, default=0.15, dest="unusable_rate",
                    help="probability that a camera has one unusable window (motion blur or wrong framing; "
                         "default 0.15)")
    sy.add_argument("--no-rgb", action="store_true", help="mattes only, no RGB frames")
    sy.add_argument("--footage-codec", choices=sorted(CODECS), default="mjpeg", dest="footage_codec",
                    help="the footage's codec: mjpeg (Motion-JPEG q92 4:2:0, default) or ffv1 (lossless, 4x the "
                         "bytes: to tell the keying's error from the compression's)")
    sy.add_argument("--workers", type=positive_int, default=None, help="render processes (default: the cores)")
    sy.add_argument("--preview", metavar="DIR", help="write a contact sheet PNG into DIR")
    sy.add_argument("--overwrite", action="store_true", help="replace an existing session")
    sy.add_argument("--json", action="store_true", help="print the session summary as JSON")
    sy.set_defaults(func=_cmd_synth)

    rc = sub.add_parser("reconstruct", help="keying, conservative visual hull, meshes and tracks over a session")
    rc.add_argument("session")
    rc.add_argument("--tolerance", type=nonnegative_float, default=3.0, help="CVH tolerance, px (default 3; 0 = classic)")
    rc.add_argument("--voxel", type=positive_float, default=0.02, help="voxel edge, metres (default 0.02)")
    rc.add_argument("--min-views", type=positive_int, default=3, dest="min_views", help="cameras that must see a voxel")
    rc.add_argument("--max-rejections", type=nonnegative_int, default=0, dest="max_rejections",
                    help="cameras allowed to veto a voxel without removing it (default 0, the paper's rule)")
    rc.add_argument("--keep-all-cameras", action="store_true", dest="keep_all_cameras",
                    help="do not leave out inconsistent (wrongly framed) cameras")
    rc.add_argument("--exclude", action="append", metavar="CAMERA[:START[:STOP]]",
                    help="leave a camera out of frames START..STOP-1 (e.g. cam03:10:40; repeatable)")
    _add_mattes_flags(rc)
    rc.add_argument("--true-mattes", action="store_true", dest="true_mattes",
                    help="the same as --mattes true (synthetic sessions)")
    rc.add_argument("--eval-every", type=positive_int, default=10, dest="eval_every", help="frames between truth evaluations")
    rc.add_argument("--workers", type=positive_int, default=None)
    rc.add_argument("--max-memory", type=positive_float, default=None, dest="max_memory", metavar="GB",
                    help="memory the carving may take, GiB (default half the available; $WORKBENCH_MAX_MEMORY_GB)")
    rc.add_argument("--json", action="store_true", help="print the measured figures as one JSON object")
    rc.set_defaults(func=_cmd_reconstruct)

    me = sub.add_parser("measures", help="paper section 4.3: the seven measures against the ground truth (ROC, AUC)")
    me.add_argument("--out", type=output_folder, default=None, help="folder for Figure 3 (Psi matrices) and Figure 4 (ROC) PNGs")
    me.add_argument("--seed", type=nonnegative_int, default=0)
    me.add_argument("--json", action="store_true", help='print {"auc": {...}, ...} as one JSON object')
    me.set_defaults(func=_cmd_measures)

    ma = sub.add_parser("match", help="action matching of every player track (shape / action / action+pose)")
    ma.add_argument("session")
    ma.add_argument("--method", default="all", choices=("shape", "action", "action+pose", "action+pose+smooth", "all"),
                    help="method to run beside the three of Table 1 (default all four)")
    ma.add_argument("--json", action="store_true")
    ma.set_defaults(func=_cmd_match)

    ev = sub.add_parser("evaluate", help="Table 1: judge the matches against the synthetic truth")
    ev.add_argument("session")
    ev.add_argument("--method", default="all", choices=("shape", "action", "action+pose", "action+pose+smooth", "all"),
                    help="methods to match if the session has no matches yet")
    ev.add_argument("--rematch", action="store_true", help="match again first")
    ev.add_argument("--every", type=positive_int, default=10, help="judge every N-th frame (default 10, the paper's)")
    ev.add_argument("--out", type=output_folder, default=None, help="folder for per-track lambda(t) and emission/path PNGs")
    ev.add_argument("--json", action="store_true", help='print {"methods": {...}} as one JSON object')
    ev.set_defaults(func=_cmd_evaluate)

    sv = sub.add_parser("serve", help="the analyst dashboard in the browser (Panel)")
    sv.add_argument("session", help="the session shown first; the browser may open the others under --root")
    sv.add_argument("--port", type=port, default=5006)
    sv.add_argument("--address", default="127.0.0.1",
                    help="listening address (default loopback; any other asks for a password)")
    sv.add_argument("--root", default=None, help="sessions root (default: the session's parent folder)")
    sv.add_argument("--password", default=None, help=argparse.SUPPRESS)   # refused: `ps` shows it
    sv.add_argument("--password-file", default=None, dest="password_file", metavar="FILE",
                    help="file whose first line is the login password on a non-loopback address (default "
                         "$WORKBENCH_DASHBOARD_PASSWORD, else a prompt, else a random one printed at start)")
    sv.add_argument("--user", default="analyst", help="the login's user name (default analyst)")
    sv.add_argument("--login-attempts", type=positive_int, default=5, dest="login_attempts", metavar="N",
                    help="failed logins per client address in 10 minutes before it is refused (default 5)")
    sv.add_argument("--ssl-certfile", default=None, dest="ssl_certfile", metavar="PEM",
                    help="serve HTTPS with this certificate (chain); with --ssl-keyfile")
    sv.add_argument("--ssl-keyfile", default=None, dest="ssl_keyfile", metavar="PEM", help="the certificate's key")
    sv.add_argument("--allow-origin", nargs="*", default=None, dest="allow_origin", metavar="HOST:PORT",
                    help="extra websocket origins (e.g. behind a proxy)")
    sv.add_argument("--show", action="store_true", help="open a browser")
    sv.set_defaults(func=_cmd_serve)

    ru = sub.add_parser("run", help="the whole pipeline over a session; current stages are skipped")
    ru.add_argument("session")
    ru.add_argument("--from", dest="from_stage", default=None,
                    choices=("keying", "reconstruct", "match", "evaluate", "render"), help="force a rerun from this stage")
    ru.add_argument("--params", default=None, help="TOML or YAML file of stage parameters")
    ru.add_argument("--out", type=output_folder, default=None,
                    help="folder for the render stage's figures (no renders without it)")
    _add_mattes_flags(ru)
    ru.add_argument("--tolerance", type=nonnegative_float, default=None, help="CVH tolerance, px")
    ru.add_argument("--executor", type=executor_spec, default="local", help="local (default), serial, dask or dask:ADDRESS")
    ru.add_argument("--workers", type=positive_int, default=None)
    ru.add_argument("--max-memory", type=positive_float, default=None, dest="max_memory", metavar="GB",
                    help="memory the carving may take, GiB (default half the available; $WORKBENCH_MAX_MEMORY_GB)")
    ru.add_argument("--json", action="store_true", help="print Table 1 as one JSON object")
    ru.set_defaults(func=_cmd_run)

    de = sub.add_parser("demo", help="synthesise the default scene, run everything, print Table 1, write figures")
    de.add_argument("out", nargs="?", default="out/demo", help="output folder (default out/demo)")
    de.add_argument("--players", type=int_in(1, MAX_PLAYERS), default=8)
    de.add_argument("--frames", type=positive_int, default=100)
    de.add_argument("--cameras", type=int_in(MIN_CAMERAS, MAX_CAMERAS), default=12)
    de.add_argument("--size", type=parse_size, default=(1920, 1080), help="image size WxH (default 1920x1080)")
    de.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the scene, the rig and the noise (default 0)")
    de.add_argument("--judge-every", type=positive_int, default=10,
                    help="the judge scores every n-th frame (default 10, the paper's)")
    de.add_argument("--workers", type=positive_int, default=None)
    de.add_argument("--mattes", default="keyed", choices=("keyed", "degraded", "true"),
                    help="matte source (default keyed: key the footage of all cameras; degraded / true: the "
                         "synthetic truth's mattes, for experiments)")
    de.add_argument("--json", action="store_true", help="print, last, the JSON of `workbench evaluate --json` with "
                    '"mattes" and "timings_s" per stage')
    de.set_defaults(func=_cmd_demo)

    inf = sub.add_parser("info", help="summarise a session")
    inf.add_argument("session")
    inf.add_argument("--json", action="store_true")
    inf.set_defaults(func=_cmd_info)

    from workbench.render.cli_render import add_render_commands

    add_render_commands(sub)  # render, export
    from workbench.session.cli_recording import add_recording_commands

    add_recording_commands(sub)  # import, export-recording
    from workbench.cli_tracks import add_tracks_command

    add_tracks_command(sub)  # tracks SESSION merge|split|swap|delete|undo|list
    from workbench.cli_batch import add_batch_command

    add_batch_command(sub)  # batch SESSION_OR_GLOB... on one executor (serial, local, dask)
    from workbench.study.cli_study import add_study_command

    add_study_command(sub)  # study measures|boost SESSION...
    from workbench.capture.cli_calibrate import add_calibrate_command

    add_calibrate_command(sub)  # calibrate SESSION | --image FILE --init FILE
    return p


def main(argv=None) -> int:
    """Run one ``workbench`` command; the exit status is returned, never raised.

    Every error takes one path (:func:`workbench.cli_errors.explain`): one line on stderr
    naming the file and field where known, status 2 for bad input, 3 without off-screen
    rendering, 130 for Ctrl-C, 1 for an internal error; no traceback unless
    ``WORKBENCH_TRACEBACK=1``.
    """
    import warnings

    from workbench.cli_errors import explain, show_warning, want_traceback

    warnings.showwarning = show_warning   # "workbench: warning: ...", no source line
    from workbench.interrupts import redeliver_dropped_interrupts

    redeliver_dropped_interrupts()        # a Ctrl-C CPython drops (in a finaliser, an at-fork hook) comes again
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv[:2] == ["library", "add"]:  # its own options (workbench/library/cli_library.py)
            from workbench.library.cli_library import add_parser, run_add

            args = add_parser().parse_args(argv[2:])
            args.func = run_add
        else:
            args = build_parser().parse_args(argv)
    except SystemExit as e:          # argparse: --help (0) or a usage error (2), already printed
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except KeyboardInterrupt:
        print("workbench: interrupted", file=sys.stderr)
        return 130
    try:
        return int(args.func(args) or 0)
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except BrokenPipeError:          # `workbench info s | head`: the reader left; say nothing
        import os

        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 141
    except BaseException as e:       # noqa: BLE001 - the one error path
        status, message = explain(e)
        if want_traceback():
            import traceback

            traceback.print_exc()
        print(f"workbench: {'error: ' if status != 130 else ''}{message}", file=sys.stderr)
        return status


if __name__ == "__main__":
    sys.exit(main())
