"""The analyst's label store (SQLite, WAL): writes, summaries, concurrency, crash safety."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from workbench.session.annotations import (
    HIT_LABELS,
    KEYS,
    LABELS,
    AnnotationStore,
    agreement,
    due_frames,
    next_unannotated,
    table_one,
)


@pytest.fixture
def store(tmp_path):
    return AnnotationStore(tmp_path / "annotations.sqlite")


def test_set_get_overwrite_clear(store):
    store.set("action+pose", 3, 20, "exact", author="a")
    store.set("action+pose", 3, 30, "near")
    store.set("shape", 3, 20, "miss")
    assert store.get("action+pose", 3, 20) == "exact"
    assert store.get("shape", 3, 20) == "miss"
    assert store.get("action", 3, 20) is None
    store.set("action+pose", 3, 20, "mirror", author="b")       # a later label of the same key wins
    assert store.get("action+pose", 3, 20) == "mirror"
    assert [r["label"] for r in store.rows("action+pose")] == ["mirror", "near"]
    store.clear("action+pose", 3, 30)
    assert store.get("action+pose", 3, 30) is None
    log = store.log()
    assert [e["label"] for e in log] == ["exact", "near", "miss", "mirror", None]   # nothing is forgotten
    assert store.revision() == log[-1]["id"]
    assert store.labelled("action+pose") == {(3, 20)}


def test_rejects_unknown_label(store):
    with pytest.raises(ValueError, match="not one of"):
        store.set("action", 1, 0, "hit")
    assert store.rows() == []


def test_wal_and_file_beside_session(tmp_path):
    from workbench.session.annotations import annotations_path

    class S:
        path = tmp_path
    st = AnnotationStore.for_session(S())
    st.set("action", 0, 0, "exact")
    assert annotations_path(S()) == tmp_path / "annotations.sqlite"
    mode = sqlite3.connect(tmp_path / "annotations.sqlite").execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_keys_and_labels():
    assert [KEYS[k] for k in "1230"] == list(LABELS)
    assert HIT_LABELS == ("exact", "near", "mirror")


def test_table_one_counts_hits_and_filters_tracks():
    rows = [{"method": "action+pose", "track_id": 1, "t": 0, "label": "exact"},
            {"method": "action+pose", "track_id": 1, "t": 10, "label": "mirror"},
            {"method": "action+pose", "track_id": 2, "t": 0, "label": "miss"},
            {"method": "action+pose", "track_id": 9, "t": 0, "label": "near"},
            {"method": "shape", "track_id": 1, "t": 0, "label": "miss"}]
    tab = table_one(rows, methods=("shape", "action", "action+pose"))
    assert list(tab) == ["shape", "action", "action+pose"]
    ap = tab["action+pose"]
    assert (ap["exact"], ap["near"], ap["mirror"], ap["hit"], ap["miss"], ap["n"]) == (1, 1, 1, 3, 1, 4)
    assert ap["hit_rate"] == 0.75
    assert tab["action"]["n"] == 0 and math.isnan(tab["action"]["hit_rate"])
    only = table_one(rows, track_ids=[1, 2])["action+pose"]          # track 9 was deleted
    assert only["n"] == 3 and only["near"] == 0


def test_agreement_with_judge():
    judge = {"every": 10, "methods": {"action+pose": [
        {"t": 0, "actor": 0, "track_id": 1, "label": "exact"},
        {"t": 10, "actor": 0, "track_id": 1, "label": "near"},
        {"t": 0, "actor": 1, "track_id": 2, "label": "miss"},
        {"t": 0, "actor": 2, "track_id": None, "label": "miss"}]}}
    rows = [{"method": "action+pose", "track_id": 1, "t": 0, "label": "exact"},
            {"method": "action+pose", "track_id": 1, "t": 10, "label": "mirror"},   # both hits, not the same
            {"method": "action+pose", "track_id": 2, "t": 0, "label": "miss"},
            {"method": "action+pose", "track_id": 2, "t": 20, "label": "miss"},     # not judged
            {"method": "shape", "track_id": 1, "t": 0, "label": "exact"}]           # no judge for shape
    ag = agreement(rows, judge)
    assert set(ag) == {"action+pose"}
    a = ag["action+pose"]
    assert (a["n"], a["agree"], a["hit_agree"]) == (3, 2, 3)
    assert a["rate"] == pytest.approx(2 / 3)
    assert a["confusion"][2][1] == 1                  # manual mirror, judge near
    # Cohen's kappa by hand: p_o = 2/3; manual exact/mirror/miss and judge exact/near/miss a third
    # each, so p_e = 1/9 + 1/9 = 2/9 and kappa = (2/3 - 2/9) / (1 - 2/9) = 4/7
    assert a["kappa"] == pytest.approx(4 / 7)
    assert agreement(rows, None) == {}


def test_next_unannotated_pass_order():
    assert due_frames(35, 10) == [0, 10, 20, 30]
    ids = [4, 7]
    done = {(4, 0), (4, 10)}
    assert next_unannotated(done, ids, 35, track_id=4, t=0) == (4, 20)
    assert next_unannotated(done, ids, 35, track_id=4, t=25) == (4, 30)
    assert next_unannotated(done, ids, 35, track_id=4, t=30) == (4, 20)      # the player's earlier frames first
    done4 = done | {(4, 20), (4, 30)}
    assert next_unannotated(done4, ids, 35, track_id=4, t=30) == (7, 0)      # then the next player
    assert next_unannotated(done4 | {(7, f) for f in (0, 10, 20, 30)}, ids + [9], 35, track_id=9, t=0) == (9, 10)
    assert next_unannotated(done, ids, 35, track_id=7, t=30) == (7, 0)      # wraps within the player
    assert next_unannotated(done, ids, 35) == (4, 20)
    full = {(i, f) for i in ids for f in due_frames(35)}
    assert next_unannotated(full, ids, 35, 4, 0) is None
    assert next_unannotated(set(), [], 35) is None


def test_threads_share_one_store(store):
    def work(k):
        for t in range(50):
            store.set("action", k, t, LABELS[(k + t) % 4])

    ths = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for th in ths:
        th.start()
    for th in ths:
        th.join()
    assert len(store.rows()) == 200


_WRITER = textwrap.dedent("""
    import sys, time
    from workbench.session.annotations import AnnotationStore, LABELS
    path, who, n, tag = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    st = AnnotationStore(path, timeout=30)
    for i in range(n):
        # distinct keys per writer, and one key both writers label
        st.set("action+pose", who, i, LABELS[i % 4], author=tag)
        st.set("shared", 0, i, LABELS[who % 4], author=tag)
        print(i, flush=True)
