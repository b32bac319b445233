"""The tiny sessions the pipeline tests share (test_pipeline.py, test_match.py, test_keyed_pipeline.py).

``matched_session``: synthetic, no footage (2 cameras, 160 x 90, 60 frames), its
"reconstruction" the true body volumes tracked by the real tracker, so the matching stages
see clean shapes and run fast. ``keyed_session``: synthetic with footage for every camera
(4 cameras, 640 x 360, 6 frames), recorded as ``workbench synth`` records it;
``keyed_and_carved``: that session keyed and carved once by the pipeline (the ``keyed_template``
fixture of conftest.py builds it once per test run; each module works on its own copy).
"""

from workbench.pipeline import PipelineParams, record_synth, run_pipeline
from workbench.reconstruct.mesh import Component
from workbench.reconstruct.run import ReconstructParams
from workbench.reconstruct.tracking import track_components
from workbench.reconstruct.tracks import save_tracks
from workbench.session.truth import SessionTruth
from workbench.synth.generate import SynthParams, synthesize_session
from workbench.synth.noise import NoiseParams
from workbench.synth.rig import RigParams
from workbench.synth.scene import SceneParams

VOXEL = 0.03


def truth_reconstruction(session):
    truth = SessionTruth(session)
    frames = []
    for t in range(session.n_frames):
        comps = []
        for a in range(len(truth.actors)):
            idx = truth.body_voxels(t, a, VOXEL)
            comps.append(Component.from_indices(idx, VOXEL, frame=t, label=a))
        frames.append(comps)
    tracks = track_components(frames, session.rate_hz)
    save_tracks(session, tracks, frames)
    # recorded as the default reconstruct stage of a session without footage (its matte source
    # resolves to the degraded truth), so that the pipeline takes these tracks as current
    session.record_stage("reconstruct", ReconstructParams(mattes="degraded").as_dict(), inputs=["mattes"],
                         outputs=["tracks", "tracks_voxels"])


def matched_session(out):
    """The matching tests' session at ``out`` (its path)."""
    params = SynthParams(scene=SceneParams(n_players=3, n_frames=60, seed=5, close_passes=0, out_of_library=0.34),
                         rig=RigParams(n_cameras=2, image_size=(160, 90), seed=5),
                         noise=NoiseParams(seed=5, unusable_rate=0.0, phantoms=0), rgb=False, workers=1)
    s, _ = synthesize_session(out, params, progress=False)
    truth_reconstruction(s)
    return out


def keyed_session(out):
    """The keying tests' session at ``out`` (its path)."""
    params = SynthParams(scene=SceneParams(n_players=3, n_frames=6, rate_hz=5.0, seed=2),
                         rig=RigParams(n_cameras=4, image_size=(640, 360), seed=2),
                         noise=NoiseParams(seed=2, phantoms=0), workers=1)
    s, _ = synthesize_session(out, params, progress=False)
    record_synth(s, params)         # as `workbench synth` does
    return out


def keyed_and_carved(out):
    """:func:`keyed_session` at ``out``, then its first run: keying then reconstruct (every
    third frame evaluated), both recorded. Returns the run's report."""
    from workbench.session import open_session

    keyed_session(out)
    return run_pipeline(open_session(out), PipelineParams(reconstruct=ReconstructParams(eval_every=3)),
                        stop_after="reconstruct", progress=False, log=None)


def keyed_copy(template, out):
    """A copy at ``out`` of the ``keyed_template`` session and a deep copy of its first run's
    report: ``(out, report)``, as if that run had been made on ``out``."""
    import copy
    import shutil

    path, report = template
    shutil.copytree(path, out)
    return out, copy.deepcopy(report)
