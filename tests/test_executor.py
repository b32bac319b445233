"""The executor interface stages map through."""

import operator

import pytest

from workbench.executor import ProcessExecutor, SerialExecutor, get_executor

_STATE = {}


def _init(k):
    _STATE["k"] = k


def _times_k(x):
    return x * _STATE["k"]


@pytest.mark.parametrize("ex", [SerialExecutor(), ProcessExecutor(2)], ids=["serial", "processes"])
def test_map_keeps_order_and_runs_the_initializer(ex):
    assert list(ex.map(_times_k, range(7), initializer=_init, initargs=(3,), progress=False)) == [3 * i for i in range(7)]


def test_workers_are_spawned_once_this_process_has_rendered(monkeypatch):
    import workbench.render.offscreen as off

    monkeypatch.setattr(off, "gl_used", lambda: True)
    from workbench import executor

    assert executor._rendered()
    assert list(ProcessExecutor(2).map(operator.neg, [1, 2, 3], progress=False)) == [-1, -2, -3]


def test_get_executor_specs():
    assert isinstance(get_executor("serial"), SerialExecutor)
    assert isinstance(get_executor("local", 1), SerialExecutor)
    assert get_executor("local", 3).workers == 3
    with pytest.raises(ValueError, match="executor"):
        get_executor("cluster")


def test_dask_without_distributed_says_how_to_install(monkeypatch):
    import sys

    from workbench.executor import DaskExecutor, ExecutorError

    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    with pytest.raises(ExecutorError, match=r"pip install 'dask\[distributed\]'"):
        DaskExecutor()


def test_dask_unreachable_scheduler_is_a_clear_error_within_the_timeout():
    import socket
    import time

    from workbench.executor import DaskExecutor, ExecutorError

    with socket.socket() as s:       # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(ExecutorError, match=rf"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 1 s"):
        DaskExecutor(f"127.0.0.1:{port}", connect_timeout_s=1)
    assert time.perf_counter() - t0 < 15


def test_dask_executor_spec_is_parsed():
    from workbench.executor import ExecutorError, _scheduler_address

    assert _scheduler_address("10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert _scheduler_address("tls://h:1") == "tls://h:1"
    with pytest.raises(ExecutorError, match="needs an address"):
        _scheduler_address(" ")



def test_a_pool_forked_after_opencv_ran_starts_with_one_opencv_thread_and_does_not_hang():
    """The local pool's workers, forked after this process's OpenCV pool has run and gone idle,
    get one OpenCV thread each from their parent and never set it themselves (at 0b5df59 they
    called ``cv2.setNumThreads`` and waited for ever); the parent's count is restored."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import json, time, cv2, numpy as np\n"
        "from workbench.executor import get_executor\n"
        "def threads(_):\n"
        "    return cv2.getNumThreads()\n"
        "img = np.random.default_rng(0).integers(0, 255, (1500, 1500, 3), dtype=np.uint8)\n"
        "for _ in range(3): cv2.GaussianBlur(img, (0, 0), 3)\n"
        "time.sleep(2)\n"
        "before = cv2.getNumThreads()\n"
        "workers = list(get_executor('local', 2).map(threads, range(4), progress=False))\n"
        "print(json.dumps([workers, before, cv2.getNumThreads()]))\n")
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    workers, before, after = json.loads(r.stdout.strip().splitlines()[-1])
    assert workers == [1, 1, 1, 1] and after == before, r.stdout


_FORK_SIGINT = """
import os, signal, sys, time
from workbench.executor import get_executor
forks = []
def at_fork():                        # in the parent, as each worker is forked: Ctrl-C to the group, then
    forks.append(1)                   # (while the hook still runs) Python's handler, where CPython drops
    if len(forks) == 2:               # what it raises; the worker just forked is still starting
        os.killpg(0, signal.SIGINT)
        sum(range(1000))
os.register_at_fork(after_in_parent=at_fork)
def slow(x):
    time.sleep(0.5)
    return x
try:
    print("results", list(get_executor("local", 2).map(slow, range(6), progress=False)), flush=True)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_ctrl_c_while_the_pool_forks_is_raised_after_it_and_spares_the_workers():
    """SIGINT to the process group in the very moment a local pool forks its workers (from an
    at-fork hook): the map raises KeyboardInterrupt (before, CPython dropped it in the hook and
    the map ran to its end), and no worker dies of it (before, a worker still starting printed a
    KeyboardInterrupt traceback and the pool broke)."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-c", _FORK_SIGINT], capture_output=True, text=True, timeout=120,
                       cwd=Path(__file__).resolve().parents[1], start_new_session=True)
    assert r.stdout.strip() == "interrupted", (r.stdout, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr[-2000:]


_DROPPED_SIGINT = """
import os, signal, sys, time
from workbench.interrupts import redeliver_dropped_interrupts
if sys.argv[1] == "hook":
    redeliver_dropped_interrupts()
class Finalised:
    def __del__(self):                # Ctrl-C handled inside a finaliser: CPython drops the exception
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(1000))
try:
    Finalised()
    t0 = time.time()
    while time.time() - t0 < 3:
        time.sleep(0.01)
    print("ran on", flush=True)
except KeyboardInterrupt:
    print("interrupted %.2f" % (time.time() - t0), flush=True)
"""


@pytest.mark.parametrize("hook", ["hook", "plain"])
def test_a_ctrl_c_dropped_in_a_finaliser_comes_again(hook):
    """A KeyboardInterrupt raised in a ``__del__`` is dropped by CPython ("Exception ignored"):
    with :func:`~workbench.interrupts.redeliver_dropped_interrupts` (the command line's) the
    main thread is interrupted again at once, and nothing is printed; without it the run goes on."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-c", _DROPPED_SIGINT, hook], capture_output=True, text=True, timeout=60,
                       cwd=Path(__file__).resolve().parents[1])
    if hook == "plain":               # the CPython behaviour the hook is for
        assert r.stdout.strip() == "ran on" and "KeyboardInterrupt" in r.stderr, (r.stdout, r.stderr)
        return
    out = r.stdout.strip()
    assert out.startswith("interrupted") and float(out.split()[1]) < 1.0, (r.stdout, r.stderr)
    assert r.stderr == "", r.stderr
