"""End to end: `workbench synth` writes a session with truth that reproduces; `info` reads it."""

import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.session import open_session
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams


def _params(seed=0, rgb=True):
    return SynthParams(scene=SceneParams(n_players=4, n_frames=4, seed=seed),
                       rig=RigParams(n_cameras=4, image_size=(1280, 720), seed=seed),
                       noise=NoiseParams(seed=seed), rgb=rgb, workers=1)


@pytest.fixture(scope="module")
def small(tiny_session):
    return open_session(tiny_session(params=_params()))


def test_session_contents(small):
    s = small
    assert s.n_frames == 4 and s.n_cameras == 4 and s.cameras_true is not None
    assert s.mattes.shape == (4, 4, 720, 1280) and s.mattes_true.shape == (4, 4, 720, 1280)
    assert s.has_video()
    img = s.frame(3, 1)
    assert img.shape == (720, 1280, 3) and img.dtype == np.uint8
    assert s.array("truth_joints").shape == (4, 5, 15, 3)
    assert len(s.meta["truth"]["actors"]) == 5
    assert all(1.0 <= r <= 2.05 for r in s.meta["calibration_rms_px"])
    # the exact mattes hold the players; the degraded ones are close but not equal
    mt, m = s.array("mattes_true")[:], s.array("mattes")[:]
    assert mt.sum() > 0
    # operator cameras (zoomed in): the degraded matte keeps most of the true silhouette
    op = [c for c in range(4) if s.cameras[c].kind == "operator"]
    inter = (mt[:, op] & m[:, op]).sum()
    assert inter / mt[:, op].sum() > 0.6 and not np.array_equal(mt, m)
    assert "synth" in s.stages


def test_same_seed_same_session(small, tmp_path):
    from workbench.synth import background

    session, _ = synthesize_session(tmp_path / "again", _params(), progress=False)
    assert not background._MIP_CACHE          # the texture's pyramid (~160 MB at 1080p) is not kept
    a = open_session(tmp_path / "again")
    assert np.array_equal(a.array("mattes")[:], small.array("mattes")[:])
    assert np.array_equal(a.array("truth_joints")[:], small.array("truth_joints")[:])
    for c in range(4):
        assert np.array_equal(a.cameras[c].R, small.cameras[c].R)


def test_mattes_follow_the_true_cameras(small):
    """A true matte contains the projections of the actors' trunk joints (true calibration)."""
    names = small.meta["truth"]["joint_names"]
    trunk = [names.index(n) for n in ("root", "chest", "neck")]
    joints = small.array("truth_joints")[:][:, :, trunk]
    hits = total = 0
    for t in range(4):
        for c in range(4):
            cam = small.camera(c, t, true=True)
            uv, z = cam.project(joints[t].reshape(-1, 3))
            ok = cam.in_image(uv, z, margin=-2)
            px = np.round(uv[ok]).astype(int)
            m = small.matte(t, c, true=True)
            hits += m[px[:, 1], px[:, 0]].sum()
            total += ok.sum()
    assert total > 0 and hits / total > 0.97


def test_cli_synth_and_info(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["synth", str(out), "--players", "3", "--cameras", "4", "--frames", "4", "--size", "256x144",
               "--seed", "2", "--workers", "1", "--json", "--preview", str(tmp_path / "prev")])
    assert rc == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["players"] == 3 and info["cameras"] == 4 and info["frames"] == 4
    assert 1.0 <= info["reprojection_rms_px"] <= 2.05
    assert (tmp_path / "prev" / "cli_contact_sheet.png").stat().st_size > 10_000
    rc = main(["info", str(out), "--json"])
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and again["players"] == 3 and again["reprojection_rms_px"] == info["reprojection_rms_px"]
    rc = main(["info", str(out)])
    text = capsys.readouterr().out
    assert "3 players" in text and "reprojection RMS" in text


