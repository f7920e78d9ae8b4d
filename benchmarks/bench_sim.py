"""One simulated full lap without camera against real time (issue 3, item 7).

Times the closed loop of ``fepilot experiment lap`` (truth sensor with noise, the real
``full_lap`` Controller, vehicle at 0.01 s sub-steps) over the simulated time of one lap, and
the simulator alone (track + vehicle, no controller) over the same steps; prints each
speed-up factor over real time.
"""

from __future__ import annotations

import numpy as np

from fepilot import Controller
from fepilot.experiments.runner import Testbed, run_experiment
from fepilot.human.scripted import Schedule
from fepilot.sim.vehicle import Vehicle
from timing import timed


def main(repeats: int = 5) -> None:
    ctrl = Controller.from_preset("full_lap")
    sched = Schedule.constant("F")
    tb = Testbed()
    probe = run_experiment(ctrl, sched, kind="lap", duration=60.0, seed=0, testbed=tb)
    lap_s = float(np.interp(probe.track.length, probe.arrays["s"], probe.arrays["time"]))
    lap_s = round(lap_s / 0.2) * 0.2
    best = min(timed(lambda: run_experiment(ctrl, sched, kind="lap", duration=lap_s, seed=1,
                                             testbed=tb)) for _ in range(repeats))
    cmds = np.c_[probe.arrays["chosen_v"], probe.arrays["chosen_omega"]][: round(lap_s / 0.2)]

    def sim_only() -> None:
        veh = Vehicle(tb.vehicle, probe.track.start_pose(), np.random.default_rng(0))
        for v, w in cmds:
            probe.track.lane_pose(*veh.pose)
            veh.step(float(v), float(w))

    sim = min(timed(sim_only) for _ in range(repeats))
    print(f"one lap = {lap_s:.1f} s simulated ({len(cmds)} control steps)")
    print(f"closed loop (controller + simulator): {best * 1e3:.1f} ms -> "
          f"{lap_s / best:.0f}x faster than real time")
    print(f"simulator alone (track + vehicle):    {sim * 1e3:.1f} ms -> "
          f"{lap_s / sim:.0f}x faster than real time")


if __name__ == "__main__":
    main()
