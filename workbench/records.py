"""Parameter records: a parameter dataclass as the document a stage or a cache records.

A session's stage record (:meth:`~workbench.session.model.Session.stage_current`), the
demo's cached synthesis and a study condition's cached session are reused when the
recorded document equals the wanted one. A parameter added to a class later would make
every document recorded before it differ, and so re-run every existing session's stage
(a match's carve takes minutes) although its default changes nothing. A class maps such
fields to the value the records made before them imply (the behaviour of then) in
``RECORDED_WHEN_SET`` (a ``ClassVar`` dict): :func:`record_doc` leaves a field out while it
holds that value, so older records stay current, and records it otherwise (a new default
that changes the behaviour included: then the older records are due).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

__all__ = ["record_doc"]


def record_doc(obj: Any) -> Any:
    """``dataclasses.asdict(obj)``, less the late fields (``RECORDED_WHEN_SET``) at their implied value.

    Nested dataclasses (in fields, lists, tuples and dicts) are treated the same way,
    each with its own class's ``RECORDED_WHEN_SET``.

    Parameters
    ----------
    obj : dataclass instance, or any value

    Returns
    -------
    dict, or a deep copy of ``obj`` when it is no dataclass instance
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        late = getattr(type(obj), "RECORDED_WHEN_SET", {})
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.name in late and value == late[f.name]:
                continue
            out[f.name] = record_doc(value)
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(record_doc(v) for v in obj)
    if isinstance(obj, dict):
        return {k: record_doc(v) for k, v in obj.items()}
    return copy.deepcopy(obj)
