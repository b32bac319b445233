"""The keyed hull keeps more of its bodies when it carves the keyed matte plus its unsure band.

On the tiny keyed session of :func:`pipeline_sessions.keyed_session` (3 players, 4 cameras at
640 x 360, 6 frames), keyed and carved once per test run by the ``keyed_template`` fixture.
"""

import numpy as np
import pytest
from pipeline_sessions import keyed_copy

from workbench.reconstruct.cvh import conservative_visual_hull, distance_to_foreground
from workbench.reconstruct.run import ReconstructParams, truth_volume_kept, with_session_volume
from workbench.reconstruct.sources import lattice_keys, lean_on_band, strict_parts, strict_vetoes
from workbench.session import open_session
from workbench.session.truth import SessionTruth


@pytest.fixture(scope="module")
def keyed(keyed_template, tmp_path_factory):
    return keyed_copy(keyed_template, tmp_path_factory.mktemp("keyed_hull") / "s")


def _kept(s, array: str, t: int, params, views=None, cameras_of=None) -> tuple:
    """:func:`truth_volume_kept` of frame ``t``'s hull carved from ``array``, and the hull's
    ``stats``: with ``views``, that hull through :func:`lean_on_band` against the strict keyed
    mattes; with ``cameras_of`` (another carve's stats), carved with its cameras (no check)."""
    truth = SessionTruth(s)
    arr = s.array(array)
    cams = [s.camera(c, t) for c in range(s.n_cameras)]
    ms = [np.asarray(arr[t, c]) != 0 for c in range(s.n_cameras)]
    stats = {}
    same = {} if cameras_of is None else {"exclude": cameras_of["excluded_cameras"], "detect": False}
    hull = conservative_visual_hull(cams, ms, params, distances=[distance_to_foreground(m) for m in ms],
                                    stats=stats, **same)
    if views is not None:
        strict = [np.asarray(s.array("mattes_keyed")[t, c]) for c in range(s.n_cameras)]
        v = strict_vetoes(hull, cams, strict, params, stats["excluded_cameras"], stats["blurred_cameras"])
        assert v.shape == (len(hull),) and v.max() <= s.n_cameras
        hull = lean_on_band(hull, v, params, views)
    bodies = [truth.body_voxels(t, a, params.voxel) for a in range(len(truth.actors))]
    return truth_volume_kept(hull, bodies), stats, hull


