"""The dashboard's models without a browser: timeline, sessions root, tab model, corrections."""

from __future__ import annotations

import os
from html import escape as html_escape

import numpy as np
import pytest

from workbench.dashboard.roots import NotASession, Refused, SessionRoot
from workbench.dashboard.timeline import Timeline

# ---------------------------------------------------------------------------------- timeline


def test_timeline_steps_clamps_and_emits():
    tl = Timeline(5, 25.0)
    seen = []
    tl.connect("frame", lambda frame, previous: seen.append((previous, frame)))
    assert tl.step(-1) is False and tl.frame == 0            # clamped at the start, no event
    tl.step()
    tl.step(3)
    tl.step()
    assert tl.frame == 4 and seen == [(0, 1), (1, 4)]
    assert tl.set_frame(99) is False                         # already at the end
    tl.set_frame(2)
    assert tl.time_s == pytest.approx(0.08)


def test_timeline_play_stops_at_end_or_loops():
    tl = Timeline(4)
    tl.set_frame(2)
    tl.play()
    assert tl.playing
    assert tl.tick() is False and tl.frame == 3 and not tl.playing   # end: playback stops
    tl.play()                                                        # play again from the start
    assert tl.frame == 0 and tl.playing
    tl.set_loop(1, 2, enabled=True)
    assert tl.frame == 1
    frames = []
    for _ in range(5):
        assert tl.tick() is True
        frames.append(tl.frame)
    assert frames == [2, 1, 2, 1, 2]
    tl.step(1)
    assert tl.frame == 1                                     # stepping wraps in the loop too
    tl.toggle()
    assert not tl.playing
    tl.set_loop(3, 0)                                        # reversed range is sorted
    assert (tl.loop_start, tl.loop_stop) == (0, 3)


def test_timeline_needs_frames():
    with pytest.raises(ValueError):
        Timeline(0)


# ---------------------------------------------------------------------------------- the caches


def test_lru_drops_the_least_recently_used_and_keeps_its_bound():
    from workbench.dashboard.lru import LRU

    c = LRU(3)
    for k in "abc":
        c.put(k, k.upper())
    assert c.keys() == ["a", "b", "c"]                       # least to most recently used
    assert c.get("a") == "A"                                 # a hit makes a the most recent
    c.put("d", "D")
    assert c.keys() == ["c", "a", "d"]
    assert "b" not in c and c.get("b", "gone") == "gone"     # b, the least recently used, went
    c.put("c", "C2")                                         # a put of a present key refreshes it
    c.put("e", "E")
    assert c.keys() == ["d", "c", "e"] and c.get("c") == "C2"
    for i in range(100):
        c.put(i, i)
        assert len(c) <= 3
    assert c.keys() == [97, 98, 99]
    calls = []
    assert c.get_or_compute("x", lambda: calls.append(1) or "X") == "X"
    assert c.get_or_compute("x", lambda: calls.append(1) or "Y") == "X" and calls == [1]   # computed once
    c.put("none", None)
    assert c.get_or_compute("none", lambda: "computed") is None          # a stored None is a hit
    c.clear()
    assert len(c) == 0 and c.keys() == []
    with pytest.raises(ValueError, match="at least one"):
        LRU(0)


