"""The analyst's camera exclusions kept in the session: set in the dashboard's Cameras tab,
used by every later reconstruct (workbench.reconstruct.exclusions)."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from workbench.cli import main
from workbench.errors import DataError
from workbench.reconstruct.exclusions import EXCLUSIONS, session_exclusions, set_session_exclusions
from workbench.session import open_session


def test_kept_exclusions_are_checked_and_carved(tiny_session, capsys):
    """Bad specs name ``camera_exclusions`` and save nothing; kept ones make the reconstruct
    stage due, and the next reconstruct leaves the camera out of exactly those frames."""
    from workbench.pipeline import PipelineParams, stage
    from workbench.reconstruct.run import ReconstructParams

    def current(s) -> bool:     # the reconstruct stage as recorded by the command, with today's inputs
        p = PipelineParams(reconstruct=ReconstructParams(mattes="degraded"))
        return s.stage_current("reconstruct", s.stages["reconstruct"]["params"], stage("reconstruct").inputs(s, p))

    path = tiny_session(frames=4, footage=False, copy=True)
    s = open_session(path)
    name = s.camera_names[1]
    for bad in (["nocam:1:2"], [f"{name}:5:9"], [f"{name}:2:1"], [7]):
        with pytest.raises(DataError, match=EXCLUSIONS):
            set_session_exclusions(s, bad)
    assert not s.has(EXCLUSIONS) and session_exclusions(s) == ()
    assert set_session_exclusions(s, [f"{name}:1:3", f"{name}:1:3"]) == (f"{name}:1:3",)
    # the camera check off: on this 4-camera, 320 x 180 scene of 2 players it finds a sound camera
    # harmful in frames 0-1 (the matte's noise uncovers 0.12 of the others' silhouettes), and
    # the exclusions kept are what this test is about
    assert main(["reconstruct", str(path), "--json", "--workers", "1", "--mattes", "degraded",
                 "--keep-all-cameras"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["camera_faults"]["analyst"] == [{"camera": name, "start": 1, "stop": 3}]
    frames = open_session(path).json("cvh_frames")
    assert [name in f["excluded"] for f in frames] == [False, True, True, False]
    # the stage recorded them as an input: current now, due once they change
    s = open_session(path)
    assert current(s)
    set_session_exclusions(s, [f"{name}:1:2"])
    assert not current(open_session(path))
    # a damaged document names the product (reconstruct reads it before it carves)
    s = open_session(path)
    s.put_json(EXCLUSIONS, {"exclude": "cam00"})
    with pytest.raises(DataError, match=EXCLUSIONS):
        session_exclusions(s)


@pytest.fixture
def model(tmp_path_factory, tmp_path):
    from workbench.dashboard.demo import make_demo_session
    from workbench.dashboard.model import DashboardModel
    from workbench.dashboard.shared import SharedSession

    base = tmp_path_factory.getbasetemp() / "excl_demo"
    if not base.exists():
        make_demo_session(base, n_frames=12, match=False)
    path = tmp_path / "demo"
    shutil.copytree(base, path)
    return DashboardModel(SharedSession(path), author="test")


def _rows(view) -> list[str]:
    return re.findall(r"<td>([^<]*)</td>", view.table.object)


def test_the_cameras_tab_leaves_out_and_takes_back(model):
    """What the tab shows follows what is saved: leave out the camera shown over a range,
    a second tab sees it, *use again* takes it back; a bad range is refused and said."""
    from workbench.dashboard.exclusions_view import ExclusionsView
    from workbench.dashboard.model import DashboardModel

    m = model
    v = ExclusionsView(m)
    assert _rows(v) == [] and "none kept" in v.table.object and v.use_again.disabled
    cam = m.session.camera_names[1]
    m.set_camera(1)
    assert v.camera.value == cam                           # it follows the camera shown
    m.timeline.set_frame(4)
    assert v.frames.value == (4, 5)                        # a one-frame range follows the frame
    v.frames.value = (4, 9)
    v.leave_out.clicks += 1
    assert _rows(v) == [f"{cam}:4:9"] and v.kept.value == f"{cam}:4:9" and not v.use_again.disabled
    assert "workbench run" in v.table.object
    assert session_exclusions(open_session(m.session.path)) == (f"{cam}:4:9",)
    other = ExclusionsView(DashboardModel(m.shared, author="other"))
    assert _rows(other) == [f"{cam}:4:9"]
    said = []
    m.connect("status", lambda text, level: said.append((level, text)))
    v.camera.value = m.session.camera_names[0]
    v.frames.value = (3, 3)                                # empty: refused, nothing saved
    v.leave_out.clicks += 1
    assert said[-1][0] == "danger" and EXCLUSIONS in said[-1][1] and _rows(v) == [f"{cam}:4:9"]
    v.use_again.clicks += 1
    assert _rows(v) == [] and session_exclusions(open_session(m.session.path)) == ()
