"""The look-ahead's cost (issue 13, item 4): precompute time of the cost-to-go and the per-step
cost of ``act`` for H = 1, 3, 10 on the paper grid, side by side with H = 1 (the paper)."""

from __future__ import annotations

import time

import numpy as np

from fepilot import Controller
from fepilot.rover.preferences import Preference


def main(steps: int = 300) -> None:
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-0.08, 0.08, 64), rng.uniform(-0.5, 0.5, 64)])
    base = None
    for H in (1, 3, 10):
        t0 = time.perf_counter()
        ctrl = Controller.from_preset("full_lap", horizon=H)
        if ctrl._lookahead is not None:
            for pref in Preference:  # the cache of every preference
                ctrl._lookahead.values(pref)
        pre = time.perf_counter() - t0
        t0 = time.perf_counter()
        for k in range(steps):
            ctrl.act(states[k % 64], "F")
        per = (time.perf_counter() - t0) / steps
        base = per if base is None else base
        grid = ctrl.params.horizon_grid
        print(f"H = {H:2d}: build + cost-to-go for 5 preferences {pre * 1e3:7.1f} ms "
              f"({grid} x {grid} grid, M = {ctrl.M}); act {per * 1e3:.3f} ms/step, "
              f"{per / base:.1f}x the one-step policy")


if __name__ == "__main__":
    main()
