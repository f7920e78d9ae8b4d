"""The paper's behaviours (issue item 6) on the simulator, with the real Controller and the
published presets (``straight``, ``full_lap``), on a testbed with sensing and actuation noise."""

from __future__ import annotations

import numpy as np
import pytest

from fepilot import Controller
from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import RunResult, Testbed, run_experiment
from fepilot.human.scripted import Schedule, random_conflicting_schedule
from fepilot.rover.preferences import Preference as P  # noqa: N817

HALF_LANE = 0.105


def _sched(*events: tuple[float, str]) -> Schedule:
    return Schedule(tuple(t for t, _ in events), tuple(P.parse(p) for _, p in events))


@pytest.fixture(scope="module")
def lap_ctrl() -> Controller:
    return Controller.from_preset("full_lap")


def _run(ctrl: Controller, sched: Schedule, kind: str, duration: float, seed: int = 0,
         testbed: Testbed | None = None) -> RunResult:
    return run_experiment(ctrl, sched, kind=kind, duration=duration, seed=seed,  # type: ignore[arg-type]
                          testbed=testbed or Testbed())


@pytest.mark.parametrize("preset", ["straight", "full_lap"])
def test_forward_on_a_straight_is_followed(preset: str) -> None:
    r = _run(Controller.from_preset(preset), _sched((0.0, "F")), "straight", 30.0, seed=1)
    m = compute_metrics(r)
    assert m["agreement"]["F"]["mean_v"] == pytest.approx(0.2, abs=0.01)  # v near v_ref
    assert m["in_lane_fraction"] == 1.0 and m["lane_departures"] == 0
    assert m["progress_m"] == pytest.approx(0.2 * 30.0, rel=0.05)


def test_right_on_a_straight_is_rejected(lap_ctrl: Controller) -> None:
    # Right asks for omega = -2 rad/s: 8 s of it would spin the robot 2.5 turns.
    r = _run(lap_ctrl, _sched((0.0, "F"), (2.0, "R")), "lap", 10.0, seed=2)
    a = r.arrays
    right = a["preference"] == "R"
    assert np.all(a["segment"][right] == "straight")
    assert np.max(np.abs(r.path_d)) < HALF_LANE  # the robot keeps within its lane
    assert np.max(np.abs(a["phi_true"][right])) < 0.4  # and keeps (about) its heading
    assert np.mean(a["chosen_omega"][right]) > -0.5


def test_right_on_a_straight_with_progress_preset_drives_on() -> None:
    """full_lap_progress (c_u rewards progress up to v_ref): the robot keeps driving straight."""
    ctrl = Controller.from_preset("full_lap_progress")
    r = _run(ctrl, _sched((0.0, "F"), (2.0, "R")), "lap", 6.0, seed=2)
    a = r.arrays
    right = a["preference"] == "R"
    assert np.all(a["segment"][right] == "straight")
    assert np.mean(a["chosen_v"][right]) > 0.15  # drives on instead of standing still
    assert np.max(np.abs(r.path_d)) < HALF_LANE
    assert np.max(np.abs(a["phi_true"][right])) < 0.3
    assert abs(np.mean(a["chosen_omega"][right])) < 0.5  # the Right turn is rejected


def test_forward_entering_a_curve_is_overridden(lap_ctrl: Controller) -> None:
    r = _run(lap_ctrl, _sched((0.0, "F")), "lap", 34.0, seed=3)
    a, m = r.arrays, compute_metrics(r)
    curve = a["segment"] == "curve"
    # u_ref = (0.2, 0): yet on the (left-turning) curves the robot turns with the road ...
    assert np.mean(a["chosen_omega"][curve]) > 0.3
    assert np.mean(a["chosen_omega"][~curve]) == pytest.approx(0.0, abs=0.1)
    # ... and stays in its lane around the whole lap.
    assert m["laps"] > 0.95 and m["in_lane_fraction"] == 1.0 and m["lane_departures"] == 0


def test_stop_halts_the_robot_at_once(lap_ctrl: Controller) -> None:
    r = _run(lap_ctrl, _sched((0.0, "F"), (3.0, "S")), "lap", 5.0, seed=4,
             testbed=Testbed(sensing=Testbed().sensing))
    a = r.arrays
    stop = np.flatnonzero(a["preference"] == "S")
    assert np.all(a["chosen_v"][stop] == 0.0) and np.all(a["chosen_omega"][stop] == 0.0)
    k = stop[0] * r.testbed.vehicle.n_sub
    moving = np.abs(np.diff(r.path[k:, :2], axis=0)).max()
    assert moving == 0.0  # not a millimetre after the first Stop period starts


@pytest.mark.slow
def test_no_lane_departure_under_random_conflicting_schedules(lap_ctrl: Controller) -> None:
    departures, worst = 0, 0.0
    for seed in range(50):
        sched = random_conflicting_schedule(np.random.default_rng(1000 + seed), 40.0)
        m = compute_metrics(_run(lap_ctrl, sched, "lap", 40.0, seed=seed))
        departures += m["lane_departures"]
        worst = max(worst, m["max_abs_d_true"])
    assert departures == 0
    assert worst < HALF_LANE
