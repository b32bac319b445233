"""The main job end to end on a tiny scene: `workbench demo OUT --json`."""

import json
import re
from pathlib import Path

import pytest

from workbench.cli import main


@pytest.mark.slow
def test_demo_end_to_end_then_resumes(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", str(out), "--players", "3", "--frames", "24", "--cameras", "8", "--size", "640x360", "--json"]
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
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

    rep = run_demo(out, demo_synth_params(players=3, frames=24, cameras=8, size=(640, 360)), progress=False, log=None)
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
