"""The adaptation experiment: its 'true gains' against the simulated robot, and its outputs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fepilot.experiments.adapt import MISMATCH, VARIANTS, AdaptSpec, run_adaptation, true_gains
from fepilot.sim.vehicle import Vehicle


def test_true_gains_are_what_the_simulated_robot_does() -> None:
    """Hold (v, 0) long after the lags: the body speed is g_v v and the trim turns the robot at
    trim_rate * v (measured on the vehicle, not from the formula)."""
    cfg = dataclasses.replace(MISMATCH, wheel_noise_std=0.0)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    v = 0.2
    for _ in range(15):  # 3 s: delay and lags have settled
        veh.step(v, 0.0)
    x0, y0, th0 = veh.pose
    veh.step(v, 0.0)
    x1, y1, th1 = veh.pose
    g = true_gains(cfg)
    turn_rate = (th1 - th0) / cfg.period
    speed = math.hypot(x1 - x0, y1 - y0) / cfg.period
    np.testing.assert_allclose(turn_rate / v, g["trim_rate"], rtol=0.02)
    np.testing.assert_allclose(speed / v, g["speed_gain"], rtol=0.02)
    assert g["curvature_coupling"] == -g["speed_gain"]


def test_short_adaptation_run_writes_metrics_and_figures(tmp_path: Path) -> None:
    report = run_adaptation(AdaptSpec(seeds=(4,), duration=12.0), tmp_path, progress=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["variants"]) == set(VARIANTS)
    for v in VARIANTS:
        run = m["variants"][v]["runs"][0]
        assert 0.0 <= run["in_lane_fraction"] <= 1.0
        assert math.isfinite(run["rms_d_last30"]) and math.isfinite(run["rms_phi_last30"])
        assert ("gains" in run) == (v != "fixed")
    for name in ("gains.png", "prediction_error.png", "lane_pose.png", "policies.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.glob("env_model_*.npz")) == [
        "env_model_explore_seed4.npz", "env_model_learned_q_nominal_seed4.npz",
        "env_model_learned_seed4.npz"]
    # the fixed variant's one-step errors are those of the unicycle: recompute one step
    r = report.runs["fixed"][0]
    a = r.arrays
    k = 20
    np.testing.assert_allclose(a["pred_phi"][k], a["phi"][k] + a["chosen_omega"][k] * 0.2,
                               atol=1e-12)
    assert "fixed" in report.text and "learned" in report.text


def _learned_gain_errors(seeds: tuple[int, ...], phi_std: float,
                         estimator: str = "filter") -> dict[str, float]:
    from fepilot.drive.loop import environment_model
    from fepilot.experiments.runner import Testbed, run_experiment
    from fepilot.human.scripted import load_scenario
    from fepilot.rover.controller import Controller
    from fepilot.rover.params import load_preset
    from fepilot.sim.vehicle import SensingNoise

    params = load_preset("full_lap").replace(generative_state="environment")
    truth = true_gains(MISMATCH)
    errors: dict[str, list[float]] = {k: [] for k in truth}
    for seed in seeds:
        ctrl = Controller(params, environment_model=environment_model(
            params.dt, "online", estimator=estimator))
        r = run_experiment(ctrl, load_scenario("lap"), kind="lap", duration=60.0, seed=seed,
                           testbed=Testbed(vehicle=MISMATCH,
                                           sensing=SensingNoise(0.01, phi_std)), learn="online")
        assert np.all(np.abs(r.path_d) <= r.track.lane_width / 2)  # learning stays in the lane
        for k, g in ctrl.environment_model.gains().items():
            errors[k].append(g - truth[k])
    return {k: float(np.mean(v)) for k, v in errors.items()}


@pytest.mark.slow
def test_learned_gains_converge_to_the_robots_on_held_out_seeds() -> None:
    """60 s of the lap on seeds not used in the design (docs/experiments.md): the joint filter
    learns every gain within the experiment's tolerance (0.1 speed and turn, 0.2 trim rad/m and
    curvature); the regression of the measured increments, on the same runs, the turn gain
    biased high by the closed loop on a noisy heading (0.05 rad)."""
    err = _learned_gain_errors((7, 8, 9), phi_std=0.05)
    assert abs(err["speed_gain"]) < 0.1
    assert abs(err["turn_gain"]) < 0.1
    assert abs(err["trim_rate"]) < 0.2
    assert abs(err["curvature_coupling"]) < 0.2
    regression = _learned_gain_errors((7, 8, 9), phi_std=0.05, estimator="regression")
    assert regression["turn_gain"] > 0.05 + abs(err["turn_gain"])
