"""Correct under misuse (issue 13): bad input and interruptions give one clear message, the
right exit status, no traceback, and leave a session's files byte-identical.

One small session is made once per module (2 players, 4 cameras, 6 frames, 5 cm voxels)
and copied for each probe. Probes run the command line in this process
(``workbench.cli.main``); only kill -9, Ctrl-C and the read-only file system need a
subprocess. Every probe of :data:`PROBES` asserts

- the exit status (2 for bad input, 0 where the case holds),
- a message naming the file or the field (each expected piece, case-insensitive),
- no traceback on stderr,
- the session's files byte-identical afterwards when the command failed.
"""

from __future__ import annotations

import hashlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main

ROOT = Path(__file__).resolve().parents[1]
# reconstruct flags of the small session: the degraded truth mattes (the `mattes` array the probes damage)
FAST = ["--mattes", "degraded", "--voxel", "0.05", "--eval-every", "100", "--workers", "1"]


# ----------------------------------------------------------------------------- the sessions


def _run(argv, capsys=None) -> int:
    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """``base``: synthesised, reconstructed, matched and judged; ``stale``: its copy
    reconstructed again at another tolerance (new tracks, old matches)."""
    root = tmp_path_factory.mktemp("misuse")
    base = root / "base"
    assert _run(["synth", base, "--players", 2, "--cameras", 4, "--frames", 6, "--seed", 1, "--small",
                 "--workers", 1, "--json"]) == 0
    assert _run(["reconstruct", base, *FAST, "--json"]) == 0
    assert _run(["match", base, "--json"]) == 0
    assert _run(["evaluate", base, "--json"]) == 0
    stale = root / "stale"
    shutil.copytree(base, stale)
    assert _run(["reconstruct", stale, *FAST, "--tolerance", "1.5", "--json"]) == 0
    synth_only = root / "synth_only"
    assert _run(["synth", synth_only, "--players", 1, "--cameras", 3, "--frames", 2, "--small", "--no-rgb",
                 "--workers", 1, "--json"]) == 0
    recording = root / "recording"
    assert _run(["export-recording", base, recording, "--json"]) == 0
    return {"base": base, "stale": stale, "synth_only": synth_only, "recording": recording}


