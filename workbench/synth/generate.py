"""Synthesise a whole broadcast session: scene, rig, renders, degradation, truth, on disk.

:func:`synthesize_session` is what ``workbench synth`` runs. Frames are rendered in a
process pool (one task per frame, every camera of it); the main process streams each
frame's mattes and images into the session's arrays, so memory stays at a few frames.

What a session gets:

- ``cameras`` (degraded calibration, what the pipeline is given) and ``cameras_true``;
- ``mattes_true`` (T, C, H, W) bool: exact silhouettes of players, referee and ball;
- ``mattes`` (T, C, H, W) bool: the degraded mattes the pipeline uses (plus phantom
  foreground, unusable windows);
- the footage, one Motion-JPEG video per camera (``video_<camera>`` products, read with
  ``Session.frame``; unless ``rgb=False``), for the keying stage;
- for every static camera with footage, its empty-scene plate (``plate_<camera>``, a PNG
  product, :func:`workbench.session.recording.session_plate`): the pitch with no one on it,
  the footage's background, sensor noise and codec (a Motion-JPEG clip at the footage's
  quality), the per-pixel median of ``PLATE_RENDERS`` such renders (what an analyst's plate video
  gives; ``plates=False`` writes none). Operator cameras get none (their view moves);
- ``truth_*`` arrays (:class:`~workbench.synth.scene.SceneTruth`) and ``meta["truth"]``
  (actors, actions, clips), ``meta["scene"]``, ``meta["rig"]``, ``meta["noise"]`` (every
  parameter), ``meta["calibration_rms_px"]`` per camera, ``meta["unusable"]`` windows,
  ``meta["phantoms"]``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from workbench.library.body import forward_kinematics
from workbench.session.truth import TRUTH_PREFIX
from workbench.session.video import VideoWriters, video_product
from workbench.synth.noise import (
    NoiseParams,
    apply_framing_errors,
    degrade_calibration,
    degrade_matte,
    phantom_placements,
    phantom_skeleton,
    unusable_windows,
)
from workbench.synth.rig import RigParams, broadcast_rig, views_per_actor
from workbench.synth.scene import IN_LIBRARY_ACTIONS, ROLE_REFEREE, Scene, SceneParams, synthesize_scene
from workbench.threads import single_threaded_libraries

__all__ = ["SynthParams", "INCOMPLETE", "synthesize_session", "frame_bodies", "render_frame", "render_plate", "render_plate_task"]

INCOMPLETE = "synthesis_incomplete"
"""The ``session.meta`` flag a synthesis sets when it creates the session and clears at its
end: a session that still carries it holds an interrupted synthesis."""

PLATE_RENDERS = 5
"""Noisy renders of the empty scene whose per-pixel median is a static camera's plate."""
PLATE_WARMUP = 4
"""Frames a plate clip starts with, dropped (the Motion-JPEG encoder settles over its first frames)."""

@dataclass(frozen=True)
class SynthParams:
    """Everything ``workbench synth`` takes: scene, rig, noise, and what to render."""

    scene: SceneParams = SceneParams()
    rig: RigParams = RigParams()
    noise: NoiseParams = NoiseParams()
    rgb: bool = True
    rgb_noise: float = 0.0
    rgb_cameras: tuple | None = None   # camera indices that get footage (None: all)
    plates: bool = True                # static cameras with footage get an empty-scene plate
    workers: int | None = None
    footage_codec: str = "mjpeg"       # workbench.session.video.CODECS: "ffv1" is lossless (experiments)

    #: field -> the value records made before it imply: :func:`~workbench.records.record_doc` leaves it out then
    RECORDED_WHEN_SET: ClassVar[dict] = {"footage_codec": "mjpeg"}

    def __post_init__(self):
        from workbench.errors import check_range
        from workbench.session.video import CODECS

        check_range("SynthParams", "rgb_noise", self.rgb_noise, lo=0)
        check_range("SynthParams", "footage_codec", self.footage_codec, choices=sorted(CODECS))
        if self.workers is not None:
            check_range("SynthParams", "workers", self.workers, lo=1, integer=True)


# ---------------------------------------------------------------------------------------
# Per-frame rendering (runs in worker processes)

_STATE: dict = {}


