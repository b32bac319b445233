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
