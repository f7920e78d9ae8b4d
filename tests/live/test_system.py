"""The live loop: logging, the final zero command, faults, pause and reset, configuration."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fepilot.drive.loop import log_columns
from fepilot.live import LIVE_COLUMNS, LiveConfig
from fepilot.recording.csvlog import COLUMNS, read_log
from tests.support import wait_until


def test_finite_run_logs_every_step_and_ends_with_zero(make_system):
    system = make_system(control=True, duration=1.0)
    assert system.wait(timeout=10.0)
    system.stop()
    log = read_log(system.log_path)
    n = system.n_steps
    assert n == 5
    assert len(log["step"]) == n + 1  # every control step, then the halt row
    assert list(log["step"]) == list(range(n + 1))
    assert log["halt"][-1] == 1 and np.all(log["halt"][:-1] == 0)
    assert log["chosen_v"][-1] == 0.0 and log["chosen_omega"][-1] == 0.0
    with open(system.log_path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    assert tuple(header) == COLUMNS + LIVE_COLUMNS + log_columns(system.controller)
    assert {"pred_d", "pred_phi", "theta_d_S"} <= set(header)
    metrics = json.loads((system.out / "metrics.json").read_text())
    assert metrics["steps"] == n + 1
    stop_reason = metrics["live"]["stop_reason"]
    assert stop_reason == "duration reached"
    assert metrics["live"]["final_command"] == [0.0, 0.0]
    assert (system.out / "config.toml").read_text().startswith("[rover]")


def test_sim_time_and_true_pose_follow_the_vehicle(make_system):
    system = make_system(ideal=True)
    for _ in range(3):
        system.submit("F", "test")
        system.step_once()
    log = read_log(system.log_path)
    assert np.allclose(log["time"], np.arange(3) * system.params.dt)
    # ideal testbed: the controller saw the ground truth, and x grows at v along +x
    assert np.allclose(log["d"], log["d_true"]) and np.allclose(log["phi"], log["phi_true"])
    x_next = system.vehicle.pose[0]
    assert x_next > log["x"][-1]


def test_every_logged_row_is_on_disk_before_the_next_step(make_system):
    system = make_system()
    for k in range(4):
        system.step_once()
        rows = system.log_path.read_text().strip().splitlines()
        assert len(rows) == k + 2  # header + k + 1 rows, flushed


class BrokenSensor:
    """A sensor that fails, as a disconnected camera would."""

    name = "broken"

    def reset(self) -> None:
        pass

    def measure(self, *args, **kwargs):
        raise RuntimeError("sensor unplugged")


def test_a_fault_in_the_loop_stops_the_robot(make_system):
    system = make_system(control=True)
    system.submit("F", "test")
    assert wait_until(lambda: system.step_index >= 2)
    system.sensor = BrokenSensor()
    assert system.wait(timeout=5.0)
    system.stop()
    assert system.fault is not None and "sensor unplugged" in system.fault
    log = read_log(system.log_path)
    assert log["halt"][-1] == 1 and log["chosen_v"][-1] == 0 and log["chosen_omega"][-1] == 0
    assert system.metrics["live"]["fault"] == system.fault


def test_pause_freezes_and_reset_restarts(make_system):
    system = make_system(control=True)
    system.submit("F", "test")
    assert wait_until(lambda: system.step_index >= 3)
    system.set_paused(True)
    k = system.step_index
    assert wait_until(lambda: system.state.latest()[0]["paused"])
    frozen = system.vehicle.pose
    assert not wait_until(lambda: system.step_index > k + 1, timeout=0.8)
    assert system.vehicle.pose == frozen
    system.request_reset()
    system.set_paused(False)
    assert wait_until(lambda: system.episode == 1 and system.step_index > k + 1)
    log = read_log(system.log_path)
    first = np.flatnonzero(log["episode"] == 1)[0]
    assert (log["x"][first], log["y"][first], log["theta"][first]) == pytest.approx(
        system.start_pose)


def test_camera_frames_follow_the_sub_step_path(make_system):
    system = make_system(ideal=True)
    system.submit("F", "test")
    system.step_once()
    path = system.vehicle.path
    assert path.shape == (round(system.params.dt / system.testbed.vehicle.substep) + 1, 3)
    frame = system.frames.latest()
    assert frame is not None and (frame.width, frame.height) == (640, 480)
    assert frame.jpeg[:2] == b"\xff\xd8"
    x = system.pose_now()[0]
    assert path[0, 0] <= x <= path[-1, 0]


def test_config_is_validated():
    with pytest.raises(ValueError, match="nonsense"):
        LiveConfig.from_mapping({"nonsense": 1})
    with pytest.raises(ValueError, match="camera_fps"):
        LiveConfig(camera_fps=0)
    with pytest.raises(ValueError, match="safe_mode"):
        LiveConfig(safe_mode="panic")
    with pytest.raises(ValueError, match="timeout_s"):
        LiveConfig(timeout_s=math.nan)
    assert "link_token" not in LiveConfig(link_token="x").to_dict()


def test_langevin_sampler_drives_the_live_loop(make_system):
    from fepilot import Controller
    from fepilot.live import LiveConfig, LiveSystem

    ctrl = Controller.from_preset("full_lap", sampler="langevin")
    system = LiveSystem(LiveConfig(link_port=0, camera_fps=15.0), controller=ctrl).start(
        control=False)
    try:
        system.submit("F", "test")
        snaps = [system.step_once() for _ in range(5)]
    finally:
        system.stop()
    v = np.array([s["chosen"]["v"] for s in snaps])
    # Continuous actions (off the grid) near u_ref = (0.2, 0) on the first straight.
    assert np.all(np.isfinite(v)) and np.all(np.abs(v - 0.2) < 0.05)
    assert not np.all(np.isin(v, ctrl.actions[:, 0]))


def test_vision_perception_in_the_live_loop(make_system):
    system = make_system(perception="vision")
    system.submit("F", "test")
    snaps = [system.step_once() for _ in range(25)]
    system.stop()
    log = read_log(system.log_path)
    seen = np.array([[s["d"], s["phi"]] for s in snaps])
    true = np.array([[s["d_true"], s["phi_true"]] for s in snaps])
    # The estimate comes from the camera image, not the ground truth: close, not equal.
    assert np.all(log["known"][:-1] == 1)
    assert np.median(np.abs(seen[5:, 0] - true[5:, 0])) < 0.02
    assert not np.allclose(seen, true)
    assert np.all(np.abs(true[:, 0]) < 0.105)  # and the robot keeps its lane


def test_online_learning_in_the_live_loop_saves_the_posterior(make_system):
    """--learn online: the live loop learns from its transitions and leaves env_model.npz,
    which the next run loads with --env-model."""
    from fepilot.rover.env_filter import FilteredLaneModel
    from fepilot.rover.env_model import load_environment_model

    system = make_system(learn="online", ideal=True)
    system.submit("F", "test")
    for _ in range(40):
        system.step_once()
    model = system.controller.environment_model
    assert isinstance(model, FilteredLaneModel) and model.accepted > 20  # the default learner
    system.stop()
    log = read_log(system.log_path)
    assert np.ptp(log["theta_phi_w"][:-1]) > 0  # the parameters move while it learns
    saved = load_environment_model(system.out / "env_model.npz")
    np.testing.assert_array_equal(saved.theta, model.theta)
    again = make_system(env_model=system.out / "env_model.npz")
    np.testing.assert_array_equal(again.controller.environment_model.theta, model.theta)


def test_a_slow_first_frame_is_not_a_stale_pose(make_system):
    """The pose is stamped when the measurement is done: a sensor that takes longer than the
    pose timeout (a camera pipeline warming up) still drives the step it measured for."""
    import time as _time

    from fepilot.sim.sensors import TruthSensor

    class SlowSensor(TruthSensor):
        def measure(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            _time.sleep(0.6)  # longer than the 0.5 s pose timeout
            return super().measure(*args, **kwargs)

    system = make_system()
    system.sensor = SlowSensor()
    system.submit("F", "test")
    snap = system.step_once()
    system.stop()
    assert snap["chosen"]["v"] > 0  # driven by the fresh pose, not stopped as stale
    assert read_log(system.log_path)["reason"][0] == "control"
