"""Parameter records: a parameter added later leaves the records made before it current."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from workbench.reconstruct.cvh import CVHParams
from workbench.reconstruct.run import ReconstructParams
from workbench.records import record_doc
from workbench.session import open_session
from workbench.synth.generate import SynthParams


@dataclasses.dataclass(frozen=True)
class _Inner:
    a: int = 1
    late: float = 0.5
    RECORDED_WHEN_SET: ClassVar[dict] = {"late": 0.5}


@dataclasses.dataclass(frozen=True)
class _Outer:
    inner: _Inner = _Inner()
    items: tuple = (_Inner(late=2.0),)
    flag: bool = False
    RECORDED_WHEN_SET: ClassVar[dict] = {"flag": False}


def test_record_doc_leaves_late_fields_out_at_their_default_only():
    assert record_doc(_Outer()) == {"inner": {"a": 1}, "items": ({"a": 1, "late": 2.0},)}
    assert record_doc(_Outer(flag=True, inner=_Inner(late=0.7))) == {
        "inner": {"a": 1, "late": 0.7}, "items": ({"a": 1, "late": 2.0},), "flag": True}
    assert record_doc(3) == 3


def _older(doc: dict, *keys) -> dict:
    return {k: v for k, v in doc.items() if k not in keys}


def test_the_records_of_before_the_late_fields_stay_current(tiny_session):
    """A reconstruct record of session 10 (before ``fault_min_frames``, with ``keyed_overrule``
    unrecorded) is current while the new fields have the value it implies; a synthesis document
    of before ``footage_codec`` equals today's at the default."""
    old = dataclasses.asdict(ReconstructParams(cvh=CVHParams(fault_min_frames=1)))
    old = _older(old, "keyed_overrule")
    old["cvh"] = _older(old["cvh"], "fault_min_frames")
    old["exclude"] = list(old["exclude"])
    s = open_session(tiny_session(frames=2, footage=False, copy=True))
    s.record_stage("reconstruct", old, inputs=["mattes"])
    then = ReconstructParams(cvh=CVHParams(fault_min_frames=1))
    assert s.stage_current("reconstruct", then.as_dict(), ["mattes"])
    # a value other than the implied one is recorded: the stage is due (the default
    # fault_min_frames, 3, changes what is found, so a record of before it is due)
    assert not s.stage_current("reconstruct", dataclasses.replace(then, keyed_overrule=True).as_dict(), ["mattes"])
    assert not s.stage_current("reconstruct", ReconstructParams().as_dict(), ["mattes"])
    assert ReconstructParams().as_dict()["cvh"]["fault_min_frames"] == 3
    assert record_doc(SynthParams()) == _older(dataclasses.asdict(SynthParams()), "footage_codec")
    assert record_doc(SynthParams(footage_codec="ffv1"))["footage_codec"] == "ffv1"
