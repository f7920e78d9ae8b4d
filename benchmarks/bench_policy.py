"""Benchmark: Controller.act against the authors' per-action loop, side by side in one run.

The baseline mirrors the authors' controller as NOTES.md describes it: for each grid action,
one regression prediction (a scikit-learn LinearRegression loaded with our coef/intercept, as
their .npz was produced) and one cost evaluation, in Python, then weights, normalization and
the argmax. Prints per-step times and the ratio, plus the large-grid and batch figures.

    .venv/bin/python benchmarks/bench_policy.py
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Iterator

import numpy as np

from fepilot import Controller


def authors_loop_step(ctrl: Controller, reg, x, u_ref) -> tuple[float, float]:
    """One control step the way the authors' node computes it: a Python loop over actions."""
    p = ctrl.params
    d, phi = float(x[0]), float(x[1])
    weights, actions = [], []
    for v, w in ctrl.actions:
        if abs(w) > 1e-6:  # environment model mean mu_p (exact unicycle)
            d_p = d + (v / w) * (math.cos(phi) - math.cos(phi + w * p.dt))
        else:
            d_p = d + v * math.sin(phi) * p.dt
        phi_p = phi + w * p.dt
        mu_p = np.array([d_p, phi_p])
        mu_q = reg.predict(np.array([[d, phi, v, w, p.dt]]))[0]  # generative model mean
        kl = np.sum((mu_p - mu_q) ** 2) / (2 * p.sigma_p**2)
        d_bar, phi_bar = mu_p[0] / p.d_scale, mu_p[1] / p.phi_scale
        c_err = p.gamma_d * d_bar**2 + p.gamma_phi * phi_bar**2 + p.gamma_c * d_bar * phi_bar
        c_bar = p.gamma_barrier * (np.log(1 + np.exp(p.beta * (abs(d_bar) - p.d_th))) / p.beta) ** 2
        dv, dw = (v - u_ref[0]) / p.sigma_v, (w - u_ref[1]) / p.sigma_omega
        q = np.exp(-0.5 * (dv**2 + dw**2))
        weights.append(q * np.exp(-(kl + c_err + c_bar)))
        actions.append((v, w))
    weights_arr = np.array(weights)
    if weights_arr.sum() == 0:  # their fallback to the prior (never needed in log space)
        weights_arr = np.ones_like(weights_arr)
    probs = weights_arr / weights_arr.sum()
    return actions[int(np.argmax(probs))]


def time_per_call(fn, repeat: int) -> float:
    """Median seconds per call over ``repeat`` calls (after a warm-up)."""
    for _ in range(min(20, repeat)):
        fn()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def main() -> None:
    from sklearn.linear_model import LinearRegression

    ctrl = Controller.from_preset("full_lap")
    reg = LinearRegression()
    reg.coef_ = ctrl.generative_model.coef
    reg.intercept_ = ctrl.generative_model.intercept
    reg.n_features_in_ = 5
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-0.08, 0.08, 64), rng.uniform(-0.5, 0.5, 64)])
    u_ref = ctrl.u_ref("F")
    for x in states[:8]:  # the two compute the same action
        assert authors_loop_step(ctrl, reg, x, u_ref) == ctrl.act(x, "F")

    k = iter(range(10**9))
    t_base = time_per_call(lambda: authors_loop_step(ctrl, reg, states[next(k) % 64], u_ref), 30)
    t_ours = time_per_call(lambda: ctrl.act(states[next(k) % 64], "F"), 3000)
    print(f"paper grid (M = {ctrl.M}): authors' per-action loop {t_base * 1e3:8.3f} ms/step")
    print(f"paper grid (M = {ctrl.M}): Controller.act          {t_ours * 1e3:8.4f} ms/step")
    print(f"ratio: {t_base / t_ours:.0f}x faster (target >= 500x)")

    big = Controller.from_preset("full_lap", M_v=100, M_omega=100, feasibility_filter=False)
    t_big = time_per_call(lambda: big.act(states[next(k) % 64], "F"), 300)
    print(f"10,000-action grid (M = {big.M}): Controller.act {t_big * 1e3:.3f} ms/step "
          "(target < 1 ms)")

    batch = np.column_stack([rng.uniform(-0.1, 0.1, 1024), rng.uniform(-0.6, 0.6, 1024)])
    t_batch = time_per_call(lambda: ctrl.act_batch(batch, "F"), 100)
    t_probs = time_per_call(lambda: ctrl.policy_batch(batch, "F"), 100)
    print(f"batch of 1024 states (M = {ctrl.M}): act_batch {t_batch * 1e3:.3f} ms, "
          f"policy_batch {t_probs * 1e3:.3f} ms (target < 5 ms)")

    # With the learnable environment model (docs/learning.md): the general path with the full
    # predictive covariance, against the per-action loop of the authors above; both learners.
    for estimator in ("filter", "regression"):
        _learned(estimator, ctrl, states, rng, k, t_base)


def _learned(estimator: str, ctrl: Controller, states: np.ndarray, rng: np.random.Generator,
             k: Iterator[int], t_base: float) -> None:
    """Controller.act with a learnable environment model, at the prior and after 300
    observations, and one observe."""
    from fepilot.rover.env_model import EnvContext, LearnedLaneModelConfig, make_environment_model

    model = make_environment_model(LearnedLaneModelConfig(dt=ctrl.params.dt, estimator=estimator))
    learned = Controller(ctrl.params.replace(generative_state="environment"),
                         environment_model=model)
    ctx = EnvContext(u_hist=np.tile([0.2, 0.3], (model.config.history, 1)), kappa=2.4)
    u0 = np.array([0.2, 0.5])  # driving: inside the model's operating region (min_speed)
    x0 = states + rng.normal(0.0, [0.01, 0.05], (64, 2))

    def observe() -> None:
        i = next(k) % 64
        model.observe(states[i], u0, ctx, x0[i])

    def act() -> None:
        learned.act(states[next(k) % 64], "F", context=ctx)

    t_fresh = time_per_call(act, 100)
    t_obs = time_per_call(observe, 300)
    t_learn = time_per_call(act, 300)
    assert model.accepted > 0 and model.skipped == 0
    print(f"learned environment model, {estimator} (M = {learned.M}): Controller.act "
          f"{t_fresh * 1e3:.3f} ms/step at the prior, {t_learn * 1e3:.3f} ms after 300 "
          f"observations ({t_base / t_learn:.0f}x the authors' loop); observe "
          f"{t_obs * 1e3:.3f} ms (target: both well inside the 200 ms period)")

if __name__ == "__main__":
    main()
