"""The command line's one error path: an exception becomes one message and an exit status.

:func:`explain` maps what a command raised to ``(status, message)``:

- 2: the user can fix it (bad input data or parameters, a stale product, a file that
  exists, cannot be written or is missing, another command writing the same session);
- 3: off-screen rendering is unavailable on this machine;
- 130: interrupted (Ctrl-C);
- 1: anything else, an internal error (the message says how to get the traceback).

Messages speak the command line: an API hint such as ``pass overwrite=True`` reads
``pass --overwrite``. No traceback is printed unless ``WORKBENCH_TRACEBACK=1``.
"""

from __future__ import annotations

import errno
import os
import re

__all__ = ["explain", "show_warning", "TRACEBACK_ENV"]

TRACEBACK_ENV = "WORKBENCH_TRACEBACK"

# API wording -> command-line wording (a message from the library read at the prompt)
_CLI_WORDS = [
    (re.compile(r"pass overwrite=True"), "pass --overwrite"),
    (re.compile(r"overwrite=True"), "--overwrite"),
    (re.compile(r"reopen it with open_session and redo the change"), "run the command again once the other one has finished"),
]


def cli_words(message: str) -> str:
    """Replace Python-API hints in ``message`` by their command-line flags."""
    for pat, rep in _CLI_WORDS:
        message = pat.sub(rep, message)
    return message


def _os_message(e: OSError) -> str:
    name = e.filename if e.filename is not None else ""
    if e.filename2 is not None:
        name = f"{name} -> {e.filename2}"
    why = e.strerror or str(e)
    if isinstance(e, PermissionError):
        why = f"permission denied ({why.lower()}); make it writable or choose another folder"
    elif e.errno == errno.ENOSPC:
        why = "no space left on the device"
    elif isinstance(e, FileExistsError) and not e.filename:
        return cli_words(str(e))
    return f"{name}: {why}" if name else cli_words(why)


def explain(exc: BaseException) -> tuple[int, str]:
    """Exit status and one-line message for an exception a command raised.

    Parameters
    ----------
    exc : BaseException
        What the command raised.

    Returns
    -------
    (int, str)
        Exit status (2 bad input, 3 no off-screen rendering, 130 interrupted, 1 internal
        error) and the message, without the ``workbench: error:`` prefix.

    Examples
    --------
    >>> explain(FileExistsError("s: folder is not empty; pass overwrite=True to replace the session"))
    (2, 's: folder is not empty; pass --overwrite to replace the session')
    >>> explain(KeyboardInterrupt())[0]
    130
    """
    from concurrent.futures.process import BrokenProcessPool

    from workbench.errors import DataError

    if isinstance(exc, KeyboardInterrupt):
        return 130, "interrupted; the session keeps its last committed state"
    if isinstance(exc, DataError):
        return 2, cli_words(str(exc))
    try:
        from workbench.session.store import SessionConflict
    except Exception:  # noqa: BLE001 - the error path must not fail on an import
        SessionConflict = ()  # type: ignore[assignment]
    if SessionConflict and isinstance(exc, SessionConflict):
        return 2, cli_words(str(exc)) + " (another workbench command wrote this session meanwhile)"
    try:
        from workbench.render.offscreen import OffscreenUnavailable
    except Exception:  # noqa: BLE001
        OffscreenUnavailable = ()  # type: ignore[assignment]
    if OffscreenUnavailable and isinstance(exc, OffscreenUnavailable):
        return 3, str(exc)
    if isinstance(exc, BrokenProcessPool):
        return 1, ("a worker process died (killed, or out of memory); nothing was committed: "
                   "run again with --workers 1 to see its error")
    if isinstance(exc, OSError):
        return 2, _os_message(exc)
    if isinstance(exc, RecursionError):
        return 2, "input nested too deeply to read (recursion limit): " + str(exc)
    if isinstance(exc, MemoryError):
        return 2, "out of memory: use fewer frames, cameras or a coarser --voxel"
    if isinstance(exc, KeyError):
        return 2, cli_words(str(exc.args[0] if exc.args else exc))
    if isinstance(exc, ValueError):
        return 2, cli_words(str(exc))
    return 1, (f"internal error: {type(exc).__name__}: {exc} "
               f"(set {TRACEBACK_ENV}=1 for the traceback, and please report it)")


def want_traceback() -> bool:
    """Whether ``WORKBENCH_TRACEBACK=1`` asks for the traceback as well."""
    return os.environ.get(TRACEBACK_ENV, "") not in ("", "0")


def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` for the command line: one line, no source location."""
    import sys

    stream = file if file is not None else sys.stderr
    try:
        stream.write(f"workbench: warning: {message}\n")
    except (OSError, ValueError):
        pass
