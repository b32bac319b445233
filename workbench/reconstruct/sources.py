"""Which mattes a reconstruction carves: the matte sources and the session arrays they name.

A session may hold several sets of mattes: ``mattes_keyed`` (keyed from footage),
``mattes`` (imported with a recording, or, on a synthetic session, the truth's silhouettes
degraded by the noise model) and ``mattes_true`` (synthetic sessions). A reconstruction
names its source (:attr:`~workbench.reconstruct.run.ReconstructParams.mattes`);
:func:`matte_source` resolves ``auto`` and checks the session has it. Keyed mattes come
with ``mattes_keyed_wide``, the keyed matte plus the pixels next to it the key was unsure
of: the conservative hull carves that one (:func:`carved_array`), so an unsure limb is
kept rather than carved away. :func:`lean_on_band` limits that: a voxel of the hull carved
from the wide mattes stays only if the strict mattes of all but ``views`` of the cameras
keep it (:func:`strict_vetoes`), so a limb one camera's key missed is kept while the band
of every camera does not fatten every body; :func:`strict_parts` cuts the components down
to the strict hull, so that the shapes matched are not fattened either.
:func:`overrule_vetoes` gives back to the components of a hull carved from keyed mattes the
voxels next to them that one or two cameras veto while every other camera that sees them holds
them on its matte (a far player's thin leg, a boot on a line, the referee's dark socks, each
missed by a camera's key), each attached to the component that reaches it.
"""

from __future__ import annotations

import numpy as np

from workbench.errors import DataError
from workbench.reconstruct.cvh import _cell_keys as lattice_keys

__all__ = ["MATTE_SOURCES", "KEYED_WIDE", "KEYED_CONSENSUS", "KEYED_OVERRULE", "matte_source", "carved_array",
           "keyed_cvh", "overrule_vetoes", "refuted_vetoes", "reads_strict", "strict_vetoes",
           "leaning", "lean_on_band", "lattice_keys", "strict_parts"]

#: matte source -> the session array it carves. ``given`` and ``degraded`` are both the
#: ``mattes`` array: mattes imported with a recording, or (synthetic sessions) the truth's
#: silhouettes degraded by the noise model, an experiment.
MATTE_SOURCES = {"keyed": "mattes_keyed", "given": "mattes", "degraded": "mattes", "true": "mattes_true"}

#: The keyed mattes with their unsure band (``workbench.capture.keying_stage`` writes both).
KEYED_WIDE = "mattes_keyed_wide"


def carved_array(session, source: str, unsure_band: bool = True) -> str:
    """The session array a reconstruction from ``source`` carves.

    Parameters
    ----------
    session : Session
    source : str
        A resolved source (:func:`matte_source`).
    unsure_band : bool
        ``keyed``: carve ``mattes_keyed_wide`` (matte plus unsure band) when the session has
        it; otherwise, and for the other sources, :data:`MATTE_SOURCES`' array.

    Returns
    -------
    str
    """
    if source == "keyed" and unsure_band and session.has(KEYED_WIDE):
        return KEYED_WIDE
    return MATTE_SOURCES[source]


#: The per-region consensus keyed mattes are carved with (:func:`keyed_cvh`): on, and a camera
#: overruled in a region where it vetoes alone more than a quarter of it, and at least 1.5
#: times as much as any other camera.
KEYED_CONSENSUS = {"consensus": True, "consensus_dominance": 1.5, "consensus_fraction": 0.25}