def _init_worker(scene: Scene, cams_true, noise: NoiseParams, unusable, phantoms, rgb, rgb_noise: float,
                 codec: str = "mjpeg"):
    """``rgb``: the set of camera indices that get footage (empty: none); ``codec`` the
    footage's (:data:`workbench.session.video.CODECS`), which the plates pass through."""
    from workbench.capture.pitch import Pitch

    rgb = set(rgb or ())
    _STATE.update(scene=scene, cams=cams_true, noise=noise, unusable=unusable, phantoms=phantoms, rgb=rgb,
                  rgb_noise=rgb_noise, codec=codec,
                  texture=Pitch().texture() if rgb else None, backgrounds={})


def _init_forked_worker(*init):
    """:func:`_init_worker` in a forked render worker: Ctrl-C is the parent's to handle
    (:func:`workbench.interrupts.ignore_sigint`; it was blocked from the fork)."""
    from workbench.interrupts import ignore_sigint

    ignore_sigint()
    _init_worker(*init)


def _init_spawned_worker(*init):
    """:func:`_init_forked_worker` in a worker that was spawned, not forked (no ``fork`` start
    method): it inherits no thread counts, so it sets one OpenCV and BLAS thread itself
    (:func:`workbench.threads.one_library_thread`)."""
    from workbench.threads import one_library_thread

    one_library_thread()
    _init_forked_worker(*init)


def frame_bodies(scene: Scene, t: int, phantoms=()) -> tuple[list, list]:
    """Posed bodies of frame t: (actors and ball, phantoms: stewards and mis-keyed ghosts)."""
    from workbench.synth.bodies import PosedBody
    from workbench.synth.kits import AWAY_KIT, HOME_KIT, REFEREE_KIT, Kit

    tr = scene.truth
    bodies = []
    for a, actor in enumerate(scene.actors):
        fr = forward_kinematics(actor.skeleton, tr.root[t:t + 1, a], tr.rotations[t:t + 1, a])
        kit = REFEREE_KIT if actor.role == ROLE_REFEREE else (HOME_KIT, AWAY_KIT)[actor.team % 2]
        bodies.append(PosedBody.from_frames(actor.skeleton, fr, 0, kit=kit, name=f"actor{a}"))
    bodies.append(PosedBody.ball(tr.ball[t]))
    ghost = []
    hivis = Kit(shirt=(215, 235, 40), shorts=(30, 30, 35), socks=(30, 30, 35), skin=(205, 160, 125),
                boots=(25, 25, 25), hair=(40, 30, 20), name="steward")
    for ph in phantoms:
        pos = ph["positions"][t]
        if ph["kind"] == "steward":
            sk, rot = ph["skeleton"], ph["rotations"]
            fr = forward_kinematics(sk, (pos + [0.0, 0.0, ph["root_height"]])[None], rot[None])
            ghost.append(PosedBody.from_frames(sk, fr, 0, kit=hivis, name="steward"))
        else:
            ghost.append(PosedBody(ph["skeleton"], pos.reshape(1, 3), np.eye(3)[None], kit=hivis, name="ghost"))
    return bodies, ghost


