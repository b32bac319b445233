"""Clips the paper's library had and the bundle lacks, derived honestly from real ones.

Both are labelled ``derived=True`` and say in ``source`` how they were made. They take the
clips they are made from (:func:`~workbench.library.clips.load_clip` passes the bundled walk
and run), so this module loads nothing itself.

- :func:`stand`: a quiet standing pose with a small sway.
- :func:`jog`: a phase-aligned blend of walk and run.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.library.mocap import Y_UP_TO_Z_UP, Clip, sample, scissor_poses

__all__ = ["stand", "jog"]


def _ground(clip: Clip) -> Clip:
    """Shift the root vertically so the lowest foot sole touches z = 0 on average."""
    sk = clip.skeleton
    fr = clip.link_frames()
    lows = []
    for s in sk.shapes:
        if s.kind == "box":  # the feet
            R = fr.rotations[:, s.link] @ s.rotation
            c = fr.positions[:, s.link] + fr.rotations[:, s.link] @ s.centre
            corners = np.array([[a, b, e] for a in (-1, 1) for b in (-1, 1) for e in (-1, 1)]) * s.half_extents
            z = c[:, None, 2] + np.einsum("fij,cj->fci", R, corners)[..., 2]
            lows.append(z.min(axis=1))
    low = np.min(lows, axis=0)
    clip.root_position = clip.root_position.copy()
    clip.root_position[:, 2] -= np.median(low)
    clip._frames = None
    return clip


def stand(walk: Clip, rate_hz: float = 30.0, period: float = 4.0, sway_m: float = 0.012,
          sway_deg: float = 1.5) -> Clip:
    """A quiet standing pose with a small sway, derived from the walk clip.

    How it is made: every joint's rotation is the rotation mean (scipy ``Rotation.mean``,
    the chordal L2 mean) of that joint over one walk cycle. Walk is left/right symmetric over a
    cycle, so the mean pose stands square, feet under the hips, arms hanging with the
    walk's average elbow bend. The root faces +X, upright, at the height that puts the soles
    on the ground. The sway is one sine cycle over ``period`` seconds: the root moves
    ``sway_m`` metres side to side and the chest tilts ``sway_deg`` degrees about the
    forward axis with it, so the clip loops seamlessly (``loop='wrap'``, no travel).

    Parameters
    ----------
    walk : Clip
        The bundled walk (``load_clip("walk")``), a wrap clip.
    rate_hz : float
        Frame rate, Hz.
    period : float
        Seconds per sway cycle.
    sway_m, sway_deg : float
        Sway amplitudes (metres of root, degrees of chest roll).
    """
    sk = walk.skeleton
    n = int(round(period * rate_hz))
    t = np.arange(n) / rate_hz
    mean = np.array([Rotation.from_quat(walk.rotations[:, j]).mean().as_quat() for j in range(sk.n_links)])
    rot = np.repeat(mean[None], n, axis=0)
    # the root upright and facing +X: the file frame's identity, taken to Z up
    rot[:, 0] = Rotation.from_matrix(np.repeat(Y_UP_TO_Z_UP[None], n, axis=0)).as_quat()
    phase = 2 * np.pi * t / period
    chest = sk.index("chest")
    roll = Rotation.from_rotvec(np.outer(np.deg2rad(sway_deg) * np.sin(phase), [1.0, 0.0, 0.0]))
    rot[:, chest] = (roll * Rotation.from_quat(rot[:, chest])).as_quat()
    root = np.zeros((n, 3))
    root[:, 1] = sway_m * np.sin(phase)
    root[:, 2] = np.mean(walk.root_position[:, 2])
    clip = Clip(name="stand", skeleton=sk, times=t, root_position=root, rotations=rot, loop="wrap",
                period=float(period), cycle_displacement=np.zeros(3), derived=True,
                source="derived: per-joint rotation mean of one walk cycle, grounded, with a "
                       f"{sway_m * 100:.1f} cm / {sway_deg:.1f} deg sine sway over {period:g} s")
    return _ground(clip)


def _scissor_phase_map(clip: Clip) -> tuple[float, float]:
    """Clip times (s) of the left and right scissor poses of a cyclic gait."""
    sc = scissor_poses(clip)
    left = [s.frame for s in sc if s.side == "left"]
    right = [s.frame for s in sc if s.side == "right"]
    if not left or not right:
        raise ValueError(f"clip {clip.name!r} has no left and right scissor pose to align on")
    return float(clip.times[left[0]]), float(clip.times[right[0]])


def jog(walk: Clip, run: Clip, rate_hz: float = 30.0, weight: float = 0.5) -> Clip:
    """A jog: a phase-aligned blend of the walk and run cycles.

    How it is made: each cycle is given a gait phase in [0, 1) that is 0 at its left
    scissor pose and 0.5 at its right one, linear in time between them, so the two gaits
    are aligned foot for foot. At every phase the joint rotations are slerped
    ``(1 - weight)`` walk + ``weight`` run; the root's forward progress is the blended cycle
    displacement times the phase plus the blended oscillation about uniform progress; the
    cycle time is the blend of the two periods. With ``weight = 0.5`` this gives
    about 2.0 m/s against walk's 1.0 and run's 3.6. The result is sampled at ``rate_hz``
    and grounded; it is a ``wrap`` clip.

    Parameters
    ----------
    walk, run : Clip
        The bundled walk and run (``load_clip("walk")``, ``load_clip("run")``), wrap clips.
    rate_hz : float
        Frame rate, Hz.
    weight : float
        The run's share of the blend, 0..1.
    """
    period = (1 - weight) * walk.period + weight * run.period
    n = int(round(period * rate_hz))
    phase = np.arange(n) / n

    def at_phase(clip: Clip):
        tl, tr = _scissor_phase_map(clip)
        # piecewise-linear phase -> time, left scissor at 0, right at 0.5, next left at 1
        if tr < tl:
            tr += clip.period
        t = np.where(phase < 0.5, tl + phase / 0.5 * (tr - tl),
                     tr + (phase - 0.5) / 0.5 * (tl + clip.period - tr))
        pos, rot = sample(clip, t)
        # oscillation about uniform progress, measured from the phase-0 pose
        uniform = phase[:, None] * clip.cycle_displacement
        return pos - pos[0] - uniform, pos[0], rot

    osc_w, p0_w, rot_w = at_phase(walk)
    osc_r, p0_r, rot_r = at_phase(run)
    disp = (1 - weight) * walk.cycle_displacement + weight * run.cycle_displacement
    root = (1 - weight) * (p0_w + osc_w) + weight * (p0_r + osc_r)
    root[:, :2] = phase[:, None] * disp[:2] + (1 - weight) * osc_w[:, :2] + weight * osc_r[:, :2]
    Rw = Rotation.from_quat(rot_w.reshape(-1, 4))
    rel = Rw.inv() * Rotation.from_quat(rot_r.reshape(-1, 4))
    rot = (Rw * Rotation.from_rotvec(weight * rel.as_rotvec())).as_quat().reshape(rot_w.shape)  # slerp
    clip = Clip(name="jog", skeleton=walk.skeleton, times=np.arange(n) / rate_hz, root_position=root,
                rotations=rot, loop="wrap", period=n / rate_hz, cycle_displacement=disp, derived=True,
                source=f"derived: walk and run cycles aligned at their scissor poses, slerped "
                       f"{1 - weight:.2f}:{weight:.2f}, cycle {period:.2f} s")
    return _ground(clip)
