"""Synthetic match scenes: players, a referee and a ball on a pitch, with full ground truth.

Each player is simulated forward in time as a sequence of *action segments* (1.5-4 s).
A segment picks an action (stand, walk, jog, run; with probability ``out_of_library`` one
the matching library lacks: a kick, walking backwards, walking sideways), a time warp
(0.85-1.15) and whether the motion is the clip's left/right mirror. The player's path
speed is the clip's own speed times the warp, so the feet do not skate; the heading steers
toward a target near the play with a turn rate that suits the action; the body faces along
the motion (backwards: away from it; sideways: across it). Consecutive segments cross-fade
over ``blend_s`` seconds (slerp of every joint), and truth in a cross-fade names the action
with the larger weight. Pairs of players are sent through the same point at the same time
(``close_passes``) so that their volumes merge, a real failure mode of the tracker.

Bodies differ from the library body (:class:`~workbench.library.body.BodyVariation`).

**Motion the library does not hold.** With ``motions`` (BVH segments,
:class:`~workbench.library.user.BvhSpec`: ``workbench synth --motion FILE.bvh[:A:B[:LABEL]]``)
every player acts those segments instead of the library clips: each segment picks one, is
looped (a clip found cyclic, :func:`~workbench.library.user.find_cycle`) or cut to the
segment's length (a clip that is not, played from a random start and moving along its own
trajectory, as a kick does), time-warped and turned along the player's path. The body drawn
is the player's varied humanoid driven by the BVH motion retargeted onto it
(:func:`~workbench.library.retarget.retarget_to_humanoid`); the truth keeps the BVH's own
joints (``truth.common``: the common joints of the BVH skeleton, scaled to the player and
placed and turned as the drawn body). The action is the segment's label; it is in the
library when the default library (the bundled clips and the user's BVH clips) has a clip
with that label. The referee keeps the library clips; there are no scripted close passes.

Ground truth per actor per frame: action, clip, library phase (the frame of the clip's
one-cycle library resampling at the scene rate), mirrored, in-library, root position,
facing and heading, joint positions and local rotations (so the body can be re-posed), the
cross-fade weight; per actor: role, team, body parameters, track identity (its index).

Examples
--------
>>> scene = synthesize_scene(SceneParams(n_players=4, n_frames=50, seed=1))
>>> scene.truth.joints.shape        # (T, A, J, 3): 4 players + referee
(50, 5, 15, 3)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.library.body import BodyVariation, LinkFrames, Skeleton, forward_kinematics, humanoid_skeleton
from workbench.library.clips import load_clip
from workbench.library.joints import common_joints
from workbench.library.mocap import Clip, mirror, sample

__all__ = ["SceneParams", "Actor", "SceneTruth", "Scene", "synthesize_scene", "ACTIONS", "IN_LIBRARY_ACTIONS",
           "ROLE_PLAYER", "ROLE_REFEREE"]

ACTIONS = ("stand", "walk", "jog", "run", "kick", "walk_backward", "walk_sideways")
"""Actions of the synthetic players; the first four are in the matching library."""

IN_LIBRARY_ACTIONS = ("stand", "walk", "jog", "run")
_ACTION_CLIP = {"stand": "stand", "walk": "walk", "jog": "jog", "run": "run", "kick": "kick",
                "walk_backward": "walk", "walk_sideways": "walk"}
_TURN_RATE = {"stand": 0.0, "walk": 1.2, "jog": 0.8, "run": 0.5, "kick": 0.0,
              "walk_backward": 0.6, "walk_sideways": 0.6}  # rad/s
ROLE_PLAYER, ROLE_REFEREE = "player", "referee"


def _leg_length(clip) -> float:
    """Thigh plus shank length of a clip's skeleton (left side), in its own units."""
    sk = clip.skeleton
    return float(np.linalg.norm(sk.offsets[sk.index("left_knee")]) + np.linalg.norm(sk.offsets[sk.index("left_ankle")]))