def test_info_on_a_damaged_session_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "session.json").write_text('{"schema": 1, "name": ')
    assert main(["info", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "session.json" in err and "line" in err


_SYNTH_FORK_SIGINT = """
import os, signal, sys
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams
forks = []
def at_fork():                        # in the parent, as each render worker is forked: Ctrl-C to the group
    forks.append(1)
    if len(forks) == 2:
        os.killpg(0, signal.SIGINT)
        sum(range(1000))
os.register_at_fork(after_in_parent=at_fork)
params = SynthParams(scene=SceneParams(n_players=1, n_frames=6, seed=0),
                     rig=RigParams(n_cameras=2, image_size=(160, 90), seed=0), rgb=True, workers=2)
try:
    synthesize_session(sys.argv[1], params, progress=False)
    print("finished", flush=True)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_ctrl_c_while_the_render_workers_fork_interrupts_the_synthesis(tmp_path):
    """SIGINT to the process group in the moment the synthesis forks its render workers: the
    synthesis raises KeyboardInterrupt (CPython drops one raised in the at-fork hook, and a worker
    still starting died of it), and no worker prints a traceback."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-c", _SYNTH_FORK_SIGINT, str(tmp_path / "s")], capture_output=True,
                       text=True, timeout=300, cwd=Path(__file__).resolve().parents[1], start_new_session=True)
    assert r.stdout.strip() == "interrupted", (r.stdout, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr[-2000:]


def test_footage_file_is_verified_in_blocks_and_names_the_field(small, tmp_path, monkeypatch):
    """A camera's video is checked against session.json without reading it whole (a video can
    be gigabytes: Session.file reads a product whole, which the dashboard's index did), and a
    truncated one is refused naming the file and field."""
    import shutil

    from workbench.errors import DataError
    from workbench.session.model import Session

    s = open_session(shutil.copytree(small.path, tmp_path / "s"))
    monkeypatch.setattr(Session, "_read_product", lambda *a: pytest.fail("a video was read whole"))
    path = s.footage_file("cam01")
    assert path.suffix == ".avi" and path.stat().st_size > 0
    assert s.frame(2, "cam01").shape == (720, 1280, 3)
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size - 100)
    with pytest.raises(DataError, match=r"video_cam01.*products\.video_cam01"):
        open_session(s.path).footage_file(1)
    with pytest.raises(KeyError):
        s.footage_file("nope")


def _avi_key_frames(path) -> list[bool]:
    """Each video chunk's key-frame flag (AVIIF_KEYFRAME, 0x10) in the AVI's ``idx1`` index."""
    import struct

    data = open(path, "rb").read()
    at = data.rfind(b"idx1")
    n = struct.unpack("<I", data[at + 4:at + 8])[0] // 16
    return [bool(struct.unpack("<4sIII", data[at + 8 + 16 * k:at + 24 + 16 * k])[1] & 0x10) for k in range(n)]


def test_lossless_footage_is_intra_only(tmp_path):
    """Every FFV1 frame is a key frame, as Motion-JPEG's are (FFmpeg's FFV1 made one every
    12 frames: a seek then decoded up to 11 frames more), and a seek reads the frame exactly."""
    from workbench.session.video import VideoFrames, VideoWriters

    img = np.random.default_rng(1).integers(0, 256, (14, 48, 64, 3), dtype=np.uint8)
    for codec in ("ffv1", "mjpeg"):
        w = VideoWriters(tmp_path / codec, ["cam"], (64, 48), 25.0, codec=codec)
        for k in range(len(img)):
            w.write(img[k][None])
        (path,) = w.close()
        flags = _avi_key_frames(path)
        assert len(flags) == len(img) and all(flags), (codec, flags)
    r = VideoFrames(path.parent.parent / "ffv1" / path.name, len(img), (64, 48))
    np.testing.assert_array_equal(r.read(13), img[13])
    np.testing.assert_array_equal(r.read(2), img[2])
    r.close()


def test_lossless_footage_is_the_rendered_pixels(tmp_path, capsys):
    """``--footage-codec ffv1``: a frame written is the frame read, exactly (Motion-JPEG is
    not); a synthesised session's footage and plates are FFV1, recorded as such in its synth
    stage, and the scene is the Motion-JPEG session's to within the JPEG error."""
    from workbench.pipeline import synth_record
    from workbench.session.video import VideoFrames, VideoWriters

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (2, 90, 160, 3), dtype=np.uint8)
    got = {}
    for codec in ("ffv1", "mjpeg"):
        w = VideoWriters(tmp_path / codec, ["cam"], (160, 90), 25.0, codec=codec)
        for k in range(2):
            w.write(img[k][None])
        (path,) = w.close()
        r = VideoFrames(path, 2, (160, 90))
        got[codec] = np.stack([r.read(0), r.read(1)])
        r.close()
    np.testing.assert_array_equal(got["ffv1"], img)
    assert np.abs(got["mjpeg"].astype(int) - img).mean() > 5          # noise does not survive JPEG
    with pytest.raises(ValueError, match="codec"):
        VideoWriters(tmp_path / "x", ["cam"], (160, 90), 25.0, codec="h264")
    sessions = {}
    for codec in ("ffv1", "mjpeg"):
        out = tmp_path / f"s_{codec}"
        assert main(["synth", str(out), "--players", "2", "--cameras", "4", "--frames", "2", "--size", "320x180",
                     "--workers", "1", "--footage-codec", codec]) == 0
        sessions[codec] = open_session(out)
    capsys.readouterr()
    s = sessions["ffv1"]
    assert VideoFrames(s.footage_file(0)).fourcc.upper() == "FFV1"
    assert VideoFrames(sessions["mjpeg"].footage_file(0)).fourcc.upper() == "MJPG"
    a, b = s.frame(1, 0).astype(int), sessions["mjpeg"].frame(1, 0).astype(int)
    assert 0 < np.abs(a - b).mean() < 3
    assert synth_record(SynthParams(footage_codec="ffv1"))["footage_codec"] == "ffv1"
    assert "footage_codec" not in synth_record(SynthParams())       # the default's record is as before
    with pytest.raises(ValueError, match="footage_codec"):
        SynthParams(footage_codec="h264")
