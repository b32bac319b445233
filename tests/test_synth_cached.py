"""A synthetic session kept by its recipe (workbench.synth.cached): what it reuses, remakes, refuses."""

import json

import pytest

from workbench.demo import demo_synth_params
from workbench.errors import DataError
from workbench.session import open_session
from workbench.synth.cached import derive_cached, synthesize_cached
from workbench.synth.generate import INCOMPLETE, synthesize_session

PARAMS = demo_synth_params(players=1, frames=3, size=(160, 90), cameras=4, seed=1)
RECIPE = {"what": "test", "seed": 1}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A session made by synthesize_cached (its synth stage recorded)."""
    s, seconds = synthesize_cached(tmp_path_factory.mktemp("src") / "base", PARAMS, "test_recipe", RECIPE)
    assert seconds is not None and "synth" in s.stages and INCOMPLETE not in s.meta
    return s.path


def test_a_finished_session_without_a_synth_stage_is_not_overwritten(tmp_path):
    """A session synthesize_session finished (no synth stage: only synthesize_cached records
    one) is an analyst's: refused, and its work is kept. Before, the missing stage was read as
    an interrupted synthesis and the session was synthesised again, its arrays lost."""
    s, _ = synthesize_session(tmp_path / "s", PARAMS, progress=False)
    assert "synth" not in s.stages and INCOMPLETE not in s.meta and s.meta["synthetic"]
    s.put_array("analyst_work", [1, 2, 3])
    with pytest.raises(DataError, match="test_recipe.*not overwritten"):
        synthesize_cached(tmp_path / "s", PARAMS, "test_recipe", RECIPE)
    assert list(open_session(tmp_path / "s").array("analyst_work")[:]) == [1, 2, 3]


@pytest.mark.parametrize("where", ["frames", "before the recipe"])
def test_an_interrupted_synthesis_is_made_again(tmp_path, monkeypatch, where):
    """Interrupted while rendering the frames, or between the generator's end and the save
    that records the recipe: the flag stays, and the folder is synthesised again. Before, the
    generator cleared the flag and saved first, so a folder interrupted in the second place
    was refused for good ("did not make")."""
    import workbench.pipeline as pipeline
    import workbench.synth.generate as generate

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    module, name = (generate, "render_frame") if where == "frames" else (pipeline, "record_synth")
    with monkeypatch.context() as m:
        m.setattr(module, name, interrupted)
        with pytest.raises(KeyboardInterrupt):
            synthesize_cached(tmp_path / "s", PARAMS, "test_recipe", RECIPE)
    meta = json.loads((tmp_path / "s" / "session.json").read_text())["meta"]
    assert meta[INCOMPLETE] is True and "test_recipe" not in meta
    lines = []
    s, seconds = synthesize_cached(tmp_path / "s", PARAMS, "test_recipe", RECIPE, log=lines.append)
    assert seconds is not None and any("interrupted synthesis" in ln for ln in lines), lines
    assert INCOMPLETE not in s.meta and s.meta["test_recipe"] == RECIPE and "synth" in s.stages


def test_derive_refuses_a_folder_that_is_not_a_session(source, tmp_path):
    """An analyst's folder at the target is refused and nothing in it is deleted (before, it
    was emptied before the copy)."""
    target = tmp_path / "8-cameras"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a session"):
        derive_cached(target, source, PARAMS, "derived_recipe", RECIPE)
    assert (target / "notes.txt").read_text() == "mine"


def test_derive_copies_the_synthesis_but_not_a_calibrated_one(source, tmp_path):
    """A copy holds the source's synthesis; once the source is calibrated (its cameras an
    estimate, the given calibration kept aside) it is not copied: the caller synthesises."""
    got = derive_cached(tmp_path / "copy", source, PARAMS, "derived_recipe", RECIPE)
    assert got is not None and set(got[0].stages) == {"synth"} and got[0].meta["derived_recipe"] == RECIPE
    calibrated = tmp_path / "calibrated"
    import shutil

    shutil.copytree(source, calibrated)
    s = open_session(calibrated)
    s.put_json("calibration_given", {"cameras": []})
    lines = []
    assert derive_cached(tmp_path / "copy2", calibrated, PARAMS, "derived_recipe", RECIPE, log=lines.append) is None
    assert any("calibrated since" in ln for ln in lines) and not (tmp_path / "copy2").exists()