def keyed_cvh(cvh, source: str, keyed_consensus: bool = True):
    """The CVH parameters a reconstruction from ``source`` carves with.

    A key loses a far player (15-40 px tall) camera by camera: kit close to the grass,
    dark legs read as shadow. Where one camera's matte lost most of him, that camera alone
    vetoes him, and the conservative hull follows it. Keyed mattes are therefore carved
    with the per-region camera consensus (:func:`~workbench.reconstruct.cvh.region_consensus`,
    :data:`KEYED_CONSENSUS`): in a region (a player) where one camera alone vetoes a good
    share that every other seeing camera keeps, that camera's tolerance is widened there.
    Its dominance is 1.5, not the default 2: a far player two cameras cut (on the demo,
    frame 0, actor 5: cam05 vetoes 50 % of his region alone, cam01 29 %) is given back by
    the worse one. Its share is 0.25, not 0.15: at 0.15 good tele cameras that trim a fifth
    of a player's excess (cam10, cam11, frames 43-46) are overruled, widened 8-13 px, and the
    player's hull takes in the ball at his feet (the ball's track is lost). On the demo's
    keyed mattes (evaluated frames 0, 10, ..., 90) this takes the true body kept from 0.918
    to 0.933, the worst body from 0.136 to 0.722, for excess 4.40 -> 4.57 true volumes, with
    0 identity switches and Table 1's action+pose unchanged (README, Keying).

    Parameters
    ----------
    cvh : CVHParams
    source : str
        A resolved matte source (:func:`matte_source`).
    keyed_consensus : bool
        ``ReconstructParams.keyed_consensus``; False returns ``cvh`` as given.

    Returns
    -------
    CVHParams
        ``cvh``, with :data:`KEYED_CONSENSUS` for keyed mattes (a dominance set lower is kept).
    """
    import dataclasses

    if source != "keyed" or not keyed_consensus or cvh.max_rejections != 0:
        return cvh
    return dataclasses.replace(cvh, consensus=True,
                               consensus_dominance=min(cvh.consensus_dominance, KEYED_CONSENSUS["consensus_dominance"]),
                               consensus_fraction=max(cvh.consensus_fraction, KEYED_CONSENSUS["consensus_fraction"]))


#: The veto overrule keyed mattes are carved with (:func:`overrule_vetoes`): up to 2 cameras
#: vetoing a voxel, each by at most 8 px beyond its limit, are overruled where every other
#: seeing camera (at least ``min_views``) holds the voxel centre within 2 px of its matte;
#: what is given back is attached to the component it reaches within 0.4 m.
KEYED_OVERRULE = {"views": 2, "on_matte_px": 2.0, "reach_px": 8.0, "attach_m": 0.4}


def overrule_vetoes(hull, components, cameras, distances, params, exclude=(), blurred=None,
                    views: int = KEYED_OVERRULE["views"], on_matte_px: float = KEYED_OVERRULE["on_matte_px"],
                    reach_px: float = KEYED_OVERRULE["reach_px"], attach_m: float = KEYED_OVERRULE["attach_m"]):
    """The components of a hull carved from keyed mattes, with the vetoes the other cameras' mattes refute given back.

    A key misses limbs camera by camera: a far player's legs one or two pixels wide in a
    wide shot (smeared by the footage's compression), a boot standing on a line (paint
    over paint), the referee's dark socks (a shadow's colour). On the demo's keyed mattes
    (frames 0, 10, ..., 90) 68 % of the true voxels the hull loses are vetoed by one
    camera and 23 % by two, and 76 % of those vetoes stand with the camera's true
    calibration too (0.2 % are the calibration's alone): the key loses them. A voxel not
    in ``hull`` is given back when at most ``views`` cameras in use veto it
    (:func:`~workbench.reconstruct.cvh.conservative_visual_hull`'s finest rule), each by
    at most ``reach_px`` beyond its limit (tolerance plus the voxel's projected radius),
    and every other camera that sees it (at least ``params.min_views`` of them) has its
    centre within ``on_matte_px`` of foreground: on its matte within the calibration's
    error, not merely within the tolerance. Where the others only reach a voxel with
    their tolerance (the shell around every body) the vetoes stand.

    Only what a component reaches is tested and given back
    (:func:`~workbench.reconstruct.mesh.grow_components`): its neighbours, theirs where
    given back, and so on, up to ``attach_m``. So the components and their labels stay
    those of ``hull``: given-back voxels never join two components, nor make one (the
    feet given back next to the ball do not take the ball in), and the cost is the
    voxels around the components, not a second carve of the pitch. A ball-like
    component is given nothing: the carved ball holds the ball already, and what the
    rule would give it is its shell (on the demo it doubled the ball's volume, 0.007 ->
    0.015 m^3).

    Parameters
    ----------
    hull : Hull
        Carved from the mattes ``distances`` come from, with ``params`` (its consensus included).
    components : list of Component
        ``hull``'s (:func:`~workbench.reconstruct.mesh.connected_components`).
    cameras : list of Camera
        The frame's cameras, all of them.
    distances : list of ndarray, each (H, W) float32
        :func:`~workbench.reconstruct.cvh.distance_to_foreground` of each matte.
    params : CVHParams
        The hull's parameters (``max_rejections`` 0).
    exclude : sequence of int
        The hull's ``excluded_cameras``: left out here too.
    blurred : dict, optional
        The hull's ``blurred_cameras``: their distances are widened the same way
        (:func:`~workbench.reconstruct.blur.widened_distances`).
    views : int
        Most cameras overruled on a voxel (0: nothing is given back).
    on_matte_px : float
        Distance to foreground (px) within which every other seeing camera must hold the
        voxel's centre.
    reach_px : float
        Most an overruled camera's distance may exceed its limit by, pixels.
    attach_m : float
        Farthest a voxel given back may lie from its component, metres (in 26-connected
        steps of voxels given back).

    Returns
    -------
    components : list of Component
        ``components`` (the same objects where nothing was given back), each with the
        voxels given back to it; same order, frames, labels and ``ball`` flags.
    back : ndarray of int32, shape (N, 3)
        Every voxel given back (none in ``hull``).
    """
    from workbench.reconstruct.blur import widened_distances
    from workbench.reconstruct.mesh import Component, grow_components

    steps = int(round(attach_m / hull.voxel))
    if views < 1 or not components or steps < 1:
        return list(components), np.zeros((0, 3), np.int32)
    out = set(int(i) for i in exclude)
    use = [c for c in range(len(cameras)) if c not in out]
    dists = list(distances)
    if blurred:
        dists = widened_distances(dists, {int(c): b for c, b in blurred.items() if int(c) in use})
    # the most selective cameras first (the finest pixels), as the carve: most voxels tested
    # are refused by one of the first
    use.sort(key=lambda c: -max(cameras[c].K[0, 0], cameras[c].K[1, 1]))
    cams, ds = [cameras[c] for c in use], [dists[c] for c in use]
    hk = np.sort(lattice_keys(hull.indices))

    def given_back(ind):
        k = lattice_keys(ind)
        pos = np.minimum(np.searchsorted(hk, k), max(len(hk) - 1, 0))
        ok = ~(hk[pos] == k) if len(hk) else np.ones(len(k), bool)
        cand = np.flatnonzero(ok)
        ok[cand] = refuted_vetoes(cams, ds, (ind[cand] + 0.5) * hull.voxel, hull.voxel, params, views,
                                  on_matte_px, reach_px)
        return ok

    bodies = [c for c in components if not c.ball]
    grown = dict(zip((c.label for c in bodies), grow_components(bodies, given_back, steps)))
    comps = [Component.from_indices(np.concatenate([c.indices, grown[c.label]]), c.voxel, c.frame, c.label, c.ball)
             if len(grown.get(c.label, ())) else c for c in components]
    return comps, np.concatenate(list(grown.values()) or [np.zeros((0, 3), np.int32)])


