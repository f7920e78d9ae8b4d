"""Scripted operators: a schedule of (time, preference) standing in for the human.

A schedule is a step function: the preference of the latest event at or before ``t``
(``Preference.NONE`` before the first event). It is read from TOML::

    name = "straight"
    description = "..."
    duration = 60.0              # s, optional
    [[events]]
    t = 0.0
    preference = "F"
    [[snapshots]]                # optional: moments worth a figure
    t = 1.0
    label = "Forward on a straight"

or from CSV with the header ``time,preference``. The paper's scenarios ship in
``fepilot/sim/scenarios`` (see ``load_scenario``).
"""

from __future__ import annotations

import bisect
import csv
import io
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from itertools import pairwise
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.rover.preferences import Preference

_TOP_KEYS = {"name", "description", "duration", "events", "snapshots"}
_EVENT_KEYS = {"t", "preference"}
_SNAPSHOT_KEYS = {"t", "label", "preference", "segment"}


@dataclass(frozen=True)
class Snapshot:
    """A moment of a scenario worth a figure: near ``t``, optionally where a condition holds.

    Attributes
    ----------
    t : float
        Target time, s.
    label : str
    preference : Preference or None
        Pick a step with this preference in force.
    segment : str or None
        Pick a step on this kind of piece (``"straight"`` or ``"curve"``).
    """

    t: float
    label: str
    preference: Preference | None = None
    segment: str | None = None


@dataclass(frozen=True)
class Schedule:
    """Preference events (t_i, p_i), sorted by time; ``at(t)`` is the step function.

    Attributes
    ----------
    times : tuple of float
        Event times, s, strictly increasing.
    preferences : tuple of Preference
    name, description : str
    duration : float or None
        Suggested run length, s.
    snapshots : tuple of Snapshot
    """

    times: tuple[float, ...]
    preferences: tuple[Preference, ...]
    name: str = "schedule"
    description: str = ""
    duration: float | None = None
    snapshots: tuple[Snapshot, ...] = field(default=())

    def __post_init__(self) -> None:
        if len(self.times) != len(self.preferences):
            raise ValueError("Schedule: times and preferences differ in length")
        if not self.times:
            raise ValueError("Schedule: at least one event is needed")
        t = np.asarray(self.times, dtype=np.float64)
        if not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("Schedule: event times must be finite and >= 0")
        if np.any(np.diff(t) <= 0):
            raise ValueError("Schedule: event times must be strictly increasing")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"Schedule: duration must be positive, got {self.duration!r}")

    @classmethod
    def constant(cls, preference: Preference | str, name: str = "constant") -> Schedule:
        """One preference for ever."""
        return cls((0.0,), (Preference.parse(preference),), name=name)

    def at(self, t: float) -> Preference:
        """The preference in force at time ``t`` (NONE before the first event)."""
        i = bisect.bisect_right(self.times, t + 1e-9) - 1
        return self.preferences[i] if i >= 0 else Preference.NONE

    def at_many(self, t: ArrayLike) -> NDArray[np.str_]:
        """Wire symbols (``"F"``, ..., ``"none"``) in force at each time of ``t``."""
        i = np.searchsorted(self.times, np.asarray(t, dtype=np.float64) + 1e-9, side="right") - 1
        table = np.array([p.value for p in self.preferences] + [Preference.NONE.value])
        return table[np.where(i >= 0, i, len(self.preferences))]

    # -------------------------------------------------------------- I/O
    @classmethod
    def from_toml(cls, text: str) -> Schedule:
        """Parse the TOML form (module docstring); unknown keys are errors naming the key."""
        data = tomllib.loads(text)
        for key in data:
            if key not in _TOP_KEYS:
                raise ValueError(f"unknown schedule key {key!r}")
        events = data.get("events")
        if not isinstance(events, list) or not events:
            raise ValueError("a schedule needs a non-empty [[events]] list")
        times, prefs = [], []
        for ev in events:
            for key in ev:
                if key not in _EVENT_KEYS:
                    raise ValueError(f"unknown schedule event key {key!r}")
            if "t" not in ev or "preference" not in ev:
                raise ValueError("every schedule event needs t and preference")
            times.append(float(ev["t"]))
            prefs.append(Preference.parse(ev["preference"]))
        snaps = []
        for sn in data.get("snapshots", []):
            for key in sn:
                if key not in _SNAPSHOT_KEYS:
                    raise ValueError(f"unknown schedule snapshot key {key!r}")
            pref = Preference.parse(sn["preference"]) if "preference" in sn else None
            seg = sn.get("segment")
            if seg not in (None, "straight", "curve"):
                raise ValueError(f"snapshot segment must be straight or curve, got {seg!r}")
            snaps.append(Snapshot(float(sn["t"]), str(sn.get("label", "")), pref, seg))
        duration = data.get("duration")
        return cls(tuple(times), tuple(prefs), name=str(data.get("name", "schedule")),
                   description=str(data.get("description", "")),
                   duration=None if duration is None else float(duration),
                   snapshots=tuple(snaps))

    @classmethod
    def from_csv(cls, text: str, name: str = "schedule") -> Schedule:
        """Parse ``time,preference`` rows (a header row is required)."""
        reader = csv.DictReader(io.StringIO(text))
        if reader.fieldnames is None or set(reader.fieldnames) != {"time", "preference"}:
            raise ValueError(f"a CSV schedule needs exactly the columns time,preference, "
                             f"got {reader.fieldnames}")
        rows = [(float(r["time"]), Preference.parse(r["preference"])) for r in reader]
        if not rows:
            raise ValueError("the CSV schedule has no rows")
        return cls(tuple(r[0] for r in rows), tuple(r[1] for r in rows), name=name)

    @classmethod
    def load(cls, path: str | Path) -> Schedule:
        """Read a ``.toml`` or ``.csv`` schedule file."""
        p = Path(path)
        text = p.read_text(encoding="utf-8")
        if p.suffix.lower() == ".csv":
            return cls.from_csv(text, name=p.stem)
        if p.suffix.lower() == ".toml":
            return cls.from_toml(text)
        raise ValueError(f"schedule files are .toml or .csv, got {p.name!r}")

    def to_toml(self) -> str:
        """The TOML form, loadable with ``from_toml``."""
        lines = [f"name = {_q(self.name)}", f"description = {_q(self.description)}"]
        if self.duration is not None:
            lines.append(f"duration = {self.duration!r}")
        for t, p in zip(self.times, self.preferences, strict=True):
            lines += ["", "[[events]]", f"t = {t!r}", f"preference = {_q(p.value)}"]
        for sn in self.snapshots:
            lines += ["", "[[snapshots]]", f"t = {sn.t!r}", f"label = {_q(sn.label)}"]
            if sn.preference is not None:
                lines.append(f"preference = {_q(sn.preference.value)}")
            if sn.segment is not None:
                lines.append(f"segment = {_q(sn.segment)}")
        return "\n".join(lines) + "\n"

    def intervals(self, t_end: float) -> list[tuple[float, float, Preference]]:
        """(start, end, preference) pieces covering [0, t_end]."""
        edges = [0.0, *[t for t in self.times if 0.0 < t < t_end], t_end]
        return [(a, b, self.at(a)) for a, b in pairwise(edges) if b > a]


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def scenario_names() -> list[str]:
    """Names of the shipped scenarios."""
    root = resources.files("fepilot.sim") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name: str) -> Schedule:
    """A shipped scenario by name (``"straight"``, ``"lap"``, ...)."""
    root = resources.files("fepilot.sim") / "scenarios"
    f = root / f"{name}.toml"
    if not f.is_file():
        raise ValueError(f"unknown scenario {name!r}; shipped: {', '.join(scenario_names())}")
    return Schedule.from_toml(f.read_text(encoding="utf-8"))


