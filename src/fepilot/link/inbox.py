"""Where preferences wait between control steps: operators, a silence timeout, a safe mode.

Preferences arrive asynchronously (network threads) and are read once per control step
(paper, "Intention encoding routine": the last received gesture is held as u_ref). Each source
is an *operator* (a link connection or its ``operator`` name, a console session, a ROS topic).

- ``operators = "single"`` (default): the first source to submit becomes the *driver*;
  submissions of other sources are refused while the driver is active. When the driver
  disconnects or stays silent longer than ``timeout_s``, the driver slot is free for the next
  source.
- ``operators = "shared"``: every source's latest preference is kept;
  :meth:`PreferenceInbox.operators` lists those heard within ``timeout_s`` (the drive loop pools
  them, docs/pooling.md); a silent or disconnected operator drops out.

With nobody active, :meth:`PreferenceInbox.current` returns the safe mode's preference —
``STOP`` (``safe_mode="stop"``) or ``NONE`` (``safe_mode="agent"``: q(u) uniform, the agent
follows its own task). In shared mode ``current`` is Stop if anyone active asks for Stop (a
veto), else the most recent preference.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from fepilot.rover.preferences import Preference

__all__ = ["OPERATOR_MODES", "InboxStatus", "PreferenceInbox"]

_SAFE = {"stop": Preference.STOP, "agent": Preference.NONE}
#: ``--operators``: one driver at a time, or everyone pooled.
OPERATOR_MODES: tuple[str, ...] = ("single", "shared")


@dataclass(frozen=True)
class InboxStatus:
    """A snapshot of the inbox.

    Attributes
    ----------
    preference : Preference
        What the controller should use now.
    driver : str or None
        The active driver's source name, None when there is none.
    safe : bool
        True when ``preference`` is the safe mode's (no active driver).
    reason : str
        ``"driving"``, ``"no driver yet"``, ``"disconnected"`` or ``"silent"``.
    age_s : float or None
        Seconds since the driver's last submission (None without any).
    version : int
        Number of accepted submissions so far.
    operators : tuple of (name, preference, age_s)
        The operators active now (shared mode: everyone heard within the timeout; single mode:
        the driver), sorted by name.
    """

    preference: Preference
    driver: str | None
    safe: bool
    reason: str
    age_s: float | None
    version: int
    operators: tuple[tuple[str, Preference, float], ...] = ()


class PreferenceInbox:
    """Thread-safe holder of the latest operator preference.

    Parameters
    ----------
    timeout_s : float
        Silence after which the driver counts as gone (s, > 0; default 1).
    safe_mode : {"stop", "agent"}
        What to fall back to without an active driver.
    clock : callable, optional
        Monotonic clock in seconds (default :func:`time.monotonic`); times passed to
        :meth:`submit` and :meth:`current` are on this clock.
    operators : {"single", "shared"}
        One driver at a time (default), or every operator kept and listed.
    """

    def __init__(
        self,
        timeout_s: float = 1.0,
        safe_mode: str = "stop",
        clock: Callable[[], float] | None = None,
        operators: str = "single",
    ) -> None:
        if not isinstance(timeout_s, int | float) or not math.isfinite(timeout_s) or timeout_s <= 0:
            raise ValueError(f"timeout_s must be a finite number > 0, got {timeout_s!r}")
        if safe_mode not in _SAFE:
            raise ValueError(f"safe_mode must be 'stop' or 'agent', got {safe_mode!r}")
        if operators not in OPERATOR_MODES:
            raise ValueError(f"operators must be one of {OPERATOR_MODES}, got {operators!r}")
        self.shared = operators == "shared"
        self.mode = operators
        self._latest: dict[str, tuple[Preference, float]] = {}  # shared: source -> (pref, t)
        self.timeout_s = float(timeout_s)
        self.safe_mode = safe_mode
        self.safe_preference = _SAFE[safe_mode]
        self._clock: Callable[[], float] = clock if clock is not None else time.monotonic
        self._cond = threading.Condition()
        self._driver: str | None = None
        self._pref = self.safe_preference
        self._t_last: float | None = None
        self._gone_reason = "no driver yet"
        self._version = 0

    def _now(self, t: float | None) -> float:
        return float(self._clock()) if t is None else float(t)

    def _active(self, now: float) -> bool:
        # caller holds the lock
        return (
            self._driver is not None
            and self._t_last is not None
            and now - self._t_last <= self.timeout_s
        )

    def submit(self, preference: Preference | str, source: str, t: float | None = None) -> bool:
        """Offer a preference from ``source``.

        Parameters
        ----------
        preference : Preference or str
            Parsed with :meth:`Preference.parse`.
        source : str
            Who sends it (e.g. ``"tcp:127.0.0.1:50211"``).
        t : float, optional
            Arrival time on the inbox clock (default: now).

        Returns
        -------
        bool
            True if accepted (``source`` is, or became, the driver), False if another
            source is driving.

        Raises
        ------
        ValueError
            For an unknown preference or a non-finite time.
        """
        pref = Preference.parse(preference)
        now = self._now(t)
        if not math.isfinite(now):
            raise ValueError(f"t must be finite, got {t!r}")
        with self._cond:
            if self.shared:
                self._latest[source] = (pref, now)
                self._latest = {k: v for k, v in self._latest.items()  # forget the long gone
                                if now - v[1] <= 60.0 * self.timeout_s}
            elif self._driver != source:
                if self._active(now):
                    return False
                self._driver = source
            self._pref = pref
            self._t_last = now
            self._version += 1
            self._cond.notify_all()
            return True

    def disconnect(self, source: str) -> None:
        """Tell the inbox that ``source`` is gone; if it was driving, the safe mode applies now."""
        with self._cond:
            if self._latest.pop(source, None) is not None:
                if not self._latest:
                    self._gone_reason = "disconnected"
                self._version += 1
                self._cond.notify_all()
            if self._driver == source:
                self._driver = None
                self._gone_reason = "disconnected"
                self._version += 1
                self._cond.notify_all()

    def status(self, now: float | None = None) -> InboxStatus:
        """The full state at time ``now`` (default: the clock's now)."""
        now_f = self._now(now)
        with self._cond:
            age = None if self._t_last is None else now_f - self._t_last
            if self.shared:
                ops = tuple(sorted((n, p, now_f - t) for n, (p, t) in self._latest.items()
                                   if now_f - t <= self.timeout_s))
                if not ops:
                    reason = "silent" if self._latest else self._gone_reason
                    return InboxStatus(self.safe_preference, None, True, reason, age,
                                       self._version)
                stoppers = [n for n, p, _ in ops if p is Preference.STOP]
                newest = min(ops, key=lambda o: o[2])
                pref = Preference.STOP if stoppers else newest[1]
                return InboxStatus(pref, stoppers[0] if stoppers else newest[0], False,
                                   "driving", newest[2], self._version, ops)
            if self._active(now_f):
                assert self._driver is not None and age is not None
                return InboxStatus(self._pref, self._driver, False, "driving", age,
                                   self._version, ((self._driver, self._pref, age),))
            reason = "silent" if self._driver is not None else self._gone_reason
            return InboxStatus(self.safe_preference, None, True, reason, age, self._version)

    def operators(self, now: float | None = None) -> dict[str, Preference]:
        """The operators active at ``now`` and their preferences (single mode: the driver)."""
        return {name: pref for name, pref, _ in self.status(now).operators}

    def current(self, now: float | None = None) -> Preference:
        """The preference the controller should use at ``now``.

        Returns the driver's latest preference, or the safe mode's (``STOP``, or ``NONE`` for
        ``"agent"``) once the driver is silent longer than ``timeout_s`` or gone.
        """
        return self.status(now).preference

    @property
    def driver(self) -> str | None:
        """The active driver now, or None."""
        return self.status().driver

    @property
    def version(self) -> int:
        """Number of accepted submissions and disconnects so far (changes wake :meth:`wait`)."""
        with self._cond:
            return self._version

    def wait(self, version: int, timeout: float | None = None) -> int:
        """Block until :attr:`version` differs from ``version`` (or ``timeout`` s pass).

        Returns
        -------
        int
            The version at return.
        """
        with self._cond:
            self._cond.wait_for(lambda: self._version != version, timeout)
            return self._version