@dataclass(frozen=True)
class SceneParams:
    """Every number of the synthetic match, with the demo's defaults.

    Attributes
    ----------
    n_players : int
        Players (12 for the demo, 29 as in the paper's rugby sequence for the benchmark).
    n_frames : int
    rate_hz : float
        Scene frame rate, Hz (25: PAL broadcast).
    seed : int
    referee : bool
    action_weights : dict
        Relative frequency of the in-library actions.
    out_of_library : float
        Fraction of the players who perform actions outside the matching library (in
        about half of their segments).
    out_of_library_actions : tuple of str
    segment_s : tuple of float
        Segment duration range, seconds.
    time_warp : tuple of float
        Playback speed range of the clips.
    limb_scale, girth_scale : tuple of float
        Body variation ranges.
    blend_s : float
        Cross-fade between segments, seconds.
    play_area : tuple of float
        Half extents (m) of the region around the play centre players stay near.
    play_drift_mps : float
        Speed of the play centre's drift, m/s.
    close_passes : int
        Pairs of players sent straight at each other to pass shoulder to shoulder.
    mirror_probability : float
        Probability that a segment plays the mirrored clip.
    motions : tuple of BvhSpec
        BVH segments the players act instead of the library clips (module notes).
    """

    n_players: int = 12
    n_frames: int = 150
    rate_hz: float = 25.0
    seed: int = 0
    referee: bool = True
    action_weights: dict = field(default_factory=lambda: {"stand": 0.15, "walk": 0.3, "jog": 0.3, "run": 0.25})
    out_of_library: float = 0.25
    out_of_library_actions: tuple = ("kick", "walk_backward", "walk_sideways")
    segment_s: tuple = (1.5, 4.0)
    time_warp: tuple = (0.85, 1.15)
    limb_scale: tuple = (0.9, 1.1)
    girth_scale: tuple = (1.0, 1.3)
    blend_s: float = 0.24
    play_area: tuple = (30.0, 20.0)
    play_drift_mps: float = 1.5
    close_passes: int = 2
    mirror_probability: float = 0.5
    motions: tuple = ()

    def __post_init__(self):
        from workbench.errors import check_pair, check_range
        from workbench.library.user import BvhSpec
        from workbench.limits import MAX_FRAMES, MAX_PLAYERS

        object.__setattr__(self, "motions", tuple(BvhSpec.coerce(m) for m in self.motions))
        src = "SceneParams"
        check_range(src, "n_players", self.n_players, lo=1, hi=MAX_PLAYERS, integer=True)
        check_range(src, "n_frames", self.n_frames, lo=1, hi=MAX_FRAMES, integer=True)
        check_range(src, "rate_hz", self.rate_hz, lo=0, lo_open=True, hi=1000)
        check_range(src, "seed", self.seed, lo=0, integer=True)
        for f in ("out_of_library", "mirror_probability"):
            check_range(src, f, getattr(self, f), lo=0, hi=1)
        for f in ("segment_s", "time_warp", "limb_scale", "girth_scale"):
            check_pair(src, f, getattr(self, f), lo=0, lo_open=True)
        check_range(src, "blend_s", self.blend_s, lo=0)
        for v in tuple(self.play_area):
            check_range(src, "play_area", v, lo=0, lo_open=True)
        check_range(src, "play_drift_mps", self.play_drift_mps, lo=0)
        check_range(src, "close_passes", self.close_passes, lo=0, integer=True)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Actor:
    """Someone on the pitch: a player or the referee.

    Attributes
    ----------
    index : int
        Track identity in the truth.
    role : str
        'player' or 'referee'.
    team : int
        0 or 1 for players, -1 for the referee.
    body : BodyVariation
    skeleton : Skeleton
        The library skeleton varied by ``body``.
    """

    index: int
    role: str
    team: int
    body: BodyVariation
    skeleton: Skeleton

    def as_dict(self) -> dict:
        return {"index": self.index, "role": self.role, "team": self.team, "body": dataclasses.asdict(self.body)}


@dataclass
class SceneTruth:
    """Ground truth of a scene: frame-first arrays over T frames and A actors.

    Attributes
    ----------
    action : ndarray of int, shape (T, A)
        Index into :data:`ACTIONS`.
    clip : ndarray of int, shape (T, A)
        Index into ``clip_names`` of the clip the motion came from.
    clip_names : list of str
    phase : ndarray, shape (T, A)
        Library frame: position in the clip's one-cycle resampling at the scene rate
        (fractional; for non-cyclic clips the frame at the scene rate).
    mirrored, in_library : ndarray of bool, shape (T, A)
    blend : ndarray, shape (T, A)
        Weight of the other segment in a cross-fade (0 outside one, at most 0.5).
    root : ndarray, shape (T, A, 3)
        Root link position, world metres.
    facing, heading : ndarray, shape (T, A)
        Body yaw and direction of motion, radians about +Z from +X.
    speed : ndarray, shape (T, A)
        Path speed, m/s.
    rotations : ndarray, shape (T, A, J, 4)
        Local link rotations (scipy quaternions), the root's in the world.
    joints : ndarray, shape (T, A, J, 3)
        Link origins, world metres.
    common : ndarray, shape (T, A, 13, 3)
        The common joints the judge compares (:data:`~workbench.library.rigs.COMMON_JOINTS`),
        world metres: of the drawn body, or of the BVH skeleton for BVH-acted frames.
    ball : ndarray, shape (T, 3)
        Ball centre, world metres.
    """

    action: np.ndarray
    clip: np.ndarray
    clip_names: list
    phase: np.ndarray
    mirrored: np.ndarray
    in_library: np.ndarray
    blend: np.ndarray
    root: np.ndarray
    facing: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    rotations: np.ndarray
    joints: np.ndarray
    ball: np.ndarray
    common: np.ndarray = None

    ARRAYS = ("action", "clip", "phase", "mirrored", "in_library", "blend", "root", "facing", "heading",
              "speed", "rotations", "joints", "ball", "common")


