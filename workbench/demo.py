"""``workbench demo``: synthesise the default scene, run the whole pipeline, write the figures.

What a new user runs first. The demo scene (:data:`DEMO_SYNTH`) is the default broadcast
scene made small enough to go end to end in a few minutes on two cores; everything else
(calibration and matte noise, phantoms, unusable windows, out-of-library players) is as in
``workbench synth``. Footage is rendered for every camera and the pipeline keys it (the
``keying`` stage), as it would an analyst's recording: Table 1 is on keyed mattes. The
output folder gets the session (``OUT/session``), the figures and an ``index.md`` that says
what each figure is; rerunning reuses what is current.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from pathlib import Path

import numpy as np

from workbench.synth.generate import SynthParams
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams

__all__ = ["DEMO_SYNTH", "demo_synth_params", "write_figures", "run_demo"]


def demo_synth_params(players: int = 8, frames: int = 100, size=(1920, 1080), cameras: int = 12,
                      seed: int = 0) -> SynthParams:
    """The demo scene: the default rig (1080p) and noise, fewer players and frames.

    Footage (RGB) is rendered for every camera: the demo keys it, so its mattes come from
    the footage as a recording's would (the degraded truth mattes are stored too, for
    ``--mattes degraded``). 720p images are not a cheaper choice: the calibration and
    matte errors are 1-2 px at any resolution, so coarser pixels carve a fatter hull
    (median single-player component 0.58 m3 at 720p against 0.30 m3 at 1080p, measured
    on the degraded mattes) and a slower one.
    """
    return SynthParams(scene=SceneParams(n_players=players, n_frames=frames, seed=seed),
                       rig=RigParams(n_cameras=cameras, image_size=tuple(size), seed=seed),
                       noise=NoiseParams(seed=seed), rgb_cameras=None)


DEMO_SYNTH = demo_synth_params()


def _measures(out: Path) -> dict:
    """Section 4.3 figures, cached by parameters (they depend on the library only)."""
    from workbench.library.build import LibraryParams, cache_dir
    from workbench.shape.measures import MeasureParams, run_measures

    # hashlib, not hash(): str hashes are salted per process, so the old key never hit again
    key = f"{LibraryParams().key()}-{hashlib.sha1(repr(MeasureParams()).encode()).hexdigest()[:10]}"
    cdir = cache_dir() / "measures" / key
    if not (cdir / "measures.json").exists():
        tmp = cdir.with_name(cdir.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        from workbench.executor import get_executor

        d = run_measures(tmp, executor=get_executor("local"))
        for k in ("figure3", "figure4"):
            if d.get(k):
                d[k] = Path(d[k]).name
        (tmp / "measures.json").write_text(json.dumps(d))
        shutil.rmtree(cdir, ignore_errors=True)
        tmp.rename(cdir)
    d = json.loads((cdir / "measures.json").read_text())
    for k in ("figure3", "figure4"):
        if d.get(k):
            shutil.copy(cdir / d[k], out / d[k])
            d[k] = str(out / d[k])
    return d


def _best_tracks(session, n: int) -> list[int]:
    """Track ids to show: long-observed player tracks, most scissor hits first."""
    from workbench.matching.match import load_matches

    m = load_matches(session)
    score = [(m.observed(t).mean() > 0.8, len(m.hits(t)), -int(t)) for t in m.track_ids]
    order = np.argsort([-(a * 100 + b) for a, b, _ in score], kind="stable")
    return [int(m.track_ids[i]) for i in order[:n]]


def write_figures(session, out, camera: str | None = None, frame: int | None = None, tracks: int = 3,
                  animation_frames: int | None = 50) -> dict:
    """Write the demo's figures into ``out`` and an ``index.md`` describing them.

    Parameters
    ----------
    session : Session
        Matched (and, for Figure 2 and the judge, synthetic).
    out : path-like
    camera : str, optional
        Camera of the split comparison image (default: the first operator camera).
    frame : int, optional
        Frame of the split image and of Figure 2 (default: the middle).
    tracks : int
        Tracks that get Figure 6 (emission + paths) and lambda(t) plots.
    animation_frames : int, optional
        Frames in the proxy animation, spread over the sequence (default 50; None: all).

    Returns
    -------
    dict
        figure name -> path (and a few figures' numbers).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = session.n_frames // 2 if frame is None else int(frame)
    written: dict = {}
    entries: list[tuple[str, str]] = []
    # the section 4.3 evaluation maps over processes: before this process renders anything
    ms = _measures(out)
    written["figure3"], written["figure4"] = ms.get("figure3"), ms.get("figure4")
    auc = ", ".join(f"{k} {v:.3f}" for k, v in ms["auc"].items())
    entries.append((Path(ms["figure3"]).name, "Figure 3: Psi similarity matrices of the seven measures for a noisy "
                    "library sequence against the library, beside the ground truth (section 4.3)."))
    entries.append((Path(ms["figure4"]).name, f"Figure 4: ROC curves of the seven measures; AUC {auc}."))
    synthetic = session.has("truth_root")
    if synthetic:
        from workbench.render.figures import figure2

        f2 = figure2(session, out / "figure2_cvh.png", t=t)
        written["figure2"] = f2["png"]
        entries.insert(0, ("figure2_cvh.png", f"Figure 2: one player at frame {t}, the classic visual hull beside the "
                        f"conservative one over the true body (red); kept {f2['kept']['classic'] * 100:.0f}% vs "
                        f"{f2['kept']['conservative'] * 100:.0f}% of the body."))
    from workbench.evaluate.figures import write_match_figures
    from workbench.matching.match import load_matches

    m = load_matches(session)
    ids = _best_tracks(session, tracks)
    sub = [p for p in write_match_figures(session, out, matches=m, track_ids=ids)]
    for p in sub:
        p = Path(p)
        tid = p.stem.split("_")[1]
        if p.name.startswith("emission"):
            entries.append((p.name, f"Figure 6: track {tid}, crop of the emission matrix (clips the paths visit) "
                            "with the Viterbi paths without (left) and with (right) the key-pose boost; cyan "
                            "marks library scissor states."))
        else:
            entries.append((p.name, f"Figure 5: track {tid}, the key-pose score lambda(t) with the detector's "
                            "left / right hits; dotted lines are the truth's scissor poses."))
    written["figure6"] = [str(p) for p in sub]
    written.update(_renders(session, out, camera, t, entries, animation_frames))
    index = ["# Demo figures", "", f"Session `{session.name}` ({session.n_frames} frames, {session.n_cameras} "
             f"cameras). Each file and what it shows:", ""]
    index += [f"- `{name}`: {text}" for name, text in entries]
    if session.has("table1"):
        from workbench.evaluate.table import format_table_one

        index += ["", "## Table 1 (automatic judge against the synthetic truth)", "", "```",
                  format_table_one(session.json("table1")), "```"]
    (out / "index.md").write_text("\n".join(index) + "\n")
    written["index"] = str(out / "index.md")
    return written


def _renders(session, out: Path, camera, t: int, entries: list, animation_frames) -> dict:
    """Split comparison image, a proxy animation (GIF) from a virtual view, the animated GLB."""
    from workbench.render.proxies import export_glb, session_proxies
    from workbench.render.split import pick_camera, render_view

    written = {}
    proxies = session_proxies(session, "action+pose")
    cam = pick_camera(session, t, proxies=proxies) if camera is None else camera
    name = session.camera_names[cam] if isinstance(cam, (int, np.integer)) else str(cam)
    png = out / "split.png"
    render_view(session, cam, t, "split", proxies=proxies, path=png)
    written["split"] = str(png)
    entries.append(("split.png", f"Figure 1 style split comparison, camera {name}, frame {t}: original image, "
                    "matte, conservative visual hull and the matched proxies (action + pose), labelled by track."))
    ov = out / "overlay.png"
    render_view(session, cam, t, "overlay", proxies=proxies, crop="players", path=ov)
    written["overlay"] = str(ov)
    entries.append(("overlay.png", f"The proxies drawn over camera {name}'s frame {t} in its exact view "
                    "(given calibration), zoomed on the players."))
    gif, tid, n = _follow_animation(session, out / "proxies.gif", proxies, animation_frames)
    written["animation"] = str(gif)
    entries.append(("proxies.gif", f"Track {tid} followed over {n} frames by a virtual camera at 9 m: its matched "
                    "proxy (action + pose) inside its conservative visual hull (translucent), neighbours as they "
                    "pass; in time with the footage."))
    glb = export_glb(proxies, out / "proxies.glb")
    written["glb"] = str(glb)
    entries.append(("proxies.glb", "The same proxies as one animated glTF 2.0 binary: open it in Blender or a "
                    "browser glTF viewer (one node per player and link, TRS channels per frame)."))
    return written


def _follow_animation(session, path: Path, proxies, n_frames: int | None, track_id: int | None = None,
                      size=(960, 540), distance_m: float = 9.0, progress: bool = True) -> tuple[Path, int, int]:
    """A GIF of one track followed by a virtual camera, its proxy inside its CVH.

    Returns
    -------
    (path, track id, frames)
    """
    from PIL import Image
    from scipy.ndimage import gaussian_filter1d

    from workbench.matching.match import load_matches
    from workbench.render.camera_view import orbit_camera
    from workbench.render.split import virtual_view

    m = load_matches(session)
    tid = _best_tracks(session, 1)[0] if track_id is None else int(track_id)
    pos = gaussian_filter1d(m.position(tid), 3.0, axis=0, mode="nearest")  # a steady camera
    T = session.n_frames
    n = min(T, n_frames or T)
    frames = np.unique(np.linspace(0, T - 1, n).round().astype(int))
    from tqdm import tqdm

    images = []
    for f in tqdm(frames, desc="animation", unit="frame", disable=not progress):
        cam = orbit_camera([pos[f, 0], pos[f, 1], 0.9], distance_m, -90.0, 12.0, size=size, fov_deg=35.0)
        img, _ = virtual_view(session, int(f), camera=cam, proxies=proxies, show_cvh=True)
        images.append(Image.fromarray(img))
    step = (T - 1) / max(len(frames) - 1, 1)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * step / session.rate_hz),
                   loop=0, optimize=True)
    return path, tid, len(frames)


