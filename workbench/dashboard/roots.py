"""Which session folders the dashboard may open: only those under its sessions root.

A browser names a session by its path relative to the root (``?session=small``). Absolute
paths, ``..`` components, and names that resolve (through symbolic links) outside the root
are refused, so nothing a browser sends reaches another folder.

Examples
--------
>>> import tempfile, pathlib
>>> root = pathlib.Path(tempfile.mkdtemp())
>>> (root / "small").mkdir(); _ = (root / "small" / "session.json").write_text("{}")
>>> r = SessionRoot(root)
>>> r.resolve("small").name, r.sessions()
('small', ['small'])
>>> r.resolve("../etc")  # doctest: +IGNORE_EXCEPTION_DETAIL
Traceback (most recent call last):
...
workbench.dashboard.roots.Refused: '../etc' is outside the sessions root
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SessionRoot", "Refused", "NotASession"]


class Refused(PermissionError):
    """A session name that leads outside the sessions root."""


class NotASession(FileNotFoundError):
    """A name under the root that is not a session folder (no session.json)."""


class SessionRoot:
    """The folder whose sessions a server may open.

    Parameters
    ----------
    root : path-like
        An existing folder.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root).resolve()
        if not self.root.is_dir():
            raise NotADirectoryError(f"sessions root {self.root} is not a folder")

    def resolve(self, name: str) -> Path:
        """The session folder of ``name`` (relative to the root).

        Raises
        ------
        Refused
            If ``name`` is absolute, has a ``..`` part, or resolves outside the root.
        NotASession
            If it is under the root but has no ``session.json``.
        """
        name = str(name or "").strip()
        if not name or "\x00" in name:
            raise Refused(f"{name!r} is not a session name")
        p = Path(name)
        if p.is_absolute() or name.startswith(("~", "\\")) or ".." in p.parts or ":" in p.parts[0]:
            raise Refused(f"{name!r} is outside the sessions root")
        full = (self.root / p).resolve()
        if full != self.root and not full.is_relative_to(self.root):
            raise Refused(f"{name!r} is outside the sessions root")
        if not (full / "session.json").is_file():
            raise NotASession(f"{name!r} is not a session under the sessions root (no session.json)")
        return full

    def name_of(self, path: str | Path) -> str:
        """The name (relative path) of a session folder under the root.

        Raises
        ------
        Refused
            If the folder is not under the root.
        """
        full = Path(path).resolve()
        if not full.is_relative_to(self.root) or full == self.root:
            raise Refused(f"{path} is not under the sessions root {self.root}")
        return full.relative_to(self.root).as_posix()

    def sessions(self, depth: int = 2) -> list[str]:
        """Names of the session folders under the root, at most ``depth`` levels down."""
        out = []
        base = len(self.root.parts)
        for dirpath, dirnames, filenames in os.walk(self.root, followlinks=False):
            d = Path(dirpath)
            level = len(d.parts) - base
            if "session.json" in filenames and d != self.root:
                out.append(d.relative_to(self.root).as_posix())
                dirnames[:] = []
                continue
            if level >= depth:
                dirnames[:] = []
            dirnames[:] = [n for n in dirnames if not n.startswith(".") and not n.endswith(".zarr")]
        return sorted(out)
