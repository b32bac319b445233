"""Measure, in a headless browser, the time from a frame step to every panel showing the new frame.

``python -m workbench.dashboard.measure SESSION [--steps 10]`` serves the session on a free
loopback port, opens it in Debian's Chromium (Playwright, ``/usr/bin/chromium``), and
steps it forward with the right-arrow key ``steps`` times. Each step is timed in the page:
from the key event to the moment every panel caption (``span.wb-frame``) and every image
(``img.wb-image``, once the new picture has loaded) carries the new frame number, plus two
animation frames for the paint. Prints the median and all samples (JSON with ``--json``).

The browser tests use the same helpers (:func:`server`, :func:`launch_args`,
:func:`step_latency_ms`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

__all__ = ["CHROMIUM", "launch_args", "free_port", "server", "FIND_ALL_JS", "step_latency_ms", "wait_frame"]

CHROMIUM = "/usr/bin/chromium"

FIND_ALL_JS = """
(sel) => {
  const out = [];
  const walk = (root) => {
    out.push(...root.querySelectorAll(sel));
    for (const el of root.querySelectorAll('*')) if (el.shadowRoot) walk(el.shadowRoot);
  };
  walk(document);
  return out;
}
"""

_STEP_JS = """
async ([key, target, timeoutMs]) => {
  const findAll = %s;
  const ready = () => {
    const caps = findAll('span.wb-frame');
    const imgs = findAll('img.wb-image');
    return caps.length > 0 && caps.every(c => c.dataset.frame === String(target))
        && imgs.every(i => i.dataset.frame === String(target) && i.complete);
  };
  const t0 = performance.now();
  document.dispatchEvent(new KeyboardEvent('keydown', {key: key, bubbles: true, composed: true}));
  while (!ready()) {
    if (performance.now() - t0 > timeoutMs) return -1;
    await new Promise(r => requestAnimationFrame(r));
  }
  await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  return performance.now() - t0;
}
""" % FIND_ALL_JS.strip()


def launch_args() -> dict:
    """Playwright launch arguments for Debian's Chromium (RECIPES.md)."""
    return {"executable_path": CHROMIUM,
            "args": ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync"]}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def server(session: str | Path, port: int | None = None, root: str | Path | None = None, log: str | Path | None = None,
           timeout: float = 90.0, extra=()):
    """Run ``workbench serve`` in a subprocess until the block ends; yields (base URL, Popen)."""
    port = port or free_port()
    cmd = [sys.executable, "-m", "workbench.cli", "serve", str(session), "--port", str(port), *extra]
    if root is not None:
        cmd += ["--root", str(root)]
    out = open(log, "w") if log else subprocess.DEVNULL
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}/"
    try:
        t0 = time.time()
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"workbench serve exited with {proc.returncode} (log: {log})")
            try:                          # /liveness: up, without building a page
                urllib.request.urlopen(url + "liveness", timeout=5)
                break
            except Exception:
                if time.time() - t0 > timeout:
                    raise RuntimeError(f"workbench serve did not answer on {url} within {timeout:.0f} s")
                time.sleep(0.3)
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if log:
            out.close()


def wait_frame(page, frame: int, timeout_ms: float = 30000) -> None:
    """Wait until every panel of the page shows ``frame``."""
    page.wait_for_function(
        """([f, findAllSrc]) => { const findAll = eval(findAllSrc);
             const caps = findAll('span.wb-frame'); const imgs = findAll('img.wb-image');
             return caps.length > 0 && caps.every(c => c.dataset.frame === String(f))
                 && imgs.length > 0 && imgs.every(i => i.dataset.frame === String(f)); }""",
        arg=[int(frame), FIND_ALL_JS], timeout=timeout_ms)


def current_frame(page) -> int:
    return int(page.locator(".wb-frame-number").get_attribute("data-frame"))


def step_latency_ms(page, key: str = "ArrowRight", target: int | None = None, timeout_ms: float = 30000) -> float:
    """One step by ``key``, timed in the page until every panel shows the new frame (ms)."""
    if target is None:
        t = current_frame(page)
        target = t + 1 if key == "ArrowRight" else t - 1
    ms = page.evaluate(_STEP_JS, [key, int(target), float(timeout_ms)])
    if ms < 0:
        raise TimeoutError(f"panels did not all show frame {target} within {timeout_ms:.0f} ms")
    return float(ms)


def measure(session: str | Path, steps: int = 10, start: int = 0, viewport=(1700, 1150), log=None,
            warm_s: float = 0.0) -> dict:
    """Serve ``session`` and time ``steps`` frame steps in Chromium; returns the samples (ms).

    ``warm_s``: seconds to wait after the page has loaded before stepping (the mesh cache
    fills in the background meanwhile, as it does while an analyst looks at the first frame).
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
    p = argparse.ArgumentParser(prog="python -m workbench.dashboard.measure", description=__doc__.splitlines()[0])
    p.add_argument("session")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--start", type=int, default=0, help="frames to step before measuring")
    p.add_argument("--log", default=None, help="server log file")
    p.add_argument("--warm", type=float, default=0.0, help="seconds to wait after loading before stepping")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    r = measure(a.session, a.steps, a.start, log=a.log, warm_s=a.warm)
    if a.json:
        print(json.dumps(r))
    else:
        print(f"{r['session']}: page loaded in {r['load_s']:.1f} s; step to all panels updated: median "
              f"{r['median_ms']:.0f} ms (min {r['min_ms']:.0f}, max {r['max_ms']:.0f}) over {r['steps']} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
