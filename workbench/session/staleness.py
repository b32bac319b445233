"""Whether a session's products are current: made from the versions of their inputs it holds now.

Every stage records the versions of what it read and wrote
(:meth:`~workbench.session.model.Session.record_stage`). A product is *stale* when the
stage that wrote its current version read an input whose version has changed since (new
tracks after a ``reconstruct``, tracks edited in the dashboard), or read a product that is
itself stale. A product no stage wrote (imported, or edited by hand after its stage) is
taken as given.

Readers of products call :func:`require_current` before they read, so no command scores,
renders or exports old matches against new tracks; the message names the command that
brings the product up to date.

Examples
--------
>>> # s: a session whose tracks were rebuilt after matching
>>> # stale_inputs(s, "matches") -> [("matches", "tracks", 1, 2)]
"""

from __future__ import annotations

__all__ = ["producing_stage", "stale_inputs", "require_current", "COMMANDS"]

#: stage -> the command that re-runs it (``{s}``: the session folder)
COMMANDS = {
    "keying": "workbench run {s} --from keying",
    "reconstruct": "workbench reconstruct {s}",
    "match": "workbench match {s}",
    "evaluate": "workbench evaluate {s}",
    "render": "workbench run {s} --out DIR",
}


def producing_stage(session, name: str) -> str | None:
    """The stage whose record wrote the current version of ``name`` (None if none did)."""
    if not session.has(name):
        return None
    v = session.version(name)
    for stage, rec in session.stages.items():
        outs = rec.get("outputs", {}) if isinstance(rec, dict) else {}
        if outs.get(name) == v:
            return stage
    return None


def stale_inputs(session, name: str, _seen: frozenset = frozenset()) -> list[tuple[str, str, int, int | None]]:
    """Why ``name`` is stale: ``(product, input, version read, version now)`` for each changed input.

    Follows the inputs upstream: matches made from current tracks that were carved from
    replaced mattes are stale too. ``version now`` is None when the input is gone. Empty
    when ``name`` is current (or no stage made it).

    Also checks the matches' own record of the tracks they were made from
    (``tracks_version``), which sessions older than the stage records hold.
    """
    if name in _seen:
        return []
    stage = producing_stage(session, name)
    out = []
    if name == "matches":
        try:
            made = session.json("matches").get("tracks_version")
        except Exception:  # noqa: BLE001 - an unreadable product is its reader's error to report
            made = None
        if made is not None and session.has("tracks") and int(made) != session.version("tracks"):
            out.append(("matches", "tracks", int(made), session.version("tracks")))
    if stage is None:
        return out
    for inp, v in session.stages[stage].get("inputs", {}).items():
        now = session.version(inp) if session.has(inp) else None
        if now != v:
            if not any(o[1] == inp for o in out):
                out.append((name, inp, int(v), now))
        else:
            out.extend(stale_inputs(session, inp, _seen | {name}))
    return out


def require_current(session, name: str, command: str, *, hint: str | None = None) -> None:
    """Raise :class:`~workbench.errors.StaleError` unless product ``name`` is current.

    Parameters
    ----------
    session : Session
    name : str
        The product about to be read (``matches``, ``tracks``, ``judge`` ...).
    command : str
        The command that wants it (for the message), e.g. ``"evaluate"``.
    hint : str, optional
        Another way out, added to the message (e.g. ``evaluate --rematch``).

    Raises
    ------
    StaleError
        Naming the session file, the product, the input that changed (version read, version
        now) and the command to run first.
    """
    from workbench.errors import StaleError

    why = stale_inputs(session, name)
    if not why:
        return
    product, inp, v, now = why[0]
    stage = producing_stage(session, product) or {"matches": "match", "tracks": "reconstruct"}.get(product, "run")
    fix = COMMANDS.get(stage, "workbench run {s}").format(s=session.path)
    now_s = f"v{now}" if now is not None else "gone"
    msg = (f"{command}: product '{name}' is stale: '{product}' was made from '{inp}' v{v}, the session now holds "
           f"'{inp}' {now_s}; run `{fix}` first")
    if hint:
        msg += f" (or {hint})"
    raise StaleError(session.session_file, msg)
