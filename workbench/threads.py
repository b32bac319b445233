"""The numerical libraries' own thread pools in a worker process (a local pool's, a Dask
worker's): one thread each, the tasks being the parallelism."""

from __future__ import annotations

__all__ = ["one_library_thread"]


def one_library_thread() -> None:
    """One thread for the numerical libraries' own pools in this worker process: the tasks
    are the parallelism. OpenCV starts a thread per core whatever ``OMP_NUM_THREADS`` says
    (``cv2.setNumThreads(1)``), and a forked pool worker inherits the BLAS pool its parent
    loaded (``threadpoolctl``), so N workers on N cores ran N x N threads. Table 1 does not
    depend on it (``bench/batch.py`` checks it is identical to the serial run's)."""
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