def refuted_vetoes(cameras, distances, centres: np.ndarray, voxel: float, params,
                   views: int = KEYED_OVERRULE["views"], on_matte_px: float = KEYED_OVERRULE["on_matte_px"],
                   reach_px: float = KEYED_OVERRULE["reach_px"]) -> np.ndarray:
    """Which voxels :func:`overrule_vetoes` gives back: at most ``views`` cameras veto them,
    each by at most ``reach_px``, and every other seeing camera holds them within ``on_matte_px``.

    The finest rule of :func:`~workbench.reconstruct.cvh.conservative_visual_hull` camera
    by camera (the voxel's centre projected and rounded to a pixel; its limit the
    tolerance plus its projected radius), each voxel dropped at the first camera that
    refuses it (off its matte by more than ``on_matte_px`` yet within the limit, beyond
    the limit by more than ``reach_px``, or one veto too many), so most voxels around a
    body are projected into a camera or two.

    Parameters
    ----------
    cameras : list of Camera
        The cameras in use (any order; the most selective first is the fastest).
    distances : list of ndarray, each (H, W) float32
        Their :func:`~workbench.reconstruct.cvh.distance_to_foreground` maps.
    centres : ndarray, shape (M, 3)
        Voxel centres, metres.
    voxel : float
        Voxel edge, metres.
    params : CVHParams
        ``tolerance_px`` and ``min_views``.
    views, on_matte_px, reach_px
        As :func:`overrule_vetoes`.

    Returns
    -------
    ndarray of bool, shape (M,)
        Given back: at least one veto, at most ``views``, and ``params.min_views`` seeing
        cameras besides the vetoing ones.
    """
    from workbench.reconstruct.cvh import project_soa

    X = np.asarray(centres, np.float64)
    M = len(X)
    n_seen = np.zeros(M, np.int16)
    n_veto = np.zeros(M, np.int16)
    live = np.arange(M)
    for cam, D in zip(cameras, distances):
        if not len(live):
            break
        H, W = D.shape
        r = max(cam.K[0, 0], cam.K[1, 1]) * (voxel / 2) * np.sqrt(3)
        u, v, z = project_soa(cam, X[live, 0], X[live, 1], X[live, 2])
        s = (z > 0) & (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
        k = np.flatnonzero(s)
        d = D.reshape(-1)[np.rint(v[k]).astype(np.intp) * W + np.rint(u[k]).astype(np.intp)]
        rz = r / z[k]
        veto = d > params.tolerance_px + rz
        refused = np.zeros(len(live), bool)
        refused[k] = (d > (params.tolerance_px + reach_px) + rz) | (~veto & (d > on_matte_px))
        n_seen[live[k]] += 1
        n_veto[live[k[veto]]] += 1
        refused |= n_veto[live] > views
        live = live[~refused]
    out = np.zeros(M, bool)
    out[live] = (n_veto[live] >= 1) & (n_seen[live] - n_veto[live] >= params.min_views)
    return out


def matte_source(session, requested: str = "auto") -> str:
    """The matte source a reconstruction of ``session`` carves.

    Parameters
    ----------
    session : Session
    requested : {'auto', 'keyed', 'given', 'degraded', 'true'}
        ``auto``: ``keyed`` when every camera has footage (keyed first), else the mattes the
        session holds (``degraded`` on a synthetic session, ``given`` otherwise).
        ``degraded`` and ``true`` need a synthetic session; ``given`` / ``degraded`` on a
        session of the other kind name the same ``mattes`` array and are resolved to its kind.

    Returns
    -------
    str
        One of ``keyed``, ``given``, ``degraded``, ``true``.

    Raises
    ------
    DataError
        If the session has neither footage nor the mattes asked for.
    """
    synthetic = session.has("truth_root")
    footage = bool(session.n_cameras) and all(session.has_footage(c) for c in range(session.n_cameras))
    if requested == "auto":
        if footage:
            return "keyed"
        if session.has("mattes"):
            return "degraded" if synthetic else "given"
        raise DataError(session.path, "the session has neither footage for every camera (to key) nor 'mattes'")
    if requested not in MATTE_SOURCES:
        raise ValueError(f"mattes is one of auto, {', '.join(MATTE_SOURCES)}; got {requested!r}")
    if requested == "keyed" and not footage and not session.has("mattes_keyed"):
        raise DataError(session.path, "mattes='keyed' needs footage for every camera; cameras without: "
                        f"{[n for i, n in enumerate(session.camera_names) if not session.has_footage(i)]}")
    if requested in ("given", "degraded"):
        requested = "degraded" if synthetic else "given"
    if not session.has(MATTE_SOURCES[requested]) and requested != "keyed":
        raise DataError(session.path, f"mattes={requested!r}: the session has no {MATTE_SOURCES[requested]!r} array")
    return requested


def reads_strict(session, params) -> bool:
    """Whether a reconstruction with ``params`` reads the strict keyed mattes (``mattes_keyed``)
    besides the array it carves: it carves the wide ones (:func:`carved_array`) and limits
    the band (``unsure_views``, :func:`lean_on_band`) or cuts the shapes to the strict hull
    (``strict_shapes``, :func:`strict_parts`). The reconstruction (``run.reconstruct_frame``)
    and the pipeline's record of its inputs ask this one question.

    Parameters
    ----------
    session : Session
    params : ReconstructParams
        With ``mattes`` resolved (:func:`matte_source`).

    Returns
    -------
    bool
    """
    return (carved_array(session, params.mattes, params.unsure_band) == KEYED_WIDE
            and (params.unsure_views is not None or params.strict_shapes))


def strict_vetoes(hull, cameras, strict, params, exclude=(), blurred=None) -> np.ndarray:
    """How many cameras' strict keyed mattes veto each voxel of a hull carved from the wide ones.

    ``hull`` was carved from the keyed mattes plus their unsure band (``mattes_keyed_wide``),
    so a voxel stays when it projects near the band of every camera. Here each of its
    voxels is tested again (the finest level's rule of
    :func:`~workbench.reconstruct.cvh.carve_level`, same tolerance and radius) against the
    strict keyed mattes of the cameras in use.

    Parameters
    ----------
    hull : Hull
        Carved from the wide mattes (:func:`~workbench.reconstruct.cvh.conservative_visual_hull`).
    cameras : list of Camera
        The frame's cameras, all of them (the order of ``strict``).
    strict : list of ndarray, each (H, W) bool
        The strict keyed mattes (``mattes_keyed``), one per camera.
    params : CVHParams
        The hull's parameters (``voxel``, ``tolerance_px``, ``radius``).
    exclude : sequence of int
        Cameras left out of the frame (the hull's ``excluded_cameras``): they do not vote.
    blurred : dict, optional
        The hull's ``blurred_cameras``: their strict mattes are widened the same way
        (:func:`~workbench.reconstruct.blur.widened_distances`).

    Returns
    -------
    ndarray of int16, shape (len(hull),)
        Vetoes per voxel, in the order of ``hull.indices``.
    """
    from workbench.reconstruct.blur import widened_distances
    from workbench.reconstruct.cvh import _centres, carve_level, distance_to_foreground

    if len(strict) != len(cameras):
        raise DataError("strict_vetoes", f"{len(cameras)} cameras but {len(strict)} strict mattes")
    if len(hull) == 0:
        return np.zeros(0, np.int16)
    out = set(int(i) for i in exclude)
    use = [c for c in range(len(cameras)) if c not in out]
    dists = [distance_to_foreground(np.asarray(m, bool)) if c in use else None for c, m in enumerate(strict)]
    if blurred:
        dists = widened_distances(dists, {int(c): b for c, b in blurred.items() if int(c) in use})
    half = params.voxel / 2
    centres = _centres(hull.indices, params.voxel)
    vetoes = np.zeros(len(hull), np.int16)
    for c in use:       # one camera at a time: its verdict (min_views 0: a camera that does not see it abstains)
        r = carve_level([cameras[c]], [dists[c]], centres, half, params.tolerance_px, 0, params.radius, True, 0,
                        fine_half_edge=half)
        vetoes += ~r["keep"]
    return vetoes


def leaning(vetoes: np.ndarray, params, views: int = 1) -> np.ndarray:
    """Which voxels lean on at most ``views`` bands: at most ``params.max_rejections + views``
    of the cameras in use veto them by their strict keyed mattes (:func:`lean_on_band`'s rule).

    Parameters
    ----------
    vetoes : ndarray of int, shape (N,)
        :func:`strict_vetoes`.
    params : CVHParams
    views : int

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    return np.asarray(vetoes) <= params.max_rejections + int(views)


def lean_on_band(hull, vetoes: np.ndarray, params, views: int = 1):
    """The voxels of a hull carved from the wide mattes that lean on at most ``views`` bands.

    A voxel stays when at most ``params.max_rejections + views`` of the cameras in use
    veto it by their strict keyed mattes (:func:`strict_vetoes`). A limb that one
    camera's key missed (a dark boot read as shadow in that camera) is kept by the others'
    strict mattes and that camera's band; a voxel that only the bands of two or more
    cameras keep (the band's fattening of every body, and of the ball) is carved.
    ``views`` 0 gives the strict hull inside the wide one: the hull of the strict mattes
    carved with the wide hull's cameras (its ``excluded_cameras``; voxel for voxel, tested
    in ``tests/test_keyed_hull.py``). The strict mattes' own camera check may leave out
    other cameras (a camera where three players cover 30 pixels flips on a pixel's
    change), and then their own hull differs.

    Parameters
    ----------
    hull : Hull
    vetoes : ndarray of int, shape (len(hull),)
        :func:`strict_vetoes` of ``hull``.
    params : CVHParams
    views : int

    Returns
    -------
    Hull
        A subset of ``hull``.
    """
    from workbench.reconstruct.hull import Hull

    return Hull(hull.voxel, hull.indices[leaning(vetoes, params, views)])


def strict_parts(components, strict_hull) -> list:
    """Each component cut down to its voxels inside ``strict_hull``: what the matching reads
    (``ReconstructParams.strict_shapes``).

    Parameters
    ----------
    components : list of Component
        One frame's, from the hull carved with the band.
    strict_hull : Hull
        The strict hull inside it (:func:`lean_on_band` with ``views`` 0).

    Returns
    -------
    list of Component
        Same frame, labels and ``ball`` flags; a component with no strict voxel is kept whole.
    """
    from workbench.reconstruct.mesh import Component

    hk = np.unique(lattice_keys(strict_hull.indices))
    out = []
    for c in components:
        ind = c.indices
        k = lattice_keys(ind)
        pos = np.minimum(np.searchsorted(hk, k), max(len(hk) - 1, 0))
        inside = hk[pos] == k if len(hk) else np.zeros(len(k), bool)
        out.append(Component.from_indices(ind[inside], c.voxel, c.frame, c.label, c.ball) if inside.any() else c)
    return out
