"""Thread-safe publication of the live state and of camera frames to any number of viewers.

The control loop and the camera thread *publish*; viewers (the console's HTTP handlers, the
benchmarks) *read* the latest item or subscribe a callback. Publishing never waits for a
viewer: callbacks must be cheap (the console's only schedules work on its event loop), and a
failing callback is dropped rather than allowed to stop the robot.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, TypeVar

log = logging.getLogger("fepilot.live")

T = TypeVar("T")


class Board(Generic[T]):
    """The latest published item, a version counter and change callbacks.

    Parameters
    ----------
    initial : T
        The item before the first publication.
    history : int
        How many past items :meth:`history` keeps (0: none).
    """

    def __init__(self, initial: T, history: int = 0) -> None:
        self._cond = threading.Condition()
        self._item = initial
        self._version = 0
        self._history: deque[T] = deque(maxlen=max(1, history))
        self._keep_history = history > 0
        self._listeners: list[Callable[[T, int], None]] = []

    def publish(self, item: T) -> int:
        """Make ``item`` the latest; returns its version (1, 2, ...)."""
        with self._cond:
            self._item = item
            self._version += 1
            version = self._version
            if self._keep_history:
                self._history.append(item)
            self._cond.notify_all()
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(item, version)
            except Exception:  # a viewer's fault never reaches the publisher
                log.exception("board listener failed; removing it")
                self.unsubscribe(fn)
        return version

    def latest(self) -> tuple[T, int]:
        """(item, version) of the latest publication."""
        with self._cond:
            return self._item, self._version

    def wait(self, version: int, timeout: float | None = None) -> tuple[T, int]:
        """Block until a version newer than ``version`` exists (or ``timeout`` s pass)."""
        with self._cond:
            self._cond.wait_for(lambda: self._version > version, timeout)
            return self._item, self._version

    def history(self) -> list[T]:
        """The kept past items, oldest first."""
        with self._cond:
            return list(self._history)

    def clear_history(self) -> None:
        """Forget the kept past items."""
        with self._cond:
            self._history.clear()

    def subscribe(self, fn: Callable[[T, int], None]) -> None:
        """Call ``fn(item, version)`` after each publication (from the publishing thread)."""
        with self._cond:
            self._listeners.append(fn)

    def unsubscribe(self, fn: Callable[[T, int], None]) -> None:
        """Stop calling ``fn`` (no error if it was not subscribed)."""
        with self._cond:
            if fn in self._listeners:
                self._listeners.remove(fn)


def jsonable(value: Any) -> Any:
    """Floats that JSON can carry: NaN and infinities become None (recursively)."""
    if isinstance(value, float):
        return value if value == value and abs(value) != float("inf") else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value