def test_keyed_hull_keeps_the_bodies(keyed):
    """Keyed with the unsure band (``unsure_px`` 8), the keyed matte plus its band
    (``mattes_keyed_wide``) keeps more of the true bodies than the keyed matte alone.

    Measured (frame 3; 4 cameras at 640 x 360 carve fat hulls; 4 cm voxels, no blur
    widening, to be quick; ``keep_near_px`` 2, the default): the wide mattes keep 0.921
    (excess 75.8 true volumes), the strict ones 0.757 (31.6) on the same four cameras. The
    strict mattes' own camera check leaves cam00 out (three players cover 30 of its pixels
    and a pixel's change moves its alignment gain over the threshold, 0.108 against 0.045),
    and the three others keep 0.862 (36.7). With ``keep_near_px`` 0 these were 0.816, 0.668
    and 0.668 (no camera left out). Floors: the band 0.75 and 0.08 above the strict mattes
    on the same cameras, and no lower than theirs on their own cameras; the strict mattes
    0.72 on the same cameras (``keep_near_px``'s gain: 0.668 without it).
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
    wide, wstats, _ = _kept(s, "mattes_keyed_wide", 3, params)
    strict, _, strict_hull = _kept(s, "mattes_keyed", 3, params, cameras_of=wstats)
    own, _, _ = _kept(s, "mattes_keyed", 3, params)
    assert wide["kept"] >= 0.75 and wide["kept"] >= strict["kept"] + 0.08 and wide["kept"] >= own["kept"]
    assert strict["kept"] >= 0.72
    # a voxel that may lean on one camera's band only (the others' strict mattes keep it):
    # between the two, and thinner than the wide hull. Measured: kept 0.873, excess 51.7
    one, _, _ = _kept(s, "mattes_keyed_wide", 3, params, views=1)
    assert strict["kept"] + 0.04 <= one["kept"] <= wide["kept"] and one["excess"] < wide["excess"]
    # leaning on no band is the hull of the strict mattes on the wide hull's cameras, voxel for
    # voxel (no blur widening here: it is found on the wide mattes)
    _, _, zero = _kept(s, "mattes_keyed_wide", 3, params, views=0)
    assert np.array_equal(np.unique(lattice_keys(zero.indices)), np.unique(lattice_keys(strict_hull.indices)))


def test_strict_parts_cut_components_to_the_strict_hull():
    """:func:`strict_parts`: each component keeps its label, frame and ball flag and only
    its voxels inside the strict hull; one with none inside is kept whole."""
    from workbench.reconstruct.hull import Hull
    from workbench.reconstruct.mesh import connected_components

    a = np.array([[i, j, k] for i in range(4) for j in range(4) for k in range(10)], np.int32)
    b = a + [20, 0, 0]
    comps = connected_components(Hull(0.02, np.concatenate([a, b])), min_volume=0, frame=7)
    assert len(comps) == 2
    inner = a[a[:, 2] < 5]                       # the strict hull: half of the first body
    cut = strict_parts(comps, Hull(0.02, inner))
    assert [c.label for c in cut] == [0, 1] and all(c.frame == 7 for c in cut)
    assert cut[0].n_voxels == len(inner) and np.array_equal(cut[0].indices, inner[np.lexsort(inner.T[::-1])])
    assert cut[1] is comps[1]


def test_no_band_writes_no_wide_mattes_and_deletes_a_stale_one(keyed):
    """Keyed without a band (the default), the stage writes ``mattes_keyed`` only, and deletes
    a ``mattes_keyed_wide`` left by a keying with a band: its record then lists
    ``mattes_keyed`` alone, the stage is current, and the band's hull is not carved. The
    second keying runs on forked workers after the first ran in this process (serially),
    which hung before the keying workers held what they inherited instead of freeing it."""
    from workbench.capture.keying import KeyingParams
    from workbench.pipeline import PipelineParams, record, stage_status
    from workbench.reconstruct.sources import carved_array

    path, _ = keyed
    s = open_session(path)
    from workbench.capture.keying_stage import key_footage
    from workbench.executor import get_executor

    band = PipelineParams(keying=KeyingParams(unsure_px=8), reconstruct=ReconstructParams(unsure_band=True))
    key_footage(s, band.keying, executor=get_executor("serial"), progress=False)     # in this process
    record(s, "keying", band)
    assert set(s.stages["keying"]["outputs"]) == {"mattes_keyed", "mattes_keyed_wide"}
    assert stage_status(open_session(path), band)["keying"] == "current"
    assert carved_array(s, "keyed", True) == "mattes_keyed_wide"
    # the default keying (the stage's own function), on forked workers after the serial keying
    # above ran in this process: a worker that freed the video decoders it inherited hung for good
    with get_executor("local", 2) as ex:
        rep = key_footage(s, KeyingParams(), executor=ex, progress=False)
    record(s, "keying", PipelineParams())
    s = open_session(path)
    assert not s.has("mattes_keyed_wide") and rep["camera_frames"] == 24
    assert s.stages["keying"]["outputs"] == {"mattes_keyed": s.version("mattes_keyed")}
    assert stage_status(s, PipelineParams())["keying"] == "current"
    assert stage_status(s, band)["keying"] == "due"          # the band asked for: key again
    assert carved_array(s, "keyed", True) == "mattes_keyed"  # no stale band carved


def test_keyed_mattes_are_carved_with_the_region_consensus(keyed):
    """:func:`keyed_cvh` turns the per-region consensus on for keyed mattes only, and the hull
    carved so holds the hull without it and keeps at least as much of the true bodies (on
    the tiny scene's 4 cameras with ``consensus_min_views`` 3, so that a lone veto counts)."""
    import dataclasses

    from workbench.reconstruct.sources import KEYED_CONSENSUS, keyed_cvh

    path, _ = keyed
    s = open_session(path)
    # the camera check off: on these 4 cameras the consistency check leaves cam03 out of frame 0
    # altogether (its key's cut of one player uncovers that player in the others' images), and the
    # region consensus, which gives that region back alone, is what this test is about
    base = dataclasses.replace(with_session_volume(s, ReconstructParams()).cvh, voxel=0.04, blur=False,
                               consensus_min_views=3, exclude_cameras=False)
    on = keyed_cvh(base, "keyed")
    assert on.consensus and on.consensus_dominance == KEYED_CONSENSUS["consensus_dominance"]
    assert on.consensus_fraction == KEYED_CONSENSUS["consensus_fraction"]
    assert keyed_cvh(base, "degraded") == base and keyed_cvh(base, "keyed", False) == base
    assert keyed_cvh(dataclasses.replace(base, max_rejections=1), "keyed").consensus is False
    assert ReconstructParams().keyed_consensus
    # frame 0: all four cameras in use, and cam03 alone vetoes 28 % of a region (overruled)
    without, wstats, hull0 = _kept(s, "mattes_keyed", 0, base)
    with_, ostats, hull1 = _kept(s, "mattes_keyed", 0, on, cameras_of=wstats)
    assert wstats["consensus"] is None and ostats["consensus"]["overruled"]
    k0, k1 = set(map(tuple, hull0.indices.tolist())), set(map(tuple, hull1.indices.tolist()))
    assert k0 <= k1
    assert with_["kept"] >= without["kept"] and with_["kept_min"] >= without["kept_min"]


def _ring_scene():
    """A sphere (radius 0.4 m, centre 1 m up) seen by 8 cameras at 640 x 480 on a ring 12 m out."""
    from workbench.capture.camera import Camera
    from workbench.library.body import Shape, Skeleton
    from workbench.synth.bodies import PosedBody
    from workbench.synth.render import render_matte

    centre, radius = np.array([0.3, -0.2, 1.0]), 0.4
    sk = Skeleton(("ball",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)),
                  (Shape(0, "sphere", np.zeros(3), np.eye(3), radius=radius),), name="sphere")
    body = PosedBody(sk, centre[None], np.eye(3)[None])
    cams = []
    for k in range(8):
        a = 2 * np.pi * k / 8
        pos = centre + np.array([12 * np.cos(a), 12 * np.sin(a), 4.0 + 2.0 * (k % 2)])
        cams.append(Camera.look_at(pos, centre, focal_px=900, size=(640, 480), name=f"c{k}"))
    g = np.stack(np.meshgrid(*[np.arange(np.floor((centre[k] - radius) / 0.02), np.ceil((centre[k] + radius) / 0.02))
                               for k in range(3)], indexing="ij"), -1).reshape(-1, 3).astype(int)
    truth = g[np.linalg.norm((g + 0.5) * 0.02 - centre, axis=1) <= radius]
    return cams, [render_matte(c, [body]) for c in cams], truth, centre


