"""The main job end to end on a small scene: `workbench demo OUT --json`."""

import json
import os
import re
from pathlib import Path

import pytest

from workbench.cli import main

# The test's demo scene: a keyed scene on which matching works (2 players, 12
# cameras at 960 x 540, 40 frames, seed 0, judged every 2nd frame: 40 player-frames). The
# scene it replaced (3 players, 8 cameras at 640 x 360, 24 frames, every 10th frame: 9
# player-frames) had 0 hits for every method (2 of its 8 cameras wrongly framed throughout).
SCENE = {"players": 2, "frames": 40, "cameras": 12, "size": (960, 540), "seed": 0}
JUDGE_EVERY = 2


@pytest.mark.slow
def test_demo_end_to_end_then_resumes(tmp_path, capsys):
    """The demo end to end on keyed footage: its figures, Table 1 with floors, then a rerun
    that skips every stage.

    Table 1's floors, measured at 3aa9347 (``workbench demo OUT --players 2 --frames 40
    --cameras 12 --size 960x540 --judge-every 2 --json``, shared box at load 9-10: 118 s of
    CPU): all 40 judged player-frames in the library; shape 16, action 20, action+pose 20
    hits (0.40, 0.50, 0.50), action+pose sync error median 1.5 frames. The floors: action+pose
    in-library >= 0.35 (14 of 40, six hits of slack: consecutive frames of 2 players are not
    independent, one player's path going wrong for 6 judged frames is within it),
    action+pose >= action >= shape in library (the paper's ordering, which holds here with
    a tie), and the sync error <= 3 frames. A change that breaks keying, the hull, the tracks
    or the matching of this scene takes action+pose to 0-2 hits, as on the old scene.
    """
    out = tmp_path / "demo"
    w, h = SCENE["size"]
    args = ["demo", str(out), "--players", str(SCENE["players"]), "--frames", str(SCENE["frames"]),
            "--cameras", str(SCENE["cameras"]), "--size", f"{w}x{h}", "--seed", str(SCENE["seed"]),
            "--judge-every", str(JUDGE_EVERY), "--json"]
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # Table 1's floors (docstring), on the in-library frames where the ordering claim is read
    t = d["methods"]
    rates = {m: t[m]["in_library_hit_rate"] for m in ("shape", "action", "action+pose")}
    assert {m: t[m]["judged_in_library"] for m in rates} == {m: 40 for m in rates}, t
    assert rates["action+pose"] >= 0.35, rates
    assert rates["action+pose"] >= rates["action"] >= rates["shape"], rates
    assert t["action+pose"]["sync_error_frames_median"] <= 3, t["action+pose"]
    # footage for every camera, keyed: Table 1 is on keyed mattes, and the time of each stage is said
    assert d["mattes"] == "keyed"
    assert {"synth", "keying", "reconstruct", "match", "evaluate", "render", "total"} <= set(d["timings_s"])
    assert d["timings_s"]["total"] >= max(v for k, v in d["timings_s"].items() if k != "total") > 0
    from workbench.session import open_session

    s = open_session(out / "session")
    assert s.has_video() and s.stages["reconstruct"]["params"]["mattes"] == "keyed"
    assert s.stages["reconstruct"]["inputs"] == {"mattes_keyed": s.version("mattes_keyed")}
    for m in ("shape", "action", "action+pose"):
        r = d["methods"][m]
        assert {"exact", "near", "mirror", "hits", "misses", "hit_rate", "in_library_hit_rate"} <= set(r)
        # Table 1's out-of-library columns: the judged frames split in two, their hits add up
        assert r["judged_in_library"] + r["judged_out_of_library"] == r["judged"] > 0, r
        assert r["in_library"]["hits"] + r["out_of_library"]["hits"] == r["hits"], r
    index = (out / "index.md").read_text()
    named = re.findall(r"^- `([^`]+)`", index, flags=re.M)
    for name in ("figure2_cvh.png", "figure3_psi.png", "figure4_roc.png", "split.png", "overlay.png", "proxies.gif",
                 "proxies.glb"):
        assert name in named, name
    assert any(n.startswith("emission_") for n in named) and any(n.startswith("lambda_") for n in named)
    for name in named:
        assert (out / name).stat().st_size > 0, name
    assert "Table 1" in index and "out-lib near" in index and "on in-library frames" in index
    # a second run reuses the session and skips every current stage
    from workbench.demo import demo_synth_params, run_demo

    rep = run_demo(out, demo_synth_params(**SCENE), progress=False, log=None, judge_every=JUDGE_EVERY)
    assert all(v.startswith("skipped") or v == "not applicable" for v in rep["stages"].values()), rep["stages"]
    assert rep["stages"]["keying"] == "skipped (current)" and rep["mattes"] == "keyed"
    assert "synth" not in rep["seconds"]
    assert rep["table"]["methods"]["action+pose"] == d["methods"]["action+pose"]
    assert Path(out / "session" / "session.json").exists()


def test_measures_cache_key_is_the_same_in_every_process():
    """The section 4.3 cache key is a sha256 of the parameters' JSON: two processes with
    different hash seeds agree (hash() of a str did not), so a rerun finds the cache."""
    import os
    import subprocess
    import sys

    code = "from workbench.report import measures_key; print(measures_key())"
    keys = set()
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        keys.add(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                check=True).stdout.strip())
    assert len(keys) == 1 and re.fullmatch(r"[0-9a-f]{16}-[0-9a-f]{10}", keys.pop())


def test_measures_cache_survives_two_writers(tmp_path, monkeypatch):
    """Two writers filling the section 4.3 cache at once both get the whole report, and the
    cache is left complete (no temporary folder behind). Before, both wrote into one
    ``<key>.tmp`` folder that each deleted on start, so the first writer lost its files
    (FileNotFoundError writing ``measures.json``)."""
    import threading
    import time

    import workbench.shape.measures as sm
    from workbench import report

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))
    started = threading.Barrier(2)

    def fake_run_measures(out_dir, executor=None):
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)      # as run_measures does (write_figure3)
        started.wait(timeout=30)            # both writers are inside at once
        (out_dir / "figure3_psi.png").write_bytes(b"psi")
        time.sleep(0.2)
        (out_dir / "figure4_roc.png").write_bytes(b"roc")
        return {"auc": {"L2": 0.9}, "figure3": str(out_dir / "figure3_psi.png"),
                "figure4": str(out_dir / "figure4_roc.png")}

    monkeypatch.setattr(sm, "run_measures", fake_run_measures)
    results, errors = {}, []

    def writer(i):
        out = tmp_path / f"out{i}"
        out.mkdir()
        try:
            results[i] = report.measures(out)
        except Exception as e:  # noqa: BLE001 - the test reports it
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    assert not errors, errors
    for i in range(2):
        assert results[i]["auc"] == {"L2": 0.9}
        assert Path(results[i]["figure3"]).read_bytes() == b"psi"
        assert Path(results[i]["figure4"]).read_bytes() == b"roc"
    cdir = tmp_path / "cache" / "measures" / report.measures_key()
    assert json.loads((cdir / "measures.json").read_text())["figure4"] == "figure4_roc.png"
    assert sorted(p.name for p in cdir.parent.iterdir()) == [cdir.name]
    umask = os.umask(0)
    os.umask(umask)
    assert cdir.stat().st_mode & 0o777 == 0o777 & ~umask      # not mkdtemp's 0700: a shared cache