def run_demo(out, params: SynthParams = DEMO_SYNTH, progress: bool = True, log=print, workers: int | None = None,
             mattes: str = "keyed") -> dict:
    """Synthesise (or reuse) the demo session under ``out/session``, run the pipeline, write figures.

    Parameters
    ----------
    out : path-like
    params : SynthParams
    progress : bool
    log : callable or None
    workers : int, optional
        Processes (default: the cores).
    mattes : {'keyed', 'degraded', 'true'}
        Matte source (:func:`~workbench.reconstruct.sources.matte_source`); the truth's mattes
        are for experiments.

    Returns
    -------
    dict
        The pipeline report (``mattes``, ``stages``, ...) plus ``table`` (Table 1),
        ``seconds`` (per stage: ``synth`` when it ran, ``keying``, ``reconstruct``,
        ``match``, ``evaluate``, ``render``, and ``total``) and ``peak_rss_mb``.
    """
    import resource

    from workbench.executor import get_executor
    from workbench.pipeline import PipelineParams, run_pipeline
    from workbench.session import open_session
    from workbench.synth.generate import synthesize_session

    t0 = time.perf_counter()
    log = log or (lambda *a, **k: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spath = out / "session"
    want = json.loads(json.dumps(_synth_doc(params)))
    session = None
    if (spath / "session.json").exists():
        try:
            s = open_session(spath)
            if s.meta.get("demo_params") == want:
                session = s
                log(f"[synth] reusing {spath}")
        except Exception as e:  # noqa: BLE001 - a damaged old demo session is re-made, and said so
            log(f"[synth] {spath} cannot be reused ({e}); synthesising again")
    seconds = {}
    if session is None:
        log(f"[synth] {params.scene.n_players} players, {params.rig.n_cameras} cameras "
            f"{params.rig.image_size[0]}x{params.rig.image_size[1]}, {params.scene.n_frames} frames")
        ts = time.perf_counter()
        session, _ = synthesize_session(spath, params, progress=progress, overwrite=True)
        session.meta["demo_params"] = want
        session.save()
        seconds["synth"] = round(time.perf_counter() - ts, 2)
    from workbench.reconstruct.run import ReconstructParams

    report = run_pipeline(session, PipelineParams(reconstruct=ReconstructParams(mattes=mattes)), out=out, executor=get_executor("local", workers),
                          progress=progress, log=log)
    seconds.update(report["seconds"])
    seconds["total"] = round(time.perf_counter() - t0, 2)
    report["seconds"] = seconds
    peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    report["peak_rss_mb"] = round(peak / 1024, 1)
    return report


def _synth_doc(params: SynthParams) -> dict:
    import dataclasses

    return dataclasses.asdict(params)
