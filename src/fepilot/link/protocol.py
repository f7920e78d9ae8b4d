"""The operator link's wire formats, as a pure incremental parser (no sockets, no clocks).

Two protocols share the robot's port; the first significant byte of a connection decides:

* **byte** (the authors' format): one ASCII byte per command, ``F`` / ``L`` / ``R`` / ``S``,
  no framing, typically one byte per camera frame. Whitespace (space, tab, CR, LF) is ignored
  so that ``nc`` can be used by hand. Any other byte is *invalid*.
* **json**: one JSON object per line (LF terminated, UTF-8), starting with ``{``::

      {"preference": "F", "seq": 12, "t": 1718000000.25, "token": "secret", "operator": "ana"}\n

  ``preference`` is required (``F``, ``L``, ``R``, ``S``, ``none`` or a long name);
  ``operator`` (optional, 1–64 printable characters) names who sends it, so that several
  people can drive together (``--operators shared``) and each keeps their own trust;
  ``robot`` (optional, an integer >= 0; default 0) names the robot it drives
  (``fepilot serve --robots N``);
  ``seq`` (int >= 0) and ``t`` (sender's clock, seconds) are optional; a message whose ``seq``
  is not larger than the last one accepted on the connection is *stale* and dropped;
  ``token`` is checked when the server has one. ``{"type": "ping"}`` is a keep-alive that
  changes nothing. A line longer than ``max_line`` bytes is invalid and discarded up to its
  end, so memory stays bounded whatever arrives.

The parser is fed arbitrary chunks (a stream split at any byte boundary gives the same events)
and returns :class:`Event` objects; what an invalid input *means* (Stop by default, as the
authors' robot treats an unknown command) is decided here through ``on_invalid``.
"""

from __future__ import annotations

import hmac
import json
import math
from dataclasses import dataclass
from enum import StrEnum

from fepilot.rover.preferences import Preference

__all__ = ["BYTE_COMMANDS", "Event", "EventKind", "LinkParser", "ParserConfig"]

#: The authors' command bytes.
BYTE_COMMANDS: dict[int, Preference] = {
    ord("F"): Preference.FORWARD,
    ord("L"): Preference.LEFT,
    ord("R"): Preference.RIGHT,
    ord("S"): Preference.STOP,
}
_WHITESPACE = frozenset(b" \t\r\n")


class EventKind(StrEnum):
    """What the parser found in the stream."""

    PREFERENCE = "preference"  # a valid command (or an invalid one mapped by on_invalid)
    KEEPALIVE = "keepalive"  # a JSON ping: the sender is alive, nothing changes
    INVALID = "invalid"  # logged; carries the mapped preference or None (ignored)
    STALE = "stale"  # a JSON message with a non-increasing seq: dropped
    AUTH_FAILED = "auth_failed"  # wrong or missing token: the server closes the connection


@dataclass(frozen=True)
class Event:
    """One parsed item of the stream.

    Attributes
    ----------
    kind : EventKind
    preference : Preference or None
        The preference to submit (for ``PREFERENCE``, and for ``INVALID`` when ``on_invalid``
        maps it to one), else None.
    detail : str
        A human-readable reason (for logs), empty for valid commands.
    seq : int or None
        The JSON sequence number, if any.
    t : float or None
        The sender's timestamp, if any.
    operator : str or None
        The JSON ``operator`` name, if any.
    robot : int or None
        The JSON ``robot`` index, if any.
    """

    kind: EventKind
    preference: Preference | None = None
    detail: str = ""
    seq: int | None = None
    t: float | None = None
    operator: str | None = None
    robot: int | None = None


@dataclass(frozen=True)
class ParserConfig:
    """Settings of :class:`LinkParser`.

    Attributes
    ----------
    on_invalid : Preference or None
        What an unknown byte or malformed message is treated as: a preference to apply
        (default ``STOP``, as the authors do) or None to ignore it (keep the last one).
    max_line : int
        Longest JSON line accepted, in bytes (the buffer never holds more).
    token : str or None
        Shared secret a JSON message must carry; with a token, the byte protocol (which
        cannot carry one) is refused.
    """

    on_invalid: Preference | None = Preference.STOP
    max_line: int = 4096
    token: str | None = None

    def __post_init__(self) -> None:
        if self.on_invalid is not None:
            object.__setattr__(self, "on_invalid", Preference.parse(self.on_invalid))
        if not isinstance(self.max_line, int) or self.max_line < 64:
            raise ValueError(f"max_line must be an int >= 64, got {self.max_line!r}")
        if self.token is not None and (not isinstance(self.token, str) or not self.token):
            raise ValueError("token must be a non-empty string or None")


_KNOWN_KEYS = frozenset({"preference", "seq", "t", "token", "type", "operator", "robot"})
_MAX_OPERATOR = 64


