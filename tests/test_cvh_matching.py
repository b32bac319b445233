"""Matching quality on real conservative-visual-hull volumes (issue 15).

test_match.py matches the true body volumes; here the whole path runs as it does on an
analyst's session: degraded mattes (1-2 px boundary noise, clutter blobs, phantom volumes,
calibration 1-2 px RMS) -> CVH -> meshes and tracks -> histograms -> KLD -> Markov model
-> Viterbi -> the judge. The scene is the smallest one on which the paper's methods
work at all: 2 players, 12 cameras at 1920 x 1080 (on 8 cameras at 960 x 540 and 3
players, action+pose in-library was 2 hits of 12), 60 frames at 25 Hz, no wrongly framed
or blurred camera (those are issue 18's tests), every action in the library.
"""

import pytest

from workbench.evaluate.judge import JudgeParams
from workbench.pipeline import PipelineParams, run_pipeline
from workbench.session import open_session
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams

SEED = 4


@pytest.fixture(scope="module")
def carved_and_matched(tmp_path_factory):
    out = tmp_path_factory.mktemp("cvh-matching") / "s"
    params = SynthParams(scene=SceneParams(n_players=2, n_frames=60, seed=SEED, out_of_library=0.0),
                         rig=RigParams(n_cameras=12, seed=SEED),
                         noise=NoiseParams(seed=SEED, unusable_rate=0.0), rgb=False, workers=1)
    synthesize_session(out, params, progress=False)
    report = run_pipeline(open_session(out), PipelineParams(judge=JudgeParams(every=5)), progress=False, log=None)
    return out, report


@pytest.mark.slow
def test_action_pose_on_cvh_volumes_reaches_its_floor_and_is_at_least_action(carved_and_matched):
    """action+pose in-library hit rate >= 0.75 on real CVH volumes, and >= action >= shape.

    Measured at 3b65fc5 (this scene, judged every 5th frame: 24 player-frames, all in-library):
    shape 16, action 21, action+pose 21 hits (0.667, 0.875, 0.875), sync error median 0 frames.
    The floor, 18 of 24, allows a change that costs up to three hits; a change that breaks the
    hull, the tracks or the matching fails it (the same pipeline on 8 cameras at 960 x 540
    reached 2 of 12).
    """
    _, report = carved_and_matched
    assert report["mattes"] == "degraded"
    table = report["table"]["methods"]
    rates = {m: table[m]["in_library_hit_rate"] for m in ("shape", "action", "action+pose")}
    judged = {m: table[m]["judged_in_library"] for m in rates}
    assert judged == {m: 24 for m in rates}, judged
    assert rates["action+pose"] >= 0.75, rates
    assert rates["action+pose"] >= rates["action"] >= rates["shape"], rates
    assert table["action+pose"]["sync_error_frames_median"] <= 2, table["action+pose"]


@pytest.mark.slow
def test_the_hull_keeps_the_bodies_it_is_matched_on(carved_and_matched):
    """The CVH under the matching keeps >= 0.97 of the true body volume on the evaluated frames and
    links each player into one track."""
    _, report = carved_and_matched
    rec = report["reconstruct"]
    # measured at 3b65fc5: 0.981 kept, worst body 0.892 (6 frames evaluated), 0 identity switches
    assert rec["conservative"]["truth_volume_kept"] >= 0.97, rec["conservative"]
    assert rec["conservative"]["truth_volume_kept_min_body"] >= 0.85, rec["conservative"]
    assert rec["tracks"]["id_switches"] == 0, rec["tracks"]
    assert report["stages"]["match"] == "ran"
