"""Connected components of sparse hulls, the volume floor and ball rule, component meshes."""

import numpy as np
import pytest
from scipy import ndimage

from workbench.reconstruct.hull import Hull
from workbench.reconstruct.mesh import (
    BALL_RADIUS,
    Component,
    component_mesh,
    connected_components,
    grow_components,
    hull_from_scene,
    label_voxels,
)

V = 0.02


def box(lo, n):
    """Lattice indices of a box of n voxels starting at lattice index lo."""
    return np.argwhere(np.ones(tuple(n), bool)) + np.asarray(lo)


def sphere(centre, radius, voxel=V):
    c = np.asarray(centre, float)
    lo = np.floor((c - radius) / voxel).astype(int)
    hi = np.ceil((c + radius) / voxel).astype(int)
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    return g[(((g + 0.5) * voxel - c) ** 2).sum(1) <= radius ** 2]


def person(x, y, voxel=V):
    """A 0.4 x 0.4 x 1.8 m block standing at (x, y)."""
    n = np.round(np.array([0.4, 0.4, 1.8]) / voxel).astype(int)
    return box(np.round(np.array([x - 0.2, y - 0.2, 0.0]) / voxel).astype(int), n)


def test_two_separate_blobs_are_two_components():
    h = Hull(V, np.concatenate([person(0, 0), person(1.0, 0.0)]))
    comps = connected_components(h)
    assert len(comps) == 2
    assert [c.label for c in comps] == [0, 1]
    np.testing.assert_allclose(comps[0].centroid, [0.0, 0.0, 0.9], atol=1e-9)
    np.testing.assert_allclose(comps[1].centroid, [1.0, 0.0, 0.9], atol=1e-9)
    for c in comps:
        assert c.n_voxels == 20 * 20 * 90
        assert c.volume == pytest.approx(0.4 * 0.4 * 1.8)
        assert c.height == pytest.approx(1.8)
        assert c.base == pytest.approx(0.0)
        np.testing.assert_allclose(c.extent, [0.4, 0.4, 1.8])
        assert c.indices.dtype == np.int32 and c.indices.shape == (c.n_voxels, 3)
        assert not c.ball


def test_touching_blobs_are_one_component_and_corner_contact_depends_on_connectivity():
    a = person(0, 0)
    # the second block touches the first along one face
    comps = connected_components(Hull(V, np.concatenate([a, a + [20, 0, 0]])))
    assert len(comps) == 1 and comps[0].n_voxels == 2 * len(a)
    # corner contact only: one voxel diagonal in i, j and k from the first block's corner
    a = box([0, 0, 0], [20, 20, 90])
    b = box([20, 20, 90], [20, 20, 90])
    h = Hull(V, np.concatenate([a, b]))
    assert len(connected_components(h, connectivity=26, max_base=None)) == 1
    assert len(connected_components(h, connectivity=18, max_base=None)) == 2
    assert len(connected_components(h, connectivity=6, max_base=None)) == 2
    # edge contact: 18 and 26 join, 6 does not
    c = box([20, 20, 0], [20, 20, 90])
    h = Hull(V, np.concatenate([a, c]))
    assert [len(connected_components(h, connectivity=k)) for k in (6, 18, 26)] == [2, 1, 1]


@pytest.mark.parametrize("conn", [6, 18, 26])
def test_sparse_labelling_matches_ndimage(conn):
    rng = np.random.default_rng(conn)
    occ = rng.random((40, 30, 25)) < 0.3
    idx = np.argwhere(occ) + [-17, 5, 3]
    st = ndimage.generate_binary_structure(3, {6: 1, 18: 2, 26: 3}[conn])
    ref, n_ref = ndimage.label(occ, st)
    lab, n = label_voxels(idx, conn)
    assert n == n_ref
    # same partition: labels correspond one to one
    pairs = np.unique(np.stack([lab, ref[tuple((idx - [-17, 5, 3]).T)]], 1), axis=0)
    assert len(pairs) == n
    # numbered by the lowest (i, j, k) voxel, whatever the input order
    order = np.lexsort(idx[:, ::-1].T)
    _, first = np.unique(lab[order], return_index=True)
    assert np.all(np.diff(first) > 0)
    perm = rng.permutation(len(idx))
    lab_p, _ = label_voxels(idx[perm], conn)
    np.testing.assert_array_equal(lab_p, lab[perm])


