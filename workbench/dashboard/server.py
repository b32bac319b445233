"""``workbench serve``: the Panel server of the dashboard.

Loopback (127.0.0.1) by default: only this machine reaches it and no login is asked. On
any other address the server asks for a login (:mod:`workbench.dashboard.login`): the user
``--user`` (default ``analyst``) and a password from ``$WORKBENCH_DASHBOARD_PASSWORD``,
``--password-file`` or a prompt (else a random one printed at start; never an argument,
which ``ps`` would show), with at most 5 failed attempts per client address in 10 minutes.
With ``--ssl-certfile`` / ``--ssl-keyfile`` it serves HTTPS; without them it warns loudly
that the password and the pages cross the network in clear text. Sessions are opened only under the sessions root (the
session's parent folder unless ``--root`` says otherwise): the browser picks one with
``?session=NAME``, and nothing it sends reaches outside the root.
"""

from __future__ import annotations

import ipaddress
import secrets
import sys
from pathlib import Path

from workbench.dashboard.login import DEFAULT_USER, PASSWORD_ENV

__all__ = ["serve", "is_loopback", "PASSWORD_ENV"]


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
        from workbench.dashboard.registry import shared_session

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
          out=sys.stdout, password_file: str | Path | None = None, user: str = DEFAULT_USER,
          ssl_certfile: str | Path | None = None, ssl_keyfile: str | Path | None = None,
          max_failures: int | None = None) -> int:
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
        For a non-loopback address (Python callers; the command line takes it from
        ``$WORKBENCH_DASHBOARD_PASSWORD``, ``password_file`` or a prompt, else random).
    show : bool
        Open a browser.
    allow_origin : list of str, optional
        Extra ``host:port`` websocket origins (e.g. a proxy's name).
    password_file : path-like, optional
        A file whose first line is the password.
    user : str
        The one user name the login accepts.
    ssl_certfile, ssl_keyfile : path-like, optional
        Serve HTTPS with this certificate chain and key (PEM).
    max_failures : int, optional
        Failed logins per client address in 10 minutes (default 5).

    Returns
    -------
    int
        Exit status.
    """
    import faulthandler
    import signal

    if hasattr(signal, "SIGUSR1"):      # `kill -USR1 <pid>` prints every thread's stack to stderr
        try:
            faulthandler.register(signal.SIGUSR1, all_threads=True)
        except (ValueError, OSError):   # stderr without a file descriptor (captured)
            pass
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
    from workbench.dashboard.login import AttemptLimiter, auth_provider, resolve_password
    from workbench.errors import DataError

    kwargs = {}
    if (ssl_certfile is None) != (ssl_keyfile is None):
        raise DataError(ssl_certfile or ssl_keyfile, "HTTPS needs both --ssl-certfile and --ssl-keyfile")
    if ssl_certfile is not None:
        for flag, f in (("--ssl-certfile", ssl_certfile), ("--ssl-keyfile", ssl_keyfile)):
            if not Path(f).is_file():
                raise DataError(f, f"{flag}: file does not exist")
        import ssl

        try:
            ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(str(ssl_certfile), str(ssl_keyfile))
        except (ssl.SSLError, OSError, ValueError) as e:
            raise DataError(ssl_certfile, f"not a usable certificate and key (PEM): {e}") from None
        kwargs.update(ssl_certfile=str(ssl_certfile), ssl_keyfile=str(ssl_keyfile))
    scheme = "https" if ssl_certfile is not None else "http"
    loopback = is_loopback(address)
    if loopback:
        access = "loopback only, no login"
    else:
        if password is not None:
            source = "the caller"
        else:
            password, source = resolve_password(password_file)
        limiter = AttemptLimiter(**({"max_failures": max_failures} if max_failures else {}))
        kwargs.update(auth_provider=auth_provider(user, password, limiter), cookie_secret=secrets.token_hex(32))
        shown = password if source == "generated" else f"(from {source})"
        access = (f"NOT loopback: login required (user {user!r}, password {shown}; "
                  f"{limiter.max_failures} failed attempts per address in {limiter.window_s / 60:g} min)")
        if ssl_certfile is None:
            print("workbench serve: WARNING: serving plain HTTP on a non-loopback address: the password and "
                  "every page cross the network in clear text; give --ssl-certfile and --ssl-keyfile, or serve "
                  "behind an HTTPS proxy", file=sys.stderr, flush=True)
    import panel as pn

    from workbench.dashboard.app import make_app

    _warm_up(spath, name)
    hosts = {address, "127.0.0.1", "localhost"} if loopback else {address}
    origins = sorted(f"{h}:{port}" for h in hosts) + list(allow_origin or [])
    if not loopback and address in ("0.0.0.0", "::"):
        import socket

        origins += [f"{socket.gethostname()}:{port}", f"{socket.getfqdn()}:{port}"]
    host = "127.0.0.1" if address in ("0.0.0.0", "::") else address
    print(f"workbench serve: {scheme}://{host}:{port}/?session={name}", file=out)
    print(f"  sessions root {sroot.root} ({len(sroot.sessions())} sessions); {access}", file=out, flush=True)
    pn.extension()
    pn.serve(make_app(sroot, name), port=int(port), address=address, websocket_origin=origins, show=show,
             title="workbench", verbose=False, liveness=True, **kwargs)
    return 0
