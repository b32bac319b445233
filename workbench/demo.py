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

import json
import time
from pathlib import Path

from workbench.report import write_figures  # noqa: F401 - its old import path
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


def run_demo(out, params: SynthParams = DEMO_SYNTH, progress: bool = True, log=print, workers: int | None = None,
             mattes: str = "keyed", judge_every: int = 10) -> dict:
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
    judge_every : int
        The judge scores every n-th frame (10, the paper's; a short scene is judged more
        often to have enough player-frames).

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
    from workbench.synth.cached import synthesize_cached

    t0 = time.perf_counter()
    log = log or (lambda *a, **k: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spath = out / "session"
    want = json.loads(json.dumps(_synth_doc(params)))
    sc, rig = params.scene, params.rig
    session, synth_s = synthesize_cached(
        spath, params, "demo_params", want, progress=progress, log=log, label="synth",
        what=f"{sc.n_players} players, {rig.n_cameras} cameras {rig.image_size[0]}x{rig.image_size[1]}, "
             f"{sc.n_frames} frames")
    seconds = {} if synth_s is None else {"synth": synth_s}
    from workbench.evaluate.judge import JudgeParams
    from workbench.reconstruct.run import ReconstructParams

    report = run_pipeline(session, PipelineParams(reconstruct=ReconstructParams(mattes=mattes),
                                                  judge=JudgeParams(every=judge_every)), out=out,
                          executor=get_executor("local", workers),
                          progress=progress, log=log)
    seconds.update(report["seconds"])
    seconds["total"] = round(time.perf_counter() - t0, 2)
    report["seconds"] = seconds
    peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    report["peak_rss_mb"] = round(peak / 1024, 1)
    return report


def _synth_doc(params: SynthParams) -> dict:
    from workbench.records import record_doc

    return record_doc(params)