def test_lru_computes_a_key_once_while_threads_ask_for_it():
    """A thread asking for a key another thread is computing waits for its value (the
    pre-sending thread and the mesh prefetch ask for the same meshes); a failed computation
    leaves the key to the next thread."""
    import threading
    import time

    from workbench.dashboard.lru import LRU

    c, calls, got = LRU(4), [], []

    def slow():
        calls.append(1)
        time.sleep(0.2)
        return "V"

    threads = [threading.Thread(target=lambda: got.append(c.get_or_compute("k", slow))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(5)
    assert got == ["V"] * 3 and calls == [1]

    computing = threading.Event()

    def fails():
        computing.set()
        time.sleep(0.1)
        raise RuntimeError("no")

    errors = []
    t = threading.Thread(target=lambda: errors.append(pytest.raises(RuntimeError, c.get_or_compute, "f", fails)))
    t.start()
    assert computing.wait(5)                  # the other thread computes "f" before this one asks
    assert c.get_or_compute("f", lambda: "after") == "after"      # computed by the waiting thread
    t.join(5)
    assert len(errors) == 1


def test_shared_session_caches_are_bounded_lrus(demo_path, tmp_path):
    """Every cache of a shared session is the one LRU helper, bounded; meshes are computed once."""
    import shutil

    from workbench.dashboard.lru import LRU
    from workbench.dashboard.shared import SharedSession

    p = tmp_path / "demo"
    shutil.copytree(demo_path, p)
    sh = SharedSession(p)
    caches = [sh.corrections._undo, sh.hulls._voxels, sh.hulls._meshes, sh.matching._matches, sh.matching._matrices,
              sh.matching._library, sh.matching._judge]
    assert all(isinstance(c, LRU) for c in caches)
    tr = sh.tracks()
    labels = sorted({int(v) for v in tr.label[0] if v >= 0})
    m1 = sh.mesh(0, labels[0])
    assert sh.mesh(0, labels[0]) is m1                       # the cached surface, not a new one
    sh.hulls._meshes.maxsize = 2                             # a small bound: the oldest meshes go
    for t in range(4):
        sh.mesh(t, int(tr.label[t][tr.label[t] >= 0][0]), "detail")
    assert len(sh.hulls._meshes) == 2
    assert sh.mesh(0, labels[0]) is not m1 and np.array_equal(sh.mesh(0, labels[0])[1], m1[1])


# ---------------------------------------------------------------------------------- sessions root


def test_sessions_root_refuses_escapes(tmp_path):
    root = tmp_path / "sessions"
    (root / "a").mkdir(parents=True)
    (root / "a" / "session.json").write_text("{}")
    (root / "nested" / "b").mkdir(parents=True)
    (root / "nested" / "b" / "session.json").write_text("{}")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "session.json").write_text("{}")
    os.symlink(outside, root / "link")
    r = SessionRoot(root)
    assert r.resolve("a") == (root / "a").resolve()
    assert r.resolve("nested/b").name == "b"
    assert r.sessions() == ["a", "nested/b"]
    for bad in ("../outside", "/etc", str(outside), "a/../../outside", "link", "~/x", "", "a\x00"):
        with pytest.raises(Refused):
            r.resolve(bad)
    with pytest.raises(NotASession):
        r.resolve("nested")
    with pytest.raises(Refused):
        r.name_of(outside)
    assert r.name_of(root / "nested" / "b") == "nested/b"


# ---------------------------------------------------------------------------------- a tab's model


class FakeMatches:
    """The interface of workbench.matching.match.Matches, with made-up paths (a walk library)."""

    def __init__(self, tracks, library):
        self.library_params = library.params
        self.methods = ("shape", "action", "action+pose", "action+pose+smooth")
        self.track_ids = np.array([int(tracks.ids[p]) for p in tracks.players()])
        self.n_frames = tracks.n_frames
        self.S = library.n_states
        self._lib = library

    def _path(self, method, tid):
        base = (np.arange(self.n_frames) + 3 * tid) % self._lib.clip_start[1]
        return base if method != "shape" else (base + 1) % self.S

    def state(self, method, tid):
        return self._path(method, tid)

    def frame(self, method, tid):
        return self._lib.state_frame[self._path(method, tid)].astype(float)

    def kld(self, tid):
        rng = np.random.default_rng(tid)
        return rng.random((self.n_frames, self.S)).astype(np.float32)

    def log_emission(self, method, tid):
        return -self.kld(tid) * 5

    def keypose_score(self, tid):
        return np.sin(np.arange(self.n_frames) / 3.0).astype(np.float32)

    def hits(self, tid):
        return [{"frame": 4, "side": "left", "score": 0.9}, {"frame": 11, "side": "right", "score": 0.8}]

    def yaw(self, tid):
        return np.zeros(self.n_frames)

    def observed(self, tid):
        return np.ones(self.n_frames, bool)


@pytest.fixture(scope="module")
def demo_path(tmp_path_factory):
    from workbench.dashboard.demo import make_demo_session

    p = tmp_path_factory.mktemp("dash") / "demo"
    make_demo_session(p, n_frames=20, match=False)
    return p


@pytest.fixture
def model(demo_path, tmp_path, monkeypatch):
    import shutil

    from workbench.dashboard.model import DashboardModel
    from workbench.dashboard.shared import SharedSession
    from workbench.library.build import LibraryParams, build_library

    path = tmp_path / "demo"
    shutil.copytree(demo_path, path)
    sh = SharedSession(path)
    lib = build_library(LibraryParams(clips=("walk",), rate_hz=25.0))
    fake = FakeMatches(sh.tracks(), lib)
    monkeypatch.setattr(sh, "matches_entry", lambda: (("fake", sh.session.version("tracks")), fake, ""))
    started = []
    monkeypatch.setattr(sh.job, "start", lambda ids: started.append(list(ids)))
    m = DashboardModel(sh, author="test")
    m.started = started
    return m


def test_model_selection_methods_and_keys(model):
    m = model
    assert m.selected == m.player_ids[0]
    assert m.methods == ["shape", "action", "action+pose", "action+pose+smooth"] and m.method == "action+pose"
    seen = []
    m.connect("selected", lambda track_id: seen.append(track_id))
    m.select(m.player_ids[1])
    assert seen == [m.player_ids[1]]
    with pytest.raises(KeyError):
        m.select(999)
    assert m.key("ArrowRight") == "step+1" and m.frame == 1
    assert m.key("ArrowLeft") == "step-1" and m.frame == 0
    assert m.key(" ") == "toggle" and m.timeline.playing
    assert m.key("ArrowRight") == "step+1" and not m.timeline.playing      # a step pauses
    assert m.key("q") is None
    m.set_method("shape")
    assert m.method == "shape"
    with pytest.raises(KeyError):
        m.set_method("nope")


def test_camera_view_shows_the_mattes_the_hull_was_carved_from(model):
    """A keyed session's camera view shows the keyed mattes, not the degraded truth beside them."""
    m = model
    s = m.shared.session
    given = np.asarray(s.matte(5, m.camera)) > 127
    keyed = np.zeros(s.mattes.shape, np.uint8)
    keyed[:, :, :8, :8] = 255                       # unlike any real matte
    with s.writer("mattes_keyed", keyed.shape, np.uint8) as w:
        w[:] = keyed
    rec = s.stages.get("reconstruct", {})
    assert m.camera_overlay(5)["matte"].sum() == given.sum()       # carved from `mattes` so far
    s.record_stage("reconstruct", {**rec.get("params", {}), "mattes": "keyed"})
    ov = m.camera_overlay(5)
    assert ov["matte"].sum() == 64 and ov["matte"][:8, :8].all()


def test_camera_overlay_projects_labels_and_proxies(model):
    m = model
    m.timeline.set_frame(5)
    ov = m.camera_overlay()
    W, H = ov["size"]
    assert ov["frame"].shape == (H, W, 3) and ov["matte"].shape == (H, W) and ov["matte"].any()
    assert [lab["id"] for lab in ov["labels"]] == m.track_ids
    sel = [lab for lab in ov["labels"] if lab["selected"]]
    assert len(sel) == 1 and sel[0]["id"] == m.selected
    vis = [lab for lab in ov["labels"] if lab["visible"] and lab["observed"]]
    assert vis
    for lab in vis:                        # the label sits above the player, on the matte's column
        x, y = np.rint(lab["foot"]).astype(int)
        col = ov["matte"][:, max(0, x - 3):x + 4]
        assert col.any()
        assert lab["uv"][1] < lab["foot"][1]
    assert ov["skeletons"], "matched players get a projected proxy"
    sk = ov["skeletons"][0]
    assert sk["uv"].shape[1] == 2 and sk["bones"].shape[1] == 2
    from workbench.dashboard.render import compose_camera_image

    img = compose_camera_image(ov, 300)
    assert img.shape == (round(H * 300 / W), 300, 3)
    seen = []
    m.connect("camera", lambda index: seen.append(index))
    m.set_camera("cam02")                                 # switch camera, by name or index
    assert seen == [2] and m.camera_overlay()["camera"] == "cam02"


def test_scene_pose_and_matching_content(model):
    m = model
    m.timeline.set_frame(3)
    items = m.scene_items()
    tr = m.tracks
    n_comp = len({int(v) for v in tr.label[3] if v >= 0})
    assert len(items["meshes"]) == n_comp
    assert sum(it["selected"] for it in items["meshes"]) <= 1
    assert all(it["points"].shape[1] == 3 and it["faces"].shape[1] == 3 for it in items["meshes"])
    assert len(items["proxies"]) >= 1
    pose = m.pose_items()
    assert pose["track_id"] == m.selected and pose["joints"].shape[1] == 3
    assert pose["label"].startswith("walk")
    psi = m.psi()
    assert psi["kld"].shape == (m.timeline.n_frames, len(psi["state_labels"]))
    assert psi["state_labels"][0] == "walk:0"
    cr = m.emission_crop(half_window=4)
    assert (cr["t0"], cr["t1"]) == (0, 7)
    assert cr["log_e"].shape == (8, cr["s1"] - cr["s0"] + 1)
    for p in cr["paths"].values():
        assert len(p) == 8 and (p >= cr["s0"]).all() and (p <= cr["s1"]).all()
    lib_sides = {s for s, _ in cr["scissors"]}
    assert all(cr["s0"] <= s <= cr["s1"] for s in lib_sides)
    kp = m.keypose()
    assert [h["frame"] for h in kp["hits"]] == [4, 11] and len(kp["lambda"]) == m.timeline.n_frames
    rows = m.track_rows()
    assert [r["id"] for r in rows] == m.track_ids
    assert sum(r["selected"] for r in rows) == 1
    assert rows[0]["matched"].startswith("walk:")


def test_annotate_table_and_next(model):
    m = model
    tid = m.selected
    m.timeline.set_frame(10)
    m.annotate("exact")
    assert m.current_label() == "exact"
    assert m.shared.annotations.get("action+pose", tid, 10) == "exact"
    assert m.key("3") == "mirror" and m.current_label() == "mirror"
    tab = m.table()
    assert tab["action+pose"]["mirror"] == 1 and tab["action+pose"]["n"] == 1
    st = m.annotation_status()
    assert st["done"] == 1 and st["due"] == 2 * len(m.player_ids) and st["is_due"]
    assert m.next_unannotated() == (tid, 0)
    assert m.frame == 0
    m.annotate("miss")
    nxt = m.next_unannotated()
    assert nxt == (m.player_ids[1], 0) and m.selected == m.player_ids[1]
    # another tab sees the labels at its next poll
    from workbench.dashboard.model import DashboardModel

    other = DashboardModel(m.shared, author="other")
    other.shared.annotations.set("action+pose", m.player_ids[1], 0, "near")
    assert "annotations" in m.poll()
    assert m.current_label() == "near"


def test_corrections_saved_at_once_undo_and_rematch_requested(model):
    from workbench.reconstruct.tracks import load_tracks
    from workbench.session import open_session

    m = model
    before = list(m.track_ids)
    a, b = before[0], before[-1]           # the demo's track broken in two: the first and the last
    m.correct("merge", a, b)
    assert b not in m.track_ids and len(m.track_ids) == len(before) - 1
    assert m.started[-1] == [a]                               # only the merged track is re-matched
    on_disk = load_tracks(open_session(m.shared.path))        # saved at once
    assert [int(i) for i in on_disk.ids] == m.track_ids
    assert on_disk.observed[:, on_disk.index(a)].sum() == m.timeline.n_frames
    doc = open_session(m.shared.path).json("tracks")
    assert doc["voxels"]["index"] and doc["corrections"][-1]["kind"] == "merge"
    assert m.can_undo.startswith("merged")
    m.undo()
    assert m.track_ids == before
    assert sorted(m.started[-1]) == sorted([a, b])
    m.timeline.set_frame(12)
    with pytest.raises(ValueError, match="nothing to split"):
        m.correct("split", a)                                 # track a ends at frame 9
    c = before[1]
    m.correct("split", c)                                     # at the current frame
    new = m.track_ids[-1]
    # the pieces that are players by their class are re-matched (a piece shorter than the
    # classifier's minimum lifetime is clutter: it gets no match)
    assert new not in before and m.started[-1] == sorted(i for i in (c, new) if m.kind_of(i) == "player")
    m.correct("swap", a, c, 5)
    assert m.started[-1] == sorted([a, c])
    m.correct("delete", new)
    assert new not in m.track_ids
    with pytest.raises(ValueError):
        m.correct("swap", a, a)
    with pytest.raises(ValueError):
        m.shared.correct("nope", a)
    # undo goes back through every correction, newest first, and the tracks view lists them
    from workbench.dashboard.tracks_view import TracksView

    view = TracksView(m)
    m.refresh()
    h = m.undo_history
    assert len(h) == 3 and h[0].startswith("deleted") and h[1].startswith("swapped") and h[2].startswith("split")
    assert "data-depth='3'" in view.history.object and html_escape(h[1]) in view.history.object
    m.undo()
    assert m.undo_history == h[1:] and "data-depth='2'" in view.history.object
    while m.can_undo:
        m.undo()
    assert m.track_ids == before and m.undo_history == [] and "nothing to undo" in view.history.object
    with pytest.raises(ValueError, match="nothing to undo"):
        m.undo()


def test_dashboard_and_command_line_correct_tracks_alike(model, capsys):
    """One code path: a correction made with `workbench tracks` is the dashboard's to undo,
    and one made in the dashboard is undone by `workbench tracks undo`."""
    from workbench.cli import main
    from workbench.reconstruct.tracks import load_tracks
    from workbench.session import open_session

    m = model
    before = list(m.track_ids)
    a, b = before[0], before[-1]
    assert main(["tracks", str(m.shared.path), "merge", str(a), str(b)]) == 0
    capsys.readouterr()
    m.poll()                                                  # the tab picks up the outside write
    assert b not in m.track_ids and m.can_undo == f"merged track {b} into track {a}"
    m.undo()
    assert m.track_ids == before and m.can_undo is None
    m.correct("delete", a)
    assert main(["tracks", str(m.shared.path), "undo"]) == 0
    assert "undid: deleted track" in capsys.readouterr().out
    m.poll()
    assert m.track_ids == before
    assert [int(i) for i in load_tracks(open_session(m.shared.path)).ids] == before


def test_shared_session_picks_up_outside_writes(model):
    from workbench.session import open_session

    m = model
    rev = m.shared.revision
    other = open_session(m.shared.path)                   # another process, in effect
    other.put_json("judge", {"every": 10, "methods": {"action+pose": [
        {"t": 0, "actor": 0, "track_id": m.player_ids[0], "label": "exact"}]}})
    assert "data" in m.poll() and m.shared.revision > rev
    m.annotate("exact", m.player_ids[0], 0)
    ag = m.agreement()
    assert ag["action+pose"]["n"] == 1 and ag["action+pose"]["agree"] == 1


def test_malformed_session_raises_data_error(tmp_path, demo_path):
    import shutil

    from workbench.dashboard.shared import SharedSession
    from workbench.errors import DataError

    p = tmp_path / "broken"
    shutil.copytree(demo_path, p)
    text = (p / "session.json").read_text()
    (p / "session.json").write_text(text.replace('"n_frames": 20', '"n_frames": "twenty"', 1))
    with pytest.raises(DataError, match="session.json"):
        SharedSession(p)


def test_views_follow_the_model_by_themselves(model):
    """Views built on a model redraw from its events alone: no page calls them. While the
    page plays, the server rewrites no caption or timeline text (each rewrite lays the page
    out again), and does where playback stops. The default 3-D view is over the players and
    leaves cameras out; "fit all" shows every camera's frustum and every track."""
    from workbench.dashboard.annotate_view import AnnotateView
    from workbench.dashboard.timeline_view import TimelineView
    from workbench.dashboard.tracks_view import TracksView
    from workbench.dashboard.view3d import SceneView
    from workbench.dashboard.webgl import frustum_lines, project

    m = model
    timeline, tracks, annotate, scene = TimelineView(m), TracksView(m), AnnotateView(m), SceneView(m)
    m.refresh()                                               # a new page: every view draws itself
    assert 'data-frame="0"' in timeline.info.object
    aspect = scene.size[0] / scene.size[1]
    ends = np.vstack([frustum_lines(m.session.camera(c, 0))[0] for c in range(m.session.n_cameras)])
    inside = lambda v, P: (np.abs(project(v, P, aspect)) <= 1).all(1)       # noqa: E731
    assert not inside(scene.view.view, ends).all()           # the default orbit: cameras outside
    scene.fit.clicks += 1                                    # "fit all"
    centroids = m.tracks.centroid.reshape(-1, 3)
    assert inside(scene.view.view, ends).all() and inside(scene.view.view, centroids[np.isfinite(centroids).all(1)]).all()
    info, cap = timeline.info.object, scene.cap.object
    m.timeline.play()
    m.timeline.step(2)
    assert timeline.info.object == info and scene.cap.object == cap     # playing: left to the page
    m.timeline.pause()
    assert 'data-frame="2"' in timeline.info.object and "paused" in timeline.info.object
    assert 'data-frame="2"' in scene.cap.object
    m.timeline.set_frame(0)
    a, b = m.player_ids[0], m.player_ids[1]
    assert tracks.players.value == a and f"track {a} · frame 0" in annotate.state.object
    m.timeline.step(3)                                        # a frame step ...
    assert 'data-frame="3"' in timeline.info.object and timeline.slider.value == 3
    assert "frame 3" in tracks.table.object and tracks.split.label == "split at frame 3"
    assert 'data-frame="3"' in annotate.state.object
    m.select(b)                                               # ... a new selection ...
    assert tracks.players.value == b and b not in tracks.other.options.values()
    row = [r for r in tracks.table.object.split("<tr ") if f"data-track='{b}'" in r][0]
    assert "font-weight:bold" in row                          # the selected row is bold
    assert f"track {b} · frame 3" in annotate.state.object
    m.annotate("near")                                        # ... a label ...
    assert "data-label='near'" in annotate.state.object
    near = [r for r in annotate.table.object.split("<tr") if "action+pose" in r][0]
    assert "<td>1</td>" in near                               # Table 1 counts it
    m.set_method("shape")                                     # ... a new method
    assert annotate.method.value == "shape" and "matched (shape)" in tracks.table.object
    seen = []
    m.connect("status", lambda text, level: seen.append((text, level)))

    def broken():
        raise RuntimeError("no pixels")

    from workbench.dashboard.events import subscribe

    subscribe(m.timeline, "frame", "broken view", broken, m.status)
    m.timeline.step(1)                                        # a failing view says so, the others go on
    assert seen == [("broken view: RuntimeError: no pixels", "danger")]
    assert 'data-frame="4"' in timeline.info.object and "frame 4" in tracks.table.object


# ---------------------------------------------------------------------------------- the server


def test_loopback_detection():
    from workbench.dashboard.server import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.1.2.3")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4") and not is_loopback("example.org")


