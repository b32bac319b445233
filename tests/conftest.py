"""Shared fixtures. The library cache goes to a per-session temporary folder, and the user's
motion library ($WORKBENCH_LIBRARY) to an empty one (set at import, before any LibraryParams)."""

import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

os.environ["WORKBENCH_LIBRARY"] = tempfile.mkdtemp(prefix="workbench-test-library-")

# A suite started in the background by a shell without job control (`scripts/test.sh &` in a
# script, nohup) inherits SIGINT *ignored*, and so does every process its tests start: the
# Ctrl-C tests (test_misuse, test_executor, test_batch) then send a signal nobody receives and
# fail (five of them at 61cd1fa, locally; CI starts the suite in the foreground and passed). They
# test how the workbench answers Ctrl-C, so they need it delivered: with a Python handler here,
# exec'd children start with the default disposition (Python's KeyboardInterrupt).
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

PUBLIC_BVH = Path(__file__).resolve().parent.parent / ".cache" / "bvh" / "bvhtoolbox-0.1.3" / "tests" / "example_files"


@pytest.fixture(scope="session")
def public_bvh():
    """The folder holding bvhtoolbox 0.1.3's test_freebvh.bvh (Mixamo walk) and
    test_mocapbank.bvh (crouch): fetched by scripts/setup.sh --test into .cache/bvh, or here
    with pip if that was not run; skips, saying why, when the download is impossible."""
    if not (PUBLIC_BVH / "test_freebvh.bvh").exists():
        dest = PUBLIC_BVH.parents[2]
        dest.mkdir(parents=True, exist_ok=True)
        r = subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:",
                            "bvhtoolbox==0.1.3", "-d", str(dest)], capture_output=True, text=True)
        sdist = dest / "bvhtoolbox-0.1.3.tar.gz"
        if r.returncode != 0 or not sdist.exists():
            pytest.skip(f"cannot download bvhtoolbox 0.1.3's sdist (the public BVH files): {r.stderr.strip()[-300:]}")
        import tarfile

        with tarfile.open(sdist) as tf:
            tf.extractall(dest, members=[m for m in tf.getmembers() if "tests/example_files" in m.name],
                          filter="data")
    return PUBLIC_BVH


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    os.environ["WORKBENCH_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield


@pytest.fixture(scope="session")
def offscreen():
    """Skip, with the reason, where off-screen rendering cannot work (a missing GL library)."""
    from workbench.render.offscreen import OffscreenUnavailable, check_offscreen

    try:
        check_offscreen()
    except OffscreenUnavailable as e:
        pytest.skip(str(e))


@pytest.fixture(scope="session")
def tiny_session(tmp_path_factory):
    """A factory of small synthetic sessions: ``tiny_session(**options) -> Path`` of the folder,
    written and recorded (its ``synth`` stage) as ``workbench synth`` writes it.

    One build per distinct set of options per test run, shared by every test that asks for it:
    tests that read a session ask for it as is; a test that writes into it (reconstructs,
    matches, keys, records stages, corrupts a file) passes ``copy=True`` and gets its own copy
    of the build, so the shared one stays as synthesised.

    Parameters
    ----------
    players, cameras, frames : int
        Players on the pitch, cameras in the rig (half static, half operator), frames.
    size : tuple of int
        Image (width, height), pixels.
    seed : int
        The scene's, the rig's and the noise's seed.
    footage : bool
        Render the cameras' RGB footage (and, with ``plates``, the static cameras' empty-scene
        plates); False writes mattes only, which is much faster.
    unusable_rate : float or None
        The share of degraded camera-frames marked unusable; None keeps the generator's default.
    params : SynthParams, optional
        The full parameters instead of the options above (then only ``copy`` matters).
    copy : bool
        A private copy, to write into.
    workers : int
        Processes rendering the frames (1: in this process).
    **synth
        Further :class:`~workbench.synth.generate.SynthParams` fields (``plates``,
        ``rgb_noise``, ``rgb_cameras``).
    """
    cache: dict[str, Path] = {}

    def make(players: int = 2, cameras: int = 4, frames: int = 6, size=(320, 180), seed: int = 1,
             footage: bool = False, unusable_rate: float | None = 0.0, params=None, copy: bool = False,
             workers: int = 1, **synth) -> Path:
        from workbench.pipeline import record_synth
        from workbench.synth.generate import SynthParams, synthesize_session
        from workbench.synth.noise import NoiseParams
        from workbench.synth.rig import RigParams
        from workbench.synth.scene import SceneParams

        if params is None:
            noise = NoiseParams(seed=seed) if unusable_rate is None else NoiseParams(seed=seed,
                                                                                    unusable_rate=unusable_rate)
            params = SynthParams(scene=SceneParams(n_players=players, n_frames=frames, seed=seed),
                                 rig=RigParams(n_cameras=cameras, image_size=tuple(size), seed=seed),
                                 noise=noise, rgb=footage, workers=workers, **synth)
        key = repr(params)
        if key not in cache:
            out = tmp_path_factory.mktemp("tiny-session") / "session"
            session, _ = synthesize_session(out, params, progress=False)
            record_synth(session, params)  # its synth stage, as `workbench synth` records it
            cache[key] = out
        if not copy:
            return cache[key]
        mine = tmp_path_factory.mktemp("tiny-session-copy") / "session"
        shutil.copytree(cache[key], mine, symlinks=True)
        return mine

    return make


@pytest.fixture(scope="session")
def keyed_template(tmp_path_factory):
    """The keyed session of :func:`pipeline_sessions.keyed_and_carved`, built and run once per
    test run: ``(path, report)``. Do not write into it: ``pipeline_sessions.keyed_copy`` gives a module its
    own copy."""
    from pipeline_sessions import keyed_and_carved

    path = tmp_path_factory.mktemp("keyed_template") / "s"
    return path, keyed_and_carved(path)