""")


def test_two_processes_lose_nothing(tmp_path):
    path = tmp_path / "annotations.sqlite"
    AnnotationStore(path)
    n = 150
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(path), str(w), str(n), f"p{w}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for w in (1, 2)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
    st = AnnotationStore(path)
    assert st.labelled("action+pose") == {(w, i) for w in (1, 2) for i in range(n)}
    assert len(st.rows("shared")) == n                    # one label per key, the later one
    assert len(st.log()) == 4 * n                         # and every write is in the log


def test_killed_writer_loses_no_committed_label(tmp_path):
    path = tmp_path / "annotations.sqlite"
    AnnotationStore(path)
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(path), "1", "100000", "k"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    committed = []
    t0 = time.time()
    while len(committed) < 40 and time.time() - t0 < 60:
        line = p.stdout.readline()
        if not line:
            break
        committed.append(int(line))
    os.kill(p.pid, signal.SIGKILL)                        # mid-write, no clean-up
    p.wait()
    assert len(committed) >= 40, p.stderr.read()
    st = AnnotationStore(path)                            # reopening recovers the WAL
    assert st._conn().execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    have = st.labelled("action+pose")
    assert {(1, i) for i in committed} <= have            # every label printed as saved is there
    st.set("action+pose", 2, 0, "exact")                  # and the store takes writes again
    assert st.get("action+pose", 2, 0) == "exact"
