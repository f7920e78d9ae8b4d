"""Closed loop with ``--perception vision``: camera + estimator instead of ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot import Controller
from fepilot.cli import main
from fepilot.drive.config import SafeReaction
from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import run_experiment
from fepilot.experiments.sensors import TruthSensor, make_sensor, perception_names
from fepilot.experiments.vision import VisionSensor, vision_env
from fepilot.human.scripted import load_scenario
from fepilot.sim.track import Track


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "preset"), [("straight", "straight"), ("lap", "full_lap")])
def test_vision_keeps_the_robot_in_its_lane(kind: str, preset: str) -> None:
    r = run_experiment(Controller.from_preset(preset), load_scenario(kind), kind=kind,
                       duration=50.0, seed=0, sensor=make_sensor("vision"))
    m = compute_metrics(r)
    assert r.perception == "vision"
    assert m["lane_departures"] == 0 and m["in_lane_fraction"] == 1.0
    a = r.arrays
    # the controller saw the camera's estimate, not the truth: close to it, but not equal
    err = np.abs(a["d"] - a["d_true"])
    assert 0.0 < np.median(err) < 0.01
    assert m["progress_m"] > 5.0  # it drove (0.2 m/s for most of the 50 s)


def test_vision_is_registered_explicitly() -> None:
    assert {"truth", "vision"} <= set(perception_names())
    assert isinstance(make_sensor("vision"), VisionSensor)


def test_unknown_pose_stops_or_slows_the_robot() -> None:
    class Flaky:
        """Ground truth, but every third step there is no estimate."""

        name = "flaky"

        def __init__(self) -> None:
            self.truth, self.k = TruthSensor(), 0

        def reset(self) -> None:
            self.k = 0

        def measure(self, track, pose, rng, *, t, command):  # type: ignore[no-untyped-def]
            self.k += 1
            if self.k % 3 == 0:
                return math.nan, math.nan, 0.0
            return self.truth.measure(track, pose, rng, t=t, command=command)

    ctrl = Controller.from_preset("full_lap")
    for safe in (SafeReaction("stop"), SafeReaction("slow", 0.5)):
        r = run_experiment(ctrl, load_scenario("lap"), kind="lap", duration=6.0,
                           sensor=Flaky(), safe=safe)
        a = r.arrays
        unknown = ~a["known"]
        assert unknown.sum() == r.invalid_measurements == 10
        assert np.flatnonzero(unknown).tolist() == list(range(2, 30, 3))
        v, w = a["chosen_v"][unknown], a["chosen_omega"][unknown]
        if safe.mode == "stop":
            assert np.all(v == 0.0) and np.all(w == 0.0)
        else:  # half of what the policy picks at the held estimate: at most half of v_max
            assert np.all(v <= 0.5 * ctrl.params.v_max + 1e-12) and np.any(v > 0)
        assert np.all(np.isfinite(a["chosen_v"])) and np.all(np.isfinite(a["chosen_omega"]))


def test_safe_reaction() -> None:
    assert SafeReaction("stop").apply(0.2, 1.0, False) == (0.0, 0.0)
    assert SafeReaction("slow", 0.5).apply(0.2, 1.0, False) == (0.1, 0.5)
    assert SafeReaction().apply(0.2, 1.0, True) == (0.2, 1.0)
    assert SafeReaction().apply(float("nan"), 0.0, True) == (0.0, 0.0)
    with pytest.raises(ValueError, match="mode"):
        SafeReaction("brake")


def test_unknown_when_nothing_visible() -> None:
    tr = Track.loop()
    sensor = VisionSensor()
    _, ymin, xmax, ymax = tr.bounds()
    # beyond the track, looking away from it at the empty floor
    d, phi, conf = sensor.measure(tr, (xmax + 1.0, 0.5 * (ymin + ymax), 0.0), None, t=0.0,
                                  command=(0.0, 0.0))
    assert math.isnan(d) and math.isnan(phi) and conf is not None and conf < 0.2
    assert sensor.last is not None and not sensor.last.known


def test_vision_env_observes_the_estimate() -> None:
    env = vision_env(image=True, track="loop")
    obs, info = env.reset(seed=0, options={"s": 0.2, "d": 0.03, "phi": 0.1})
    assert env.observation_space.contains(obs) and obs["image"].shape == (480, 640, 3)
    errs = []
    for _ in range(15):
        d, phi = (float(v) for v in obs["pose"])
        obs, _, term, _, info = env.step([0.2, -4.0 * d - 2.0 * phi])  # a simple P law
        assert not term and info["known"]
        errs.append(abs(float(obs["pose"][0]) - info["d_true"]))
    assert np.median(errs) < 0.015  # the truth stays in info; the observation is estimated
    assert not np.allclose(errs, 0.0)
    plain = vision_env()
    assert plain.observation_space.shape == (2,)


def test_cli_vision(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "v"
    assert main(["experiment", "straight", "--perception", "vision", "--on-unknown", "slow",
                 "--duration", "4", "--figures", "none", "--quiet", "--out", str(out)]) == 0
    assert (out / "metrics.json").is_file()