@dataclass
class Scene:
    """A synthesised match: its parameters, actors and truth."""

    params: SceneParams
    actors: list
    truth: SceneTruth
    play_centre: np.ndarray  # (T, 2) metres
    actions: tuple = ACTIONS  # action names truth.action indexes (ACTIONS + BVH labels)

    @property
    def n_frames(self) -> int:
        return self.params.n_frames

    def link_frames(self, t: int, a: int) -> LinkFrames:
        """World frames of actor ``a``'s links at frame ``t`` (length-1 LinkFrames)."""
        tr = self.truth
        return forward_kinematics(self.actors[a].skeleton, tr.root[t:t + 1, a], tr.rotations[t:t + 1, a])


# ---------------------------------------------------------------------------------------
# Segments


@dataclass
class _Segment:
    action: str
    clip: Clip             # possibly mirrored
    start: int             # first frame
    stop: int              # one past the last frame
    warp: float
    tau0: float            # clip time at `start`
    mirrored: bool
    body_offset: float     # body yaw relative to the path heading, radians
    target: np.ndarray     # steering target (2,)
    speed: float           # path speed, m/s
    clip_name: str = ""    # the truth's clip name
    source: Clip | None = None   # a BVH segment: the BVH clip (mirrored like `clip`), for the truth
    scale: float = 1.0     # BVH skeleton to humanoid length ratio

    @property
    def anchored(self) -> bool:
        """A clip that is not cyclic moves the body along its own trajectory (a kick)."""
        return self.clip.loop != "wrap"

    def tau(self, t: np.ndarray, rate: float) -> np.ndarray:
        """Clip time at frames t (backwards walking plays the clip in reverse)."""
        sign = -1.0 if self.action == "walk_backward" else 1.0
        return self.tau0 + sign * self.warp * (np.asarray(t, float) - self.start) / rate


def _clip_velocity(clip: Clip) -> np.ndarray:
    """Mean root velocity of a cyclic clip (m/s, horizontal); zero for the others."""
    if clip.loop == "wrap" and clip.period:
        return clip.cycle_displacement / clip.period
    return np.zeros(3)


def _local_pose(seg: _Segment, t: np.ndarray, rate: float):
    """Clip pose for frames t with its mean progress removed: offsets (N, 3), rotations (N, J, 4).

    For cyclic clips the offset is ``p(tau) - tau v`` (sway, bob and the oscillation about
    uniform progress); for a kick it is the displacement from the segment's first pose
    (horizontal) plus the height.
    """
    tau = seg.tau(t, rate)
    return _offsets(seg, seg.clip, tau)


def _offsets(seg: _Segment, clip: Clip, tau: np.ndarray):
    pos, rot = sample(clip, tau)
    if clip.loop == "wrap":
        off = pos - tau[:, None] * _clip_velocity(clip)
        off[:, :2] -= (clip.root_position[0, :2])
    else:
        p0, _ = sample(clip, np.array([seg.tau0]))
        off = pos.copy()
        off[:, :2] -= p0[0, :2]
    return off, rot


def _phase(seg: _Segment, t: int, rate: float) -> float:
    """Library frame of the clip at frame t: position in its one-cycle resampling."""
    tau = float(seg.tau(np.array([t]), rate)[0])
    c = seg.clip
    if c.loop == "wrap" and c.period:
        n = max(1, int(round(c.period * rate)))
        return (tau % c.period) / c.period * n
    return min(max(tau, 0.0), c.duration) * rate


