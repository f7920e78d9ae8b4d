"""Scripted operators: schedule files, the shipped scenarios, random generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fepilot.human.scripted import (
    Schedule,
    ScriptedOperator,
    load_scenario,
    random_conflicting_schedule,
    random_schedule,
    scenario_names,
)
from fepilot.rover.preferences import Preference as P  # noqa: N817

TOML = """
name = "demo"
duration = 9.0
[[events]]
t = 1.0
preference = "forward"
[[events]]
t = 3.5
preference = "R"
"""


def test_step_function() -> None:
    s = Schedule.from_toml(TOML)
    op = ScriptedOperator(s)
    assert [op.preference(t) for t in (0.0, 0.99, 1.0, 3.4, 3.5, 100.0)] == [
        P.NONE, P.NONE, P.FORWARD, P.FORWARD, P.RIGHT, P.RIGHT]
    assert s.at_many([0.0, 2.0, 4.0]).tolist() == ["none", "F", "R"]
    assert s.intervals(5.0) == [(0.0, 1.0, P.NONE), (1.0, 3.5, P.FORWARD), (3.5, 5.0, P.RIGHT)]


def test_toml_round_trip_and_csv(tmp_path: Path) -> None:
    s = load_scenario("lap")
    again = Schedule.from_toml(s.to_toml())
    assert again == s
    f = tmp_path / "s.csv"
    f.write_text("time,preference\n0,F\n2.5,left\n4,S\n")
    c = Schedule.load(f)
    assert c.preferences == (P.FORWARD, P.LEFT, P.STOP) and c.times == (0.0, 2.5, 4.0)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (TOML + "colour = 1\n", "colour"),
        ("[[events]]\nt = 0\npreference = 'F'\nwhen = 2\n", "when"),
        ("[[events]]\nt = 0\npreference = 'X'\n", "preference"),
        ("[[events]]\nt = 2\npreference = 'F'\n[[events]]\nt = 1\npreference = 'L'\n",
         "increasing"),
        ("name = 'x'\n", "events"),
    ],
)
def test_bad_schedules(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Schedule.from_toml(text)


def test_bad_csv(tmp_path: Path) -> None:
    f = tmp_path / "bad.csv"
    f.write_text("t,pref\n0,F\n")
    with pytest.raises(ValueError, match="time,preference"):
        Schedule.load(f)


def test_shipped_scenarios_are_the_papers() -> None:
    assert {"straight", "lap"} <= set(scenario_names())
    straight = load_scenario("straight")
    assert {P.FORWARD, P.LEFT, P.RIGHT} <= set(straight.preferences)  # consistent + conflicting
    lap = load_scenario("lap")
    wanted = [(1.0, P.FORWARD, "straight"), (10.0, P.RIGHT, "straight"), (50.0, P.FORWARD, "curve")]
    for sn, (t, pref, seg) in zip(lap.snapshots, wanted, strict=True):
        assert abs(sn.t - t) < 1.0 and sn.preference is pref and sn.segment == seg
        assert lap.at(sn.t) is pref
    with pytest.raises(ValueError, match="unknown scenario"):
        load_scenario("nope")


def test_random_schedules() -> None:
    a = random_schedule(np.random.default_rng(3), 300.0, mean_hold=2.0, min_hold=0.5)
    b = random_schedule(np.random.default_rng(3), 300.0, mean_hold=2.0, min_hold=0.5)
    assert a == b
    assert all(p != q for p, q in zip(a.preferences[:-1], a.preferences[1:], strict=True))
    holds = np.diff(a.times)
    assert holds.min() >= 0.5 - 1e-6
    assert holds.mean() == pytest.approx(2.0, rel=0.2)  # min_hold + Exp(mean - min)
    c = random_conflicting_schedule(np.random.default_rng(4), 2000.0)
    share = np.mean([p in (P.LEFT, P.RIGHT) for p in c.preferences])
    # With no repeats, F follows every L/R run: the stationary share of L/R is about 0.65.
    assert 0.55 < share < 0.8
    with pytest.raises(ValueError):
        random_schedule(np.random.default_rng(0), 10.0, preferences=("F",))
