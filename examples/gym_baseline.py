"""The paper's controller as a Gymnasium policy, against a PD lane follower.

Both policies drive ``fepilot/LaneFollowing-v0`` (the loop, with the experiments' wheel and
sensing noise, ``fepilot.experiments.runner.REALISTIC_VEHICLE`` / ``REALISTIC_SENSING``) on the
same seeds. The paper's controller is ``Controller.from_preset("full_lap")`` (the lap
experiment's preset) with the operator's preference held at Forward: observation [d, phi] ->
``controller.act([d, phi], "F")``. The PD policy drives at the paper's v_ref = 0.2 m/s and
turns at omega = -(k_d d + k_phi phi): proportional on the offset d, with the heading phi as
its derivative (d' = v sin phi). No curvature feed-forward: it sees only [d, phi].

Prints the mean return (progress along the road, m, minus 1 per step out of the lane) and the
fraction of steps with the robot's centre in its lane for both, writes ``summary.json`` to
``--out`` and records one episode of the paper's controller there as MP4 (gymnasium's
``RecordVideo``, which needs moviepy, in the ``test`` extra; without moviepy the same frames
are written with OpenCV's ``VideoWriter``).

    python examples/gym_baseline.py --episodes 5 --steps 300 --out runs/gym_baseline
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from fepilot.experiments.runner import REALISTIC_SENSING, REALISTIC_VEHICLE
from fepilot.rover.controller import Controller
from fepilot.sim import ENV_ID
from fepilot.sim.env import lane_pose_observation

Policy = Callable[[Any], NDArray[np.float32]]


class PaperPolicy:
    """The integrated controller of a preset with a fixed preference, as a Gymnasium policy.

    Parameters
    ----------
    preset : str
        A shipped preset (default: the lap experiment's ``full_lap``).
    preference : str
        The operator's preference held throughout (default: Forward).
    seed : int
    """

    def __init__(self, preset: str = "full_lap", preference: str = "F", seed: int = 0) -> None:
        self.controller = Controller.from_preset(preset, seed=seed)
        self.preference = preference

    def __call__(self, obs: Any) -> NDArray[np.float32]:
        x = lane_pose_observation(obs).astype(np.float64)
        return np.asarray(self.controller.act(x, self.preference), dtype=np.float32)


class PDPolicy:
    """Constant speed, omega = -(k_d d + k_phi phi).

    Parameters
    ----------
    v : float
        Speed, m/s.
    k_d : float
        Gain on the offset d, rad/s per m.
    k_phi : float
        Gain on the heading error phi, rad/s per rad.
    """

    def __init__(self, v: float = 0.2, k_d: float = 10.0, k_phi: float = 4.0) -> None:
        self.v, self.k_d, self.k_phi = float(v), float(k_d), float(k_phi)

    def __call__(self, obs: Any) -> NDArray[np.float32]:
        d, phi = (float(a) for a in lane_pose_observation(obs))
        return np.array([self.v, -(self.k_d * d + self.k_phi * phi)], dtype=np.float32)


def make_env(steps: int, **kwargs: Any) -> gym.Env[Any, Any]:
    """The loop with the experiments' noise, ``steps`` control periods long."""
    return gym.make(ENV_ID, track="loop", max_steps=steps, vehicle=REALISTIC_VEHICLE,
                    sensing=REALISTIC_SENSING, **kwargs)


def run_episode(env: gym.Env[Any, Any], policy: Policy, seed: int) -> dict[str, Any]:
    """One episode: its return, steps, in-lane fraction and whether it left the road."""
    half_lane = 0.5 * float(env.get_wrapper_attr("track").lane_width)
    obs, _ = env.reset(seed=seed)
    ret, steps, in_lane, terminated, truncated = 0.0, 0, 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        ret += float(reward)
        steps += 1
        in_lane += int(abs(info["d_true"]) <= half_lane)
    return {"seed": seed, "return": ret, "steps": steps, "in_lane": in_lane / steps,
            "left_road": bool(terminated)}


def evaluate(policy: Policy, seeds: Sequence[int], steps: int) -> dict[str, Any]:
    """Episodes on ``seeds`` and their means."""
    env = make_env(steps)
    episodes = [run_episode(env, policy, s) for s in seeds]
    env.close()
    returns = np.array([e["return"] for e in episodes])
    return {"mean_return": float(returns.mean()), "std_return": float(returns.std()),
            "in_lane": float(np.mean([e["in_lane"] for e in episodes])),
            "left_road": sum(e["left_road"] for e in episodes), "episodes": episodes}


def record_video(policy: Policy, seed: int, steps: int, out: Path, view: str,
                 name: str) -> Path:
    """One episode rendered (``render_view=view``) to ``out/<name>-episode-0.mp4``."""
    try:
        import moviepy  # noqa: F401  (what RecordVideo writes with)
    except ModuleNotFoundError:
        return _record_with_opencv(policy, seed, steps, out, view, name)
    env: gym.Env[Any, Any] = gym.wrappers.RecordVideo(
        make_env(steps, render_mode="rgb_array", render_view=view), str(out),
        episode_trigger=lambda k: k == 0, name_prefix=name, disable_logger=True)
    run_episode(env, policy, seed)
    env.close()
    return out / f"{name}-episode-0.mp4"


def _record_with_opencv(policy: Policy, seed: int, steps: int, out: Path, view: str,
                        name: str) -> Path:
    import cv2

    env = make_env(steps, render_mode="rgb_array", render_view=view)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}-episode-0.mp4"
    writer: Any = None
    obs, _ = env.reset(seed=seed)
    done = False
    while True:
        frame = np.asarray(env.render())
        if writer is None:
            h, w = frame.shape[:2]
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"),
                                     float(env.metadata["render_fps"]), (w, h))
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        if done:
            break
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        done = terminated or truncated
    writer.release()
    env.close()
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="seeds per policy")
    parser.add_argument("--steps", type=int, default=300,
                        help="control periods (0.2 s) per episode")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--view", choices=("camera", "map"), default="map",
                        help="what the video shows")
    parser.add_argument("--out", type=Path, default=Path("runs/gym_baseline"))
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.steps < 1:
        parser.error("--episodes and --steps must be >= 1")
    seeds = list(range(args.seed, args.seed + args.episodes))
    policies: dict[str, Policy] = {"full_lap": PaperPolicy(seed=args.seed), "pd": PDPolicy()}
    results = {name: evaluate(policy, seeds, args.steps) for name, policy in policies.items()}
    print(f"{args.episodes} episode(s) of {args.steps * 0.2:g} s on the loop, seeds {seeds}")
    print(f"{'policy':<10} {'mean return (m)':>16} {'in lane':>8} {'left road':>10}")
    for name, r in results.items():
        ret = f"{r['mean_return']:.3f} ± {r['std_return']:.3f}"
        print(f"{name:<10} {ret:>16} {r['in_lane']:>8.3f} {r['left_road']:>10d}")
    video = record_video(PaperPolicy(seed=args.seed), seeds[0], args.steps, args.out,
                         args.view, "full_lap")  # creates --out
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"env": ENV_ID, "episodes": args.episodes, "steps": args.steps, "seeds": seeds,
               "view": args.view, "video": video.name, "policies": results}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"video: {video}")
    print(f"summary: {args.out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
