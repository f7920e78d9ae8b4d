"""Human preferences and the intention-encoding routine's u_ref (Sec. "Control Pipeline").

Left, Right, Forward and Stop map onto u_ref = [0, omega_ref], [0, -omega_ref], [v_ref, 0] and
[0, 0]. ``NONE`` means no human input yet: q(u|x) is uniform and the agent follows its own task.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

_ALIASES: dict[str, str] = {
    "f": "F",
    "forward": "F",
    "l": "L",
    "left": "L",
    "r": "R",
    "right": "R",
    "s": "S",
    "stop": "S",
    "none": "none",
    "": "none",
}


class Preference(StrEnum):
    """A preference as the operator sends it (its value is the wire symbol)."""

    FORWARD = "F"
    LEFT = "L"
    RIGHT = "R"
    STOP = "S"
    NONE = "none"

    @classmethod
    def parse(cls, value: object) -> Preference:
        """Parse ``"F"``, ``"forward"``, ``"none"``, ... or a ``Preference``.

        Raises
        ------
        ValueError
            If ``value`` names no preference.
        """
        if isinstance(value, Preference):
            return value
        if isinstance(value, str):
            key = _ALIASES.get(value.strip().lower())
            if key is not None:
                return cls(key)
        raise ValueError(
            f"unknown preference {value!r}: expected one of F, L, R, S, none "
            "(or forward, left, right, stop)"
        )

    @property
    def label(self) -> str:
        """A human-readable name: ``"Forward"``, ..., ``"none"``."""
        return {"F": "Forward", "L": "Left", "R": "Right", "S": "Stop", "none": "none"}[self.value]


def u_ref_of(preference: Preference, v_ref: float, omega_ref: float) -> NDArray[np.float64]:
    """The desired input u_ref = [v, omega] of a preference (paper, Sec. "Control Pipeline").

    ``NONE`` has no u_ref; it returns [0, 0] (unused: its q(u|x) is uniform).
    """
    table = {
        Preference.FORWARD: (v_ref, 0.0),
        Preference.LEFT: (0.0, omega_ref),
        Preference.RIGHT: (0.0, -omega_ref),
        Preference.STOP: (0.0, 0.0),
        Preference.NONE: (0.0, 0.0),
    }
    return np.array(table[preference], dtype=np.float64)
