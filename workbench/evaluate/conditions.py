"""The harder conditions of ``study boost``: one small base scene and its variants.

Each condition is a change to the base scene's synthesis parameters (fewer cameras, smaller
images, heavier matte noise, a lower frame rate, motion from another mocap source); the
sessions are made with :func:`condition_params` and the pipeline (``workbench run``), then
``workbench study boost`` reads them (:mod:`workbench.study.boost`). Here, not in
``workbench.study``, because only ``evaluate/`` and the app may import the generator.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

__all__ = ["CONDITIONS", "BASE", "condition_params", "condition_reconstruct", "condition_doc", "make_condition",
           "make_conditions"]

CONDITIONS = {
    "base": {},
    "6 cameras": {"exclude": ("cam01", "cam03", "cam05", "cam07", "cam09", "cam11")},
    "8 cameras": {"exclude": ("cam01", "cam04", "cam07", "cam10")},
    "1280x720": {"size": (1280, 720)},
    "heavier matte noise": {"noise": {"boundary_px": (2, 4), "holes_per_player": 1.5, "hole_px": (2.0, 6.0),
                                      "clutter_per_image": 6.0, "shot_noise": 1e-3}},
    "12.5 Hz": {"rate_hz": 12.5},
    "BVH motion": {"motion": "walk"},
}
"""Conditions, as changes to the base scene (:func:`condition_params`): ``exclude``, cameras of
the base session's 12 left out of its reconstruction (:func:`condition_reconstruct`: the same
scene and mattes seen by 6 or 8 of the cameras, static and operator alike), ``size``,
``noise`` (:class:`~workbench.synth.noise.NoiseParams` fields), ``rate_hz``, ``motion`` (the
players walk a public Mixamo BVH walk, ``test_freebvh.bvh`` of bvhtoolbox 0.1.3, labelled
``walk``: in-library action, another motion source than the library's DeepMimic clips)."""


BASE = {"players": 2, "frames": 60, "cameras": 12, "size": (1920, 1080), "seed": 4, "out_of_library": 0.0}
"""The base scene of ``workbench study conditions``: tests/test_cvh_matching.py's (2 players,
12 cameras at 1920 x 1080, 60 frames at 25 Hz, seed 4, every action in the library), the
smallest scene on which the paper's methods work on CVH volumes (there: shape 16, action 21,
action+pose 21 of 24 in-library player-frames, judged every 5th frame)."""


def condition_params(name: str, players: int = 5, frames: int = 50, cameras: int = 12, size=(1920, 1080),
                     seed: int = 3, bvh=None, out_of_library: float = 0.25, workers: int | None = None):
    """The synthesis parameters of a condition (:data:`CONDITIONS`) of a small base scene.

    Parameters
    ----------
    name : str
        A key of :data:`CONDITIONS`.
    players, frames, cameras, size, seed
        The base scene (mattes only, no footage; no unusable windows, so every condition
        sees the same players).
    bvh : path-like, optional
        The BVH file of the ``motion`` condition.
    out_of_library : float
        Share of the players' segments that act out-of-library actions
        (:class:`~workbench.synth.scene.SceneParams`).
    workers : int, optional
        The generator's processes.

    Returns
    -------
    SynthParams
    """
    from workbench.synth.generate import SynthParams
    from workbench.synth.noise import NoiseParams
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    if name not in CONDITIONS:
        raise KeyError(f"unknown condition {name!r}; one of {', '.join(CONDITIONS)}")
    c = CONDITIONS[name]
    rate = c.get("rate_hz", 25.0)
    n_frames = int(round(frames * rate / 25.0))    # the same seconds at every rate
    if n_frames < 1:
        raise ValueError(f"frames: {frames} frames at 25 Hz are none at {rate:g} Hz (condition {name!r}); "
                         f"give at least {next(f for f in range(1, 100_000) if round(f * rate / 25.0) >= 1)}")
    motions = ()
    if "motion" in c:
        if bvh is None:
            raise ValueError(f"condition {name!r} needs a BVH file (bvh=)")
        motions = (f"{bvh}:::{c['motion']}",)
    scene = SceneParams(n_players=players, n_frames=n_frames, seed=seed, rate_hz=rate, motions=motions,
                        out_of_library=out_of_library)
    rig = RigParams(n_cameras=c.get("cameras", cameras), image_size=tuple(c.get("size", size)), seed=seed)
    noise = NoiseParams(seed=seed, unusable_rate=0.0, **c.get("noise", {}))
    return SynthParams(scene=scene, rig=rig, noise=noise, rgb=False, workers=workers)


def condition_reconstruct(name: str, mattes: str = "degraded"):
    """The reconstruction parameters of a condition: the base's, with its ``exclude`` cameras
    left out of every frame.

    Returns
    -------
    ReconstructParams
    """
    from workbench.reconstruct.run import ReconstructParams

    if name not in CONDITIONS:
        raise KeyError(f"unknown condition {name!r}; one of {', '.join(CONDITIONS)}")
    return ReconstructParams(mattes=mattes, exclude=tuple(CONDITIONS[name].get("exclude", ())))


def condition_doc(name: str, base: dict = BASE, bvh=None) -> dict:
    """What makes a condition's session (JSON-ready): its synthesis and reconstruction
    parameters. A cached session is reused only when its ``study_condition_doc`` equals it."""
    import dataclasses

    from workbench.records import record_doc

    params = condition_params(name, bvh=bvh, **base)
    doc = {"name": name, "base": {k: list(v) if isinstance(v, tuple) else v for k, v in base.items()},
           "synth": record_doc(dataclasses.replace(params, workers=None)),
           "reconstruct": condition_reconstruct(name).as_dict()}
    return json.loads(json.dumps(doc, default=str))


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def make_condition(out, name: str, base: dict = BASE, bvh=None, workers: int | None = None,
                   log=None) -> dict:
    """Synthesise (or reuse) one condition's session under ``out/<slug>`` and run the pipeline on it.

    The session is made by the generator with :func:`condition_params` (mattes only, no
    footage) and carved on its degraded mattes with :func:`condition_reconstruct`; the
    pipeline judges every frame. A session whose stored ``study_condition_doc``
    (:func:`condition_doc`) is the wanted one is reused, and the pipeline then skips its
    current stages, so a second run costs seconds.

    Parameters
    ----------
    out : path-like
        The folder of the condition sessions.
    name : str
        A key of :data:`CONDITIONS`.
    base : dict
        The base scene (:data:`BASE`'s keys).
    bvh : path-like, optional
        The BVH file of the motion condition.
    workers : int, optional
        Processes of the generator and of the pipeline's stages.
    log : callable, optional

    Returns
    -------
    dict
        ``name``, ``session`` (path), ``made`` (bool: made now), ``derived`` (bool: made now by
        copying the base session's synthesis, :func:`~workbench.synth.cached.derive_cached`: a
        condition with the base's synthesis parameters, the 6- and 8-camera ones, when
        ``out/base`` holds the base session), ``seconds`` (``synth`` or ``derive`` when it ran,
        then the pipeline's stages) and ``reconstruct`` (the pipeline's reconstruction summary:
        hull kept, tracks).
    """
    from workbench.evaluate.judge import JudgeParams
    from workbench.executor import get_executor
    from workbench.pipeline import PipelineParams, run_pipeline
    from workbench.synth.cached import derive_cached, synthesize_cached

    log = log or (lambda *a, **k: None)
    want = condition_doc(name, base, bvh)
    path = Path(out) / _slug(name)
    params = condition_params(name, bvh=bvh, workers=workers, **base)
    made = None
    if name != "base" and want["synth"] == condition_doc("base", base, bvh)["synth"]:
        # the base scene carved from fewer cameras: the base session's synthesis, copied
        made = derive_cached(path, Path(out) / _slug("base"), params, "study_condition_doc", want,
                             meta={"study_condition": name}, log=log, label=name)
    derived = made is not None
    if made is None:
        made = synthesize_cached(path, params, "study_condition_doc", want, meta={"study_condition": name},
                                 log=log, label=name)
    session, synth_s = made
    seconds = {} if synth_s is None else {("derive" if derived else "synth"): synth_s}
    rep = run_pipeline(session, PipelineParams(reconstruct=condition_reconstruct(name), judge=JudgeParams(every=1)),
                       executor=get_executor("local", workers), progress=False, log=None)
    seconds.update(rep.get("seconds", {}))
    log(f"[{name}] " + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items()))
    return {"name": name, "session": str(path), "made": synth_s is not None,
            "derived": derived and synth_s is not None, "seconds": seconds, "reconstruct": rep.get("reconstruct")}


