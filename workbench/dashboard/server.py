"""``workbench serve``: the Panel server of the dashboard.

Loopback (127.0.0.1) by default: only this machine reaches it and no login is asked. On
any other address the server asks for a password (Panel's basic auth: any user name, the
password given by ``--password`` or ``$WORKBENCH_DASHBOARD_PASSWORD``, else a random one
printed at start) and says so. Sessions are opened only under the sessions root (the
session's parent folder unless ``--root`` says otherwise): the browser picks one with
``?session=NAME``, and nothing it sends reaches outside the root.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import sys
from pathlib import Path

__all__ = ["serve", "is_loopback", "PASSWORD_ENV"]

PASSWORD_ENV = "WORKBENCH_DASHBOARD_PASSWORD"


def is_loopback(address: str) -> bool:
    """Whether an address only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    if address in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def _warm_up(spath: Path, name: str) -> None:
    """Before the first tab: open the session with its tracks, matches and library, import
    the panels and start the off-screen renderers (a first page then takes seconds less).
    A session that does not open is reported here; the browser gets the error page."""
    try:
        import workbench.dashboard.app  # noqa: F401  (the panels' imports)
        from workbench.dashboard.model import DashboardModel
        from workbench.dashboard.shared import shared_session

        DashboardModel(shared_session(spath))
    except Exception as e:
        print(f"workbench serve: warning: {name} does not open: {e}", file=sys.stderr)
        return
    try:
        from workbench.dashboard.render import renderer
        from workbench.dashboard.view3d import POSE_SIZE, SCENE_SIZE

        renderer(SCENE_SIZE)
        renderer(POSE_SIZE)
    except Exception as e:
        print(f"workbench serve: warning: off-screen rendering unavailable: {e}", file=sys.stderr)


def serve(session: str | Path, port: int = 5006, address: str = "127.0.0.1", root: str | Path | None = None,
          password: str | None = None, show: bool = False, allow_origin: list[str] | None = None,
          out=sys.stdout) -> int:
    """Serve the dashboard of ``session`` until interrupted.

    Parameters
    ----------
    session : path-like
        The session shown by default; must be under ``root``.
    port : int
    address : str
        Listening address; anything but loopback requires a password.
    root : path-like, optional
        Sessions root (default: the session's parent folder).
    password : str, optional
        For a non-loopback address (default ``$WORKBENCH_DASHBOARD_PASSWORD``, else random).
    show : bool
        Open a browser.
    allow_origin : list of str, optional
        Extra ``host:port`` websocket origins (e.g. a proxy's name).

    Returns
    -------
    int
        Exit status.
    """
    import faulthandler
    import signal

    import panel as pn

    from workbench.dashboard.app import make_app

    if hasattr(signal, "SIGUSR1"):      # `kill -USR1 <pid>` prints every thread's stack to stderr
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    from workbench.dashboard.roots import Refused, SessionRoot

    spath = Path(session).resolve()
    sroot = SessionRoot(root if root is not None else spath.parent)
    try:
        name = sroot.name_of(spath)
    except Refused as e:
        print(f"workbench serve: error: {e}", file=sys.stderr)
        return 2
    if not (spath / "session.json").is_file():
        print(f"workbench serve: error: {spath} is not a session (no session.json)", file=sys.stderr)
        return 2
    _warm_up(spath, name)
    kwargs = {}
    loopback = is_loopback(address)
    if loopback:
        access = "loopback only, no login"
    else:
        source = "--password"
        if password is None and os.environ.get(PASSWORD_ENV):
            password, source = os.environ[PASSWORD_ENV], f"${PASSWORD_ENV}"
        if password is None:
            password, source = secrets.token_urlsafe(12), "generated"
        kwargs.update(basic_auth=password, cookie_secret=secrets.token_hex(32))
        shown = password if source == "generated" else f"(from {source})"
        access = f"NOT loopback: login required (basic auth, any user name, password {shown})"
    hosts = {address, "127.0.0.1", "localhost"} if loopback else {address}
    origins = sorted(f"{h}:{port}" for h in hosts) + list(allow_origin or [])
    if not loopback and address in ("0.0.0.0", "::"):
        import socket

        origins += [f"{socket.gethostname()}:{port}", f"{socket.getfqdn()}:{port}"]
    host = "127.0.0.1" if address in ("0.0.0.0", "::") else address
    print(f"workbench serve: http://{host}:{port}/?session={name}", file=out)
    print(f"  sessions root {sroot.root} ({len(sroot.sessions())} sessions); {access}", file=out, flush=True)
    pn.extension()
    pn.serve(make_app(sroot, name), port=int(port), address=address, websocket_origin=origins, show=show,
             title="workbench", verbose=False, liveness=True, **kwargs)
    return 0
