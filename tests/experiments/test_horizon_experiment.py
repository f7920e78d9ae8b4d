"""``fepilot experiment horizon``: the one-step policy against the look-ahead on a rejected turn
and on the lap, checked against facts computed here independently (the plain controller's run,
the track's geometry, the preset's barrier zone)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fepilot import Controller
from fepilot.cli import main
from fepilot.experiments.horizon import (
    LAP_KEYS,
    TURN_KEYS,
    HorizonSpec,
    curve_offsets,
    run_horizon,
)
from fepilot.experiments.runner import Testbed, run_experiment
from fepilot.human.scripted import Schedule, load_scenario
from fepilot.rover.preferences import Preference
from fepilot.sim.track import Track, TrackGeometry

SEEDS = (0, 1)
LAP_S = 25.0  # long enough to drive into the first curve (entry at ~18 s)
WEAK = {"gamma_barrier": 2.0, "gamma_d": 0.7, "gamma_phi": 0.2, "gamma_c": 0.25}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("horizon")
    m = run_horizon(HorizonSpec(seeds=SEEDS, lap_duration=LAP_S), out, progress=False)
    return out, m


def _per_seed(m: dict[str, Any], variant: str, H: int, key: str) -> np.ndarray:
    return np.array(m["turn"]["variants"][variant][str(H)][key]["per_seed"], dtype=np.float64)


def test_outputs_have_the_documented_keys(run: tuple[Path, dict[str, Any]]) -> None:
    out, m = run
    data = json.loads((out / "metrics.json").read_text())
    assert data["horizons"] == [1, 3, 10] and data["seeds"] == list(SEEDS)
    assert set(data["turn"]["variants"]) == {"paper", "weak"}
    for per_h in data["turn"]["variants"].values():
        assert set(per_h) == {"1", "3", "10"}
        for s in per_h.values():
            assert set(s) == set(TURN_KEYS)
            assert all(len(s[k]["per_seed"]) == len(SEEDS) and {"mean", "std"} <= set(s[k])
                       for k in TURN_KEYS)
    for s in data["lap"]["horizons"].values():
        assert set(s) == {*LAP_KEYS, "profile"}
        assert len(s["profile"]["d_m"]) == len(s["profile"]["edges_m"]) - 1
    for name in ("turn.png", "lap.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert (out / "summary.txt").read_text().strip() == m["text"]
    assert "weak" in m["text"] and "omega before" in m["text"]


def test_turn_metrics_agree_with_the_traces(run: tuple[Path, dict[str, Any]]) -> None:
    out, m = run
    half = TrackGeometry().lane_width / 2
    p = Controller.from_preset("straight").params
    assert m["turn"]["barrier_zone_m"] == pytest.approx(p.d_th * p.d_scale)  # 0.8 x 0.105 m
    with np.load(out / "traces.npz") as tr:
        for variant in ("paper", "weak"):
            for H in (1, 3, 10):
                for i, seed in enumerate(SEEDS):
                    d = tr[f"turn_{variant}_H{H}_seed{seed}_path_d"]
                    assert _per_seed(m, variant, H, "max_abs_d_m")[i] == np.max(np.abs(d))
                    left = _per_seed(m, variant, H, "lane_departures")[i] > 0
                    assert left == bool(np.max(np.abs(d)) > half)


def test_the_look_ahead_rejects_the_turn_the_one_step_policy_follows(
        run: tuple[Path, dict[str, Any]]) -> None:
    _, m = run
    zone = m["turn"]["barrier_zone_m"]
    for variant in ("paper", "weak"):  # never further out than the one-step policy, any seed
        assert np.all(_per_seed(m, variant, 10, "max_abs_d_m")
                      <= _per_seed(m, variant, 1, "max_abs_d_m") + 1e-9)
    # weakened weights: the one-step policy turns left on the spot, then Forward carries it
    # into the barrier zone; three and ten steps ahead stay out of it and turn left less
    assert np.all(_per_seed(m, "weak", 1, "max_abs_d_m") > zone)
    # simulated seconds in the barrier zone, from the run's own trace (not a wall-clock time)
    assert np.all(_per_seed(m, "weak", 1, "barrier_time_s") > 0)
    assert np.all(_per_seed(m, "weak", 1, "phi_release_rad") > 0.5)  # turned ~1 rad left
    for H in (3, 10):
        assert np.all(_per_seed(m, "weak", H, "max_abs_d_m") < zone)
        assert np.all(_per_seed(m, "weak", H, "barrier_time_s") == 0)
        assert np.all(_per_seed(m, "weak", H, "turn_agreement")
                      < _per_seed(m, "weak", 1, "turn_agreement"))
        assert np.all(_per_seed(m, "weak", H, "phi_release_rad") < 0.25)
    # the start is the farthest point for the look-ahead: it never moves towards the edge
    start = m["turn"]["start_d_m"]
    assert np.all(_per_seed(m, "paper", 10, "max_abs_d_m") < start + 0.005)


def test_one_step_runs_are_the_plain_controller(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    turn = Schedule((0.0, 2.0), (Preference.LEFT, Preference.FORWARD))
    with np.load(out / "traces.npz") as tr:
        for seed in SEEDS:
            plain = {
                "turn_paper": run_experiment(Controller.from_preset("straight"), turn,
                                             kind="straight", duration=8.0, seed=seed,
                                             testbed=Testbed(start_d=0.06)),
                "turn_weak": run_experiment(Controller.from_preset("straight", **WEAK), turn,
                                            kind="straight", duration=8.0, seed=seed,
                                            testbed=Testbed(start_d=0.06)),
                "lap": run_experiment(Controller.from_preset("full_lap"), load_scenario("lap"),
                                      kind="lap", duration=LAP_S, seed=seed),
            }
            for name, r in plain.items():
                for col in ("chosen_v", "chosen_omega", "d_true"):
                    np.testing.assert_array_equal(tr[f"{name}_H1_seed{seed}_{col}"],
                                                  r.arrays[col])


def test_no_horizon_turns_before_the_curve(run: tuple[Path, dict[str, Any]]) -> None:
    _, m = run
    for H, s in m["lap"]["horizons"].items():
        assert all(n >= 1 for n in s["curve_entries"]["per_seed"]), H
        assert s["in_lane_fraction"]["mean"] == 1.0
        # (d, phi) carries no preview of the road: the turn starts at the entry, not before
        assert abs(s["omega_before_curve"]["mean"]) < 0.2
        assert s["omega_in_curve"]["mean"] > 0.3


def test_curve_offsets_on_the_loop() -> None:
    g = TrackGeometry()
    half_road = g.yellow_width / 2 + g.lane_width + g.white_width
    first = g.outer_size[0] - 2 * (half_road + g.corner_radius)  # the bottom straight's length
    loop = Track.loop(g)
    s = np.array([first - 0.1, first + 0.05, loop.length + first + 0.1, 0.02])
    got = curve_offsets(loop, s)
    # the last: 2 cm past the lap's start, where the last curve ended: nearest is its entry
    last_arc = 0.5 * np.pi * g.corner_radius
    np.testing.assert_allclose(got, [-0.1, 0.05, 0.1, last_arc + 0.02], atol=1e-9)
    assert np.all(np.isnan(curve_offsets(Track.straight(5.0), s)))


def test_cli_horizons_option(tmp_path: Path) -> None:
    out = tmp_path / "h"
    rc = main(["experiment", "horizon", "--horizons", "1,2", "--runs", "1", "--duration", "6",
               "--quiet", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "metrics.json").read_text())
    assert data["horizons"] == [1, 2] and set(data["lap"]["horizons"]) == {"1", "2"}
    assert main(["experiment", "horizon", "--horizons", "1,x", "--out", str(out)]) == 2
    assert main(["experiment", "horizon", "--horizons", "0", "--out", str(out)]) == 2


def test_the_curvature_preview_holds_the_lane_in_the_curves(tmp_path: Path) -> None:
    """With the road's curvature in the model the rover no longer drifts outwards in the
    curves (the straight-road model's d in the curve is about -1.5 cm), and it slows down to
    match omega = v kappa on the grid."""
    plain = run_horizon(HorizonSpec(horizons=(1,), seeds=(5,), lap_duration=LAP_S),
                        tmp_path / "plain", progress=False)["lap"]["horizons"]["1"]
    seen = run_horizon(HorizonSpec(horizons=(1, 3), seeds=(5,), lap_duration=LAP_S,
                                   preview=True), tmp_path / "preview", progress=False)
    assert seen["lap"]["preview"] is True
    for H in ("1", "3"):
        s = seen["lap"]["horizons"][H]
        assert s["in_lane_fraction"]["mean"] == 1.0
        assert abs(s["d_in_curve_m"]["mean"]) < 0.5 * abs(plain["d_in_curve_m"]["mean"])
        assert s["v_in_curve"]["mean"] < plain["v_in_curve"]["mean"]
    assert (tmp_path / "preview" / "lap.png").stat().st_size > 10_000
