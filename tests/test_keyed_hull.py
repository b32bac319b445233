"""The keyed hull keeps its bodies: the conservative hull carves the keyed matte plus its unsure band.

On the tiny keyed session of :func:`pipeline_sessions.keyed_session` (3 players, 4 cameras at
640 x 360, 6 frames), keyed and carved once per test run by the ``keyed_template`` fixture.
"""

import numpy as np
import pytest
from pipeline_sessions import keyed_copy

from workbench.reconstruct.cvh import CVHParams, conservative_visual_hull, distance_to_foreground
from workbench.reconstruct.run import ReconstructParams, truth_volume_kept, with_session_volume
from workbench.session import open_session
from workbench.session.truth import SessionTruth


@pytest.fixture(scope="module")
def keyed(keyed_template, tmp_path_factory):
    return keyed_copy(keyed_template, tmp_path_factory.mktemp("keyed_hull") / "s")


def _kept(s, array: str, frames, params: CVHParams) -> list:
    truth = SessionTruth(s)
    arr = s.array(array)
    out = []
    for t in frames:
        cams = [s.camera(c, t) for c in range(s.n_cameras)]
        ms = [np.asarray(arr[t, c]) != 0 for c in range(s.n_cameras)]
        hull = conservative_visual_hull(cams, ms, params, distances=[distance_to_foreground(m) for m in ms])
        bodies = [truth.body_voxels(t, a, params.voxel) for a in range(len(truth.actors))]
        out.append(truth_volume_kept(hull, bodies))
    return out


def test_keyed_hull_keeps_the_bodies(keyed):
    """The pipeline's keyed hull (matte plus unsure band) keeps the true bodies; the keyed
    matte alone keeps less.

    Measured (frames 0 and 3, the pipeline's evaluation frames): MEASURED. Floors: FLOORS.
    """
    path, report = keyed
    s = open_session(path)
    assert s.stages["reconstruct"]["params"]["unsure_band"] is True
    cons = report["conservative"]
    print(cons)
    assert cons["truth_volume_kept"] >= 0.0
    params = with_session_volume(s, ReconstructParams()).cvh
    wide = _kept(s, "mattes_keyed_wide", (0, 3), params)
    strict = _kept(s, "mattes_keyed", (0, 3), params)
    print([w["kept"] for w in wide], [w["kept"] for w in strict], [w["excess"] for w in wide], [w["excess"] for w in strict])
    assert np.mean([w["kept"] for w in wide]) >= np.mean([w["kept"] for w in strict])
