"""The report: the figures and renders of a matched session, and an ``index.md`` saying what each is.

What the pipeline's ``render`` stage writes (:func:`write_figures`): Figure 2 (classic
against conservative visual hull, synthetic sessions), Figures 3 and 4 (section 4.3, the
seven measures; cached on disk by their parameters, :func:`measures`), Figures 5 and 6 per
shown track (key-pose score, emission crops with the Viterbi paths), a Figure 1 style split
comparison, the proxies over a camera's frame, a GIF of one track followed by a virtual
camera and the animated glTF of every proxy. The matches are loaded once and handed to
every figure.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

__all__ = ["write_figures", "measures", "measures_key", "best_tracks", "follow_animation"]


def measures_key() -> str:
    """The section 4.3 cache key: the library's key and a sha256 of the measures' parameters
    (:func:`workbench.keys.params_key`), the same in every process."""
    from workbench.keys import params_key
    from workbench.library.build import LibraryParams
    from workbench.shape.measures import MeasureParams

    return f"{LibraryParams().key()}-{params_key(dataclasses.asdict(MeasureParams()), 10)}"


def measures(out: Path) -> dict:
    """Section 4.3 figures into ``out``, cached by parameters (they depend on the library only).

    Returns
    -------
    dict
        :func:`~workbench.shape.measures.run_measures`' report, ``figure3`` and ``figure4`` the
        paths of the copies in ``out``.
    """
    from workbench.library.build import cache_dir

    cdir = cache_dir() / "measures" / measures_key()
    if not (cdir / "measures.json").exists():
        _fill_measures_cache(cdir)
    d = json.loads((cdir / "measures.json").read_text())
    for k in ("figure3", "figure4"):
        if d.get(k):
            shutil.copy(cdir / d[k], out / d[k])
            d[k] = str(out / d[k])
    return d


def _fill_measures_cache(cdir: Path) -> None:
    """Compute the section 4.3 figures into the cache folder ``cdir``, safe beside other writers.

    The figures are written into a folder of this call's own (``tempfile.mkdtemp`` beside
    ``cdir``), which is then renamed to ``cdir`` in one step: a reader sees the whole cache
    or none of it. When another process (or thread) filled ``cdir`` first, its copy is kept
    and this one discarded; a ``cdir`` without ``measures.json`` (an older, interrupted
    writer) is replaced. Before, every writer used the same ``<key>.tmp`` folder and deleted
    it on start, so a second writer deleted the first one's files under it. The folder gets
    the umask's mode (not ``mkdtemp``'s 0700: a shared ``WORKBENCH_CACHE``), and a killed
    writer's folder (``.<key>.*.tmp``) more than a day old is deleted.
    """
    import os
    import tempfile
    import time

    from workbench.executor import get_executor
    from workbench.shape.measures import run_measures

    cdir.parent.mkdir(parents=True, exist_ok=True)
    for old in cdir.parent.glob(f".{cdir.name}.*.tmp"):     # a killed writer's (a day old: no live one)
        if time.time() - old.stat().st_mtime > 86400:
            shutil.rmtree(old, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{cdir.name}.", suffix=".tmp", dir=cdir.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)       # mkdtemp's 0700 would make the cache one user's
    try:
        d = run_measures(tmp, executor=get_executor("local"))
        for k in ("figure3", "figure4"):
            if d.get(k):
                d[k] = Path(d[k]).name
        (tmp / "measures.json").write_text(json.dumps(d))
        if cdir.exists() and not (cdir / "measures.json").exists():
            shutil.rmtree(cdir, ignore_errors=True)
        try:
            tmp.rename(cdir)
        except OSError:
            if not (cdir / "measures.json").exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def best_tracks(matches, n: int) -> list[int]:
    """Track ids to show: long-observed player tracks, most scissor hits first.

    Parameters
    ----------
    matches : workbench.matching.match.Matches
    n : int

    Returns
    -------
    list of int
        At most ``n`` track ids.
    """
    m = matches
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
    from workbench.matching.match import load_matches
    from workbench.render.offscreen import OffscreenUnavailable, check_offscreen
    from workbench.render.proxies import session_proxies

    m = load_matches(session)   # once: every figure below takes these
    proxies = session_proxies(session, "action+pose", matches=m)
    try:
        check_offscreen()       # the GL probe (a subprocess), once: the forked GIF process inherits it
    except OffscreenUnavailable:
        pass                    # not remembered: the first render raises it
    # the GIF (the longest figure, VTK rendering) is made in a forked process while this
    # one makes the rest, the section 4.3 figures first (their evaluation's serial parts leave
    # a core to the GIF); the fork comes before this process's first render (Mesa's state
    # does not survive a fork): if it has rendered already, the GIF is made here
    animation = _Animation(session, out / "proxies.gif", proxies, animation_frames, m)
    try:
        # the section 4.3 evaluation maps over processes: before this process renders anything
        ms = measures(out)
        written["figure3"], written["figure4"] = ms.get("figure3"), ms.get("figure4")
        auc = ", ".join(f"{k} {v:.3f}" for k, v in ms["auc"].items())
        entries.append((Path(ms["figure3"]).name, "Figure 3: Psi similarity matrices of the seven measures for a "
                        "noisy library sequence against the library, beside the ground truth (section 4.3)."))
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

        ids = best_tracks(m, tracks)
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
        written.update(_renders(session, proxies, out, camera, t, entries, animation))
    finally:
        animation.cancel()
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


def _renders(session, proxies, out: Path, camera, t: int, entries: list, animation: _Animation) -> dict:
    """Split comparison image, the proxy animation (GIF, from ``animation``), the animated GLB
    (``proxies``: the session's action+pose proxies, made by the caller)."""
    from workbench.render.proxies import export_glb
    from workbench.render.split import pick_camera, render_view, split_view, write_png

    written = {}
    focus = animation.track_id      # the GIF's player: its hull whole in the split's CVH band
    cam = pick_camera(session, t, proxies=proxies, focus=focus) if camera is None else camera
    name = session.camera_names[cam] if isinstance(cam, (int, np.integer)) else str(cam)
    png = out / "split.png"
    split = split_view(session, cam, t, proxies=proxies, focus=focus)
    write_png(png, split.image)
    written["split"] = str(png)
    held = (f" (track {focus}'s player whole in its band)" if split.focus_whole
            else f" (track {focus}'s player is not wholly in view here, or too near a corner for its band)")
    entries.append(("split.png", f"Figure 1 style split comparison, camera {name}, frame {t}: original image, "
                    f"matte, conservative visual hull{held} and the matched "
                    "proxies (action + pose), labelled by track."))
    ov = out / "overlay.png"
    render_view(session, cam, t, "overlay", proxies=proxies, crop="players", path=ov)
    written["overlay"] = str(ov)
    entries.append(("overlay.png", f"The proxies drawn over camera {name}'s frame {t} in its exact view "
                    "(given calibration), zoomed on the players."))
    gif, tid, n = animation.result()
    written["animation"] = str(gif)
    entries.append(("proxies.gif", f"Track {tid} followed over {n} frames by a virtual camera at 9 m: its matched "
                    "proxy (action + pose) inside its conservative visual hull (translucent), neighbours as they "
                    "pass; in time with the footage."))
    glb = export_glb(proxies, out / "proxies.glb")
    written["glb"] = str(glb)
    entries.append(("proxies.glb", "The same proxies as one animated glTF 2.0 binary: open it in Blender or a "
                    "browser glTF viewer (one node per player and link, TRS channels per frame)."))
    return written


class _Animation:
    """:func:`follow_animation` of the demo's GIF, in a process forked now when this process
    may fork (Linux; :func:`_may_fork`: from the main thread with no other non-daemon thread
    running — a Dask batch renders in its session threads, and a lock another thread holds at
    the fork would stay held in the child — and it has not rendered yet:
    :func:`~workbench.render.offscreen.gl_used`), else made here when :meth:`result` is called.
    A child that fails, dies, takes longer than ``timeout_s`` or renders no frame for
    ``stall_s`` (it says when it has rendered each) is not trusted: it is stopped, the log
    says why, and the GIF is made again here (where an error is raised as it would be
    serially). A forked child can hang for good: once in a test run (session 17), the child
    waited for ever on a lock inside VTK's first ``Render()``, some state of the parent's
    inherited in a state no thread of the child would release; the stall limit bounds what
    that costs."""

    timeout_s = 900.0
    stall_s = 120.0

    def __init__(self, session, path: Path, proxies, n_frames, matches):
        import multiprocessing as mp

        from workbench.render.offscreen import gl_used

        self.args = (session, Path(path), proxies, n_frames)
        self.matches = matches
        self.track_id = best_tracks(matches, 1)[0] if matches is not None and len(matches.track_ids) else None
        self.proc = self.conn = None
        self.started = time.time()
        if "fork" in mp.get_all_start_methods() and _may_fork() and not gl_used():
            ctx = mp.get_context("fork")
            self.conn, child = ctx.Pipe(duplex=False)
            self.proc = ctx.Process(target=_animation_child, args=(child, *self.args, matches), daemon=True,
                                    name="proxies-gif")
            self.proc.start()
            child.close()

    def cancel(self) -> None:
        """Stop the child if it still runs (the figures failed before the GIF was taken)."""
        if self.proc is not None and self.proc.is_alive():
            self.proc.terminate()
            self.proc.join()

    def result(self) -> tuple[Path, int, int]:
        """(path, track id, frames) of the written GIF."""
        if self.proc is not None:
            import logging

            got = self._answer()
            if self.proc.is_alive() and got[0] != "ok":
                self.proc.terminate()
            self.proc.join()
            self.conn.close()
            if got[0] == "ok" and self.proc.exitcode == 0:
                return self.args[1], got[1], got[2]
            # the child's own error, else (it answered, then failed on its way out) its exit code,
            # read after the join: before it, it is None
            why = got[1] if got[0] != "ok" else "it wrote the GIF"
            logging.getLogger(__name__).warning("the proxy GIF's process failed (%s; exit code %s); making it here",
                                                why, self.proc.exitcode)
        session, path, proxies, n_frames = self.args
        return follow_animation(session, path, proxies, n_frames, matches=self.matches)

    def _answer(self) -> tuple:
        """The child's answer (``("ok", tid, n)`` or ``("error", why)``), its frame messages
        read on the way; an error when it stalls or runs out of time."""
        deadline = self.started + self.timeout_s
        last = self.started                  # when the child last said it rendered a frame
        try:
            while True:
                while self.conn.poll(0):
                    msg = self.conn.recv()
                    if msg[0] != "frame":
                        return msg
                    last = max(last, msg[2])
                now = time.time()
                if now >= deadline:
                    return "error", f"no answer in {self.timeout_s:.0f} s"
                if now >= last + self.stall_s:
                    return "error", f"no frame rendered in {self.stall_s:.0f} s (hung)"
                self.conn.poll(min(deadline, last + self.stall_s) - now)
        except EOFError:
            return "error", "the process ended without an answer"


def _may_fork() -> bool:
    """Whether this process may fork a worker now: it runs in the main thread and every other
    thread is a daemon thread (zarr's I/O loop and asyncio threads, tqdm's monitor: idle
    helpers that the libraries re-create or do not need in a child). A non-daemon thread (the
    session threads of a Dask batch, a thread pool) may be working, so may hold a lock the
    child would inherit held."""
    import threading

    me = threading.current_thread()
    return me is threading.main_thread() and all(t.daemon for t in threading.enumerate() if t is not me)


def _animation_child(conn, session, path, proxies, n_frames, matches) -> None:
    try:
        _, tid, n = follow_animation(session, path, proxies, n_frames, progress=False, matches=matches,
                                     on_frame=lambda i, n: conn.send(("frame", i, time.time())))
        conn.send(("ok", int(tid), int(n)))
    except BaseException as e:  # noqa: BLE001 - the parent makes the GIF again and raises it there
        conn.send(("error", repr(e)))
    finally:
        conn.close()


def follow_animation(session, path: Path, proxies, n_frames: int | None, track_id: int | None = None,
                     size=(960, 540), distance_m: float = 9.0, progress: bool = True,
                     matches=None, on_frame=None) -> tuple[Path, int, int]:
    """A GIF of one track followed by a virtual camera, its proxy inside its CVH.

    Parameters
    ----------
    session : Session
    path : path-like
        The GIF.
    proxies : workbench.render.proxies.Proxies
    n_frames : int or None
        Frames spread over the sequence (None: all).
    track_id : int, optional
        Default the first of :func:`best_tracks`.
    size : (int, int)
        Pixels.
    distance_m : float
        Camera distance from the track, metres.
    progress : bool
    matches : Matches, optional
        The session's matches, already loaded (default: loaded here).
    on_frame : callable, optional
        ``on_frame(i, n)`` after the i-th of the n frames is rendered.

    Returns
    -------
    (path, track id, frames)
    """
    from PIL import Image
    from scipy.ndimage import gaussian_filter1d

    from workbench.matching.match import load_matches
    from workbench.render.camera_view import orbit_camera
    from workbench.render.split import virtual_view

    m = matches if matches is not None else load_matches(session)
    tid = best_tracks(m, 1)[0] if track_id is None else int(track_id)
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
        if on_frame is not None:
            on_frame(len(images) - 1, len(frames))
    step = (T - 1) / max(len(frames) - 1, 1)
    # one palette for the whole GIF (median cut over every frame at a quarter of its size),
    # each frame mapped to it without dithering: a third of the time of a palette per frame,
    # a smaller file, and no colour flicker from frame to frame
    small = [np.asarray(im.resize((max(im.width // 4, 1), max(im.height // 4, 1)))) for im in images]
    palette = Image.fromarray(np.concatenate(small, axis=0)).quantize(256, method=Image.Quantize.MEDIANCUT)
    images = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * step / session.rate_hz),
                   loop=0, optimize=True)
    return path, tid, len(frames)
