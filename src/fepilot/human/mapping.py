"""Finger states -> preference: the authors' table plus a flat palm, configurable; smoothing.

The authors' code: fist (0,0,0,0,0) -> Forward; open palm (1,1,1,1,1) -> Stop; thumb only
(1,0,0,0,0) -> Left; pinky only (0,0,0,0,1) -> Right; any other tuple -> no command
(``NONE``); no hand visible -> Stop (or, as a setting, keep the last command). The default
here adds (0,1,1,1,1) -> Stop: a flat palm with the four fingers extended means Stop whatever
the thumb does (spread, or folded across the palm as in ASL "B").
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field

from fepilot.core.config import check_keys
from fepilot.human.hand import FingerStates
from fepilot.rover.preferences import Preference

__all__ = ["AUTHORS_MAPPING", "DEFAULT_MAPPING", "CommandSmoother", "GestureMapping"]

Bits = tuple[int, int, int, int, int]

#: The authors' table, (thumb, index, middle, ring, pinky) -> command.
AUTHORS_MAPPING: dict[Bits, Preference] = {
    (0, 0, 0, 0, 0): Preference.FORWARD,
    (1, 1, 1, 1, 1): Preference.STOP,
    (1, 0, 0, 0, 0): Preference.LEFT,
    (0, 0, 0, 0, 1): Preference.RIGHT,
}

#: The default: the authors' table, and a flat palm is Stop with the thumb folded too.
DEFAULT_MAPPING: dict[Bits, Preference] = {**AUTHORS_MAPPING, (0, 1, 1, 1, 1): Preference.STOP}


def _bits(key: object) -> Bits:
    if isinstance(key, str):
        s = key.replace(",", "").replace(" ", "")
        if len(s) == 5 and set(s) <= {"0", "1"}:
            return tuple(int(c) for c in s)  # type: ignore[return-value]
    elif isinstance(key, tuple | list) and len(key) == 5 and all(v in (0, 1) for v in key):
        return tuple(int(v) for v in key)  # type: ignore[return-value]
    raise ValueError(f"a finger tuple is five 0/1 values (thumb..pinky) like '10000', "
                     f"got {key!r}")


@dataclass(frozen=True)
class GestureMapping:
    """How finger states become a preference.

    Attributes
    ----------
    table : mapping of 5-tuples of 0/1 to Preference
        Finger tuples that mean a command (keys may be given as strings like ``"10000"``);
        default :data:`DEFAULT_MAPPING`.
    other : Preference
        What any tuple not in ``table`` means (default ``NONE``: no command).
    no_hand : {"stop", "keep"}
        With no hand visible: Stop (the authors), or keep the last command.
    """

    table: Mapping[Bits, Preference] = field(default_factory=lambda: dict(DEFAULT_MAPPING))
    other: Preference = Preference.NONE
    no_hand: str = "stop"

    def __post_init__(self) -> None:
        table = {_bits(k): Preference.parse(v) for k, v in dict(self.table).items()}
        object.__setattr__(self, "table", table)
        object.__setattr__(self, "other", Preference.parse(self.other))
        if self.no_hand not in ("stop", "keep"):
            raise ValueError(f"no_hand must be 'stop' or 'keep', got {self.no_hand!r}")

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> GestureMapping:
        """Build from a TOML/JSON-like mapping; an unknown key is an error naming it."""
        check_keys(cls, values, known=("table", "other", "no_hand"))
        return cls(**values)  # type: ignore[arg-type]

    def command(self, fingers: FingerStates | None) -> Preference | None:
        """The command of one frame; None means "no hand, keep the last" (``no_hand='keep'``)."""
        if fingers is None:
            return Preference.STOP if self.no_hand == "stop" else None
        return self.table.get(fingers.as_bits(), self.other)


class CommandSmoother:
    """Majority vote over the last ``window`` frames, with hysteresis.

    The output switches to a command only once it holds at least ``min_votes`` of the last
    ``window`` frames (``min_votes`` > window / 2, so at most one command qualifies); a single
    misread frame therefore never flips it. ``None`` inputs (no hand, keep) do not vote.

    Parameters
    ----------
    window : int
        Frames remembered (>= 1).
    min_votes : int or None
        Votes needed to switch (default: a strict majority, window // 2 + 1).
    initial : Preference
        The output before any command qualifies (default Stop).
    """

    def __init__(self, window: int = 5, min_votes: int | None = None,
                 initial: Preference = Preference.STOP) -> None:
        if not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        votes = window // 2 + 1 if min_votes is None else min_votes
        if not isinstance(votes, int) or not window / 2 < votes <= window:
            raise ValueError(f"min_votes must be an int in ({window / 2}, {window}], got {votes!r}")
        self.window, self.min_votes = window, votes
        self._hist: deque[Preference] = deque(maxlen=window)
        self.output = Preference.parse(initial)

    def update(self, command: Preference | None) -> Preference:
        """Add one frame's command (None: no vote) and return the smoothed command."""
        if command is not None:
            self._hist.append(command)
            best, n = Counter(self._hist).most_common(1)[0]
            if n >= self.min_votes:
                self.output = best
        return self.output

    def reset(self, initial: Preference = Preference.STOP) -> None:
        """Forget the history."""
        self._hist.clear()
        self.output = initial
