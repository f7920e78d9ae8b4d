"""The keyboard operator: key presses -> preferences, for an operator without a webcam.

Arrows or WASD: Up/W Forward, Left/A Left, Right/D Right, Down/S or Space Stop; N releases the
robot to its own task (``NONE``); Q, Esc or Ctrl-C quits. :class:`KeyDecoder` turns the raw
bytes a terminal sends (including the escape sequences of the arrow keys, in both the
``ESC [ A`` and the application-mode ``ESC O A`` forms, split across reads anywhere) into
:class:`Key` events; it knows nothing of terminals or sockets.
"""

from __future__ import annotations

from dataclasses import dataclass

from fepilot.rover.preferences import Preference

__all__ = ["KEYMAP", "Key", "KeyDecoder"]

#: Key name -> preference.
KEYMAP: dict[str, Preference] = {
    "up": Preference.FORWARD, "w": Preference.FORWARD,
    "left": Preference.LEFT, "a": Preference.LEFT,
    "right": Preference.RIGHT, "d": Preference.RIGHT,
    "down": Preference.STOP, "s": Preference.STOP, "space": Preference.STOP,
    "n": Preference.NONE,
}
_QUIT = {"q", "ctrl-c", "ctrl-d", "esc"}
_ARROWS = {ord("A"): "up", ord("B"): "down", ord("C"): "right", ord("D"): "left"}


@dataclass(frozen=True)
class Key:
    """One decoded key: its name, the preference it means (or None) and whether it quits."""

    name: str
    preference: Preference | None
    quit: bool = False


def _key(name: str) -> Key:
    return Key(name, KEYMAP.get(name), name in _QUIT)


class KeyDecoder:
    """Incremental decoder of terminal input.

    A lone ESC is reported as ``esc`` only when :meth:`flush` is called (after a short idle
    time, as terminals do), since it may begin an arrow sequence.
    """

    def __init__(self) -> None:
        self._pending = bytearray()

    def feed(self, data: bytes) -> list[Key]:
        """Decode a chunk; returns the completed keys (unknown keys have no preference)."""
        out: list[Key] = []
        buf = self._pending + data
        i = 0
        while i < len(buf):
            b = buf[i]
            if b == 0x1B:
                if i + 1 >= len(buf):
                    break  # maybe the start of a sequence: wait
                if buf[i + 1] in (ord("["), ord("O")):
                    j = i + 2
                    while j < len(buf) and not 0x40 <= buf[j] <= 0x7E:
                        j += 1  # parameters, e.g. ESC [ 1 ; 5 A
                    if j >= len(buf):
                        if j - i > 16:  # garbage, not a sequence
                            i = j
                            continue
                        break
                    name = _ARROWS.get(buf[j])
                    out.append(_key(name) if name else Key("unknown", None))
                    i = j + 1
                    continue
                out.append(_key("esc"))
                i += 1
                continue
            if b == 0x03:
                out.append(_key("ctrl-c"))
            elif b == 0x04:
                out.append(_key("ctrl-d"))
            elif b == 0x20:
                out.append(_key("space"))
            elif 0x21 <= b <= 0x7E:
                out.append(_key(chr(b).lower()))
            i += 1
        self._pending = bytearray(buf[i:])
        return out

    def flush(self) -> list[Key]:
        """Report a pending lone ESC (call after the input has been idle briefly)."""
        if self._pending == b"\x1b":
            self._pending.clear()
            return [_key("esc")]
        self._pending.clear()
        return []
