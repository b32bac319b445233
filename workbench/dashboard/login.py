"""The dashboard's login off loopback: one user, a password never on the command line,
a limit on attempts, TLS when certificates are given.

- :func:`resolve_password`: the password from ``$WORKBENCH_DASHBOARD_PASSWORD``, a file
  (``--password-file``, first line) or a prompt on the terminal; with none of them one is
  generated and printed once. A password given as an argument would show in ``ps``.
- :class:`AttemptLimiter`: failed logins per client address in a sliding window; past
  the limit the address is refused (HTTP 429) until the window has passed, and past a
  global limit every address is (someone is guessing from many addresses).
- :func:`auth_provider`: a Panel ``BasicAuthProvider`` whose login handler checks the user
  name *and* the password (constant-time) and counts failures.

Examples
--------
>>> lim = AttemptLimiter(max_failures=2, window_s=60)
>>> lim.allowed("10.0.0.1", now=0.0)
True
>>> lim.failed("10.0.0.1", now=1.0); lim.failed("10.0.0.1", now=2.0)
>>> lim.allowed("10.0.0.1", now=3.0), lim.allowed("10.0.0.2", now=3.0)
(False, True)
>>> lim.allowed("10.0.0.1", now=62.5)
True
"""

from __future__ import annotations

import hmac
import os
import secrets
import sys
import threading
import time
from collections import defaultdict, deque
from pathlib import Path

__all__ = ["resolve_password", "AttemptLimiter", "auth_provider", "PASSWORD_ENV", "DEFAULT_USER",
           "MAX_FAILURES", "WINDOW_S"]

PASSWORD_ENV = "WORKBENCH_DASHBOARD_PASSWORD"
DEFAULT_USER = "analyst"
MAX_FAILURES = 5          #: failed logins per client address in WINDOW_S
GLOBAL_FAILURES = 50      #: failed logins from all addresses in WINDOW_S
WINDOW_S = 600.0
MIN_LENGTH = 8            #: characters of a password the workbench accepts


def resolve_password(password_file: str | Path | None = None, *, prompt: bool | None = None,
                     env: dict | None = None) -> tuple[str, str]:
    """The login password and where it came from.

    Parameters
    ----------
    password_file : path-like, optional
        A file whose first line is the password (keep it readable by you alone).
    prompt : bool, optional
        Ask on the terminal when neither the environment nor a file gives one (default:
        when stdin is a terminal).
    env : dict, optional
        The environment (default ``os.environ``).

    Returns
    -------
    (str, str)
        The password and its source: ``$WORKBENCH_DASHBOARD_PASSWORD``, the file's path,
        ``prompt`` or ``generated``.

    Raises
    ------
    DataError
        The file is missing, unreadable or empty, or a password is shorter than 8.
    """
    from workbench.errors import DataError

    env = os.environ if env is None else env
    if password_file is not None:
        p = Path(password_file)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise DataError(p, f"password file cannot be read: {e.strerror or e}") from None
        pw = text.splitlines()[0].strip() if text.strip() else ""
        if not pw:
            raise DataError(p, "password file is empty (its first line is the password)")
        source = str(p)
    elif env.get(PASSWORD_ENV):
        pw, source = env[PASSWORD_ENV], f"${PASSWORD_ENV}"
    elif prompt or (prompt is None and sys.stdin is not None and sys.stdin.isatty()):
        import getpass

        pw, source = getpass.getpass("dashboard password: "), "prompt"
        if not pw:
            raise DataError("prompt", "no password given")
    else:
        return secrets.token_urlsafe(12), "generated"
    if len(pw) < MIN_LENGTH:
        raise DataError(source, f"the dashboard password must have at least {MIN_LENGTH} characters, got {len(pw)}")
    return pw, source


class AttemptLimiter:
    """Failed logins per client address in a sliding window (thread-safe).

    Parameters
    ----------
    max_failures : int
        Failures per address before it is refused.
    window_s : float
        Window, seconds.
    global_failures : int
        Failures from all addresses before every address is refused.
    """

    def __init__(self, max_failures: int = MAX_FAILURES, window_s: float = WINDOW_S,
                 global_failures: int = GLOBAL_FAILURES):
        self.max_failures, self.window_s, self.global_failures = int(max_failures), float(window_s), int(global_failures)
        self._by_client: dict[str, deque] = defaultdict(deque)
        self._all: deque = deque()
        self._lock = threading.Lock()

    def _trim(self, q: deque, now: float) -> None:
        while q and q[0] <= now - self.window_s:
            q.popleft()

    def allowed(self, client: str, now: float | None = None) -> bool:
        """Whether ``client`` may try a password now."""
        now = time.monotonic() if now is None else now
        with self._lock:
            q = self._by_client[client]
            self._trim(q, now)
            self._trim(self._all, now)
            return len(q) < self.max_failures and len(self._all) < self.global_failures

    def failed(self, client: str, now: float | None = None) -> None:
        """Count a failed attempt of ``client``."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self._by_client[client].append(now)
            self._all.append(now)

    def retry_after_s(self, client: str, now: float | None = None) -> int:
        """Seconds until ``client`` may try again (0 if it may now)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            q = self._by_client[client]
            waits = [0.0]
            if len(q) >= self.max_failures:
                waits.append(q[len(q) - self.max_failures] + self.window_s - now)
            if len(self._all) >= self.global_failures:
                waits.append(self._all[len(self._all) - self.global_failures] + self.window_s - now)
            return int(max(waits) + 0.999)


def auth_provider(user: str, password: str, limiter: AttemptLimiter | None = None, log=None):
    """A Panel auth provider: a login page that admits ``user`` with ``password`` only.

    Parameters
    ----------
    user, password : str
    limiter : AttemptLimiter, optional
        Default: :data:`MAX_FAILURES` per address per :data:`WINDOW_S` seconds.
    log : callable, optional
        Gets one line per refused attempt (default: stderr).
    """
    import tornado.escape
    from panel.auth import BasicAuthProvider, BasicLoginHandler

    limiter = limiter or AttemptLimiter()
    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    want_user, want_pw = user.encode("utf-8"), password.encode("utf-8")

    class LimitedLoginHandler(BasicLoginHandler):
        def _validate(self, username, password_given):
            ok_user = hmac.compare_digest(str(username).encode("utf-8"), want_user)
            ok_pw = hmac.compare_digest(str(password_given).encode("utf-8"), want_pw)
            return ok_user and ok_pw

        def post(self):
            client = self.request.remote_ip or "?"
            if not limiter.allowed(client):
                wait = limiter.retry_after_s(client)
                self.set_status(429)
                self.set_header("Retry-After", str(wait))
                self.finish(f"too many failed logins from {client}; try again in {wait} s")
                log(f"workbench serve: login refused for {client}: too many failed attempts")
                return
            username = self.get_argument("username", "")
            if self._validate(username, self.get_argument("password", "")):
                self.set_current_user(username)
                from panel.auth import _validate_next_url
                from panel.io.state import state

                self.redirect(_validate_next_url(self.get_cookie("next_url", state.base_url)))
                return
            limiter.failed(client)
            log(f"workbench serve: failed login from {client} (user {username[:40]!r})")
            self.redirect(self.request.path + "?error=" + tornado.escape.url_escape("Invalid username or password!"))

    class LimitedAuthProvider(BasicAuthProvider):
        @property
        def login_handler(self):
            LimitedLoginHandler._login_endpoint = self._login_endpoint
            LimitedLoginHandler._login_template = self._login_template
            return LimitedLoginHandler

    return LimitedAuthProvider()