def _missing_bottom(cam, matte, centre):
    """``matte`` with the image of the sphere's lowest 0.2 m erased (a key that missed the boots)."""
    uv, _ = cam.project(np.array([centre - [0.0, 0.0, 0.2]]))
    out = matte.copy()
    out[int(np.ceil(uv[0, 1])):] = False
    return out


def _given_back(cams, mattes, params):
    """The hull carved from ``mattes``, its components, and :func:`overrule_vetoes` of them."""
    from workbench.reconstruct.mesh import connected_components
    from workbench.reconstruct.sources import KEYED_OVERRULE, overrule_vetoes

    dists = [distance_to_foreground(m) for m in mattes]
    carved = conservative_visual_hull(cams, mattes, params, distances=dists, detect=False)
    comps = connected_components(carved, min_volume=0.01)
    grown, back = overrule_vetoes(carved, comps, cams, dists, params, **KEYED_OVERRULE)
    return carved, comps, grown, back, dists


@pytest.mark.parametrize("missed, floor", [(1, 0.98), (2, 0.9), (3, None)])
def test_overrule_gives_back_what_one_or_two_keys_missed(missed, floor):
    """A part of a body that one or two cameras' keys missed, and that every other camera holds
    on its matte, is given back (:func:`overrule_vetoes`) and attached to the body: the
    body's component then keeps nearly as much of it as the hull of the intact mattes (one
    camera missing the bottom: 0.990 against 1.0, 0.894 before) and is no fatter. With two
    it keeps 0.923: a rim of the bottom (1352 voxels, 0.035 of the body) lies apart from
    the body, past a band one key holds within its tolerance but not on its matte (so no
    veto is refuted there), and is not attached; session 10's hull, which kept every voxel
    given back, kept 0.958. Where three cameras miss it (more than ``views`` 2) it stays
    out (under 0.96)."""
    from workbench.reconstruct.cvh import CVHParams
    from workbench.reconstruct.hull import Hull
    from workbench.reconstruct.sources import KEYED_OVERRULE, overrule_vetoes

    cams, intact, truth, centre = _ring_scene()
    params = CVHParams(voxel=0.02, region=((-1.0, 1.5), (-1.5, 1.0), (0.0, 2.56)), blur=False)
    keyed = [_missing_bottom(c, m, centre) if i in range(0, 8, 8 // missed)[:missed] else m
             for i, (c, m) in enumerate(zip(cams, intact))]
    carved, comps, grown, back, dists = _given_back(cams, keyed, params)
    full = conservative_visual_hull(cams, intact, params, detect=False)
    assert len(comps) == len(grown) == 1 and grown[0].label == comps[0].label
    body = Hull(params.voxel, grown[0].indices)                     # the limb given back is the body's
    kept = {n: truth_volume_kept(h, [truth]) for n, h in (("carved", carved), ("full", full), ("back", body))}
    assert kept["carved"]["kept"] < 0.95 * kept["full"]["kept"]        # the keys lost the bottom
    assert set(lattice_keys(carved.indices).tolist()) <= set(lattice_keys(body.indices).tolist())
    assert len(body) == len(carved) + len(back) and not np.isin(lattice_keys(back), lattice_keys(carved.indices)).any()
    if missed <= KEYED_OVERRULE["views"]:
        assert kept["back"]["kept"] >= floor * kept["full"]["kept"]
        assert kept["back"]["excess"] <= kept["full"]["excess"]          # no fatter than the intact mattes' hull
    else:
        assert kept["back"]["kept"] < 0.96 * kept["full"]["kept"]
    same, none = overrule_vetoes(carved, comps, cams, dists, params, views=0)
    assert same[0] is comps[0] and len(none) == 0


def test_overrule_leaves_the_ball_at_a_foot_its_own_component():
    """Voxels given back between a foot and the ball next to it do not glue the ball to the
    foot: seven cameras' keys hold the 0.2 m between them (their keys merged the two), the
    eighth sees the gap (15 px), so the hull as carved has the body and the ball apart, and
    the gap's voxels are given back. Made into components with the hull (session 10's
    overrule) they join the ball to the body; attached to the components they touch
    (:func:`overrule_vetoes`) they go to the body, and the ball stays its own component,
    ball-like, its voxels as carved."""
    from workbench.library.body import Shape, Skeleton
    from workbench.reconstruct.cvh import CVHParams
    from workbench.reconstruct.hull import Hull
    from workbench.reconstruct.mesh import connected_components
    from workbench.synth.bodies import PosedBody
    from workbench.synth.render import render_matte

    cams, _, _, centre = _ring_scene()

    def sphere(c, r):
        sk = Skeleton(("s",), np.array([-1]), np.zeros((1, 3)), ("root",), np.zeros((1, 3)),
                      (Shape(0, "sphere", np.zeros(3), np.eye(3), radius=r),), name="sphere")
        return PosedBody(sk, np.asarray(c, float)[None], np.eye(3)[None])

    foot = centre - [0.0, 0.0, 0.4]                          # the bottom of the body's sphere
    body, ball, gap = sphere(centre, 0.4), sphere(foot - [0.0, 0.0, 0.31], 0.11), sphere(foot - [0.0, 0.0, 0.1], 0.1)
    mattes = [render_matte(c, [body, ball] + ([gap] if i else [])) for i, c in enumerate(cams)]
    params = CVHParams(voxel=0.02, region=((-1.0, 1.5), (-1.5, 1.0), (-0.2, 2.56)), blur=False)
    carved, comps, grown, back, _ = _given_back(cams, mattes, params)
    assert len(comps) == 2 and [c.ball for c in comps].count(True) == 1 and len(back)
    joined = connected_components(Hull(params.voxel, np.concatenate([carved.indices, back])), min_volume=0.01)
    assert len(joined) == 1                                  # the old way: the gap given back glues them
    assert [(c.label, c.ball) for c in grown] == [(c.label, c.ball) for c in comps]
    was, now = (next(c for c in cs if c.ball) for cs in (comps, grown))
    assert np.array_equal(was.indices, now.indices)          # the ball is given nothing
    big = next(c for c in grown if not c.ball)
    assert big.n_voxels == next(c for c in comps if not c.ball).n_voxels + len(back)


def test_reconstruct_frame_with_the_overrule_matches_the_hull_as_carved(keyed):
    """With ``ReconstructParams.keyed_overrule`` (the default) a frame's components are those
    of the hull as carved (``tracked``: what the tracker links) with the voxels given back
    attached; the frame's hull (``hull_voxels``, what ``kept`` is measured on) is the hull
    as carved and those voxels; its shapes (what the matching reads) are the components as
    carved: the frame reconstructed without the overrule."""
    import dataclasses

    from workbench.reconstruct.run import reconstruct_frame

    path, _ = keyed
    s = open_session(path)
    base = with_session_volume(s, ReconstructParams(mattes="keyed"))
    base = dataclasses.replace(base, cvh=dataclasses.replace(base.cvh, voxel=0.04, blur=False))
    assert base.keyed_overrule
    off = reconstruct_frame((0, []), s, dataclasses.replace(base, keyed_overrule=False))
    on = reconstruct_frame((0, []), s, base)
    assert off["shapes"] is None and on["shapes"] is not None
    keys = lambda comps: [set(lattice_keys(c.indices).tolist()) for c in comps]  # noqa: E731
    assert keys(on["shapes"]) == keys(on["tracked"]) == keys(off["components"])
    assert [(c.label, c.ball) for c in on["components"]] == [(c.label, c.ball) for c in off["components"]]
    assert all(a <= b for a, b in zip(keys(off["components"]), keys(on["components"])))
    added = sum(c.n_voxels for c in on["components"]) - sum(c.n_voxels for c in off["components"])
    assert added > 0 and on["hull_voxels"] == off["hull_voxels"] + added
