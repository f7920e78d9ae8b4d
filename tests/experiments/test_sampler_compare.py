"""``fepilot experiment samplers``: argmax on the grid against Langevin on the lap."""

from __future__ import annotations

import csv
import json

import pytest

from fepilot import Controller
from fepilot.cli import main
from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import run_experiment
from fepilot.human.scripted import load_scenario


@pytest.mark.slow
def test_sampler_comparison_writes_its_table_and_figure(tmp_path):
    out = tmp_path / "cmp"
    rc = main(["experiment", "samplers", "--out", str(out), "--runs", "1", "--duration", "8",
               "--quiet"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"argmax", "grid-random", "langevin-mode", "langevin-sample"}
    assert (out / "sampler_compare.png").stat().st_size > 10_000
    with (out / "sampler_compare.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["sampler"] for r in rows} == set(summary)
    # The argmax column is the plain experiment, run independently here.
    direct = compute_metrics(run_experiment(Controller.from_preset("full_lap"),
                                            load_scenario("lap"), kind="lap", duration=8.0,
                                            seed=0))
    assert summary["argmax"]["d_true_std"]["mean"] == pytest.approx(direct["d_true_std"])
    for name in summary:  # every sampler keeps the lane on this short lap
        assert summary[name]["in_lane_fraction"]["mean"] == 1.0