def _wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class _Simulator:
    """Forward simulation of one scene (kept private: `synthesize_scene` is the API)."""

    def __init__(self, params: SceneParams):
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        self.rate = params.rate_hz
        self.T = params.n_frames
        self.clips = {n: load_clip(n) for n in sorted(set(_ACTION_CLIP.values()))}
        self.clips_m = {n: mirror(c) for n, c in self.clips.items()}
        self.action_clip = dict(_ACTION_CLIP)
        self.actions = ACTIONS
        self.motion_labels: list = []
        self.sources, self.sources_m, self.scales = {}, {}, {}
        if params.motions:
            from workbench.library.retarget import retarget_to_humanoid
            from workbench.library.user import load_spec

            for spec in params.motions:
                name = spec.name
                k = 2
                while name in self.clips:  # two segments of one file
                    name, k = f"{spec.name}_{k}", k + 1
                src = load_spec(spec)
                h = retarget_to_humanoid(src)
                self.clips[name], self.clips_m[name] = h, mirror(h)
                self.sources[name], self.sources_m[name] = src, mirror(src)
                self.scales[name] = float(_leg_length(h) / _leg_length(src))
                self.motion_labels.append((spec.label, name))
        self.play = self._play_centre()
        self.avoid_m = 2.5
        self.min_gap_m = 0.7
        self.pass_gap_m = 0.45

    # -- the play centre: a smooth drift inside the pitch --------------------------------
    def _play_centre(self) -> np.ndarray:
        T, dt = self.T, 1.0 / self.rate
        pos = np.array([self.rng.uniform(-20, 20), self.rng.uniform(-8, 8)])
        ang = self.rng.uniform(-np.pi, np.pi)
        out = np.empty((T, 2))
        for t in range(T):
            ang += self.rng.normal(0, 0.15) * np.sqrt(dt) * 3
            # keep the play away from the touchlines and the goal lines
            to_mid = -pos / np.array([35.0, 18.0])
            ang = np.arctan2(np.sin(ang) + 0.05 * to_mid[1], np.cos(ang) + 0.05 * to_mid[0])
            pos = pos + self.p.play_drift_mps * dt * np.array([np.cos(ang), np.sin(ang)])
            out[t] = pos
        return out

    def _target(self, t: int) -> np.ndarray:
        ax, ay = self.p.play_area
        c = self.play[min(t, self.T - 1)]
        tgt = c + self.rng.uniform([-ax, -ay], [ax, ay])
        return np.clip(tgt, [-50, -31], [50, 31])

    def _pick_action(self, role: str, out_of_library: bool = False, force: bool = False) -> str:
        if role == ROLE_PLAYER and self.motion_labels:
            return "bvh:" + self.motion_labels[int(self.rng.integers(len(self.motion_labels)))][1]
        if role == ROLE_PLAYER and out_of_library and (force or self.rng.random() < 0.5):
            return str(self.rng.choice(self.p.out_of_library_actions))
        w = dict(self.p.action_weights)
        if role == ROLE_REFEREE:
            w = {"stand": 0.1, "walk": 0.4, "jog": 0.5}
        names = list(w)
        pr = np.array([w[n] for n in names], float)
        return str(self.rng.choice(names, p=pr / pr.sum()))

    def _segment(self, action: str, start: int, target, forced_len: int | None = None,
                 mirrored: bool | None = None) -> _Segment:
        rng, rate = self.rng, self.rate
        if mirrored is None:
            mirrored = bool(rng.random() < self.p.mirror_probability)
        source, scale = None, 1.0
        if action.startswith("bvh:"):
            clip_name = action[4:]
            action = dict((n, lab) for lab, n in self.motion_labels)[clip_name]
            source = (self.sources_m if mirrored else self.sources)[clip_name]
            scale = self.scales[clip_name]
        else:
            clip_name = _ACTION_CLIP[action]
        clip = (self.clips_m if mirrored else self.clips)[clip_name]
        warp = float(rng.uniform(*self.p.time_warp))
        if action == "kick":
            n = int(round(clip.duration / warp * rate))
            tau0 = 0.0
        elif source is not None and clip.loop != "wrap":
            # cut to the segment's length from a random start (the whole clip if shorter)
            n = min(int(round(rng.uniform(*self.p.segment_s) * rate)), int(clip.duration / warp * rate))
            tau0 = float(rng.uniform(0, max(clip.duration - n * warp / rate, 0.0)))
        else:
            n = int(round(rng.uniform(*self.p.segment_s) * rate))
            tau0 = float(rng.uniform(0, clip.period or 1.0))
        if forced_len is not None:
            n = forced_len
        speed = float(np.linalg.norm(_clip_velocity(clip)[:2]) * warp)
        offset = {"walk_backward": np.pi, "walk_sideways": float(rng.choice([-0.5, 0.5])) * np.pi}.get(action, 0.0)
        return _Segment(action, clip, start, min(start + max(n, 2), self.T), warp, tau0, mirrored, offset,
                        np.asarray(target, float), speed, clip_name=clip_name, source=source, scale=scale)

    # -- one actor --------------------------------------------------------------------------
    def actor_segments(self, role: str, out_of_library: bool = False, scripted=None) -> list[_Segment]:
        """Segments covering all frames.

        ``out_of_library``: this player performs actions outside the matching library, in
        about half of its segments and in at least one (the first free one, when none of
        the earlier ones was). ``scripted``: (frame, action, n_frames, target) segments
        that must start at those frames (close passes).
        """
        segs: list[_Segment] = []
        t = 0
        had_ool = False
        scripted = sorted(scripted or [], key=lambda x: x[0])
        while t < self.T:
            if scripted and scripted[0][0] <= t:
                f, action, n, tgt = scripted.pop(0)
                seg = self._segment(action, t, tgt, forced_len=n, mirrored=False)
            else:
                # the last free segment before the end forces an out-of-library action if none yet
                last_chance = t >= self.T - int(round(self.p.segment_s[1] * self.rate))
                action = self._pick_action(role, out_of_library, force=out_of_library and not had_ool and last_chance)
                had_ool |= action not in IN_LIBRARY_ACTIONS and not action.startswith("bvh:")
                seg = self._segment(action, t, self._target(t))
                if scripted and seg.stop > scripted[0][0]:
                    seg.stop = max(seg.start + 2, scripted[0][0])
            segs.append(seg)
            t = seg.stop
        return segs

    def integrate_all(self, segs_all: list, pos0: np.ndarray, head0: np.ndarray, passes: list):
        """Paths of all actors in lockstep: positions (T, A, 2), headings (T, A), speeds (T, A).

        Every frame each moving actor turns (at its action's turn rate) toward its target,
        pushed away from anyone within ``avoid_m``; a close-pass pair (``passes``: (a, b,
        t_start) tuples), from its start frame, runs at each other, each aiming 0.25 m to the
        other's side, so they pass shoulder to shoulder.
        """
        T, dt, A = self.T, 1.0 / self.rate, len(segs_all)
        pos = np.empty((T, A, 2))
        head = np.empty((T, A))
        speed = np.empty((T, A))
        p = np.asarray(pos0, float).copy()
        h = np.asarray(head0, float).copy()
        owner = np.zeros(A, int)
        locked = np.zeros(A, bool)
        lock_until = np.full(A, -1)
        partner = np.full(A, -1)
        for t in range(T):
            for a in range(A):
                while segs_all[a][owner[a]].stop <= t:
                    owner[a] += 1
            for a0, b0, t_start in passes:
                if t == t_start:
                    for x, y in ((a0, b0), (b0, a0)):
                        locked[x], partner[x] = True, y
            for a in range(A):
                seg = segs_all[a][owner[a]]
                if locked[a]:
                    # close pass: head for the partner, aiming 0.25 m to its side; release
                    # the pair one second after they have passed each other
                    d = p[partner[a]] - p[a]
                    dist = np.linalg.norm(d)
                    if lock_until[a] < 0 and dist < 1.0:
                        lock_until[a] = t + int(self.rate)
                    if 0 <= lock_until[a] < t:
                        locked[a] = False
                    elif lock_until[a] < 0:
                        aim = d + 0.25 * np.array([-d[1], d[0]]) / max(dist, 1e-9)
                        turn = 3.0 * dt
                        h[a] = float(_wrap_angle(h[a] + np.clip(_wrap_angle(np.arctan2(aim[1], aim[0]) - h[a]),
                                                                -turn, turn)))
                if not locked[a] and not seg.anchored and seg.speed > 0:
                    want = _unit(seg.target - p[a])
                    d = p - p[a]
                    dist = np.linalg.norm(d, axis=1)
                    near = (dist > 1e-6) & (dist < self.avoid_m)
                    urgency = 1.0
                    if near.any():
                        push = -(d[near] / dist[near, None] ** 2).sum(axis=0)
                        want = want + 1.5 * push
                        urgency = 3.0 if dist[near].min() < 1.5 else 1.0
                    # steer away from the touchlines, harder close to them
                    edge = np.clip((np.abs(p[a]) - [48.0, 30.0]) / 3.0, 0.0, 1.0)
                    want = want * (1 - edge) - np.sign(p[a]) * edge
                    ang = np.arctan2(want[1], want[0])
                    turn = _TURN_RATE.get(seg.action, 1.0) * urgency * dt
                    h[a] = float(_wrap_angle(h[a] + np.clip(_wrap_angle(ang - h[a]), -turn, turn)))
                pos[t, a], head[t, a], speed[t, a] = p[a], h[a], seg.speed
                if seg.anchored:
                    if t == seg.stop - 1:
                        # a kick moves the body along its own trajectory: carry the displacement on
                        off, _ = _local_pose(seg, np.array([seg.stop - 1]), self.rate)
                        c, s_ = np.cos(h[a]), np.sin(h[a])
                        p[a] = p[a] + np.array([c * off[0, 0] - s_ * off[0, 1], s_ * off[0, 0] + c * off[0, 1]])
                    continue
                p[a] = p[a] + seg.speed * dt * np.array([np.cos(h[a]), np.sin(h[a])])
                # bodies do not interpenetrate: a mover stops at `min_gap_m` from anyone
                # (a close-pass pair may come to shoulder to shoulder, `pass_gap_m`)
                d = p[a] - p
                dist = np.linalg.norm(d, axis=1)
                gap = np.where(np.arange(A) == partner[a], self.pass_gap_m, self.min_gap_m)
                for o in np.flatnonzero((dist < gap) & (np.arange(A) != a)):
                    p[a] = p[o] + gap[o] * (d[o] / max(dist[o], 1e-9))
        return pos, head, speed

    def pose(self, segs: list[_Segment], pos: np.ndarray, head: np.ndarray, legs: float = 1.0):
        """Root positions (T, 3), rotations (T, J, 4), facing (T,) and per-frame truth.

        Each segment's clip pose is computed for all its frames at once (and for the next
        segment's cross-fade frames); the clip's root offset is rotated to the body's yaw
        and added to the path; the root height scales with the actor's leg length.
        """
        T, rate = self.T, self.rate
        blend_n = max(1, int(round(self.p.blend_s * rate)))

        def seg_pose(seg: _Segment, frames: np.ndarray):
            off, r = _local_pose(seg, frames, rate)
            off[:, 2] *= legs
            yaw = head[frames] + seg.body_offset if not seg.anchored else np.full(len(frames), head[seg.start])
            Rz = Rotation.from_euler("z", yaw[:, None])
            rr = r.copy()
            rr[:, 0] = (Rz * Rotation.from_quat(r[:, 0])).as_quat()
            # a kick is anchored where it started (its own trajectory moves the body)
            anchor = pos[frames] if not seg.anchored else np.repeat(pos[seg.start][None], len(frames), 0)
            base = np.concatenate([anchor, np.zeros((len(frames), 1))], axis=1)
            return base + Rz.apply(off), rr, yaw

        def seg_common(seg: _Segment, frames: np.ndarray, root_w: np.ndarray, yaw: np.ndarray):
            """A BVH segment's own common joints, scaled to the player, placed on the drawn root."""
            src = seg.source
            p_s, r_s = sample(src, seg.tau(frames, rate))
            c = common_joints(src.skeleton, forward_kinematics(src.skeleton, p_s, r_s))
            rel = (c - p_s[:, None]) * seg.scale * legs
            Rz = Rotation.from_euler("z", yaw[:, None])
            return root_w[:, None] + np.stack([Rz.apply(rel[:, k]) for k in range(rel.shape[1])], axis=1)

        J = segs[0].clip.rotations.shape[1]
        root, rot, facing = np.empty((T, 3)), np.empty((T, J, 4)), np.empty(T)
        common = np.full((T, 13, 3), np.nan)  # BVH frames only; the rest come from the drawn body
        truth = {"action": np.empty(T, int), "clip": np.empty(T, object), "phase": np.empty(T),
                 "mirrored": np.empty(T, bool), "blend": np.zeros(T)}
        for i, seg in enumerate(segs):
            fr = np.arange(seg.start, seg.stop)
            root[fr], rot[fr], facing[fr] = seg_pose(seg, fr)
            if seg.source is not None:
                common[fr] = seg_common(seg, fr, root[fr], facing[fr])
            truth["action"][fr] = self.actions.index(seg.action)
            truth["clip"][fr] = seg.clip_name
            truth["phase"][fr] = [_phase(seg, t, rate) for t in fr]
            truth["mirrored"][fr] = seg.mirrored
            if i > 0:
                # cross-fade: the previous segment carries on and fades out over blend_n frames
                fb = fr[:blend_n]
                prev = segs[i - 1]
                w = 1.0 - (fb - seg.start + 0.5) / blend_n   # weight of the previous segment
                p_b, r_b, yaw_b = seg_pose(prev, fb)
                ra, rb = Rotation.from_quat(rot[fb].reshape(-1, 4)), Rotation.from_quat(r_b.reshape(-1, 4))
                rel = (ra.inv() * rb).as_rotvec()
                ww = np.repeat(w, J)[:, None]
                rot[fb] = (ra * Rotation.from_rotvec(ww * rel)).as_quat().reshape(len(fb), J, 4)
                root[fb] = (1 - w[:, None]) * root[fb] + w[:, None] * p_b
                if seg.source is not None or prev.source is not None:
                    # the truth's BVH joints in a cross-fade: the segments' joints weighted alike
                    mine = seg_common(seg, fb, root[fb], facing[fb]) if seg.source is not None else common[fb]
                    theirs = seg_common(prev, fb, p_b, yaw_b) if prev.source is not None else np.full_like(mine, np.nan)
                    common[fb] = np.where(np.isnan(theirs), mine, np.where(np.isnan(mine), theirs,
                                          (1 - w[:, None, None]) * mine + w[:, None, None] * theirs))
                truth["blend"][fb] = np.minimum(w, 1 - w)
                # the truth names the segment with the larger weight
                early = fb[w > 0.5]
                truth["action"][early] = self.actions.index(prev.action)
                truth["clip"][early] = prev.clip_name
                truth["phase"][early] = [_phase(prev, t, rate) for t in early]
                truth["mirrored"][early] = prev.mirrored
        truth["common"] = common
        return root, rot, _wrap_angle(facing), truth