def test_serve_refuses_a_session_outside_its_root(tmp_path, demo_path):
    from workbench.cli import main

    (tmp_path / "root").mkdir()
    assert main(["serve", str(demo_path), "--root", str(tmp_path / "root")]) == 2


def test_serve_on_a_public_address_asks_for_a_login(demo_path, tmp_path):
    """Off loopback: the dashboard is behind a login; the right user and password get in, a
    wrong password or user name does not, and the 4th failure from one address is refused."""
    import http.cookiejar
    import subprocess
    import sys
    import time
    import urllib.error
    import urllib.parse
    import urllib.request

    from workbench.dashboard.browser import free_port

    port = free_port()
    pw = "s3cret-horse"
    pw_file = tmp_path / "pw.txt"
    pw_file.write_text(pw + "\n")
    p = subprocess.Popen([sys.executable, "-m", "workbench.cli", "serve", str(demo_path), "--port", str(port),
                          "--address", "0.0.0.0", "--password-file", str(pw_file), "--user", "coach", "--login-attempts", "3"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        first = p.stdout.readline() + p.stdout.readline() + p.stdout.readline()
        assert "WARNING: serving plain HTTP" in first            # no --ssl-certfile: said loudly
        assert "login required" in first and pw not in first
        t0 = time.time()
        while True:
            try:
                r = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5)
                break
            except Exception:
                assert time.time() - t0 < 60, "server did not start"
                time.sleep(0.3)
        assert "/login" in r.geturl()                       # the dashboard itself is not served
        body = r.read().decode()
        assert "password" in body.lower() and "wb-dashboard" not in body

        class NoRedirect(urllib.request.HTTPRedirectHandler):
            def redirect_request(self, *a, **k):
                return None

        def login(user, password):
            jar = http.cookiejar.CookieJar()
            opener = urllib.request.build_opener(NoRedirect, urllib.request.HTTPCookieProcessor(jar))
            data = urllib.parse.urlencode({"username": user, "password": password}).encode()
            try:
                resp = opener.open(f"http://127.0.0.1:{port}/login", data=data, timeout=10)
                return resp.status, resp.headers.get("Location", ""), {c.name for c in jar}
            except urllib.error.HTTPError as e:
                return e.code, e.headers.get("Location", ""), {c.name for c in jar}

        status, where, cookies = login("coach", pw)
        assert status == 302 and "error" not in where and "user" in cookies          # in
        for user, guess in (("coach", "wrong-password"), ("someone", pw), ("coach", pw + "x")):
            status, where, cookies = login(user, guess)
            assert status == 302 and "error=" in where and "user" not in cookies     # not in
        status, _, cookies = login("coach", pw)            # the 4th try after 3 failures: refused
        assert status == 429 and "user" not in cookies
    finally:
        p.terminate()
        p.wait(10)


def test_serve_refuses_a_password_argument_and_bad_certificates(demo_path, tmp_path, capsys):
    from workbench.cli import main

    assert main(["serve", str(demo_path), "--address", "0.0.0.0", "--password", "s3cret-horse"]) == 2
    assert "ps" in capsys.readouterr().err
    (tmp_path / "cert.pem").write_text("not a certificate")
    (tmp_path / "key.pem").write_text("not a key")
    assert main(["serve", str(demo_path), "--address", "0.0.0.0", "--ssl-certfile", str(tmp_path / "cert.pem"),
                 "--ssl-keyfile", str(tmp_path / "key.pem")]) == 2
    assert "cert.pem" in capsys.readouterr().err
    assert main(["serve", str(demo_path), "--ssl-certfile", str(tmp_path / "cert.pem")]) == 2
    assert "--ssl-keyfile" in capsys.readouterr().err


# ---------------------------------------------------------------------------------- the 3-D views


def test_3d_views_change_with_the_frame(model):
    """Two frames give different 3-D content: the still render (the screenshot taken after a
    render) and the WebGL actors; a non-player track is dimmed, unpickable, without a proxy."""
    import base64

    from workbench.dashboard.render import render_overview, render_pose
    from workbench.dashboard.view3d import DIM, pose_actors, scene_actors
    from workbench.dashboard.webgl import bone_prisms

    m = model
    a, b = m.scene_items(2), m.scene_items(9)
    ia, ib = render_overview(a, (160, 120)), render_overview(b, (160, 120))
    assert ia.shape == (120, 160, 3) and np.abs(ia.astype(int) - ib).sum() > 1000
    # this process has rendered: a child forked from it must not (the demo's GIF child, forked
    # after this test had rendered here unmarked, hung in VTK's first Render() in session 17)
    from workbench.render.offscreen import gl_used

    assert gl_used()
    assert not np.array_equal(render_pose(m.pose_items(t=2), (160, 120)), render_pose(m.pose_items(t=9), (160, 120)))
    xa, xb = scene_actors(a), scene_actors(b)
    assert set(xa) == {f"hull:{x['id']}" for x in a["meshes"]} | {f"proxy:{x['id']}" for x in a["proxies"]}
    hull = next(iter(k for k in xa if k.startswith("hull:")))
    assert xa[hull]["pos"] != xb[hull]["pos"]                  # the same actor, new vertices
    # uint16 steps over the points' box (half the bytes of float32), decoded as the browser does
    q = np.asarray(xa[hull]["q"])
    P = q[:3] + q[3:] * np.frombuffer(base64.b64decode(xa[hull]["pos"]), np.uint16).reshape(-1, 3)
    src = next(x for x in a["meshes"] if f"hull:{x['id']}" == hull)
    assert np.abs(P - src["points"]).max() <= 0.5 * q[3:].max() + 1e-6 and q[3:].max() < 1e-3
    idx = np.frombuffer(base64.b64decode(xa[hull]["idx"]), np.uint16 if xa[hull]["i16"] else np.uint32)
    assert np.array_equal(idx.reshape(-1, 3), src["faces"]) and xa[hull]["n"] == src["faces"].size
    tid = a["proxies"][0]["id"]
    dimmed = scene_actors(a, kinds={tid: "clutter"})
    assert f"proxy:{tid}" not in dimmed
    if f"hull:{tid}" in dimmed:
        assert dimmed[f"hull:{tid}"]["opacity"] == DIM and dimmed[f"hull:{tid}"]["pick"] == -1
    names = m.shared.poses(m.matches.library_params).skeleton.names
    pa = pose_actors(m.pose_items(t=2), names)
    assert {"pose:left", "pose:right", "hull", "ground"} <= set(pa)
    pts, faces = bone_prisms(np.array([[0.0, 0, 0], [0, 0, 1]]), np.array([[1, 0]]), 0.1)
    assert pts.shape == (8, 3) and faces.shape == (12, 3) and np.allclose(np.abs(pts[:, :2]).max(), 0.1)


def test_a_clutter_track_gets_no_proxy_and_is_dimmed(model):
    """The analyst classes a player as clutter (saved, undoable): it gets no proxy in the
    camera view or the 3-D view, its hull is dimmed and not pickable, its label grey, Table 1
    leaves it out; undo gives it back."""
    from workbench.dashboard.tracks_view import TracksView
    from workbench.dashboard.view3d import DIM, scene_actors

    m = model
    view = TracksView(m)
    m.refresh()
    t = 3
    tr = m.tracks
    tid = next(int(tr.ids[p]) for p in range(tr.n_tracks) if tr.label[t, p] >= 0 and int(tr.ids[p]) in m.player_ids)
    m.select(tid)
    m.timeline.set_frame(t)
    m.annotate("exact")
    assert m.kind_of(tid) == "player" and tid in {x["id"] for x in m.scene_items(t)["proxies"]}
    assert m.table()[m.method]["n"] == 1
    view.klass.value = "clutter"                              # the override control
    assert m.kind_of(tid) == "clutter" and m.class_of(tid).override == "clutter"
    assert tid not in m.player_ids and m.table()[m.method]["n"] == 0
    items = m.scene_items(t)
    assert tid not in {x["id"] for x in items["proxies"]} and items["proxies"]
    ov = m.camera_overlay(t)
    assert tid not in {x["id"] for x in ov["skeletons"]}
    assert not next(x for x in ov["labels"] if x["id"] == tid)["player"]
    kinds = {i: m.kind_of(i) for i in m.track_ids}
    actors = scene_actors(items, kinds)
    assert actors[f"hull:{tid}"]["opacity"] == DIM and actors[f"hull:{tid}"]["pick"] == -1
    row = [r for r in view.table.object.split("<tr ") if f"data-track='{tid}'" in r][0]
    assert "clutter*" in row                                  # * : the analyst's class
    m.undo()
    assert m.kind_of(tid) == "player" and tid in {x["id"] for x in m.scene_items(t)["proxies"]}


def test_matrices_stay_on_screen_marked_pending_during_a_rematch(model, monkeypatch):
    """Mid re-match, a track whose stored matrices cannot be read (rewritten under us) or
    that waits for its re-match shows its last matrices, marked pending: no error."""
    m = model
    tid = m.player_ids[0]
    first = m.shared.track_matrices(tid)
    assert first is not None and not first["pending"]
    job = {"state": "running", "pending": [tid], "current": None, "done": 0, "total": 1, "message": "",
           "elapsed_s": 0.0, "counter": 1}
    monkeypatch.setattr(m.shared.job, "snapshot", lambda: dict(job))
    assert m.shared.track_matrices(tid)["pending"]
    fake = m.matches

    def gone(track_id):
        raise KeyError(str(track_id))

    m.shared.matching._matrices.clear()
    monkeypatch.setattr(fake, "kld", gone)              # what a half-written product gives
    got = m.shared.track_matrices(tid)
    assert got["pending"] and np.array_equal(got["kld"], first["kld"])
    rows = {r["id"]: r for r in m.track_rows()}
    assert rows[tid]["pending"] and "re-match pending" in rows[tid]["matched"]
    job["state"] = "done"                               # a real failure outside a re-match is not hidden
    m.shared.matching._matrices.clear()
    m.shared.matching._last.clear()
    with pytest.raises(KeyError):
        m.shared.track_matrices(tid)


def test_timeline_lanes_show_tracks_hits_labels_and_seek(model):
    from workbench.dashboard.timeline_lanes import LABEL_COLOURS, TimelineLanes, lane_data

    m = model
    tr = m.tracks
    d = lane_data(m)
    assert d["ids"] == m.track_ids
    top = len(d["ids"]) - 1                                   # the first track's lane is on top
    p0 = 0
    obs = int((tr.label[:, p0] >= 0).sum())
    sp = [(a, b) for a, b, lane, w in zip(d["spans"]["left"], d["spans"]["right"], d["spans"]["lane"],
                                          d["spans"]["what"]) if lane == top and "observed" in w]
    assert sum(b - a for a, b in sp) == obs
    assert sorted(d["hits"]["x"])[:2] == [4.5, 4.5]           # FakeMatches: hits at frames 4 and 11 of every player
    m.timeline.set_frame(10)
    m.annotate("near")
    d = lane_data(m)
    k = d["ids"].index(m.selected)
    assert list(zip(d["labels"]["x"], d["labels"]["colour"])) == [(10.5, LABEL_COLOURS["near"])]
    assert d["labels"]["lane"] == [len(d["ids"]) - 1 - k - 0.2]
    lanes = TimelineLanes(m)
    m.refresh()
    assert lanes.cursor.location == 10.5
    other = [i for i in m.player_ids if i != m.selected][0]

    class Tap:                                                # a click on another lane, frame 5
        x, y = 5.7, float(len(d["ids"]) - 1 - d["ids"].index(other))

    lanes._tap(Tap)
    assert m.selected == other and m.frame == 5 and lanes.cursor.location == 5.5


def test_review_grid_filters_crops_poses_and_opens(model, monkeypatch):
    """The review grid: one cell per (player, due frame), filtered by label, judge, disagreement
    and miss; a crop of the footage by the track's projected box and the matched pose; a
    click opens that player-frame; hidden, it draws nothing."""
    from workbench.dashboard.review import ReviewView, filter_rows, player_box, review_rows

    m = model
    a, b = m.player_ids[0], m.player_ids[1]
    judge = {"every": 10, "methods": {m.method: [{"track_id": a, "t": 0, "label": "near"},
                                                  {"track_id": b, "t": 10, "label": "miss"}]}}
    monkeypatch.setattr(m.shared, "judge", lambda: judge)
    m.annotate("exact", a, 0)
    m.annotate("exact", b, 10)
    rows = review_rows(m)
    assert len(rows) == 2 * len(m.player_ids)                 # 20 frames, every 10th: frames 0 and 10
    assert {(r["track_id"], r["t"]) for r in filter_rows(rows, label="exact")} == {(a, 0), (b, 10)}
    assert {(r["track_id"], r["t"]) for r in filter_rows(rows, show="disagreement")} == {(a, 0), (b, 10)}
    assert [(r["track_id"], r["t"]) for r in filter_rows(rows, show="miss")] == [(b, 10)]
    assert [(r["track_id"], r["t"]) for r in filter_rows(rows, judge="near")] == [(a, 0)]
    assert len(filter_rows(rows, label="unlabelled")) == len(rows) - 2
    with pytest.raises(ValueError, match="review filter label='hit'"):
        filter_rows(rows, label="hit")
    # the projected box holds the track's label point (above the head) and its feet
    s, tr = m.session, m.tracks
    cam = s.camera(m.camera, 0)
    box, vis = player_box(cam, tr.centroid[0, tr.index(a)])
    assert vis and box[2] > box[0] and box[3] > box[1]
    ov = m.camera_overlay(0)
    lab = [d for d in ov["labels"] if d["id"] == a][0]
    for u, v in (lab["uv"], lab["foot"]):
        assert box[0] <= u <= box[2] and box[1] <= v <= box[3]
    rv = ReviewView(m)
    rv.update()                                               # hidden: nothing drawn
    assert rv.grid.cells == []
    rv.set_active(True)
    assert len(rv.grid.cells) == len(rows) and len({c["crop"] for c in rv.grid.cells}) == len(rows)
    assert all(c["crop"].startswith("data:image/jpeg") and c["pose"].startswith("data:image/png")
               for c in rv.grid.cells)
    rv.show.value = "miss"                                    # a filter changes what the grid shows
    assert [(c["track_id"], c["t"]) for c in rv.grid.cells] == [(b, 10)]
    rv.grid._handle_msg({"track_id": b, "t": 10})             # a click opens that player-frame
    assert m.selected == b and m.frame == 10


def test_pre_sending_stops_quietly_when_the_tab_is_gone():
    """A tab closed while frames are being made ahead: Bokeh destroys its document's callback
    manager, and the pre-sending thread's next post must say so (False) instead of raising
    into the server's log (seen as an AttributeError traceback in the clean-clone suite)."""
    from bokeh.document import Document

    from workbench.dashboard.app import _post

    doc = Document()
    ran = []
    assert _post(doc, lambda: ran.append(1))
    doc.callbacks.destroy()                    # what Document.destroy does when the session ends
    assert not _post(doc, lambda: ran.append(2))


def test_footage_frames_read_in_any_order_as_the_video_reader_reads_them(tmp_path):
    """The dashboard's reader of Motion-JPEG footage gives the frames the session's reader
    gives, in any order (no seek), at a half size when asked, and says what is wrong with a
    file it cannot index."""
    from workbench.errors import DataError
    from workbench.session.mjpeg import JpegFrames, reduction
    from workbench.session.video import VideoFrames, VideoWriters

    W, H, T = 160, 96, 6
    yy, xx = np.mgrid[0:H, 0:W]
    frames = np.stack([np.stack([(xx * 255 // W + 30 * t) % 256, yy * 255 // H, np.full_like(xx, 40 * t)], -1)
                       for t in range(T)]).astype(np.uint8)
    out = VideoWriters(tmp_path / "v", ["cam"], (W, H), 25.0)
    for t in range(T):
        out.write(frames[t][None])
    out.close()
    path = out.paths[0]
    jf, ref = JpegFrames(path, T), VideoFrames(path, T, (W, H))
    for t in (4, 0, 5, 2):                                           # out of order
        a, b = jf.read(t).astype(int), ref.read(t).astype(int)
        assert a.shape == (H, W, 3) and np.abs(a - b).mean() < 2.0
        assert np.abs(a - frames[t]).mean() < 6.0                    # and it is frame t
    assert jf.read(3, reduction((W, H), 80)).shape == (H // 2, W // 2, 3)
    with pytest.raises(DataError, match="holds 6 video frames, the session has 7"):
        JpegFrames(path, 7)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video")
    with pytest.raises(DataError, match="not a RIFF AVI"):
        JpegFrames(bad, 1)


def test_frusta_reach_the_pitch_the_cameras_look_at(model):
    """Each camera's frustum goes from the camera to where its optical axis meets the pitch,
    so it shows from afar where the camera stands and where it points; every camera is one
    line actor and one mesh actor."""
    from workbench.dashboard.view3d import SceneView
    from workbench.dashboard.webgl import frustum_lines

    m = model
    s = m.session
    for c in range(s.n_cameras):
        cam = s.camera(c, 0)
        P, S = frustum_lines(cam)
        C = -np.asarray(cam.R).T @ np.asarray(cam.t).reshape(3)
        assert np.allclose(P[0], C) and abs(P[5][2]) < 1e-6          # the axis ends on the pitch
        assert np.linalg.norm(P[5] - C) > 5.0 and len(S) == 9
    actors, _ = SceneView(m).make(0)
    assert {"frusta", "cameras"} <= set(actors) and not any(k.startswith("frustum:") for k in actors)
    assert actors["frusta"]["n"] == 2 * 9 * s.n_cameras and actors["cameras"]["n"] == 3 * 6 * s.n_cameras