class LinkParser:
    """Incremental parser of one connection's byte stream.

    Parameters
    ----------
    config : ParserConfig, optional

    Examples
    --------
    >>> p = LinkParser()
    >>> [e.preference.value for e in p.feed(b"FFL")]
    ['F', 'F', 'L']
    """

    def __init__(self, config: ParserConfig | None = None) -> None:
        self.config = config if config is not None else ParserConfig()
        self.mode: str | None = None  # "byte" | "json" once detected
        self._buf = bytearray()
        self._discarding = False  # inside an over-long line, skipping to its LF
        self._last_seq: int | None = None

    # -- helpers -------------------------------------------------------------------------
    def _invalid(self, detail: str) -> Event:
        return Event(EventKind.INVALID, self.config.on_invalid, detail)

    def feed(self, data: bytes) -> list[Event]:
        """Consume a chunk of the stream and return the events it completes.

        Parameters
        ----------
        data : bytes
            Any number of bytes, split anywhere.

        Returns
        -------
        list of Event
        """
        events: list[Event] = []
        view = memoryview(bytes(data))
        i = 0
        if self.mode is None:
            while i < len(view) and view[i] in _WHITESPACE:
                i += 1
            if i == len(view):
                return events
            self.mode = "json" if view[i] == ord("{") else "byte"
            if self.mode == "byte" and self.config.token is not None:
                events.append(Event(EventKind.AUTH_FAILED, None, "the byte protocol carries no "
                                    "token; this server requires one (use the JSON protocol)"))
                return events
        if self.mode == "byte":
            self._feed_bytes(view[i:], events)
        else:
            self._feed_json(view[i:], events)
        return events

    def _feed_bytes(self, view: memoryview, events: list[Event]) -> None:
        for b in view:
            pref = BYTE_COMMANDS.get(b)
            if pref is not None:
                events.append(Event(EventKind.PREFERENCE, pref))
            elif b not in _WHITESPACE:
                events.append(self._invalid(f"unknown command byte 0x{b:02x}"))

    def _feed_json(self, view: memoryview, events: list[Event]) -> None:
        data = view.tobytes()
        start = 0
        while start < len(data):
            nl = data.find(b"\n", start)
            end = len(data) if nl < 0 else nl
            if self._discarding:
                if nl >= 0:
                    self._discarding = False
                start = end + 1
                continue
            room = self.config.max_line - len(self._buf)
            if end - start > room:
                self._buf.clear()
                self._discarding = nl < 0
                events.append(self._invalid(f"line longer than {self.config.max_line} bytes"))
                start = end + 1
                continue
            self._buf += data[start:end]
            if nl < 0:
                break
            line = bytes(self._buf)
            self._buf.clear()
            start = nl + 1
            if line.strip():
                events.append(self._message(line))
        return None

    def _message(self, line: bytes) -> Event:
        try:
            obj = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            return self._invalid(f"malformed JSON: {type(exc).__name__}")
        if not isinstance(obj, dict):
            return self._invalid("a message must be a JSON object")
        token = self.config.token
        if token is not None:
            got = obj.get("token")
            if not isinstance(got, str) or not hmac.compare_digest(got.encode(), token.encode()):
                return Event(EventKind.AUTH_FAILED, None, "missing or wrong token")
        unknown = sorted(set(map(str, obj)) - _KNOWN_KEYS)
        if unknown:
            return self._invalid(f"unknown key {unknown[0]!r}")
        kind = obj.get("type", "command")
        if kind == "ping":
            return Event(EventKind.KEEPALIVE)
        if kind != "command":
            return self._invalid(f"unknown message type {kind!r}")
        seq = obj.get("seq")
        if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int) or seq < 0):
            return self._invalid("seq must be an integer >= 0")
        t = obj.get("t")
        if t is not None and (
            isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t)
        ):
            return self._invalid("t must be a finite number")
        operator = obj.get("operator")
        if operator is not None and not (
            isinstance(operator, str) and 0 < len(operator) <= _MAX_OPERATOR
            and operator.isprintable() and operator.strip() == operator
        ):
            return self._invalid(f"operator must be 1-{_MAX_OPERATOR} printable characters "
                                 "without surrounding spaces")
        robot = obj.get("robot")
        if robot is not None and (isinstance(robot, bool) or not isinstance(robot, int)
                                  or not 0 <= robot < 64):
            return self._invalid("robot must be an integer in 0..63")
        if "preference" not in obj:
            return self._invalid("missing key 'preference'")
        try:
            pref = Preference.parse(obj["preference"])
        except ValueError:
            return self._invalid(f"unknown preference {str(obj['preference'])[:32]!r}")
        if seq is not None:
            if self._last_seq is not None and seq <= self._last_seq:
                return Event(EventKind.STALE, None, f"seq {seq} <= {self._last_seq}", seq)
            self._last_seq = seq
        return Event(EventKind.PREFERENCE, pref, "", seq, None if t is None else float(t),
                     operator, robot)
