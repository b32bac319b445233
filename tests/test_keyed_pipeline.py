"""Keyed by default: a session with footage is keyed first; its plates; the matte source.

One tiny synthetic session with footage for every camera (4 cameras, 640 x 360, 6
frames, :func:`pipeline_sessions.keyed_session`), keyed once; the tests check the plates
the synthesiser writes and the keying reads, the matte source each kind of session
resolves to, and ``reconstruct --json``'s and ``run --json``'s fields. What the keying
stage records, and its skipping and rerunning, are in test_pipeline.py.
"""

import json

import numpy as np
import pytest
from pipeline_sessions import keyed_copy

from workbench.cli import main
from workbench.errors import DataError
from workbench.reconstruct.sources import matte_source
from workbench.session import open_session
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams


@pytest.fixture(scope="module")
def _keyed(keyed_template, tmp_path_factory):
    """This module's copy of the keyed session and its first run (keying then reconstruct)."""
    return keyed_copy(keyed_template, tmp_path_factory.mktemp("keyed") / "s")


@pytest.fixture(scope="module")
def session_path(_keyed):
    return _keyed[0]


@pytest.fixture(scope="module")
def keyed_run(_keyed):
    """The first run: keying then reconstruct, both recorded."""
    return _keyed[1]


def test_static_cameras_get_a_plate_that_export_and_import_carry(session_path, keyed_run, tmp_path):
    """The synthesiser writes the empty-scene plate of every static camera, none for an
    operator camera (its view moves); export-recording writes it, import reads it back."""
    from workbench.session.recording import export_recording, import_recording, plate_product, session_plate

    s = open_session(session_path)
    kinds = {n: s.cameras[c].kind for c, n in enumerate(s.camera_names)}
    assert sorted(set(kinds.values())) == ["operator", "static"]
    for n, kind in kinds.items():
        assert s.has(plate_product(n)) == (kind == "static"), n
    assert s.stages["synth"]["params"]["plates"] is True
    info = export_recording(s, tmp_path / "rec")
    assert info["cameras"] == s.camera_names
    for n, kind in kinds.items():
        assert (tmp_path / "rec" / n / "plate.png").is_file() == (kind == "static"), n
    back, rep = import_recording(tmp_path / "rec", tmp_path / "back")
    assert sorted(rep["plates"]) == sorted(n for n, k in kinds.items() if k == "static")
    for n, kind in kinds.items():
        if kind == "static":
            assert np.array_equal(session_plate(back, n), session_plate(s, n)), n
        else:
            assert session_plate(back, n) is None, n
    # the plates are the keying's inputs: a plate replaced makes it due
    import shutil

    from workbench.session.recording import png_bytes

    copy = tmp_path / "copy"
    shutil.copytree(session_path, copy)
    from workbench.capture.keying_stage import footage_inputs

    c2 = open_session(copy)
    rec = c2.stages["keying"]["params"]
    assert c2.stage_current("keying", rec, footage_inputs(c2))
    static = next(n for n, k in kinds.items() if k == "static")
    c2.put_file(plate_product(static), png_bytes(np.full((360, 640, 3), 90, np.uint8)), suffix=".png")
    c2.save()
    c2 = open_session(copy)
    assert plate_product(static) in footage_inputs(c2) and not c2.stage_current("keying", rec, footage_inputs(c2))
    # without plates: none written
    out = tmp_path / "noplates"
    synthesize_session(out, SynthParams(scene=SceneParams(n_players=1, n_frames=2, rate_hz=5.0, seed=2),
                                        rig=RigParams(n_cameras=2, image_size=(320, 180), seed=2),
                                        noise=NoiseParams(seed=2, phantoms=0), plates=False, workers=1),
                       progress=False)
    assert not any(open_session(out).has(plate_product(n)) for n in ("cam00", "cam01"))


def test_matte_source_per_kind_of_session(session_path, tmp_path):
    s = open_session(session_path)
    assert matte_source(s) == "keyed"
    assert matte_source(s, "degraded") == "degraded" and matte_source(s, "true") == "true"
    assert matte_source(s, "given") == "degraded"   # the same array: a synthetic session's is the degraded truth
    imported = _imported(s, tmp_path)
    assert matte_source(imported) == "given" and matte_source(imported, "degraded") == "given"
    with pytest.raises(DataError, match="footage"):
        matte_source(imported, "keyed")
    with pytest.raises(DataError, match="mattes_true"):
        matte_source(imported, "true")


def _imported(session, tmp_path):
    """The session's degraded mattes as PNG folders, imported: a session with no footage and no truth."""
    from PIL import Image

    from workbench.session.matte_import import import_mattes

    folder = tmp_path / "footage"
    arr = session.array("mattes")
    for c, name in enumerate(session.camera_names):
        (folder / name).mkdir(parents=True)
        for t in range(session.n_frames):
            Image.fromarray(np.asarray(arr[t, c]).astype(np.uint8) * 255).save(folder / name / f"{t:04d}.png")
    return import_mattes(folder, tmp_path / "imported", calibration=list(session.cameras), rate_hz=session.rate_hz)


def _json_last(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.slow
def test_reconstruct_json_on_synthetic_and_imported_sessions(session_path, keyed_run, tmp_path, capsys):
    assert main(["reconstruct", str(session_path), "--eval-every", "3", "--json"]) == 0
    d = _json_last(capsys)
    assert d["mattes"] == "keyed"
    players = [r for r in d["tracks"]["tracks"] if r["kind"] == "player"]
    assert players
    for r in players:
        assert {"volume_m3_median", "height_m_median"} <= set(r)
        if r["volume_m3_median"] is not None:
            # 4 cameras at 640 x 360 carve fat hulls (up to a few m3); the heights are a person's
            assert 0.01 < r["volume_m3_median"] < 10.0 and 0.3 < r["height_m_median"] < 3.0, r
    assert any(r["volume_m3_median"] is not None for r in players)
    assert "truth_volume_kept" in d["conservative"]
    # the truth's degraded mattes, asked for explicitly (an experiment)
    assert main(["reconstruct", str(session_path), "--mattes", "degraded", "--eval-every", "3", "--json"]) == 0
    assert _json_last(capsys)["mattes"] == "degraded"
    # a session with given mattes only, no truth: carves them, and still says how big each track is
    imported = _imported(open_session(session_path), tmp_path)
    assert main(["reconstruct", str(imported.path), "--json"]) == 0
    d = _json_last(capsys)
    assert d["mattes"] == "given" and "conservative" not in d
    sized = [r for r in d["tracks"]["tracks"] if r["kind"] == "player" and r["volume_m3_median"] is not None]
    assert sized and all(r["height_m_median"] > 0.3 for r in sized)


def test_keying_alias_and_run_json_say_the_source(session_path, keyed_run, capsys):
    assert main(["run", str(session_path), "--keying", "--from", "reconstruct", "--json",
                 "--params", _params_file(session_path)]) == 0
    d = _json_last(capsys)
    assert d["mattes"] == "keyed" and "keying" not in d["timings_s"] and d["timings_s"]["reconstruct"] > 0


def _params_file(session_path) -> str:
    p = session_path.parent / "fast.toml"
    p.write_text("[reconstruct]\neval_every = 3\n[match.library]\nclips = ['walk', 'run']\n")
    return str(p)