def snapshot(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (lock files aside), by relative path."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != ".session.lock":
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ----------------------------------------------------------------------------- damage helpers


def _edit_json(s: Path, fn) -> None:
    p = s / "session.json"
    d = json.loads(p.read_text())
    fn(d)
    p.write_text(json.dumps(d))


def _set_meta(key, value):
    def prep(s: Path, tmp: Path):
        _edit_json(s, lambda d: d["meta"].__setitem__(key, value))
    return prep


def _flip_chunk(array: str):
    def prep(s: Path, tmp: Path):
        chunks = sorted(p for p in (s / "arrays.zarr").glob(f"{array}.v*/c/**/*") if p.is_file())
        p = chunks[len(chunks) // 2]
        b = bytearray(p.read_bytes())
        n = len(b) // 2
        b[n:n + 8] = bytes(x ^ 0xFF for x in b[n:n + 8])
        p.write_bytes(bytes(b))
    return prep


def _remove_chunk(array: str):
    def prep(s: Path, tmp: Path):
        chunks = sorted(p for p in (s / "arrays.zarr").glob(f"{array}.v*/c/**/*") if p.is_file())
        chunks[0].unlink()
    return prep


def _garble_video(same_size: bool):
    def prep(s: Path, tmp: Path):
        p = sorted((s / "products").glob("video_cam00*"))[0]
        b = bytearray(p.read_bytes())
        if same_size:
            n = len(b) // 2
            b[n:n + 64] = bytes(64)
        else:
            b = b[: len(b) // 2]
        p.write_bytes(bytes(b))
    return prep


def _all_on_mattes(s: Path, tmp: Path):
    from workbench.session import open_session

    ss = open_session(s)
    a = ss.array("mattes")
    rec = ss._arrays["mattes"]
    ss.put_array("mattes", np.ones(a.shape, a.dtype), chunks=tuple(rec["chunks"]), layout=rec.get("layout"))


def _no_mattes(s: Path):
    from workbench.session import open_session

    ss = open_session(s)
    a = ss.array("mattes")
    rec = ss._arrays["mattes"]
    ss.put_array("mattes", np.zeros(a.shape, a.dtype), chunks=tuple(rec["chunks"]), layout=rec.get("layout"))


def _write(name: str, text: str):
    def prep(s: Path, tmp: Path):
        (tmp / name).write_text(text)
    return prep


def _touch(name: str, text: str = "keep me"):
    return _write(name, text)


def _nan_camera(s: Path, tmp: Path):
    text = (s / "session.json").read_text()
    d = json.loads(text)
    d["cameras"][0]["t"][0][0] = None
    (s / "session.json").write_text(json.dumps(d))


def _session_json(text: str):
    def prep(s: Path, tmp: Path):
        (s / "session.json").write_text(text)
    return prep


def _truncate_session_json(s: Path, tmp: Path):
    b = (s / "session.json").read_bytes()
    (s / "session.json").write_bytes(b[: len(b) // 2])


def _schema(v):
    return lambda s, tmp: _edit_json(s, lambda d: d.__setitem__("schema", v))


def _remove_product(name: str):
    def prep(s: Path, tmp: Path):
        for p in (s / "products").glob(f"{name}.v*"):
            p.unlink()
    return prep


def _calibration(edit):
    """Edit camera cam01's calibration file of a recording (``edit(text) -> text``)."""
    def prep(s: Path, tmp: Path):
        p = s / "cam01" / "calibration.yml"
        p.write_text(edit(p.read_text()))
    return prep


def _k_bottom_row_zero(text: str) -> str:
    import re

    i = text.index("camera_matrix")
    j = text.index("]", i)
    block = re.sub(r"([-\d.e+]+)(\s*)$", r"0.\2", text[i:j])        # the last number (K[2, 2]) becomes 0
    return text[:i] + block + text[j:]


def _k_rows_4(text: str) -> str:
    i = text.index("camera_matrix")
    return text[:i] + text[i:].replace("rows: 3", "rows: 4", 1)


def _deep_bvh(s: Path, tmp: Path, n: int = 5000):
    text = "HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
    text += "".join(f"JOINT j{i}\n{{\n OFFSET 0 1 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(n))
    text += "End Site\n{\n OFFSET 0 1 0\n}\n" + "}\n" * (n + 1)
    text += "MOTION\nFrames: 1\nFrame Time: 0.04\n" + " ".join(["0"] * (3 + 3 * n)) + "\n"
    (tmp / "deep.bvh").write_text(text)


def _pair(*preps):
    def prep(s, tmp):
        for p in preps:
            p(s, tmp)
    return prep


# ----------------------------------------------------------------------------- the table


@dataclass
class Probe:
    """One misuse: the command line (``{s}`` the session copy, ``{tmp}`` a scratch folder),
    the session it works on, damage done first, the exit status and message pieces wanted."""

    id: str
    argv: str
    session: str | None = "base"
    status: int = 2
    says: tuple = ()
    prep: Callable | None = None
    issue: str = ""
    check: Callable | None = None      # extra assertion on (session copy, tmp, stderr)
    unchanged: bool = field(default=True)


BAD_TOML = '[reconstruct.cvh]\ntolerance_px = -5\n'
PROBES = [
    # 1. stale results
    Probe("evaluate-stale", "evaluate {s}", "stale", 2, ("session.json", "stale", "tracks", "workbench match"), issue="1"),
    Probe("render-stale", "render {s} --frame 0 --camera 0 --kind proxies --out {tmp}/v.png", "stale", 2,
          ("stale", "workbench match"), issue="1"),
    Probe("export-stale", "export {s} --out {tmp}/ex", "stale", 2, ("stale", "workbench match"), issue="1"),
    Probe("evaluate-stale-rematch", "evaluate {s} --rematch --json", "stale", 0, (), issue="1", unchanged=False),
    Probe("evaluate-current", "evaluate {s} --json", "base", 0, (), issue="1 holds", unchanged=False),
    Probe("evaluate-stale-mattes", "evaluate {s}", "base", 2, ("stale", "mattes", "workbench reconstruct"),
          prep=_all_on_mattes, issue="1"),
    # 2. invalid parameters
    Probe("reconstruct-tolerance-neg", "reconstruct {s} --tolerance -5", "base", 2, ("--tolerance", ">= 0"), issue="2"),
    Probe("evaluate-every-neg", "evaluate {s} --every -3", "base", 2, ("--every",), issue="2"),
    Probe("evaluate-every-0", "evaluate {s} --every 0", "base", 2, ("--every",), issue="5"),
    Probe("synth-players-huge", "synth {tmp}/n --players 100000 --small", None, 2, ("--players", "1-100"), issue="2"),
    Probe("synth-players-0", "synth {tmp}/n --players 0 --small", None, 2, ("--players",), issue="2"),
    Probe("synth-cameras-1", "synth {tmp}/n --cameras 1 --small", None, 2, ("--cameras",), issue="2"),
    Probe("synth-frames-0", "synth {tmp}/n --frames 0 --small", None, 2, ("--frames",), issue="2"),
    Probe("synth-rate-0", "synth {tmp}/n --rate 0 --small", None, 2, ("--rate",), issue="5"),
    Probe("synth-seed-neg", "synth {tmp}/n --seed -1 --small", None, 2, ("--seed",), issue="2"),
    Probe("synth-out-of-library", "synth {tmp}/n --out-of-library 2 --small", None, 2, ("--out-of-library",), issue="2"),
    Probe("synth-calib-rms-neg", "synth {tmp}/n --calib-rms -1 2 --small", None, 2, ("--calib-rms",), issue="2"),
    Probe("synth-size-tiny", "synth {tmp}/n --size 10x10", None, 2, ("image size",), issue="2 holds"),
    Probe("synth-workers-0", "synth {tmp}/n --workers 0 --small", None, 2, ("--workers",), issue="2"),
    Probe("reconstruct-voxel-0", "reconstruct {s} --voxel 0", "base", 2, ("--voxel",), issue="5"),
    Probe("reconstruct-voxel-nan", "reconstruct {s} --voxel nan", "base", 2, ("--voxel",), issue="2"),
    Probe("reconstruct-min-views-0", "reconstruct {s} --min-views 0", "base", 2, ("--min-views",), issue="2"),
    Probe("reconstruct-max-rejections-neg", "reconstruct {s} --max-rejections -1", "base", 2, ("--max-rejections",),
          issue="2"),
    Probe("reconstruct-min-views-above-cameras", "reconstruct {s} --min-views 9", "base", 2,
          ("session.json", "--min-views", "4 cameras"), issue="2"),
    Probe("reconstruct-empty-hull", "reconstruct {s} --mattes degraded --workers 1 --voxel 0.05", "base", 2,
          ("mattes", "empty in all 6 frames", "nothing was committed"), prep=lambda s, tmp: _no_mattes(s), issue="2"),
    Probe("reconstruct-eval-every-0", "reconstruct {s} --eval-every 0", "base", 2, ("--eval-every",), issue="2"),
    Probe("reconstruct-workers-0", "reconstruct {s} --workers 0", "base", 2, ("--workers",), issue="2"),
    Probe("reconstruct-all-on-mattes", "reconstruct {s} --mattes degraded --workers 1", "base", 2,
          ("arrays.zarr/mattes", "gib a frame", "--max-memory"), prep=_all_on_mattes, issue="2"),
    Probe("run-executor-foo", "run {s} --executor foo", "base", 2, ("--executor",), issue="5"),
    Probe("run-tolerance-neg", "run {s} --tolerance -1", "base", 2, ("--tolerance",), issue="2"),
    Probe("run-max-memory-0", "run {s} --max-memory 0", "base", 2, ("--max-memory",), issue="2"),
    Probe("params-toml-range", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "reconstruct.cvh.tolerance_px"),
          prep=_write("p.toml", BAD_TOML), issue="2"),
    Probe("params-yaml-range", "run {s} --params {tmp}/p.yaml", "base", 2, ("p.yaml", "judge.every"),
          prep=_write("p.yaml", "judge:\n  every: 0\n"), issue="2"),
    Probe("params-toml-type", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "tolerance_px", "number"),
          prep=_write("p.toml", '[reconstruct.cvh]\ntolerance_px = "wide"\n'), issue="2"),
    Probe("params-toml-method", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "match.methods"),
          prep=_write("p.toml", '[match]\nmethods = ["shape", "guess"]\n'), issue="2"),
    Probe("params-toml-region", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "reconstruct.cvh.region"),
          prep=_write("p.toml", '[reconstruct.cvh]\nregion = [[10, -10], [-5, 5], [0, 2]]\n'), issue="2"),
    Probe("params-toml-mattes", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "reconstruct.mattes"),
          prep=_write("p.toml", '[reconstruct]\nmattes = "painted"\n'), issue="2"),
    Probe("params-toml-unknown", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "unknown", "tolerence"),
          prep=_write("p.toml", '[reconstruct.cvh]\ntolerence = 2\n'), issue="2 holds"),
    Probe("params-toml-garbled", "run {s} --params {tmp}/p.toml", "base", 2, ("p.toml", "line 1"),
          prep=_write("p.toml", '[reconstruct\n'), issue="2 holds"),
    Probe("params-missing", "run {s} --params {tmp}/nowhere.toml", "base", 2, ("nowhere.toml",), issue="2 holds"),
    Probe("library-rate-0", "library walk --selfsim walk --rate 0 --out {tmp}/lib", None, 2, ("--rate",), issue="2"),
    Probe("demo-players-0", "demo {tmp}/demo --players 0", None, 2, ("--players",), issue="2"),
    Probe("demo-judge-every-0", "demo {tmp}/demo --judge-every 0", None, 2, ("--judge-every",), issue="15"),
    # 3. a data error inside a worker reaches the parent intact
    Probe("match-damaged-chunk", "match {s}", "base", 2, ("tracks_voxels", "chunk", "damaged"),
          prep=_flip_chunk("tracks_voxels"), issue="3"),
    Probe("match-missing-chunk", "match {s}", "base", 2, ("tracks_voxels", "missing"),
          prep=_remove_chunk("tracks_voxels"), issue="3 holds"),
    # 5. messages, not tracebacks
    Probe("synth-onto-session", "synth {s} --players 2 --cameras 4 --frames 2 --small", "base", 2,
          ("not empty", "--overwrite"), issue="5"),
    Probe("synth-onto-file", "synth {tmp}/f --small", None, 2, ("exists", "not a folder"), prep=_touch("f"), issue="5"),
    Probe("export-onto-file", "export {s} --out {tmp}/f", "base", 2, ("f", "not a folder"), prep=_touch("f"), issue="5"),
    Probe("evaluate-out-onto-file", "evaluate {s} --out {tmp}/f", "base", 2, ("f", "not a folder"), prep=_touch("f"),
          issue="5"),
    Probe("export-frames-reversed", "export {s} --out {tmp}/ex --frames 8:2", "base", 2, ("--frames", "8:2"), issue="5"),
    Probe("export-frames-garbled", "export {s} --out {tmp}/ex --frames a:b", "base", 2, ("--frames",), issue="5"),
    Probe("export-frames-past-end", "export {s} --out {tmp}/ex --frames 50:60", "base", 2, ("--frames", "last frame"),
          issue="5"),
    Probe("serve-port-70000", "serve {s} --port 70000", "base", 2, ("--port",), issue="5"),
    Probe("serve-password-argv", "serve {s} --address 0.0.0.0 --password hunter2-hunter2", "base", 2,
          ("--password", "ps"), issue="7"),
    Probe("serve-cert-without-key", "serve {s} --address 0.0.0.0 --ssl-certfile {tmp}/c.pem", "base", 2,
          ("--ssl-keyfile",), prep=_touch("c.pem"), issue="7"),
    Probe("serve-outside-root", "serve {s} --root {tmp}", "base", 2, ("root",), issue="7 holds"),
    Probe("info-meta-noise", "info {s}", "base", 2, ("session.json", "meta.noise"), prep=_set_meta("noise", 5),
          issue="5"),
    Probe("info-meta-rms", "info {s}", "base", 2, ("session.json", "meta.calibration_rms_px"),
          prep=_set_meta("calibration_rms_px", "two"), issue="5"),
    Probe("info-missing-folder", "info {tmp}/nothing", None, 2, ("nothing", "does not exist"), issue="holds"),
    Probe("info-garbled-json", "info {s}", "base", 2, ("session.json", "line 1"), prep=_session_json('{"schema": 1,,'),
          issue="holds"),
    Probe("info-empty-json", "info {s}", "base", 2, ("session.json", "empty"), prep=_session_json(""), issue="holds"),
    Probe("info-truncated-json", "info {s}", "base", 2, ("session.json",), prep=_truncate_session_json, issue="holds"),
    Probe("info-schema-99", "info {s}", "base", 2, ("session.json", "schema"), prep=_schema(99), issue="holds"),
    Probe("info-camera-nan", "info {s}", "base", 2, ("session.json", "cameras[0]", "t"), prep=_nan_camera,
          issue="holds"),
    Probe("evaluate-product-gone", "evaluate {s}", "base", 2, ("matches", "does not exist"),
          prep=_remove_product("matches"), issue="holds"),
    Probe("evaluate-no-tracks", "evaluate {s}", "synth_only", 2, ("tracks",), issue="holds"),
    Probe("match-no-tracks", "match {s}", "synth_only", 2, ("tracks",), issue="holds"),
    Probe("render-no-such-camera", "render {s} --frame 0 --camera cam99 --kind matte --out {tmp}/v.png", "base", 2,
          ("cam99",), issue="holds"),
    Probe("render-frame-neg", "render {s} --frame -1 --camera 0 --kind matte --out {tmp}/v.png", "base", 2,
          ("--frame",), issue="5"),
    Probe("render-frame-past-end", "render {s} --frame 99 --camera 0 --kind matte --out {tmp}/v.png", "base", 2,
          ("--frame 99", "0-5"), issue="5"),
    Probe("render-kind-bogus", "render {s} --frame 0 --kind bogus --out {tmp}/v.png", "base", 2, ("--kind",),
          issue="holds"),
    Probe("match-method-bogus", "match {s} --method bogus", "base", 2, ("--method",), issue="holds"),
    Probe("run-from-bogus", "run {s} --from bogus", "base", 2, ("--from",), issue="holds"),
    Probe("no-command", "", None, 2, ("command",), issue="holds"),
    # 6. silent wrong results
    Probe("render-garbled-video", "render {s} --frame 3 --camera 0 --kind original --out {tmp}/v.png", "base", 2,
          ("video_cam00", "checksum"), prep=_garble_video(True), issue="6"),
    Probe("render-truncated-video", "render {s} --frame 3 --camera 0 --kind original --out {tmp}/v.png", "base", 2,
          ("video_cam00", "bytes"), prep=_garble_video(False), issue="6"),
    Probe("render-out-folder", "render {s} --frame 0 --camera 0 --kind matte --out {tmp}/logs", "base", 2,
          ("logs", "folder"), prep=lambda s, tmp: (tmp / "logs").mkdir(), issue="6",
          check=lambda s, tmp, err: not (tmp / "logs.tmp").exists()),
    Probe("render-out-exists", "render {s} --frame 0 --camera 0 --kind matte --out {tmp}/v.png", "base", 2,
          ("v.png", "--overwrite"), prep=_touch("v.png"), issue="6",
          check=lambda s, tmp, err: (tmp / "v.png").read_text() == "keep me"),
    Probe("render-out-overwrite", "render {s} --frame 0 --camera 0 --kind matte --out {tmp}/v.png --overwrite",
          "base", 0, (), prep=_touch("v.png"), issue="6",
          check=lambda s, tmp, err: (tmp / "v.png").read_bytes()[:4] == b"\x89PNG"),
    Probe("render-matte-holds", "render {s} --frame 0 --camera 0 --kind matte --out {tmp}/v.png", "base", 0, (),
          issue="holds", check=lambda s, tmp, err: (tmp / "v.png").read_bytes()[:4] == b"\x89PNG"),
    Probe("info-holds", "info {s} --json", "base", 0, (), issue="holds"),
    # calibrations, BVH (through `workbench import` and `library add`)
    Probe("import-k-bottom-row", "import {s} {tmp}/imp", "recording", 2, ("cam01/calibration.yml", "bottom row"),
          prep=_calibration(_k_bottom_row_zero), issue="6", check=lambda s, tmp, err: not (tmp / "imp").exists()),
    Probe("import-rows-cols", "import {s} {tmp}/imp", "recording", 2,
          ("cam01/calibration.yml", "camera_matrix", "rows 4 x cols 3"), prep=_calibration(_k_rows_4), issue="5",
          check=lambda s, tmp, err: not (tmp / "imp").exists()),
    Probe("import-rate-0", "import {s} {tmp}/imp --rate 0", "recording", 2, ("--rate",), issue="2"),
    Probe("import-onto-file", "import {s} {tmp}/f", "recording", 2, ("f",), prep=_touch("f"), issue="5",
          check=lambda s, tmp, err: (tmp / "f").read_text() == "keep me"),
    Probe("import-holds", "import {s} {tmp}/imp --json", "recording", 0, (), issue="holds"),
    Probe("library-add-deep-bvh", "library add {tmp}/deep.bvh", None, 2, ("deep.bvh", "nested too deeply"),
          prep=_deep_bvh, issue="5"),
]