class ScriptedOperator:
    """An operator that follows a schedule (the stand-in for the human).

    Parameters
    ----------
    schedule : Schedule
    """

    def __init__(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def preference(self, t: float) -> Preference:
        """The preference the operator gives at time ``t``."""
        return self.schedule.at(t)


def random_schedule(
    rng: np.random.Generator,
    duration: float,
    preferences: Sequence[Preference | str] = ("F", "L", "R"),
    weights: Sequence[float] | None = None,
    mean_hold: float = 3.0,
    min_hold: float = 0.4,
    name: str = "random",
) -> Schedule:
    """A random schedule: holds drawn from min_hold + Exp(mean_hold - min_hold).

    Consecutive events always change the preference.
    """
    prefs = [Preference.parse(p) for p in preferences]
    if len(prefs) < 2:
        raise ValueError("random_schedule needs at least two preferences")
    if not (duration > 0 and 0 < min_hold <= mean_hold):
        raise ValueError("random_schedule needs duration > 0 and 0 < min_hold <= mean_hold")
    w = np.ones(len(prefs)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(prefs),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be non-negative, one per preference")
    times: list[float] = []
    chosen: list[Preference] = []
    t = 0.0
    while t < duration:
        p = w.copy()
        if chosen:
            p[prefs.index(chosen[-1])] = 0.0
        if p.sum() <= 0:
            p = np.ones(len(prefs))
            p[prefs.index(chosen[-1])] = 0.0
        chosen.append(prefs[int(rng.choice(len(prefs), p=p / p.sum()))])
        times.append(round(t, 6))
        t += min_hold + float(rng.exponential(mean_hold - min_hold)) if mean_hold > min_hold \
            else min_hold
    return Schedule(tuple(times), tuple(chosen), name=name, duration=float(duration))


def random_conflicting_schedule(rng: np.random.Generator, duration: float,
                                mean_hold: float = 3.0) -> Schedule:
    """A random schedule dominated by preferences that conflict with lane keeping.

    Left and Right (which would take the robot out of its lane) carry 70 % of the weight,
    Forward (conflicting in curves only) 30 %.
    """
    return random_schedule(rng, duration, ("F", "L", "R"), (0.3, 0.35, 0.35),
                           mean_hold=mean_hold, name="random-conflicting")


def pushing_schedule(rng: np.random.Generator, duration: float,
                     burst: tuple[float, float] = (0.4, 0.8),
                     hold: tuple[float, float] = (1.5, 3.5)) -> Schedule:
    """An adversarial operator who pushes the rover towards the lane edges: short Left or Right
    bursts (``burst`` s, uniform) each followed by Forward (``hold`` s), the side drawn per
    burst."""
    if not (duration > 0 and 0 < burst[0] <= burst[1] and 0 < hold[0] <= hold[1]):
        raise ValueError("pushing_schedule needs duration > 0 and positive (low, high) ranges")
    times: list[float] = []
    prefs: list[Preference] = []
    t = 0.0
    while t < duration:
        times.append(round(t, 6))
        prefs.append(Preference.LEFT if rng.random() < 0.5 else Preference.RIGHT)
        t += float(rng.uniform(*burst))
        times.append(round(t, 6))
        prefs.append(Preference.FORWARD)
        t += float(rng.uniform(*hold))
    return Schedule(tuple(times), tuple(prefs), name="pushing", duration=float(duration))
