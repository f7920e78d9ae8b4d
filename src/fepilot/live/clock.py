"""A deadline-based periodic scheduler on ``time.perf_counter`` and its timing statistics."""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

#: The last part of a wait is spent polling the clock: a timed sleep can wake late by several
#: ms on a loaded machine (timer wake-ups were seen 4 ms late here), a short poll (3 % of a
#: 0.2 s period) does not.
_SPIN_S = 0.006


class Ticker:
    """Wakes at t0 + k * period (deadlines, not sleeps: no drift accumulates).

    Parameters
    ----------
    period : float
        Seconds between ticks.
    stop : threading.Event
        Setting it ends any wait early.
    keep : int
        How many tick times to keep for :meth:`stats`.
    """

    def __init__(self, period: float, stop: threading.Event, keep: int = 3000) -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period!r}")
        self.period = float(period)
        self._stop = stop
        self._next: float | None = None
        self.ticks: deque[float] = deque(maxlen=keep)
        self.overruns = 0  # deadlines missed by more than a whole period (skipped)

    def reset(self) -> None:
        """Start a fresh schedule at the next :meth:`wait` (after a pause)."""
        self._next = None
        self.ticks.clear()

    def clear_stats(self) -> None:
        """Forget the kept tick times (the schedule itself goes on)."""
        self.ticks.clear()

    def wait(self) -> float | None:
        """Sleep until the next deadline; returns the wake-up time, or None if stopped."""
        if self._next is None:
            self._next = time.perf_counter()
        deadline = self._next
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            if remaining > _SPIN_S:
                if self._stop.wait(remaining - _SPIN_S):
                    return None
            # else: poll the clock until the deadline
        if self._stop.is_set():
            return None
        now = time.perf_counter()
        self.ticks.append(now)
        self._next = deadline + self.period
        if now - self._next > 0:  # more than a period late: skip, do not burst
            self.overruns += 1
            self._next = now + self.period
        return now

    def stats(self) -> dict[str, float | int | None]:
        """Period statistics over the kept ticks, in milliseconds.

        ``jitter_*`` are the absolute deviations |period - nominal|.
        """
        t = np.asarray(self.ticks, dtype=np.float64)
        if t.size < 3:
            return {"n": int(max(t.size - 1, 0)), "period_mean_ms": None, "period_std_ms": None,
                    "jitter_mean_ms": None, "jitter_p50_ms": None, "jitter_p99_ms": None,
                    "jitter_max_ms": None,
                    "overruns": self.overruns}
        periods = np.diff(t)  # actual periods, s
        jitter = np.abs(periods - self.period)
        return {
            "n": int(periods.size),
            "period_mean_ms": float(1e3 * periods.mean()),
            "period_std_ms": float(1e3 * periods.std()),
            "jitter_mean_ms": float(1e3 * jitter.mean()),
            "jitter_p50_ms": float(1e3 * np.median(jitter)),
            "jitter_p99_ms": float(1e3 * np.percentile(jitter, 99)),
            "jitter_max_ms": float(1e3 * jitter.max()),
            "overruns": self.overruns,
        }