def make_conditions(out, names=None, base: dict = BASE, bvh=None, workers: int | None = None, executor=None,
                    log=None) -> list:
    """Every condition's session (:func:`make_condition`), one task per condition on ``executor``.

    Parameters
    ----------
    out : path-like
    names : sequence of str, optional
        Keys of :data:`CONDITIONS` (default: all, base first).
    executor : workbench.executor.Executor, optional
        Maps the conditions (default serial: each condition's stages map their frames over
        ``workers`` processes already).

    Returns
    -------
    list of dict
        :func:`make_condition`'s, in the order of ``names``.
    """
    from workbench.executor import SerialExecutor

    names = list(CONDITIONS) if names is None else list(names)
    if not names:
        raise ValueError("make_conditions: names is empty (None means every condition)")
    for n in names:
        if n not in CONDITIONS:
            raise KeyError(f"unknown condition {n!r}; one of {', '.join(CONDITIONS)}")
        if "motion" in CONDITIONS[n] and bvh is None:
            raise ValueError(f"condition {n!r} needs a BVH file (bvh=)")
    Path(out).mkdir(parents=True, exist_ok=True)
    task = functools.partial(_make_one, out=str(out), base=base, bvh=None if bvh is None else str(bvh),
                             workers=workers, log=log)
    ex = executor or SerialExecutor()
    base_synth = condition_doc("base", base, bvh)["synth"]
    shares = [n for n in names if n != "base" and condition_doc(n, base, bvh)["synth"] == base_synth]
    if "base" in names and shares:
        # the base first, alone: the conditions that share its synthesis copy its session
        # (make_condition) instead of synthesising the same scene again
        first = dict(zip(["base"], ex.map(task, ["base"], desc="conditions", unit="condition", progress=False)))
        rest = [n for n in names if n != "base"]
        first.update(zip(rest, ex.map(task, rest, desc="conditions", unit="condition", progress=False)))
        return [first[n] for n in names]
    return list(ex.map(task, names, desc="conditions", unit="condition", progress=False))


def _make_one(name, out, base, bvh, workers, log):
    return make_condition(out, name, base=base, bvh=bvh, workers=workers, log=log)