def synthesize_scene(params: SceneParams = SceneParams()) -> Scene:
    """Simulate a match: actors, their motions and the ground truth.

    The same parameters (seed included) give the same scene.

    Returns
    -------
    Scene
    """
    sim = _Simulator(params)
    rng = sim.rng
    labels = [lab for lab, _ in sim.motion_labels]
    sim.actions = tuple(ACTIONS) + tuple(dict.fromkeys(lab for lab in labels if lab not in ACTIONS))
    in_library = set(IN_LIBRARY_ACTIONS)
    if params.motions:
        from workbench.library.build import DEFAULT_CLIPS, LibraryParams

        in_library = set(LibraryParams(clips=DEFAULT_CLIPS).actions().values())
    base_sk = humanoid_skeleton()
    J = base_sk.n_links
    actors = []
    roles = [ROLE_PLAYER] * params.n_players + ([ROLE_REFEREE] if params.referee else [])
    for i, role in enumerate(roles):
        body = BodyVariation.random(rng, params.limb_scale, params.girth_scale)
        team = (i % 2) if role == ROLE_PLAYER else -1
        actors.append(Actor(i, role, team, body, base_sk.varied(body)))

    A, T = len(actors), params.n_frames
    out = {k: np.zeros((T, A), dtype=d) for k, d in
           (("action", int), ("clip", int), ("phase", float), ("mirrored", bool), ("in_library", bool),
            ("blend", float), ("facing", float), ("heading", float), ("speed", float))}
    rots = np.zeros((T, A, J, 4))
    joints = np.zeros((T, A, J, 3))
    clip_names = sorted(set(_ACTION_CLIP.values()) | set(sim.sources))
    commons = np.zeros((T, A, 13, 3))

    # who performs out-of-library actions, and which pairs pass close to each other
    n_ool = int(round(params.out_of_library * params.n_players))
    n_pairs = min(params.close_passes, params.n_players // 2) if not params.motions else 0
    # out-of-library players come from those without a scripted close pass where possible
    # (a pass overrides their actions from its start on)
    free = np.arange(2 * n_pairs, params.n_players)
    pool = free if len(free) >= n_ool else np.arange(params.n_players)
    ool = set(rng.choice(pool, size=n_ool, replace=False).tolist()) if n_ool else set()
    passes, scripted = [], {}
    for k in range(n_pairs):
        t_start = int(rng.uniform(0.1, 0.3) * T)
        for j, a in enumerate((2 * k, 2 * k + 1)):
            scripted[a] = [(t_start, ("jog", "run")[(k + j) % 2], T - t_start, np.zeros(2))]
        passes.append((2 * k, 2 * k + 1, t_start))

    segs_all, p0s, h0s = [], [], []
    for a, actor in enumerate(actors):
        for _ in range(100):  # start positions at least 2 m apart
            p0 = sim._target(0)
            if all(np.linalg.norm(p0 - q) >= 2.0 for q in p0s):
                break
        p0s.append(p0)
        h0s.append(rng.uniform(-np.pi, np.pi))
        segs_all.append(sim.actor_segments(actor.role, a in ool and actor.role == ROLE_PLAYER,
                                           scripted=scripted.get(a)))
    for a0, b0, t_start in passes:
        # a pass pair starts 8-12 m apart and walks or stands near its start until the pass
        p0s[b0] = np.clip(p0s[a0] + rng.uniform(8, 12) * _unit(rng.normal(size=2)), [-45, -28], [45, 28])
        for a in (a0, b0):
            for i, sg in enumerate(segs_all[a]):
                if sg.stop <= t_start and sg.action not in ("stand", "walk"):
                    stop = sg.stop
                    segs_all[a][i] = sim._segment("walk", sg.start, p0s[a])
                    segs_all[a][i].stop = stop
                if sg.stop <= t_start:
                    segs_all[a][i].target = p0s[a]
    pos, head, speed = sim.integrate_all(segs_all, np.array(p0s), np.array(h0s), passes)
    root = np.zeros((T, A, 3))
    for a, actor in enumerate(actors):
        r, q, facing, tr = sim.pose(segs_all[a], pos[:, a], head[:, a], legs=actor.body.legs)
        root[:, a], rots[:, a] = r, q
        frames = forward_kinematics(actor.skeleton, r, q)
        joints[:, a] = frames.positions
        own = common_joints(actor.skeleton, frames)
        commons[:, a] = np.where(np.isnan(tr["common"]), own, tr["common"])
        out["action"][:, a] = tr["action"]
        out["clip"][:, a] = [clip_names.index(c) for c in tr["clip"]]
        out["phase"][:, a] = tr["phase"]
        out["mirrored"][:, a] = tr["mirrored"]
        out["blend"][:, a] = tr["blend"]
        out["in_library"][:, a] = np.isin(tr["action"], [sim.actions.index(x) for x in in_library if x in sim.actions])
        out["facing"][:, a] = facing
        out["heading"][:, a] = head[:, a]
        out["speed"][:, a] = speed[:, a]

    ball = _ball_path(sim, root, [a.role for a in actors])
    truth = SceneTruth(clip_names=clip_names, root=root, rotations=rots, joints=joints, ball=ball, common=commons, **out)
    return Scene(params=params, actors=actors, truth=truth, play_centre=sim.play, actions=sim.actions)


def _ball_path(sim: _Simulator, root: np.ndarray, roles: list) -> np.ndarray:
    """Ball centre per frame: at a player's feet, passed along the ground to another at ~15 m/s."""
    T, rate, rng = sim.T, sim.rate, sim.rng
    players = [i for i, r in enumerate(roles) if r == ROLE_PLAYER]
    ball = np.zeros((T, 3))
    ball[:, 2] = 0.11
    if not players:
        return ball
    t = 0
    owner = int(rng.choice(players))
    while t < T:
        hold = int(rng.uniform(1.0, 3.0) * rate)
        for k in range(t, min(T, t + hold)):
            ball[k, :2] = root[k, owner, :2] + 0.35 * _unit(root[min(k + 1, T - 1), owner, :2] - root[max(k - 1, 0), owner, :2])
        t += hold
        if t >= T:
            break
        # pass to the nearest team-mate-ish player 8-30 m away, or anyone
        d = np.linalg.norm(root[t, players, :2] - ball[t - 1, :2], axis=1)
        cands = [p for p, dd in zip(players, d) if 8 <= dd <= 30 and p != owner] or [p for p in players if p != owner]
        recv = int(rng.choice(cands))
        start = ball[t - 1, :2].copy()
        flight = max(2, int(np.linalg.norm(root[t, recv, :2] - start) / 15.0 * rate))
        for k in range(t, min(T, t + flight)):
            s = (k - t + 1) / flight
            ball[k, :2] = (1 - s) * start + s * root[min(k, T - 1), recv, :2]
        t += flight
        owner = recv
    return ball


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0])