@pytest.mark.parametrize("probe", PROBES, ids=[p.id for p in PROBES])
def test_probe(probe: Probe, sessions, tmp_path, capsys):
    s = tmp_path / "s"
    if probe.session is not None:
        shutil.copytree(sessions[probe.session], s)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    if probe.prep is not None:
        probe.prep(s, scratch)
    before = snapshot(s) if probe.session is not None else None
    capsys.readouterr()
    argv = [a.format(s=s, tmp=scratch) for a in probe.argv.split()] if probe.argv else []
    status = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert status == probe.status, f"status {status}, stderr: {err[-800:]}"
    low = err.lower()
    for piece in probe.says:
        assert piece.lower() in low, f"{piece!r} not in: {err[-800:]}"
    if status != 0:
        last = [ln for ln in err.splitlines() if ln.strip()][-1]
        assert "error" in last, err[-400:]
    if probe.session is not None and (status != 0 or probe.unchanged):
        assert snapshot(s) == before, "the failed command changed the session's files"
    if probe.check is not None:
        assert probe.check(s, scratch, err)


def test_the_table_holds_sixty_probes():
    assert len(PROBES) >= 60
    assert len({p.id for p in PROBES}) == len(PROBES)


# ----------------------------------------------------------------------------- beyond the table


def test_errors_pickle_with_their_fields():
    import pickle

    from workbench.errors import DataError, ParameterError, StaleError

    for e in (DataError("f.json", "field 'x' is wrong"), ParameterError("run.toml", "judge.every", "must be >= 1"),
              StaleError("s/session.json", "product 'matches' is stale")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and back.source == e.source


def test_parameter_dataclasses_refuse_bad_values():
    from workbench.errors import ParameterError
    from workbench.evaluate.judge import JudgeParams
    from workbench.matching.match import MatchParams
    from workbench.reconstruct.cvh import CVHParams
    from workbench.reconstruct.run import ReconstructParams
    from workbench.synth.noise import NoiseParams
    from workbench.synth.rig import RigParams
    from workbench.synth.scene import SceneParams

    bad = [(CVHParams, {"tolerance_px": -5}, "tolerance_px"), (CVHParams, {"voxel": 0}, "voxel"),
           (CVHParams, {"min_views": 0}, "min_views"), (ReconstructParams, {"eval_every": 0}, "eval_every"),
           (ReconstructParams, {"mattes": "x"}, "mattes"), (MatchParams, {"alpha": 2}, "alpha"),
           (MatchParams, {"methods": ()}, "methods"), (JudgeParams, {"every": -3}, "every"),
           (SceneParams, {"n_players": 100000}, "n_players"), (SceneParams, {"n_frames": 0}, "n_frames"),
           (RigParams, {"n_cameras": 1}, "n_cameras"), (NoiseParams, {"shot_noise": 2}, "shot_noise"),
           (NoiseParams, {"calib_rms_px": (2, 1)}, "calib_rms_px")]
    for cls, kw, name in bad:
        with pytest.raises(ParameterError, match=name):
            cls(**kw)
    CVHParams(), ReconstructParams(), MatchParams(), JudgeParams(), SceneParams(), RigParams(), NoiseParams()


def test_calibration_errors_name_the_node(tmp_path):
    from workbench.errors import DataError
    from workbench.session.calibration_io import read_opencv_calibration

    def mat(rows, cols, data):
        return (f"!!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ "
                + ", ".join(f"{v}." for v in data) + " ]\n")

    def write(name, K, T=(0, 0, 10), t_rows=3):
        text = ("%YAML:1.0\n---\ncamera_matrix: " + mat(3, 3, K) + "distortion_coefficients: " + mat(1, 5, [0] * 5)
                + "R: " + mat(3, 3, [1, 0, 0, 0, 1, 0, 0, 0, 1]) + "T: " + mat(t_rows, 1, T)
                + "image_width: 640\nimage_height: 360\n")
        (tmp_path / name).write_text(text)
        return tmp_path / name

    good = write("good.yml", [1000, 0, 320, 0, 1000, 180, 0, 0, 1])
    assert read_opencv_calibration(good, n_frames=2).K.shape[-2:] == (3, 3)
    with pytest.raises(DataError, match="bottom row"):
        read_opencv_calibration(write("k.yml", [1000, 0, 320, 0, 1000, 180, 0, 0, 0]), n_frames=2)
    with pytest.raises(DataError, match=r"node 'T'.*rows 4 x cols 1"):
        read_opencv_calibration(write("rows.yml", [1000, 0, 320, 0, 1000, 180, 0, 0, 1], t_rows=4), n_frames=2)


def test_colour_mattes_are_warned(tmp_path):
    from PIL import Image

    from workbench.session.matte_import import ColourMatteWarning, read_matte

    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[5:15, 5:20] = (255, 0, 0)                 # red foreground
    Image.fromarray(rgb).save(tmp_path / "0001.png")
    with pytest.warns(ColourMatteWarning, match="0001.png"):
        m = read_matte(tmp_path / "0001.png")
    assert m.max() == 76                          # what the warning says
    grey = np.zeros((20, 30, 3), np.uint8)
    grey[5:15, 5:20] = 255
    (tmp_path / "g").mkdir()
    Image.fromarray(grey).save(tmp_path / "g" / "0001.png")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_matte(tmp_path / "g" / "0001.png").max() == 255   # grey stored as RGB: no warning
    # a 0/1 mask (ZJU-MoCap's, a label map) is 0/255; a matte with other small values is as stored
    Image.fromarray((grey[..., 0] > 0).astype(np.uint8), "L").save(tmp_path / "g" / "0002.png")
    m = read_matte(tmp_path / "g" / "0002.png")
    assert m.dtype == np.uint8 and set(np.unique(m)) == {0, 255} and (m > 0).sum() == 150
    soft = (grey[..., 0] > 0).astype(np.uint8) * 2
    Image.fromarray(soft, "L").save(tmp_path / "g" / "0003.png")
    assert np.array_equal(read_matte(tmp_path / "g" / "0003.png"), soft)


def test_a_5000_deep_bvh_is_a_data_error(tmp_path):
    from workbench.errors import DataError
    from workbench.library.bvh import parse_bvh

    n = 5000
    text = "HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
    text += "".join(f"JOINT j{i}\n{{\n OFFSET 0 1 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(n))
    text += "End Site\n{\n OFFSET 0 1 0\n}\n" + "}\n" * (n + 1)
    text += "MOTION\nFrames: 1\nFrame Time: 0.04\n" + " ".join(["0"] * (3 + 3 * n)) + "\n"
    (tmp_path / "deep.bvh").write_text(text)
    with pytest.raises(DataError, match="deep.bvh.*nested too deeply"):
        parse_bvh(tmp_path / "deep.bvh")


def test_the_dashboard_names_the_command_for_stale_matches(sessions):
    from workbench.dashboard.shared import SharedSession

    _, m, note = SharedSession(sessions["stale"]).matches_entry()
    assert "workbench match" in note and "tracks" in note
    _, m, note = SharedSession(sessions["base"]).matches_entry()
    assert note == "" and m is not None


def test_two_writers_conflict_with_a_message_and_lose_nothing(sessions, tmp_path, capsys, monkeypatch):
    """A second ``match`` commits while the first is computing: the first stops with exit
    status 2 and a message, and the second's commit stays."""
    import workbench.matching.match as match_mod
    from workbench.session import open_session

    s = tmp_path / "s"
    shutil.copytree(sessions["base"], s)
    real = match_mod.build_library
    done = []

    def library_then_another_writer(*a, **k):
        lib = real(*a, **k)
        if not done:
            other = open_session(s)
            other.put_json("note", {"by": "the other writer"})
            done.append(True)
        return lib

    monkeypatch.setattr(match_mod, "build_library", library_then_another_writer)
    capsys.readouterr()
    status = main(["match", str(s)])
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err
    assert "session.json" in err and "another" in err and "open_session" not in err
    assert open_session(s).json("note") == {"by": "the other writer"}


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start_carving(s: Path, extra_env=None, **popen):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **(extra_env or {}))
    p = subprocess.Popen([sys.executable, "-m", "workbench.cli", "reconstruct", str(s), "--workers", "2",
                          "--tolerance", "2.5", "--mattes", "degraded"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, **popen)
    t0 = time.time()
    while len(_children(p.pid)) < 2:           # the pool's workers are carving
        assert p.poll() is None, p.stderr.read().decode()[-2000:]
        assert time.time() - t0 < 120, "no pool workers appeared"
        time.sleep(0.05)
    time.sleep(0.3)
    return p, _children(p.pid)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG are Linux's")
def test_kill_9_leaves_no_worker_behind(sessions, tmp_path):
    s = tmp_path / "k9"
    shutil.copytree(sessions["base"], s)
    before = snapshot(s)
    p, workers = _start_carving(s)
    p.kill()
    p.wait(10)
    t_kill = time.time()
    while any(_alive(w) for w in workers) and time.time() - t_kill < 10:
        time.sleep(0.05)
    outlived = time.time() - t_kill
    assert not any(_alive(w) for w in workers), f"workers {workers} outlived their parent by {outlived:.1f} s"
    assert outlived < 5.0
    assert snapshot(s) == before                                  # nothing committed


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc is Linux's")
def test_ctrl_c_exits_130_without_a_traceback(sessions, tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) once the carve's progress
    bar shows a frame carved and others to go: the pool's workers are up and carving, whatever
    the box's load (4 cm voxels: the first frame comes in seconds, the other five take about
    as long again). A Ctrl-C while the pool forks is tests/test_executor.py's."""
    import re

    s = tmp_path / "cc"
    shutil.copytree(sessions["base"], s)
    before = snapshot(s)
    p = subprocess.Popen([sys.executable, "-m", "workbench.cli", "reconstruct", str(s), "--workers", "2",
                          "--tolerance", "2.5", "--mattes", "degraded", "--voxel", "0.04"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)), start_new_session=True)
    err = b""
    try:
        carving, deadline = None, time.monotonic() + 300                 # a silent stall fails, not hangs
        while carving is None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([p.stderr], [], [], left)[0]:
                break
            chunk = os.read(p.stderr.fileno(), 4096)                  # the bar's updates end in \r
            if not chunk:
                break
            err += chunk
            bars = re.findall(rb"cvh:[^\r\n]*?(\d+)/(\d+) \[", err)
            carving = next(((int(d), int(t)) for d, t in bars if 1 <= int(d) < int(t)), None)
        assert carving is not None and p.poll() is None, "the carve ended before a frame was done: " + err.decode()[-2000:]
        workers = _children(p.pid)
        os.killpg(p.pid, signal.SIGINT)                               # as the terminal does: the whole group
        rest = p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            p.kill()
    err = (err + rest).decode(errors="replace")
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    t0 = time.time()
    while any(_alive(w) for w in workers) and time.time() - t0 < 5:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
    assert snapshot(s) == before


@pytest.mark.skipif(shutil.which("unshare") is None or os.geteuid() != 0,
                    reason="needs root for a private read-only bind mount")
def test_a_read_only_session_fails_before_any_work(sessions, tmp_path):
    s = tmp_path / "ro"
    shutil.copytree(sessions["base"], s)
    before = snapshot(s)
    script = (f"mount --bind {s} {s} && mount -o remount,ro,bind {s} && exec {sys.executable} -m workbench.cli "
              f"reconstruct {s} --workers 1")
    t0 = time.time()
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    if "mount:" in r.stderr and r.returncode != 2:
        pytest.skip(f"no bind mounts here: {r.stderr.strip()[:200]}")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and "read-only" in r.stderr and str(s) in r.stderr
    assert time.time() - t0 < 60
    assert snapshot(s) == before
