"""The finger-tuple table and the smoothing window."""

from __future__ import annotations

import pytest

from fepilot.human.hand import FingerStates
from fepilot.human.mapping import AUTHORS_MAPPING, CommandSmoother, GestureMapping
from fepilot.rover.preferences import Preference

P = Preference


def fs(s: str) -> FingerStates:
    return FingerStates(*(c == "1" for c in s))


def test_authors_table_is_the_default() -> None:
    m = GestureMapping()
    assert [m.command(fs(b)) for b in ("00000", "11111", "10000", "00001", "01100")] == [
        P.FORWARD, P.STOP, P.LEFT, P.RIGHT, P.NONE]
    assert m.command(None) is P.STOP
    assert GestureMapping(no_hand="keep").command(None) is None
    assert len(AUTHORS_MAPPING) == 4


def test_mapping_is_configurable() -> None:
    m = GestureMapping.from_dict({"table": {"01000": "F", "01100": "L"}, "other": "S"})
    assert m.command(fs("01000")) is P.FORWARD and m.command(fs("01100")) is P.LEFT
    assert m.command(fs("00000")) is P.STOP
    for bad in ({"table": {"0100": "F"}}, {"table": {"01000": "go"}}, {"no_hand": "halt"},
                {"colour": 1}):
        with pytest.raises(ValueError):
            GestureMapping.from_dict(bad)


def test_single_misread_frame_does_not_flip() -> None:
    sm = CommandSmoother(window=5)
    seq = [P.FORWARD] * 6 + [P.LEFT] + [P.FORWARD] * 3 + [P.LEFT] * 5
    out = [sm.update(c) for c in seq]
    assert out[:2] == [P.STOP, P.STOP]  # not yet a majority
    assert out[2:10] == [P.FORWARD] * 8  # the lone LEFT (index 6) is voted down
    assert out[-1] is P.LEFT and out.index(P.LEFT) == 12  # three of five switch it


def test_none_inputs_do_not_vote() -> None:
    sm = CommandSmoother(window=3)
    for c in (P.RIGHT, P.RIGHT, None, None, None):
        out = sm.update(c)
    assert out is P.RIGHT


def test_smoother_validation() -> None:
    for w, v in ((0, None), (4, 2), (3, 4)):
        with pytest.raises(ValueError):
            CommandSmoother(w, v)