def test_pitch_wide_hull_stays_sparse():
    # players at opposite corners of the pitch: a dense 2 cm grid would be ~10^9 voxels
    h = Hull(V, np.concatenate([person(-52, -33), person(52, 33), person(0, 0)]))
    comps = connected_components(h)
    assert len(comps) == 3
    np.testing.assert_allclose(sorted(c.centroid[0] for c in comps), [-52, 0, 52], atol=1e-9)


def test_clutter_dropped_ball_kept_when_asked():
    ball = sphere([3.0, 0.0, BALL_RADIUS], BALL_RADIUS + 0.04)          # a fat ball hull, ~0.014 m^3
    ball_air = sphere([6.0, 2.0, 2.5], BALL_RADIUS + 0.02)              # a ball in the air
    speck = box([100, 100, 0], [5, 5, 5])                               # 0.001 m^3 of clutter
    sliver = box([200, 0, 0], [40, 2, 3])                               # a thin 0.8 m sliver
    floating = box([300, 0, 100], [20, 20, 40])                         # 0.064 m^3 floating at 2 m
    parts = [person(0, 0), ball, ball_air, speck, sliver, floating]
    h = Hull(V, np.concatenate(parts))
    comps = connected_components(h)
    vols = sorted(round(c.volume, 3) for c in comps)
    assert len(comps) == 3, vols
    balls = [c for c in comps if c.ball]
    assert len(balls) == 2
    assert {round(c.centroid[0]) for c in balls} == {3, 6}
    assert 0.006 < min(c.volume for c in balls) < 0.03
    # without keep_ball a ball obeys the floor: the thinner hull (0.009 m^3) goes with the
    # clutter, the fat one (0.014 m^3) is above it
    comps = connected_components(h, keep_ball=False)
    assert sorted(round(c.centroid[0]) for c in comps) == [0, 3]
    # without the base rule the floating blob stays
    assert len(connected_components(h, keep_ball=False, max_base=None)) == 3
    # max_height drops tall components, not a ball in the air
    assert sorted(round(c.centroid[0]) for c in connected_components(h, max_height=1.5)) == [3, 6]
    # a lower floor keeps the speck and the sliver; neither is ball-like
    kept = connected_components(h, min_volume=0.0001, keep_ball=False, max_base=None)
    assert len(kept) == 6
    assert sum(c.ball for c in kept) == 2


def test_grown_voxels_join_the_component_they_reach_and_never_two():
    """:func:`grow_components`: a component grows through the voxels ``accept`` admits that it
    reaches (a limb below a body, step by step), within ``reach`` steps; admitted voxels it
    does not reach are left; a strip admitted between a body and a ball goes, voxel by
    voxel, to whichever reaches it first, so the ball and the body stay two components
    (labelled with the strip, the three would be one)."""
    body = box((0, 0, 10), (20, 20, 60))
    leg = box((8, 8, 0), (4, 4, 10))                 # a limb the carve lost, under the body
    ball = box((40, 0, 8), (6, 6, 6))
    strip = box((20, 2, 10), (20, 2, 2))              # admitted from the body to the ball
    blob = box((0, 60, 0), (5, 5, 5))                 # admitted, touching nothing
    arm = box((-30, 10, 30), (30, 1, 1))              # admitted, 30 voxels out from the body's side
    comps = connected_components(Hull(V, np.concatenate([body, ball])), min_volume=0.0)
    assert len(comps) == 2
    free = {tuple(v) for v in np.concatenate([leg, strip, blob, arm]).tolist()}
    asked = []

    def accept(ind):
        asked.append(len(ind))
        return np.array([tuple(v) in free for v in ind.tolist()])

    grown = grow_components(comps, accept, reach=12)
    got = [{tuple(v) for v in g.tolist()} for g in grown]
    assert not got[0] & got[1]
    assert {tuple(v) for v in leg.tolist()} <= got[0]                  # the limb is the body's
    reached = {v for v in map(tuple, arm.tolist()) if v[0] >= -12}     # 12 steps out, no further
    assert got[0] | got[1] == {tuple(v) for v in np.concatenate([leg, strip]).tolist()} | reached
    # the strip is 20 voxels long: each end goes to the component beside it, the middle to the nearer
    assert {(x, 2, 10) for x in range(20, 30)} <= got[0] and {(x, 2, 10) for x in range(30, 40)} <= got[1]
    joined = connected_components(Hull(V, np.concatenate([body, ball, strip])), min_volume=0.0)
    assert len(joined) == 1
    assert all(len(g) == 0 for g in grow_components(comps, accept, reach=0))
    assert len(asked) <= 12


