"""Langevin sampling of the rover's continuous pi*(u|x): 1000 samples per control step.

Target (issue 7): 1000 samples per control step in at most 10 ms on one core. The vectorized
sampler runs 1000 MALA chains at once from the stratified ``cells`` start (16 x 16 cells) for a
few steps and keeps each chain's last state. Baseline: the same MALA step written per chain,
a Python loop over the 1000 chains with scalar math (what the vectorization replaces). For
context, the grid route (pi* on the 107-action grid and 1000 inverse-CDF draws) is timed too.
CPU time (``time.process_time``, all threads counted) per control step, best of 7 repeats; the
quality of the samples is the total-variation distance to the exact density on 20 x 20 bins.

    .venv/bin/python benchmarks/bench_langevin.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from fepilot import Controller
from fepilot.core.langevin import LangevinConfig, reflect
from fepilot.core.sampling import sample_index
from fepilot.rover.continuous import RoverPotential, langevin_actions

N = 1000
X = np.array([0.03, -0.2])
PREF = "F"


def per_step_ms(fn, repeats: int = 7, inner: int = 20) -> float:  # type: ignore[no-untyped-def]
    best = math.inf
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(inner):
            fn()
        best = min(best, (time.process_time() - t) / inner)
    return best * 1e3


def loop_baseline(pot: RoverPotential, u0: np.ndarray, cfg: LangevinConfig,
                  rng: np.random.Generator) -> np.ndarray:
    """The same reflected MALA, one chain at a time (scalar numpy calls per chain)."""
    lo, hi = pot.lower, pot.upper
    h = cfg.step * (hi - lo) ** 2
    std = np.sqrt(2 * h)

    def logq(y: np.ndarray, m: np.ndarray) -> float:
        total = 0.0
        for i in range(2):
            L = hi[i] - lo[i]
            s = 0.0
            for k in range(-3, 4):
                for z in (y[i] + 2 * k * L, 2 * lo[i] - y[i] + 2 * k * L):
                    s += math.exp(-0.5 * ((z - m[i]) / std[i]) ** 2)
            total += math.log(s / (std[i] * math.sqrt(2 * math.pi)))
        return total

    out = np.empty_like(u0)
    for c in range(len(u0)):
        u = u0[c]
        f, g = pot.phi_and_grad(u[None, :])
        f, g = float(f[0]), g[0]
        for _ in range(cfg.steps):
            m = u - h * g
            y = reflect(m + std * rng.standard_normal(2), lo, hi)
            fy, gy = pot.phi_and_grad(y[None, :])
            fy, gy = float(fy[0]), gy[0]
            a = f - fy + logq(u, y - h * gy) - logq(y, m)
            if math.log(rng.random()) < a:
                u, f, g = y, fy, gy
        out[c] = u
    return out


def main() -> None:
    ctrl = Controller.from_preset("full_lap")
    pot = RoverPotential.from_controller(ctrl, X, PREF)
    P = pot.bin_probabilities(20, 20)
    rng = np.random.default_rng(0)
    print(f"state x = {X.tolist()}, preference {PREF}, {N} samples per control step")
    print(f"{'method':<44} {'ms/step':>9} {'TV (20x20, 2e5 samples)':>24}")
    for steps in (2, 5, 10):
        cfg = LangevinConfig(step=0.05, steps=steps, thin=steps)
        ms = per_step_ms(lambda cfg=cfg: langevin_actions(ctrl, X, PREF, N, rng, cfg))
        many = np.concatenate([langevin_actions(ctrl, X, PREF, N, rng, cfg) for _ in range(200)])
        tv = 0.5 * np.abs(pot.histogram(many, 20, 20) - P).sum()
        print(f"{f'vectorized MALA, {N} chains x {steps} steps':<44} {ms:9.2f} {tv:24.4f}")
    floor = np.mean([0.5 * np.abs(rng.multinomial(200 * N, P.ravel()) / (200 * N) - P.ravel()).sum()
                     for _ in range(20)])
    print(f"{'(independent exact draws: the TV noise floor)':<44} {'':9} {floor:24.4f}")
    cfg = LangevinConfig(step=0.05, steps=5, thin=5)
    fast = per_step_ms(lambda: langevin_actions(ctrl, X, PREF, N, rng, cfg))
    u0 = langevin_actions(ctrl, X, PREF, N, rng, LangevinConfig(steps=1, thin=1, step=1e-12))
    t = time.process_time()
    loop_baseline(pot, u0, cfg, rng)
    slow = (time.process_time() - t) * 1e3
    print(f"{f'per-chain Python loop, {N} chains x 5 steps':<44} {slow:9.2f}")

    def grid_draws() -> np.ndarray:
        log_pi = ctrl.log_policy_batch(X[None, :], PREF)[0]
        return np.asarray(ctrl.actions[sample_index(log_pi, rng, size=N)])

    grid = per_step_ms(grid_draws)
    print(f"{f'grid pi* (M={ctrl.M}) + {N} inverse-CDF draws':<44} {grid:9.2f}   (discrete)")
    print(f"speed-up of the vectorized sampler over the loop: {slow / fast:.0f}x; "
          f"target <= 10 ms: {'met' if fast <= 10.0 else 'NOT met'} ({fast:.2f} ms)")


if __name__ == "__main__":
    main()
