"""The keying stage: a session's footage keyed into its ``mattes_keyed`` and ``mattes_keyed_wide`` arrays.

:func:`key_footage` is what the pipeline's ``keying`` stage (and so ``workbench reconstruct``
on a session with footage) runs. Cameras are keyed independently
(:func:`workbench.capture.keying.iter_keyed`, one camera per task), mapped over the
pipeline's executor; a worker sends a camera's mattes back bit-packed (about 26 MB for
100 frames at 1920 x 1080) and the main process streams them into the session, which
commits the arrays only when every camera is in. ``mattes_keyed`` is the key's matte (what
the keying is scored by, and what an analyst is shown); ``mattes_keyed_wide`` is that matte
plus its unsure band (:func:`~workbench.capture.keying.difference.unsure_band`: pixels next
to it that differ from the background, ``KeyingParams.unsure_px``), the conservative matte
the visual hull carves so that it does not lose body. Without a band (``unsure_px`` 0, the
default) the wide matte would be the matte itself: it is not written, and a
``mattes_keyed_wide`` left by an earlier keying with a band is deleted, so no stale one is
carved. The pipeline records the stage as
``keying`` with its parameters (:func:`keying_record`: ``{"params": KeyingParams.as_dict(),
"plate": ...}``) and the versions of the footage and plates it read
(:func:`footage_inputs`), so a change of any keying parameter, new footage or a new plate
makes it due again.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from workbench.capture.keying import KeyingParams

__all__ = ["KEYED", "KEYED_WIDE", "STAGE", "footage_inputs", "keying_record", "key_footage", "key_camera"]

KEYED = "mattes_keyed"
KEYED_WIDE = "mattes_keyed_wide"
STAGE = "keying"


def footage_inputs(session) -> list[str]:
    """Names of the arrays and products the stage keys from (its inputs): the footage
    (``frames`` or the ``video_<camera>`` products) and the given plates (``plate_<camera>``),
    so a plate added or replaced makes the keyed mattes due."""
    plates = sorted(n for n in session.product_names if n.startswith("plate_"))
    if "frames" in session.array_names:
        return ["frames"] + plates
    return sorted(n for n in session.product_names if n.startswith("video_")) + plates


def keying_record(params: KeyingParams, plate: str) -> dict:
    """The parameters the ``keying`` stage records (and compares to skip a current run)."""
    return {"params": params.as_dict(), "plate": plate}


_W: dict = {}
#: Worker state a forked process inherited from its parent (a serial run there leaves its
#: session, with open video decoders, in ``_W``): held, never freed in the child. Freeing an
#: inherited ``cv2.VideoCapture`` joins FFmpeg's slice threads, which do not exist after a
#: fork, and hangs the worker for good (``sws_freeContext`` -> ``avpriv_slicethread_free``;
#: seen as a keying test hanging after another keyed serially in the same process).
_INHERITED: list = []


def _worker_init(path: str, params: KeyingParams, plate: str) -> None:
    import os

    from workbench.session import open_session

    if _W.get("pid", os.getpid()) != os.getpid():
        _INHERITED.append(dict(_W))
    _W.clear()
    _W.update(pid=os.getpid(), session=open_session(path), params=params, plate=plate)


def key_camera(c: int) -> tuple[int, np.ndarray, np.ndarray, dict]:
    """Key every frame of camera ``c`` (in a worker set up by the stage).

    Returns
    -------
    c : int
    packed : ndarray of uint8, shape (T, H, ceil(W / 8))
        The mattes, ``np.packbits(matte, axis=-1)`` per frame.
    packed_wide : ndarray of uint8, shape (T, H, ceil(W / 8)), or None
        The wide mattes (matte or unsure band), packed the same way; None without a band
        (``unsure_px`` 0).
    timings : dict
        :func:`~workbench.capture.keying.iter_keyed`'s seconds per step, with ``total_s``.
    """
    from workbench.capture.keying import iter_keyed

    s = _W["session"]
    t0 = time.perf_counter()
    tm: dict = {}
    W, H = s.cameras[c].at(0).size
    out = np.zeros((s.n_frames, H, (W + 7) // 8), np.uint8)
    band = _W["params"].unsure_px > 0
    wide = np.zeros_like(out) if band else None
    for t, _, m in iter_keyed(s, cameras=[c], params=_W["params"], plate=_W["plate"], timings=tm, levels=band):
        if band:
            out[t] = np.packbits(m == 2, axis=-1)
            wide[t] = np.packbits(m > 0, axis=-1)
        else:
            out[t] = np.packbits(m, axis=-1)
    tm.pop("key_frame_s", None)
    tm["total_s"] = time.perf_counter() - t0
    return c, out, wide, tm


def key_footage(session, params: KeyingParams = KeyingParams(), plate: str = "auto", executor=None,
                progress: bool = True) -> dict:
    """Key all of a session's footage into ``mattes_keyed`` and, with an unsure band
    (``params.unsure_px`` > 0), ``mattes_keyed_wide`` (the pipeline's ``keying`` stage,
    which records it: :func:`workbench.pipeline.run_stage`). Without a band an existing
    ``mattes_keyed_wide`` is deleted (it belonged to another keying).

    Parameters
    ----------
    session : workbench.session.model.Session
        With footage for every camera (``Session.has_footage``).
    params : KeyingParams
    plate : {"auto", "median", "none"}
        See :func:`~workbench.capture.keying.iter_keyed`.
    executor : workbench.executor.Executor, optional
        Maps the cameras (default: a local process pool).
    progress : bool
        A progress bar over cameras.

    Returns
    -------
    dict
        ``seconds`` (wall), ``camera_frames``, ``ms_per_camera_frame`` (wall, all workers
        together) and ``steps_s``: seconds per step summed over the cameras (``read_s``,
        ``model_s``, ``plate_s``, ``register_s``, ``geometry_s``, ``key_s``).

    Raises
    ------
    DataError
        If a camera has no footage, or the cameras differ in image size.
    """
    from workbench.errors import DataError

    missing = [n for i, n in enumerate(session.camera_names) if not session.has_footage(i)]
    if missing:
        raise DataError(session.path, f"cameras {missing} have no footage to key (no 'frames' array, no video)")
    size = session.image_size
    if size is None:
        raise DataError(session.path, "cameras have different image sizes; the keyed mattes need one")
    if executor is None:
        from workbench.executor import get_executor

        executor = get_executor("local")
    t0 = time.perf_counter()
    T, C = session.n_frames, session.n_cameras
    W, H = size
    steps: dict = {}
    attrs = {"stage": STAGE, "plate": plate}
    band = params.unsure_px > 0
    with contextlib.ExitStack() as stack:
        w = stack.enter_context(session.writer(KEYED, (T, C, H, W), bool, layout="image", attrs=attrs))
        ww = stack.enter_context(session.writer(KEYED_WIDE, (T, C, H, W), bool, layout="image",
                                                attrs={**attrs, "unsure_band": True})) if band else None
        for c, packed, packed_wide, tm in executor.map(key_camera, range(C), initializer=_worker_init,
                                                       initargs=(str(session.path), params, plate), desc="key",
                                                       unit="camera", progress=progress):
            for t in range(T):
                w[t, c] = np.unpackbits(packed[t], axis=-1, count=W).astype(bool)
                if band:
                    ww[t, c] = np.unpackbits(packed_wide[t], axis=-1, count=W).astype(bool)
            for k, v in tm.items():
                if isinstance(v, (int, float)) and k.endswith("_s"):
                    steps[k] = steps.get(k, 0.0) + float(v)
    if not band and session.has(KEYED_WIDE):
        session.delete(KEYED_WIDE)
    wall = time.perf_counter() - t0
    return {"seconds": round(wall, 2), "camera_frames": T * C, "ms_per_camera_frame": round(1000 * wall / (T * C), 1),
            "steps_s": {k: round(v, 2) for k, v in steps.items()}}
