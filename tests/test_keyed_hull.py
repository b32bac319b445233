"""The keyed hull keeps more of its bodies when it carves the keyed matte plus its unsure band.

On the tiny keyed session of :func:`pipeline_sessions.keyed_session` (3 players, 4 cameras at
640 x 360, 6 frames), keyed and carved once per test run by the ``keyed_template`` fixture.
"""

import numpy as np
import pytest
from pipeline_sessions import keyed_copy

from workbench.reconstruct.cvh import conservative_visual_hull, distance_to_foreground
from workbench.reconstruct.run import ReconstructParams, truth_volume_kept, with_session_volume
from workbench.session import open_session
from workbench.session.truth import SessionTruth


@pytest.fixture(scope="module")
def keyed(keyed_template, tmp_path_factory):
    return keyed_copy(keyed_template, tmp_path_factory.mktemp("keyed_hull") / "s")


def _kept(s, array: str, frames, params) -> list:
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
    """Keyed with the unsure band (``unsure_px`` 8), the keyed matte plus its band
    (``mattes_keyed_wide``) keeps more of the true bodies than the keyed matte alone.

    Measured (frame 3; 4 cameras at 640 x 360 carve fat hulls; 4 cm voxels, no blur
    widening, to be quick): kept 0.816 (worst body 0.393, excess 68.8 true volumes) against
    0.668 (0.248, 29.3) by the keyed matte alone. On the demo (12 cameras at 1920 x 1080)
    the band takes the hull from 0.877 to 0.970 (README, Keying). Floors: 0.75, and 0.08
    better.
    """
    import dataclasses

    path, _ = keyed
    s = open_session(path)
    from workbench.capture.keying import KeyingParams
    from workbench.capture.keying_stage import key_footage
    from workbench.executor import get_executor

    key_footage(s, KeyingParams(unsure_px=8), executor=get_executor("serial"), progress=False)
    s = open_session(path)
    assert not (np.asarray(s.array("mattes_keyed")) & ~np.asarray(s.array("mattes_keyed_wide"))).any()
    params = dataclasses.replace(with_session_volume(s, ReconstructParams()).cvh, voxel=0.04, blur=False)
    wide = _kept(s, "mattes_keyed_wide", (3,), params)[0]
    strict = _kept(s, "mattes_keyed", (3,), params)[0]
    assert wide["kept"] >= 0.75 and wide["kept"] >= strict["kept"] + 0.08
