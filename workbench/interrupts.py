"""Ctrl-C that is never lost: around the forking of workers, and where CPython drops it.

Python runs a signal's handler in the main thread at its next bytecode, wherever that is.
Two places there drop the ``KeyboardInterrupt`` the handler raises, and the run goes on as
if no Ctrl-C had come:

- **at-fork hooks** (``os.register_at_fork``, e.g. logging's ``_releaseLock``): a SIGINT
  arriving while a local pool forks its workers had its ``KeyboardInterrupt`` raised in the
  hook, where CPython prints "Exception ignored" and drops it (seen: the carve of
  ``test_misuse.py``'s Ctrl-C test ran to its end; 1 in 40 maps interrupted at random on a
  loaded box);
- **finalisers** (``__del__``, weakref callbacks), the same way.

A worker forked (or spawned) in that moment got it too, before it had set itself to ignore
Ctrl-C: a traceback, and the pool broken (status 1 instead of 130).

So:

- :func:`sigint_deferred` wraps the starting of worker processes (a pool's fork, a Dask
  cluster's event-loop thread). SIGINT is blocked in the calling thread, so processes and
  threads started there inherit it blocked: a pool worker ignores and unblocks it first
  thing (:func:`ignore_sigint`), a Dask worker of the executor's own cluster keeps it
  blocked (its parent closes it). In the main thread the Python handler is swapped for one
  that only notes the signal; at the block's end the handler is put back and a signal that
  came is raised again there, in ordinary code.
- :func:`redeliver_dropped_interrupts` (the command line installs it) catches a
  ``KeyboardInterrupt`` that CPython drops (``sys.unraisablehook``) and interrupts the main
  thread again a moment later, once it is out of the hook or finaliser.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

__all__ = ["sigint_deferred", "ignore_sigint", "redeliver_dropped_interrupts", "REDELIVER_AFTER_S"]

#: Seconds after a dropped ``KeyboardInterrupt`` that the main thread is interrupted again.
REDELIVER_AFTER_S = 0.05

_SIGINT = {signal.SIGINT}
_BLOCKS = hasattr(signal, "pthread_sigmask")


@contextlib.contextmanager
def sigint_deferred(spawning: bool = False):
    """Hold Ctrl-C off for the block; raise it at the end if it came.

    SIGINT is blocked in this thread (so threads and processes started here inherit it
    blocked), and in the main thread a SIGINT handled meanwhile (delivered to another
    thread) is only noted. At the end the mask and the handler are put back, and a noted
    SIGINT is raised again (``signal.raise_signal``): with Python's default handler a
    ``KeyboardInterrupt`` from the ``with`` line.

    Parameters
    ----------
    spawning : bool
        The block spawns processes (multiprocessing's ``spawn``): multiprocessing's
        resource tracker is started first, outside the block, since the thread launching
        it unblocks SIGINT (CPython's ``resource_tracker.ensure_running``) and the spawned
        workers would not inherit it blocked.

    Notes
    -----
    Wrap only what is short (starting processes or a thread): Ctrl-C waits for it.
    """
    if not _BLOCKS:                                   # pragma: no cover - not POSIX
        yield
        return
    if spawning:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    main = threading.current_thread() is threading.main_thread()
    noted: list[int] = []
    old_handler = None
    if main:
        old_handler = signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGINT)
    try:
        yield
    finally:
        if signal.SIGINT not in old_mask:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGINT)   # a pending one is noted here
        if main:
            signal.signal(signal.SIGINT, old_handler)
            if noted:
                signal.raise_signal(signal.SIGINT)


def ignore_sigint() -> None:
    """In a pool worker: ignore Ctrl-C (its parent handles it and stops the workers), then
    unblock it (it was blocked from the fork or spawn by :func:`sigint_deferred`), which
    discards one that came meanwhile."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if _BLOCKS:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGINT)


def _interrupt_main_later(delay_s: float) -> None:
    import _thread
    import time

    time.sleep(delay_s)
    _thread.interrupt_main(signal.SIGINT)


def redeliver_dropped_interrupts() -> None:
    """Make a ``KeyboardInterrupt`` that CPython drops (raised in an at-fork hook, a
    ``__del__`` or a weakref callback: "Exception ignored in ...") interrupt the main thread
    again, :data:`REDELIVER_AFTER_S` later, without printing a traceback. Other unraisable
    exceptions go to the hook that was there. Idempotent."""
    previous = sys.unraisablehook
    if getattr(previous, "_workbench_redelivers", False):
        return

    def hook(unraisable) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
            threading.Thread(target=_interrupt_main_later, args=(REDELIVER_AFTER_S,), daemon=True,
                             name="workbench-redeliver-sigint").start()
            return
        previous(unraisable)

    hook._workbench_redelivers = True
    sys.unraisablehook = hook
