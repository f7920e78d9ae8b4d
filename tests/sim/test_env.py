"""The Gymnasium environment: API conformance, determinism, rewards and termination."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fepilot.sim
from fepilot.sim.env import LaneFollowingEnv
from fepilot.sim.vehicle import SensingNoise, VehicleConfig

NOISY = {"sensing": SensingNoise(0.01, 0.05), "vehicle": VehicleConfig(wheel_noise_std=0.01)}


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("track", ["loop", "loop-cw", "straight"])
def test_env_checker(track: str) -> None:
    check_env(LaneFollowingEnv(track=track, **NOISY), skip_render_check=True)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_registered_id() -> None:
    env = gym.make(fepilot.sim.ENV_ID)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert {"d_true", "phi_true", "x", "y", "theta", "segment"} <= set(info)
    env.close()


def _rollout(seed: int) -> list[tuple[list[float], float, float]]:
    env = LaneFollowingEnv(**NOISY)
    obs, info = env.reset(seed=seed)
    out = [(obs.tolist(), 0.0, info["x"])]
    for k in range(40):
        action = np.array([0.2, 0.5 * np.sin(k)], dtype=np.float32)
        obs, r, _, _, info = env.step(action)
        out.append((obs.tolist(), r, info["x"]))
    return out


def test_same_seed_same_episode() -> None:
    assert _rollout(7) == _rollout(7)
    assert _rollout(7) != _rollout(8)


def test_reward_is_progress_and_lane_exit_terminates() -> None:
    env = LaneFollowingEnv(track="straight")
    env.reset(seed=0, options={"s": 0.0, "d": 0.0, "phi": 0.0})
    _, r, term, trunc, _ = env.step([0.2, 0.0])
    assert r == pytest.approx(0.04)
    assert not term
    assert not trunc
    terminated = False
    for _ in range(30):
        # a steady left turn of radius 0.55 m takes the robot out of its lane
        _, r, terminated, _, info = env.step([0.3, 1.0])
        if terminated:
            break
    assert terminated and abs(info["d_true"]) > 0.21


def test_reset_options_are_checked() -> None:
    env = LaneFollowingEnv()
    with pytest.raises(ValueError, match="bogus"):
        env.reset(seed=0, options={"bogus": 1})
    with pytest.raises(ValueError, match="finite"):
        env.reset(seed=0)
        env.step([float("nan"), 0.0])


def test_camera_observation_when_available() -> None:
    camera_mod = pytest.importorskip("fepilot.sim.camera")
    env = LaneFollowingEnv(camera=camera_mod.Camera())
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
