"""Drive the dashboard in a headless browser: a served session and the frame-step timing.

Helpers of the browser tests (``tests/test_dashboard_browser.py``) and of the step-latency
benchmark (``bench/dashboard.py``): :func:`server` runs ``workbench serve`` on a free
loopback port until its block ends, :func:`launch_args` opens Debian's Chromium with
Playwright (``/usr/bin/chromium``, never a downloaded browser), :func:`wait_frame` waits
until every panel shows a frame, and :func:`step_latency_ms` times one step in the page:
from the key event to the moment every panel caption (``span.wb-frame``) and every image
(``img.wb-image``, once the new picture has loaded) carries the new frame number, plus two
animation frames for the paint.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

__all__ = ["CHROMIUM", "launch_args", "free_port", "server", "FIND_ALL_JS", "step_latency_ms", "wait_frame",
           "current_frame"]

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
  const findAll = FIND_ALL;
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
""".replace("FIND_ALL", FIND_ALL_JS.strip())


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
                    raise RuntimeError(f"workbench serve did not answer on {url} within {timeout:.0f} s") from None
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