def render_frame(t: int, out: np.ndarray | None = None):
    """Mattes (true and degraded, packed bits) and RGB images of every camera at frame t.

    With ``out`` (uint8, (C', H, W, 3) for the C' cameras that get footage) the images are
    written into it and ``None`` is returned in their place (:func:`render_frame_shared`).
    """
    from workbench.synth.background import render_background
    from workbench.synth.render import render_matte, render_rgb

    st = _STATE
    scene, cams, noise = st["scene"], st["cams"], st["noise"]
    bodies, ghosts = frame_bodies(scene, t, st["phantoms"])
    # stewards are people (drawn in the footage), the other ghosts matte errors only; the
    # matte of a union is the union of the mattes, so each set is rasterised once
    people = [b for b in ghosts if b.name == "steward"]
    others = [b for b in ghosts if b.name != "steward"]
    W, H = cams[0].at(t).size if cams else (0, 0)
    # packed per camera as made (a stack of 12 full mattes first cost ~50 ms a frame)
    true_p = np.empty((len(cams), H, -(-W // 8)), np.uint8)
    deg_p = np.empty_like(true_p)
    rgbs = []
    for c, cs in enumerate(cams):
        cam = cs.at(t)
        m = render_matte(cam, bodies)
        seen = render_matte(cam, people) if people else np.zeros_like(m)
        g = (seen | render_matte(cam, others)) if others else seen
        blur = None
        for w in st["unusable"]:
            if w["camera"] == c and w["start"] <= t < w["stop"] and w["kind"] == "motion_blur":
                blur = (w["blur_px"], w["angle_rad"])
        rng = np.random.default_rng([noise.seed, t, c])
        d = degrade_matte(m | g, rng, noise, blur=blur)
        true_p[c] = np.packbits(m, axis=-1)
        deg_p[c] = np.packbits(d, axis=-1)
        if c in st["rgb"]:
            if cs.kind == "static":
                bg = st["backgrounds"].get(c)
                if bg is None:
                    bg = st["backgrounds"][c] = render_background(cam, st["texture"], cache=False)
            else:
                bg = render_background(cam, st["texture"], cache=False)
            img = render_rgb(cam, bodies + people, bg, matte=m | seen, noise_sigma=st["rgb_noise"],
                             rng=[noise.seed, t, c, 1])
            if blur is not None:
                img = _motion_blur(img, *blur)
            if out is not None:
                out[len(rgbs)] = img
                img = None
            rgbs.append(img)
    return t, true_p, deg_p, (np.stack(rgbs) if rgbs and out is None else None)


_SHARED: dict = {}
"""The parent's shared footage slots (``slots``: uint8 (S, C', H, W, 3) over an anonymous
shared mapping), made before the workers fork, so they inherit it."""


def render_frame_shared(job: tuple[int, int]):
    """:func:`render_frame` of frame ``t`` in a forked worker, its images written into the
    parent's shared slot ``slot`` instead of being sent back through the pool's pipe (about
    75 MB a frame for 12 cameras at 1080p: pickled, piped and unpickled, that was a tenth of
    a second of CPU a frame, most of it in the parent, which also encodes the footage)."""
    t, slot = job
    return render_frame(t, out=_SHARED["slots"][slot])


def render_plate(camera, texture, rgb_noise: float, seed, n: int = PLATE_RENDERS, codec: str = "mjpeg") -> np.ndarray:
    """A static camera's empty-scene plate: the per-pixel median of ``n`` renders of the pitch.

    Parameters
    ----------
    camera : Camera
        The true camera (the footage is rendered through it).
    texture : PitchTexture
        :meth:`workbench.capture.pitch.Pitch.texture`, as the footage uses.
    rgb_noise : float
        Sensor noise sigma, grey levels (the footage's ``rgb_noise``).
    seed : sequence of int
        Seeds the renders' noise (render ``i`` uses ``[*seed, i]``).
    n : int
        Renders (odd: the median is one of them per pixel).
    codec : str
        The footage's codec (:data:`workbench.session.video.CODECS`).

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        RGB, the renders passed through the footage's codec (a clip of it, at the footage's
        quality) before the median.
    """
    import cv2

    from workbench.synth.background import render_background
    from workbench.synth.render import render_rgb

    bg = render_background(camera, texture, cache=False)
    renders = [render_rgb(camera, [], bg, noise_sigma=rgb_noise, rng=[*seed, i])
               for i in range(n if rgb_noise > 0 else 1)]
    # through the footage's codec: a short Motion-JPEG clip, decoded. The encoder settles
    # over its first frames (at 1080p the first two come out differently from the rest), so
    # the clip starts with PLATE_WARMUP copies of the first render, dropped
    W, H = camera.size
    tmp = Path(tempfile.mkdtemp(prefix=".plate-"))
    try:
        vw = VideoWriters(tmp, ["plate"], (W, H), 25.0, codec=codec)
        for img in [renders[0]] * PLATE_WARMUP + renders:
            vw.write(img[None])
        (path,) = vw.close()
        cap = cv2.VideoCapture(str(path))
        imgs = []
        for i in range(len(renders) + PLATE_WARMUP):
            ok, bgr = cap.read()
            if not ok:
                raise RuntimeError(f"{path}: frame {i} of the plate clip does not decode")
            if i >= PLATE_WARMUP:
                imgs.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        cap.release()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return imgs[0] if len(imgs) == 1 else np.median(np.stack(imgs), axis=0).astype(np.uint8)


def _phantoms(rng, n: int, T: int, scene: Scene) -> list[dict]:
    """Phantom bodies: stewards (a varied humanoid standing, facing the pitch) and ghosts."""
    from scipy.spatial.transform import Rotation

    from workbench.library.body import BodyVariation, humanoid_skeleton
    from workbench.library.clips import load_clip

    out = []
    stand = load_clip("stand")
    for ph in phantom_placements(rng, n, T, scene.play_centre):
        if ph["kind"] == "steward":
            sk = humanoid_skeleton().varied(BodyVariation.random(rng))
            rot = stand.rotations[0].copy()
            yaw = np.arctan2(-ph["positions"][0, 1], 0.0)  # face the pitch
            rot[0] = (Rotation.from_euler("z", yaw) * Rotation.from_quat(rot[0])).as_quat()
            ph.update(skeleton=sk, rotations=rot, root_height=float(stand.root_position[0, 2]))
        else:
            ph.update(skeleton=phantom_skeleton(rng))
        out.append(ph)
    return out


def _motion_blur(img: np.ndarray, length: float, angle: float) -> np.ndarray:
    import cv2

    from workbench.synth.noise import _blur_line

    k = _blur_line(length, angle)
    return cv2.filter2D(img, -1, k / k.sum())


# ---------------------------------------------------------------------------------------
# The session


def synthesize_session(out: str | Path, params: SynthParams = SynthParams(), progress: bool = True,
                       overwrite: bool = False, finish: bool = True):
    """Synthesise a scene and write it as a session folder.

    The worker processes start as soon as the scene, the true rig and the pitch texture
    exist: the static cameras' plates first, then the frames (a few in flight at a time,
    so memory stays bounded). The main process degrades the calibration and writes the
    session and its truth while the pitch texture is made in a thread (with footage) or
    while the workers render (without), then streams the frames into the session.

    Parameters
    ----------
    out : path-like
        The session folder (created).
    params : SynthParams
    progress : bool
        Show a progress bar over frames.
    overwrite : bool
        Replace an existing session at ``out``.
    finish : bool
        Clear the session's ``meta[INCOMPLETE]`` flag (set while it is made) and save at the
        end. False leaves both to the caller, who records more first
        (:func:`~workbench.synth.cached.synthesize_cached`): a Ctrl-C before the caller's
        save then leaves the flag, so the folder reads as an interrupted synthesis.

    Returns
    -------
    session : workbench.session.model.Session
    timings : dict
        Seconds: ``scene_s`` (scene and true rig), ``session_s`` (the degraded calibration,
        the session and its truth, written while the pitch texture is made, or without
        footage while the workers render), ``render_s`` (from the workers' start to the last
        plate), ``total_s``.
    """
    from tqdm import tqdm

    from workbench.session import create_session
    from workbench.session.store import check_new_session

    t0 = time.perf_counter()
    check_new_session(out, overwrite)  # before any work: a wrong path fails at once
    timings = {}
    # the pitch texture (~8 s) is made once, here, while the scene is simulated: the forked
    # workers find it in Pitch.texture's cache instead of each making its own
    texture = _texture_thread() if params.rgb and params.rgb_cameras != () else None
    scene = synthesize_scene(params.scene)
    timings["scene_s"] = time.perf_counter() - t0
    cams_true = broadcast_rig(scene, params.rig)
    rng = np.random.default_rng(params.noise.seed + 3)
    T = scene.n_frames
    C = len(cams_true)
    unusable = unusable_windows(rng, cams_true, T, params.scene.rate_hz, params.noise)  # (uses the camera count)
    phantoms = _phantoms(rng, params.noise.phantoms, T, scene)
    W, H = params.rig.image_size
    workers = params.workers or min(os.cpu_count() or 1, 4)
    rgb_cams = (tuple(range(C)) if params.rgb_cameras is None else tuple(sorted({int(c) for c in params.rgb_cameras}))) \
        if params.rgb else ()
    if any(not 0 <= c < C for c in rgb_cams):
        raise ValueError(f"rgb_cameras {params.rgb_cameras} outside the {C} cameras")
    plate_cams = [c for c in rgb_cams if cams_true[c].kind == "static"] if params.plates else []
    init = (scene, cams_true, params.noise, unusable, phantoms, rgb_cams, params.rgb_noise, params.footage_codec)

    def make_session():
        """The given (degraded) calibration, the session and its truth."""
        t_s = time.perf_counter()
        cams, rms = degrade_calibration(cams_true, scene.truth.joints, params.noise)
        cams = apply_framing_errors(cams, unusable)
        views = views_per_actor(cams_true, scene.truth.root)
        tr = scene.truth
        meta = {
            "synthetic": True,
            # cleared when the last frame is in: a session still carrying it was interrupted
            # (workbench.synth.cached makes it again; a finished session is never overwritten)
            INCOMPLETE: True,
            "scene": params.scene.as_dict(), "rig": params.rig.as_dict(), "noise": params.noise.as_dict(),
            "calibration_rms_px": [round(float(x), 4) for x in rms],
            "unusable": unusable,
            "phantoms": [{"kind": ph["kind"], "start": ph["positions"][0].tolist(),
                          "end": ph["positions"][-1].tolist()} for ph in phantoms],
            "truth": {"actors": [a.as_dict() for a in scene.actors], "actions": list(scene.actions),
                      "in_library_actions": list(IN_LIBRARY_ACTIONS), "clips": tr.clip_names,
                      "joint_names": list(scene.actors[0].skeleton.names),
                      "views_min": int(views.min()), "views_mean": round(float(views.mean()), 2)},
        }
        made = create_session(out, cams, name=Path(out).name, rate_hz=params.scene.rate_hz, n_frames=T,
                              cameras_true=cams_true, meta=meta, overwrite=overwrite)
        for name in tr.ARRAYS:
            arr = np.asarray(getattr(tr, name))
            made.put_array(TRUTH_PREFIX + name, arr, layout="frame")
        made.put_array(TRUTH_PREFIX + "play_centre", scene.play_centre, layout="frame")
        timings["session_s"] = time.perf_counter() - t_s
        return made

    session = None
    if texture is not None:
        # the pitch texture's thread keeps one core busy until it is done; the session is
        # written on the other meanwhile (else while the workers render, below)
        session = make_session()
        texture.join()
        from workbench.capture.pitch import Pitch
        from workbench.synth.background import warm_texture

        warm_texture(Pitch().texture())  # the levels the workers sample, shared when they fork
    t_render = time.perf_counter()
    pool = None
    tmp = None
    cv_threads = None
    try:
        if workers <= 1:
            _init_worker(*init)
            plates = ((c, render_plate_task(c)) for c in plate_cams)
            results = map(render_frame, range(T))
        else:
            ctx = _pool_context()
            shared = bool(rgb_cams) and ctx.get_start_method() == "fork"
            # in flight: with shared footage a finished frame waiting is small, so two a
            # worker keep them busy; else four (memory stays bounded either way)
            window = (2 if shared else 4) * workers
            if shared:
                # window + 1 slots: frame t's slot (t mod S) is written again only by frame
                # t + S, submitted after the parent has taken frame t (see _in_order)
                import mmap

                S_ = window + 1
                buf = mmap.mmap(-1, S_ * len(rgb_cams) * H * W * 3)
                _SHARED["slots"] = np.frombuffer(buf, np.uint8).reshape(S_, len(rgb_cams), H, W, 3)
            cv_threads = contextlib.ExitStack()
            # the workers inherit one OpenCV thread each (workbench.threads): the pool has a
            # process per core already, and OpenCV's threads on top cost ~14 % more CPU a frame
            cv_threads.enter_context(single_threaded_libraries(ctx.get_start_method() == "fork"))
            forked = ctx.get_start_method() == "fork"
            from workbench.interrupts import sigint_deferred

            # a fork pool forks its workers at the first submit: with Ctrl-C held off meanwhile
            # (CPython drops one raised in an at-fork hook, and a worker not yet ignoring it
            # dies of it: workbench.interrupts), raised once they are up
            with sigint_deferred(spawning=not forked):
                pool = ProcessPoolExecutor(workers, mp_context=ctx, initargs=init,
                                           initializer=_init_forked_worker if forked else _init_spawned_worker)
                plate_jobs = [(c, pool.submit(render_plate_task, c)) for c in plate_cams]
                if not plate_jobs:
                    pool.submit(os.getpid)
            plates = ((c, f.result()) for c, f in plate_jobs)
            if shared:
                slots = _SHARED["slots"]
                results = ((t, mt, md, slots[t % len(slots)]) for t, mt, md, _ in
                           _in_order(pool, render_frame_shared, ((t, t % len(slots)) for t in range(T)), window))
            else:
                results = _in_order(pool, render_frame, range(T), window=window)

        if session is None:  # while the workers render
            session = make_session()

        tmp = Path(tempfile.mkdtemp(prefix=f".{session.path.name}.video-", dir=session.path.parent))
        video_names = [session.camera_names[c] for c in rgb_cams]
        videos = (VideoWriters(tmp, video_names, (W, H), params.scene.rate_hz, codec=params.footage_codec)
                  if rgb_cams else None)
        with session.writer("mattes_true", (T, C, H, W), bool) as w_true, \
                session.writer("mattes", (T, C, H, W), bool) as w_deg:
            bar = tqdm(total=T, desc="render", unit="frame", disable=not progress)
            try:
                for t, mt, md, rgb in results:  # in frame order
                    w_true[t] = np.unpackbits(mt, axis=-1, count=W).view(bool)  # 0/1 bytes: a view, not a copy
                    w_deg[t] = np.unpackbits(md, axis=-1, count=W).view(bool)
                    if videos is not None:
                        videos.write(rgb)
                    bar.update(1)
            finally:
                bar.close()
        if videos is not None:
            for name, path in zip(video_names, videos.close()):
                session.put_file(video_product(name), path, suffix=".avi")
        if plate_cams:
            from workbench.session.recording import plate_product

            for c, png in plates:
                session.put_file(plate_product(session.camera_names[c]), png, suffix=".png")
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        if cv_threads is not None:
            cv_threads.close()
        _SHARED.clear()             # the mapping goes with its last view
        from workbench.synth.background import clear_mip_cache

        clear_mip_cache()           # the texture's levels (~160 MB at the demo's size) go too
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    timings["render_s"] = time.perf_counter() - t_render
    if finish:
        session.meta.pop(INCOMPLETE, None)
        session.save()
    timings["total_s"] = time.perf_counter() - t0
    return session, timings


def render_plate_task(c: int) -> bytes:
    """:func:`render_plate` of static camera ``c`` in a worker (its seed as the session's:
    ``[noise seed, frames, c, 2]``), as the PNG file the session stores
    (:func:`~workbench.session.recording.png_bytes`: encoded here, while the other worker
    renders, rather than by the main process at the end)."""
    st = _STATE
    from workbench.capture.pitch import Pitch
    from workbench.session.recording import png_bytes

    texture = st["texture"] if st["texture"] is not None else Pitch().texture()
    return png_bytes(render_plate(st["cams"][c].at(0), texture, st["rgb_noise"],
                                  [st["noise"].seed, st["scene"].n_frames, c, 2], codec=st.get("codec", "mjpeg")))


def _in_order(pool, fn, items, window: int):
    """``map(fn, items)`` on ``pool``, in order, with at most ``window`` tasks submitted and
    not yet taken (so finished results waiting for a busy consumer stay few)."""
    from collections import deque

    items = iter(items)
    pending = deque()
    for x in items:
        pending.append(pool.submit(fn, x))
        if len(pending) >= window:
            break
    while pending:
        out = pending.popleft().result()
        for x in items:
            pending.append(pool.submit(fn, x))
            break
        yield out


def _texture_thread():
    """Start making the default pitch texture in a thread (numpy and OpenCV release the GIL);
    join it before forking the workers."""
    import threading

    from workbench.capture.pitch import Pitch

    th = threading.Thread(target=Pitch().texture, name="pitch-texture", daemon=True)
    th.start()
    return th


def _pool_context():
    import multiprocessing as mp

    # fork shares the scene and textures copy-on-write; spawn elsewhere
    return mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context("spawn")


class _Null:
    def __enter__(self):
        return None

    def __exit__(self, *a):
        return False
