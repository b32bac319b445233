"""The numerical libraries' own thread pools in a worker process (a local pool's, a Dask
worker's): one thread each, the tasks being the parallelism.

The thread counts must never be set in a *forked* process: a child forked from a parent
whose OpenCV pool had run inherits the pool's state without its threads, and
``cv2.setNumThreads`` there waits for ever on their condition variables (gdb: OpenCV's
condition-variable clean-up; the local pool's workers hung so at 0b5df59). The BLAS pool's
count is set here in the parent too, by the same rule, though no hang of it was seen: OpenBLAS
re-creates its threads after a fork, and `capture/calibrate.py` limits BLAS to one thread per
fit (``threadpool_limits(1)``), forked workers included. So a parent that forks workers sets the libraries to one thread
around the fork, and the forked workers inherit it (:func:`single_threaded_libraries`); a
worker that was spawned (a Dask worker, a ``spawn`` pool) sets it itself
(:func:`one_library_thread`).
"""

from __future__ import annotations

import contextlib

__all__ = ["one_library_thread", "single_threaded_libraries"]


def one_library_thread() -> None:
    """One thread for the numerical libraries' own pools in this worker process: the tasks
    are the parallelism. OpenCV starts a thread per core whatever ``OMP_NUM_THREADS`` says
    (``cv2.setNumThreads(1)``), and a forked pool worker inherits the BLAS pool its parent
    loaded (``threadpoolctl``), so N workers on N cores ran N x N threads. Table 1 does not
    depend on it (``bench/batch.py`` checks it is identical to the serial run's). Never in a
    forked process (module docstring).
    """
    try:
        import cv2
    except ImportError:                               # pragma: no cover - a dependency
        pass
    else:
        cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                               # pragma: no cover - optional
        return
    threadpool_limits(1)


@contextlib.contextmanager
def single_threaded_libraries(enabled: bool = True):
    """OpenCV and the BLAS pools on one thread in this process for the block, then as they
    were: wrap the forking of pool workers in it, so that they inherit one thread each.

    Only a process that did not itself come from multiprocessing changes them: a forked
    child must not (module docstring); in one the block runs with the libraries as they are.

    Parameters
    ----------
    enabled : bool
        False: do nothing (a ``spawn`` pool, whose workers set it themselves).
    """
    import multiprocessing as mp

    if not enabled or mp.parent_process() is not None:
        yield
        return
    import cv2

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:                           # pragma: no cover - optional
            yield
        else:
            with threadpool_limits(1):
                yield
    finally:
        cv2.setNumThreads(n)
