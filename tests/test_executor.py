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
