"""The harder conditions of ``study boost``: one small base scene and its variants.

Each condition is a change to the base scene's synthesis parameters (fewer cameras, smaller
images, heavier matte noise, a lower frame rate, motion from another mocap source); the
sessions are made with :func:`condition_params` and the pipeline (``workbench run``), then
``workbench study boost`` reads them (:mod:`workbench.study.boost`). Here, not in
``workbench.study``, because only ``evaluate/`` and the app may import the generator.
"""

from __future__ import annotations

__all__ = ["CONDITIONS", "condition_params", "condition_reconstruct"]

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


def condition_params(name: str, players: int = 5, frames: int = 50, cameras: int = 12, size=(1920, 1080),
                     seed: int = 3, bvh=None):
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
    motions = ()
    if "motion" in c:
        if bvh is None:
            raise ValueError(f"condition {name!r} needs a BVH file (bvh=)")
        motions = (f"{bvh}:::{c['motion']}",)
    scene = SceneParams(n_players=players, n_frames=n_frames, seed=seed, rate_hz=rate, motions=motions)
    rig = RigParams(n_cameras=c.get("cameras", cameras), image_size=tuple(c.get("size", size)), seed=seed)
    noise = NoiseParams(seed=seed, unusable_rate=0.0, **c.get("noise", {}))
    return SynthParams(scene=scene, rig=rig, noise=noise, rgb=False)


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
