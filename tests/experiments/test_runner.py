"""Runs, their outputs and the ``fepilot experiment`` command."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fepilot import Controller
from fepilot.cli import main
from fepilot.experiments.metrics import PAPER_STRAIGHT, aggregate
from fepilot.experiments.output import write_run
from fepilot.experiments.runner import Testbed, run_experiment
from fepilot.experiments.sensors import LaneSensor, TruthSensor, make_sensor
from fepilot.human.scripted import load_scenario
from fepilot.recording.csvlog import COLUMNS, read_log
from fepilot.rover.params import RoverParams
from fepilot.sim.track import Track


@pytest.fixture(scope="module")
def ctrl() -> Controller:
    return Controller.from_preset("full_lap")


def test_same_seed_same_run(ctrl: Controller) -> None:
    sched = load_scenario("lap")
    a = run_experiment(ctrl, sched, kind="lap", duration=8.0, seed=5)
    b = run_experiment(ctrl, sched, kind="lap", duration=8.0, seed=5)
    c = run_experiment(ctrl, sched, kind="lap", duration=8.0, seed=6)
    for key in ("d", "phi", "chosen_v", "chosen_omega", "x", "y"):
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key])
    assert not np.array_equal(a.arrays["d"], c.arrays["d"])
    assert len(a) == 40


def test_truth_columns_match_the_track(ctrl: Controller) -> None:
    r = run_experiment(ctrl, load_scenario("lap"), kind="lap", duration=6.0, seed=1,
                       testbed=Testbed.ideal())
    a = r.arrays
    lp = Track.loop().lane_pose(a["x"], a["y"], a["theta"])
    np.testing.assert_allclose(a["d_true"], lp.d)
    np.testing.assert_allclose(a["d"], a["d_true"])  # no sensing noise: the controller sees truth
    u_ref = np.array([ctrl.u_ref(p) for p in a["preference"]])
    np.testing.assert_array_equal(np.c_[a["gesture_v"], a["gesture_omega"]], u_ref)


def test_outputs_and_metrics(tmp_path: Path, ctrl: Controller) -> None:
    r = run_experiment(ctrl, load_scenario("lap"), kind="lap", duration=12.0, seed=2)
    m = write_run(r, tmp_path, figures=False)
    log = read_log(tmp_path / "log.csv")
    assert tuple(log)[: len(COLUMNS)] == COLUMNS and len(log["time"]) == 60
    assert {"known", "pred_d", "pred_phi", "theta_d_S", "theta_phi_w"} <= set(log)
    # the paper's statistics, recomputed from the CSV
    assert m["d_mean"] == pytest.approx(float(np.mean(log["d"])), abs=1e-12)
    assert m["phi_std"] == pytest.approx(float(np.std(log["phi"])), abs=1e-12)
    assert m["distance_m"] == pytest.approx(
        float(np.sum(np.hypot(np.diff(r.path[:, 0]), np.diff(r.path[:, 1])))))
    assert json.loads((tmp_path / "metrics.json").read_text()) == m
    cfg = tomllib.loads((tmp_path / "config.toml").read_text())
    assert RoverParams.from_mapping(cfg["rover"]) == ctrl.params
    assert cfg["testbed"]["sensing"]["d_std"] == 0.01 and cfg["experiment"]["seed"] == 2
    assert set(m["agreement"]) == {"F", "R"}
    assert m["agreement"]["R"]["agreement"] == 0.0  # Right is never executed as asked


def test_sensor_plug_in(ctrl: Controller) -> None:
    class Blind:
        """A sensor that sees nothing every other step: the loop holds its last estimate."""

        name = "blind"

        def __init__(self) -> None:
            self.truth = TruthSensor()
            self.k = 0

        def reset(self) -> None:
            self.k = 0

        def measure(self, track, pose, rng, *, t, command):  # type: ignore[no-untyped-def]
            self.k += 1
            if self.k % 2 == 0:
                return float("nan"), float("nan"), 0.0
            return self.truth.measure(track, pose, rng, t=t, command=command)

    sensor = Blind()
    assert isinstance(sensor, LaneSensor)
    r = run_experiment(ctrl, load_scenario("lap"), kind="lap", duration=4.0, sensor=sensor)
    assert r.invalid_measurements == 10 and np.all(np.isfinite(r.arrays["d"]))
    assert np.array_equal(r.arrays["d"][1::2], r.arrays["d"][0::2])
    with pytest.raises(ValueError, match="unknown perception"):
        make_sensor("sonar")


def test_aggregate_mean_std() -> None:
    ms = [{"seed": i, "cost_reading": "mean", "lane_departures": i, "agreement": {},
           **{k: float(i) for k in ("d_mean", "d_std", "phi_mean", "phi_std", "d_true_mean",
                                    "d_true_std", "phi_true_mean", "phi_true_std",
                                    "max_abs_d_true", "in_lane_fraction", "distance_m",
                                    "progress_m", "laps", "barrier_fraction")}} for i in (1, 3)]
    s = aggregate(ms)
    assert s["d_mean"] == {"mean": 2.0, "std": 1.0} and s["total_lane_departures"] == 4


def test_cli_runs_and_compare_paper(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "many"
    rc = main(["experiment", "straight", "--out", str(out), "--runs", "3", "--duration", "6",
               "--figures", "none", "--compare-paper", "--quiet", "--set", "sigma_v=0.12"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "cost reading: mean" in text and f"{PAPER_STRAIGHT['phi_std']:+.4f}" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 3 and summary["seeds"] == [0, 1, 2]
    per_run = [json.loads((out / f"run_{i:03d}" / "metrics.json").read_text()) for i in range(3)]
    assert summary["d_std"]["mean"] == pytest.approx(np.mean([m["d_std"] for m in per_run]))
    cfg = tomllib.loads((out / "run_000" / "config.toml").read_text())
    assert cfg["rover"]["sigma_v"] == 0.12


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "lap", "--out", str(tmp_path), "--set", "sigma_vv=1"]) == 2
    assert "sigma_vv" in capsys.readouterr().err
    assert main(["experiment", "lap", "--out", str(tmp_path), "--schedule", "no.toml"]) == 2


@pytest.mark.slow
def test_cli_default_lap_writes_figures(tmp_path: Path) -> None:
    assert main(["experiment", "lap", "--out", str(tmp_path)]) == 0
    for name in ("log.csv", "metrics.json", "config.toml", "schedule.toml", "timeseries.png",
                 "trajectory.png", "snapshots.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "snapshots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
