"""Benchmark of the dashboard: the time from a frame step to every panel showing the new frame.

    python bench/dashboard.py [SESSION] [--steps 10] [--start 0] [--warm 0] [--log FILE] [--json]

Serves ``SESSION`` (default: the dashboard's demo session, :func:`make_demo_session` with 30
frames and the real matching, made in a temporary folder) with ``workbench serve`` on a
free loopback port, opens it in Debian's Chromium (Playwright, ``/usr/bin/chromium``),
and steps it forward with the right-arrow key: ``--start`` steps first (not measured),
one warm-up step (first render of a panel, mesh caches), then ``--steps`` timed steps at
an analyst's pace (0.25 s apart, which leaves the mesh prefetch time to work). Each step
is timed in the page (:func:`workbench.dashboard.browser.step_latency_ms`): from the key
event to the moment every panel caption and every image carries the new frame number,
plus two animation frames for the paint. ``--warm``: seconds to wait after the page has
loaded, before stepping (the mesh cache fills in the background meanwhile, as it does
while an analyst looks at the first frame).

Prints the page load time and the median, min and max step latency (ms) over the steps;
``--json`` prints exactly one JSON object as the last line of stdout, with every sample.
There is no peer to compare against (no ``speedup_vs``). The box is shared: compare
figures within one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.dashboard.browser import launch_args, server, step_latency_ms, wait_frame  # noqa: E402


def measure(session: str | Path, steps: int = 10, start: int = 0, viewport=(1700, 1150), log=None,
            warm_s: float = 0.0) -> dict:
    """Serve ``session`` and time ``steps`` frame steps in Chromium.

    Returns
    -------
    dict
        ``session``, ``steps``, ``load_s`` (page load to frame 0 shown, s), ``warm_s``,
        ``median_ms``, ``min_ms``, ``max_ms`` and ``samples_ms`` (ms per step).
    """
    from playwright.sync_api import sync_playwright

    samples = []
    with server(session, log=log, timeout=300) as (url, _), sync_playwright() as pw:
        browser = pw.chromium.launch(**launch_args())
        page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
        t0 = time.time()
        page.goto(url)
        wait_frame(page, 0, timeout_ms=300000)
        load_s = time.time() - t0
        time.sleep(warm_s)
        for _ in range(start):
            step_latency_ms(page)
        step_latency_ms(page)            # warm-up (first render of a panel, mesh caches)
        for _ in range(steps):
            samples.append(step_latency_ms(page))
            time.sleep(0.25)             # an analyst's pace: leaves the prefetch time to work
        browser.close()
    return {"session": str(session), "steps": steps, "load_s": round(load_s, 2), "warm_s": warm_s,
            "median_ms": round(statistics.median(samples), 1), "min_ms": round(min(samples), 1),
            "max_ms": round(max(samples), 1), "samples_ms": [round(s, 1) for s in samples]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench/dashboard.py", description=__doc__.split("\n\n")[0])
    p.add_argument("session", nargs="?", default=None,
                   help="session folder (default: the demo session, made in a temporary folder)")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--start", type=int, default=0, help="frames to step before measuring")
    p.add_argument("--log", default=None, help="server log file")
    p.add_argument("--warm", type=float, default=0.0, help="seconds to wait after loading before stepping")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    a = p.parse_args(argv)
    if a.steps < 1:
        p.error(f"--steps must be at least 1, not {a.steps}")
    with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp:
        session = a.session
        if session is None:
            from workbench.dashboard.demo import make_demo_session

            session = Path(tmp) / "demo"
            make_demo_session(session, n_frames=30)
        r = measure(session, a.steps, a.start, log=a.log, warm_s=a.warm)
    print(f"{r['session']}: page loaded in {r['load_s']:.1f} s; step to all panels updated: median "
          f"{r['median_ms']:.0f} ms (min {r['min_ms']:.0f}, max {r['max_ms']:.0f}) over {r['steps']} steps")
    if a.json:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
