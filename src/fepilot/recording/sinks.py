"""Where the drive loop's records go: one interface, any number of recorders.

:class:`RecordSink` is what :class:`fepilot.drive.loop.DriveLoop` calls for every pose,
preference, command, policy, model prediction, camera frame and safety event;
:class:`~fepilot.recording.mcap.McapLog` (a file) and
:class:`~fepilot.recording.foxglove.FoxgloveLive` (a live Foxglove stream) implement it, and
:class:`Sinks` forwards each record to several of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from numpy.typing import ArrayLike

from fepilot.recording.mcap import TOPICS

__all__ = ["RecordSink", "Sinks", "fan_out"]


class RecordSink(Protocol):
    """A recorder of a run's messages; times ``t`` are seconds (>= 0) on the run's log clock."""

    def lane_pose(self, t: float, d: float, phi: float, *,
                  topic: str = TOPICS["lane_pose"]) -> None:
        """A lane pose (d m, phi rad); non-finite values are recorded as null."""
        ...

    def command(self, t: float, v: float, omega: float, *, barrier: bool | None = None) -> None:
        """The command (v m/s, omega rad/s) sent to the robot."""
        ...

    def preference(self, t: float, pref: object) -> None:
        """The preference in force (a ``Preference`` or its wire symbol)."""
        ...

    def policy(self, t: float, actions: ArrayLike, probs: ArrayLike, *,
               chosen: tuple[float, float] | None = None, barrier: bool | None = None,
               heatmap: bool = True) -> None:
        """pi*(u|x): ``actions`` (M, 2) as (v, omega), ``probs`` (M,)."""
        ...

    def env_model(self, t: float, pred: tuple[float, float],
                  theta: Mapping[str, float]) -> None:
        """The environment model's prediction (d', phi') and parameters ``theta_*``."""
        ...

    def operators(self, t: float, operators: Sequence[Mapping[str, Any]],
                  veto: Sequence[str] = ()) -> None:
        """The operators present with their trust, and who vetoed with a Stop."""
        ...

    def jpeg(self, t: float, data: bytes, *, topic: str = TOPICS["image"],
             frame_id: str = "camera") -> None:
        """A JPEG camera frame."""
        ...

    def log(self, t: float, message: str, *, level: str = "info",
            name: str = "fepilot") -> None:
        """An event (``level``: debug, info, warning, error, fatal)."""
        ...


class Sinks:
    """Several recorders as one: each record goes to every sink, in order.

    Parameters
    ----------
    *sinks : RecordSink
        The recorders (e.g. an :class:`~fepilot.recording.mcap.McapLog` and a
        :class:`~fepilot.recording.foxglove.FoxgloveLive`).
    """

    def __init__(self, *sinks: RecordSink) -> None:
        self.sinks: tuple[RecordSink, ...] = sinks

    def lane_pose(self, t: float, d: float, phi: float, *,
                  topic: str = TOPICS["lane_pose"]) -> None:
        """Forward a lane pose."""
        for s in self.sinks:
            s.lane_pose(t, d, phi, topic=topic)

    def command(self, t: float, v: float, omega: float, *, barrier: bool | None = None) -> None:
        """Forward a command."""
        for s in self.sinks:
            s.command(t, v, omega, barrier=barrier)

    def preference(self, t: float, pref: object) -> None:
        """Forward the preference in force."""
        for s in self.sinks:
            s.preference(t, pref)

    def policy(self, t: float, actions: ArrayLike, probs: ArrayLike, *,
               chosen: tuple[float, float] | None = None, barrier: bool | None = None,
               heatmap: bool = True) -> None:
        """Forward the policy over the action grid."""
        for s in self.sinks:
            s.policy(t, actions, probs, chosen=chosen, barrier=barrier, heatmap=heatmap)

    def env_model(self, t: float, pred: tuple[float, float],
                  theta: Mapping[str, float]) -> None:
        """Forward the environment model's prediction and parameters."""
        for s in self.sinks:
            s.env_model(t, pred, theta)

    def operators(self, t: float, operators: Sequence[Mapping[str, Any]],
                  veto: Sequence[str] = ()) -> None:
        """Forward the operators present and the veto."""
        for s in self.sinks:
            s.operators(t, operators, veto)

    def jpeg(self, t: float, data: bytes, *, topic: str = TOPICS["image"],
             frame_id: str = "camera") -> None:
        """Forward a camera frame."""
        for s in self.sinks:
            s.jpeg(t, data, topic=topic, frame_id=frame_id)

    def log(self, t: float, message: str, *, level: str = "info",
            name: str = "fepilot") -> None:
        """Forward an event."""
        for s in self.sinks:
            s.log(t, message, level=level, name=name)


def fan_out(*sinks: RecordSink | None) -> RecordSink | None:
    """The sinks given (Nones left out) as one: None, the only one, or a :class:`Sinks`."""
    present = [s for s in sinks if s is not None]
    if not present:
        return None
    return present[0] if len(present) == 1 else Sinks(*present)
