"""A simulated minute of 8 robots on the loop, without cameras, against real time, and against
the same fleet stepped robot by robot (the baseline).

Ours: ``fepilot.experiments.fleet.simulate`` (lane poses, time-of-flight ranges and collision
checks as arrays, one ``act_batch`` per distinct controller with each robot's gap). The
baseline: the same world, but every period a Python loop over the robots calling
``Controller.act`` and the single-robot ``Vehicle`` for each, and the ranges robot by robot.
Prints the real-time factor of each and their ratio (target: ours >= 200x real time).
"""

from __future__ import annotations

import numpy as np

from fepilot.experiments.fleet import RobotSpec, controllers, simulate
from fepilot.sim.tof import TofSensor
from fepilot.sim.track import Track
from fepilot.sim.vehicle import Vehicle, VehicleConfig
from timing import timed

N, SECONDS = 8, 60.0
ROBOTS = tuple(RobotSpec(f"r{i}", "full_lap" if i % 2 else "full_lap_progress", 0.9 * i,
                         "forward") for i in range(N))


def baseline(seed: int) -> None:
    """Robot by robot: per-robot controller calls, vehicles and ranges."""
    track = Track.loop()
    ctrls = controllers(ROBOTS)
    rng = np.random.default_rng(seed)
    cfg = VehicleConfig(wheel_noise_std=0.01)
    cars = [Vehicle(cfg, track.pose_at(r.start_s), rng) for r in ROBOTS]
    tof = TofSensor()
    for _ in range(round(SECONDS / 0.2)):
        poses = np.array([c.pose for c in cars])
        ranges = [tof.true_ranges(poses)[i] for i in range(N)]  # one robot at a time
        for i, car in enumerate(cars):
            lp = track.lane_pose(*car.pose)
            v, w = ctrls[i].act(np.array([lp.d, lp.phi]), "F")
            if np.isfinite(ranges[i]) and ranges[i] < 0.12:
                v = 0.0
            car.step(v, w)


def main(repeats: int = 3) -> None:
    ctrls = controllers(ROBOTS)

    def ours() -> None:
        simulate(ROBOTS, ctrls, 0, SECONDS)

    ours()  # warm-up
    t_ours = min(timed(ours) for _ in range(repeats))
    t_base = min(timed(lambda: baseline(0)) for _ in range(repeats))
    print(f"{N} robots, {SECONDS:.0f} s simulated, no cameras")
    print(f"fleet as arrays (ours):  {t_ours * 1e3:7.1f} ms -> {SECONDS / t_ours:5.0f}x real "
          "time (target >= 200x)")
    print(f"robot by robot (baseline): {t_base * 1e3:5.1f} ms -> {SECONDS / t_base:5.0f}x real "
          "time")
    print(f"ratio: ours is {t_base / t_ours:.1f}x the baseline")


if __name__ == "__main__":
    main()