def test_empty_hull():
    assert connected_components(Hull(V, np.zeros((0, 3), np.int32))) == []


def test_mesh_watertight_and_volume_near_voxel_volume():
    idx = np.concatenate([sphere([0.0, 0.0, 1.0], 0.3), person(0.4, 0.0)])
    comps = connected_components(Hull(V, idx))
    assert len(comps) == 1
    c = comps[0]
    for smooth in (0.0, 1.0):
        m = component_mesh(c, smooth=smooth)
        assert m.is_watertight and m.is_winding_consistent
        assert m.volume > 0
        assert m.volume == pytest.approx(c.volume, rel=0.06)
        lo, hi = m.bounds
        assert np.all(lo >= c.bbox[0] - 1e-6) and np.all(hi <= c.bbox[1] + 1e-6)
    # the diagonal contact of two blocks still gives a closed surface
    a = box([0, 0, 0], [10, 10, 10])
    comps = connected_components(Hull(V, np.concatenate([a, a + 10])), min_volume=0, max_base=None)
    assert len(comps) == 1
    assert comps[0].mesh().is_watertight


def test_component_helpers():
    c = connected_components(Hull(V, person(1.0, 2.0)))[0]
    assert isinstance(c, Component)
    assert c.horizontal_distance([1.0, 2.0]) == pytest.approx(0.0, abs=1e-12)
    assert c.horizontal_distance([1.7, 2.0]) == pytest.approx(0.5, abs=1e-9)
    assert c.footprint().shape == (400, 2)
    assert c.grid().count() == c.n_voxels
    d = c.as_dict()
    assert d["n_voxels"] == c.n_voxels and d["ball"] is False


def test_hull_from_scene_gives_one_component_per_actor():
    from workbench.synth.scene import SceneParams, synthesize_scene

    scene = synthesize_scene(SceneParams(n_players=3, n_frames=3, seed=4, close_passes=0))
    h = hull_from_scene(scene, 1, voxel=0.04, dilate=0.04, clutter=4, rng=0)
    assert h.indices[:, 2].min() >= 0
    comps = connected_components(h)
    people = [c for c in comps if not c.ball]
    assert len(people) == len(scene.actors)
    for c in people:
        assert 1.5 < c.height < 2.2 and 0.05 < c.volume < 0.4
    d = np.linalg.norm(np.array([c.centroid[:2] for c in people])[:, None] - scene.truth.root[1, :, :2][None], axis=2)
    assert np.all(d.min(0) < 0.2)


def test_one_lattice_surface_for_the_viewer_the_mesh_and_the_grid():
    """The dashboard's lattice surface and a VoxelGrid's mesh are the same surface (component meshes
    share lattice_block, tested above through component_mesh)."""
    import trimesh

    from workbench.voxels import VoxelGrid, lattice_block, lattice_surface

    g = np.argwhere(np.ones((13, 13, 13), bool)) - 6
    ind = np.array([5, -7, 2]) + g[(g ** 2).sum(1) <= 30]  # a solid ball, no ambiguous cells
    occ, lo = lattice_block(ind, pad=2)
    assert occ.shape == tuple(ind.max(0) - ind.min(0) + 5) and occ.sum() == len(ind)
    assert np.array_equal(lo, ind.min(0) - 2)
    v = 0.02
    pts, faces = lattice_surface(ind, v)
    viewer = trimesh.Trimesh(pts, faces, process=True)
    grid = VoxelGrid(origin=(ind.min(0) * v).astype(float), voxel=v, occupied=occ[2:-2, 2:-2, 2:-2] > 0).mesh()
    assert viewer.is_watertight and grid.is_watertight
    assert abs(abs(viewer.volume) - grid.volume) < 1e-9
    # level 0.5 between a full and an empty centre: the crossing is the voxels' outer face
    assert np.allclose(pts.min(0), ind.min(0) * v, atol=1e-6)
    assert np.allclose(pts.max(0), (ind.max(0) + 1) * v, atol=1e-6)

