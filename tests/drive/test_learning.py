"""Online learning in the one drive loop: which transitions reach the model, and what is logged.

The claims are checked against an independent replay: a second model fed, by hand, the
transitions the loop should have fed (pose, command, previous commands, curvature -> next
pose) must end with the same posterior, bit for bit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fepilot import Controller
from fepilot.drive.config import DriveConfig
from fepilot.drive.loop import DriveLoop, ScheduledPreferences, environment_model, log_columns
from fepilot.human.scripted import Schedule
from fepilot.recording.csvlog import RunLog, read_log
from fepilot.rover.env_filter import FilteredLaneModel
from fepilot.rover.env_model import EnvContext, LearnedLaneModel, LearnedLaneModelConfig
from fepilot.rover.params import load_preset

PARAMS = load_preset("full_lap")


# no gate (the test's poses jump) and learning at any speed: every transition counts
MODEL = LearnedLaneModelConfig(dt=PARAMS.dt, gate=None, min_speed=0.0)


def _learning_loop(**cfg: object) -> tuple[DriveLoop, LearnedLaneModel]:
    model = LearnedLaneModel(MODEL)
    ctrl = Controller(PARAMS.replace(generative_state="environment"), environment_model=model)
    loop = DriveLoop(ctrl, DriveConfig(learn="online", **cfg),  # type: ignore[arg-type]
                     ScheduledPreferences(Schedule.constant("F")), clock=lambda: 0.0)
    return loop, model


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-0.05, 0.05, n), rng.uniform(-0.3, 0.3, n)]


def test_each_fresh_transition_updates_the_model_once() -> None:
    loop, model = _learning_loop()
    poses = _poses(12)
    kappas = [0.0, 2.4, 0.0, -5.46] * 3
    steps = []
    for k, (x, kap) in enumerate(zip(poses, kappas, strict=True)):
        loop.on_lane_pose(*x, now=0.2 * k, kappa=kap)
        steps.append(loop.step(now=0.2 * k))
    assert model.accepted + model.rejected == len(poses) - 1
    assert [s.learned for s in steps] == [False] + [True] * (len(poses) - 1)
    # replay by hand: the commands the loop sent, the history it must have used
    replay = LearnedLaneModel(MODEL)
    H = replay.config.history
    u = np.array([[s.v, s.omega] for s in steps])
    for k in range(len(poses) - 1):
        hist = np.zeros((H, 2))
        past = u[:k][::-1][:H]
        hist[: len(past)] = past
        replay.observe(poses[k], u[k], EnvContext(u_hist=hist, kappa=kappas[k]), poses[k + 1])
    np.testing.assert_array_equal(replay.theta, model.theta)
    np.testing.assert_array_equal(replay.bank.V, model.bank.V)
    np.testing.assert_array_equal(replay.log_w, model.log_w)


def test_no_transition_across_an_unknown_or_rejected_pose() -> None:
    loop, model = _learning_loop()
    x = _poses(6, seed=1)
    loop.on_lane_pose(*x[0], now=0.0)
    loop.step(now=0.0)
    loop.on_pose_unknown(now=0.2)  # the estimator lost the lane
    s = loop.step(now=0.2)
    assert s.reason == "unknown_pose" and not s.moving and not s.learned
    loop.on_lane_pose(*x[1], now=0.4)  # back: nothing learned across the gap
    assert not loop.step(now=0.4).learned
    assert not loop.on_lane_pose(float("nan"), 0.0, now=0.6)  # a NaN pose: ignored
    s = loop.step(now=0.6)  # no fresh pose this step: nothing to learn
    assert not s.learned
    loop.on_lane_pose(*x[2], now=0.8)
    assert not loop.step(now=0.8).learned  # the previous step had no fresh pose
    loop.on_lane_pose(*x[3], now=1.0)
    assert loop.step(now=1.0).learned
    assert model.accepted == 1


def test_logged_prediction_is_the_models_mean_for_the_command(tmp_path: Path) -> None:
    loop, model = _learning_loop()
    csv = RunLog(tmp_path / "log.csv", extra_columns=log_columns(loop.controller))
    loop.csv = csv
    preds, thetas = [], []
    for k, x in enumerate(_poses(8, seed=2)):
        loop.on_lane_pose(*x, now=0.2 * k)
        s = loop.step(now=0.2 * k)
        assert s.context is not None
        want = model.mean(x, np.array([[s.v, s.omega]]), s.context)[0]
        assert s.pred == pytest.approx(tuple(want), abs=1e-15)
        preds.append(want)
        thetas.append(model.theta_dict()["theta_phi_w"])
    csv.close()
    log = read_log(tmp_path / "log.csv")
    np.testing.assert_allclose(np.c_[log["pred_d"], log["pred_phi"]], np.array(preds))
    np.testing.assert_allclose(log["theta_phi_w"], thetas)
    assert not math.isnan(log["theta_d_S"][0])


def test_learning_needs_a_learnable_model() -> None:
    with pytest.raises(ValueError, match="learnable environment model"):
        DriveLoop(Controller(PARAMS), DriveConfig(learn="online"))


def test_a_fixed_model_logs_its_nominal_parameters(tmp_path: Path) -> None:
    ctrl = Controller(PARAMS)
    cols = log_columns(ctrl)
    assert "theta_d_S" in cols and "theta_phi_w" in cols
    loop = DriveLoop(ctrl, DriveConfig(), ScheduledPreferences(Schedule.constant("F")),
                     clock=lambda: 0.0)
    loop.on_lane_pose(0.01, 0.1, now=0.0)
    s = loop.step(now=0.0)
    row = loop.row(s)
    assert row["theta_d_S"] == 1.0 and row["theta_phi_w"] == 1.0
    # the fixed unicycle's one-step prediction, computed independently
    v, w, dt = s.v, s.omega, PARAMS.dt
    d_next = 0.01 + v / w * (math.cos(0.1) - math.cos(0.1 + w * dt)) if w else 0.01 + (
        v * dt * math.sin(0.1))
    assert row["pred_d"] == pytest.approx(d_next, abs=1e-12)
    assert row["pred_phi"] == pytest.approx(0.1 + w * dt, abs=1e-12)


def test_a_refused_update_is_logged_and_keeps_the_posterior(tmp_path: Path) -> None:
    from fepilot.recording.mcap import TOPICS, McapLog, read_messages

    model = LearnedLaneModel(LearnedLaneModelConfig(dt=PARAMS.dt, min_speed=0.0))  # gated
    ctrl = Controller(PARAMS.replace(generative_state="environment"), environment_model=model)
    mcap = McapLog(tmp_path / "run.mcap")
    loop = DriveLoop(ctrl, DriveConfig(learn="online"),
                     ScheduledPreferences(Schedule.constant("F")), mcap=mcap, clock=lambda: 0.0)
    loop.on_lane_pose(-0.45, 0.0, now=0.0)
    loop.step(now=0.0)
    before = model.theta.copy()
    loop.on_lane_pose(0.45, 0.0, now=0.2)  # 0.9 m in one period: a wrong detection
    s = loop.step(now=0.2)
    mcap.close()
    assert not s.learned and loop.updates_rejected == 1 and model.rejected == 1
    np.testing.assert_array_equal(model.theta, before)
    logs = [m.data["message"] for m in read_messages(tmp_path / "run.mcap")
            if m.topic == TOPICS["log"]]
    assert any("environment model update refused" in t and "gated" in t for t in logs)
    assert any(m.topic == TOPICS["env_model"] for m in read_messages(tmp_path / "run.mcap"))


def test_a_saved_posterior_is_read_by_the_learner_that_wrote_it(tmp_path: Path) -> None:
    """--env-model reads either learner's file; an explicit --estimator that contradicts the
    file is an error that says so, and --learn online builds the joint filter by default."""
    LearnedLaneModel(LearnedLaneModelConfig(dt=PARAMS.dt)).save(tmp_path / "regression.npz")
    FilteredLaneModel(LearnedLaneModelConfig(dt=PARAMS.dt)).save(tmp_path / "filter.npz")
    assert isinstance(environment_model(PARAMS.dt, "off", tmp_path / "regression.npz"),
                      LearnedLaneModel)
    assert isinstance(environment_model(PARAMS.dt, "online", tmp_path / "filter.npz",
                                        "filter"), FilteredLaneModel)
    with pytest.raises(ValueError, match="learned by the regression learner"):
        environment_model(PARAMS.dt, "online", tmp_path / "regression.npz", "filter")
    assert isinstance(environment_model(PARAMS.dt, "online"), FilteredLaneModel)
    assert isinstance(environment_model(PARAMS.dt, "online", None, "regression"),
                      LearnedLaneModel)
    assert environment_model(PARAMS.dt, "off") is None
