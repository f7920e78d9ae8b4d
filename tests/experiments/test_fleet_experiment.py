"""fepilot experiment fleet: the outputs it promises; the gap cost prevents the collisions that
happen without it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fepilot.cli import main
from fepilot.experiments.fleet import (
    DEFAULT_ROBOTS,
    FleetSpec,
    RobotSpec,
    controllers,
    run_fleet,
    simulate,
)


@pytest.fixture(scope="module")
def fleet_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("fleet")
    return out, run_fleet(FleetSpec(seeds=(7, 8), duration=30.0), out, progress=False)


def test_metrics_and_figures(fleet_run: tuple[Path, dict]) -> None:
    out, _ = fleet_run
    assert (out / "fleet.png").stat().st_size > 10_000
    for variant in ("gap", "no-gap"):
        m = json.loads((out / variant / "metrics.json").read_text())
        assert isinstance(m["collisions"], int)
        assert [r["name"] for r in m["robots"]] == [r.name for r in DEFAULT_ROBOTS]
        for r in m["robots"]:
            for key in ("in_lane_fraction", "min_gap_m", "lane_departures", "distance_m"):
                assert key in r
        assert (out / variant / "fleet.png").stat().st_size > 10_000


def test_the_gap_cost_prevents_the_collisions(fleet_run: tuple[Path, dict]) -> None:
    _, res = fleet_run
    gap, blind = res["variants"]["gap"], res["variants"]["no-gap"]
    assert gap["collisions"] == 0
    assert blind["runs_with_collision"] == len(blind["seeds"])  # every run without it
    for r in gap["robots"][1:]:  # the followers keep a gap and stay in their lane
        assert r["min_gap_m"] is not None and r["min_gap_m"] > 0.0
        assert r["in_lane_fraction"] == 1.0
    assert gap["robots"][1]["distance_m"] > blind["robots"][1]["distance_m"]


def test_gaps_are_the_geometry_of_the_poses() -> None:
    """The recorded true gap of a follower equals the centre distance along the straight minus a
    robot length while both are on the first straight."""
    robots = (RobotSpec("a", start_s=0.9, schedule="none"), RobotSpec("b", start_s=0.3,
                                                                        schedule="forward"))
    run = simulate(robots, controllers(robots), 0, 2.0, wheel_noise=0.0)
    centre = np.linalg.norm(run.poses[:-1, 0, :2] - run.poses[:-1, 1, :2], axis=-1)
    np.testing.assert_allclose(run.gap_true[:, 1], centre - 0.18, atol=0.01)
    assert np.all(np.isinf(run.gap_true[:, 0]))  # nobody ahead of the leader within range


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "fleet", "--runs", "1", "--duration", "4", "--quiet",
                 "--out", str(tmp_path / "f")]) == 0
    assert "collisions" in capsys.readouterr().out
    with pytest.raises(ValueError, match="1 to 8"):
        FleetSpec(robots=tuple(RobotSpec(f"r{i}") for i in range(9)))


def test_robots_in_both_directions_pass_each_other_in_their_lanes() -> None:
    """One robot each way round the loop: each keeps its own lane (d measured from its own
    lane's centre) and they meet without touching."""
    robots = (RobotSpec("ccw", start_s=0.0, schedule="forward"),
              RobotSpec("cw", start_s=0.0, schedule="forward", direction="cw"))
    run = simulate(robots, controllers(robots), 3, 40.0)
    assert run.collisions == []
    assert np.all(np.abs(run.d_true) < 0.5 * run.lane_width)
    centre = np.linalg.norm(run.poses[:, 0, :2] - run.poses[:, 1, :2], axis=-1)
    assert centre.min() < 0.35  # they did meet, in the two lanes of one road
    with pytest.raises(ValueError, match="direction"):
        RobotSpec("x", direction="up")


def test_vision_robots_see_each_other_and_keep_their_lanes() -> None:
    """With cameras (which draw the other robots) and the lane-pose estimator in the loop, a
    follower behind a slower leader keeps its lane and does not run into it."""
    robots = (RobotSpec("lead", start_s=0.7, schedule="none", overrides=(("v_ref", 0.1),)),
              RobotSpec("follow", start_s=0.0, schedule="forward"))
    run = simulate(robots, controllers(robots), 1, 12.0, perception="vision")
    assert run.collisions == []
    assert np.all(np.abs(run.d_true) < 0.5 * run.lane_width)
    assert float(np.linalg.norm(run.poses[-1, 1, :2] - run.poses[0, 1, :2])) > 0.5  # it drove
