"""The trust experiment: two scripted operators drive the lap together, pooled in the generative
model (docs/pooling.md), with fixed trust (the preset's spreads, equal weights) and with trust
learned by free energy (docs/trust.md), under sensing noise and actuation delay, over many seeds.

- ``cooperative`` asks for what the task wants: Forward all along (on the curves the agent
  turns with the road; the paper's Left and Right are turns on the spot, never what a lane
  follower needs);
- ``adversarial`` pushes towards the lane edges: Left or Right held 1-2.5 s, side drawn per
  push, with short Forward pauses (0.3-1 s) between pushes.

Variants: ``fixed`` and ``learned`` trust with the preset's cost weights, and ``weak-fixed``,
``weak-learned`` with the task weights divided by 10 (as in the safety experiment), where the
cost alone no longer holds the rover against the adversary.

Each variant writes ``OUT/<variant>/metrics.json`` (the usual aggregated keys, ``operators:
{name: {sigma_v_end, sigma_omega_end, weight_end, agreement, ...}}`` and the per-seed runs),
``trust.png`` (sigma_v, sigma_omega and weight over time), ``lane_pose.png`` (d and phi, every
seed) and ``agreement.png`` (agreement per operator, lane departures per seed); ``OUT/trust.png``
compares the variants.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fepilot.experiments.metrics import aggregate, compute_metrics, grid_tolerance
from fepilot.experiments.runner import REALISTIC_SENSING, RunResult, Testbed, run_experiment
from fepilot.human.scripted import Schedule, pushing_schedule
from fepilot.rover.controller import Controller
from fepilot.rover.params import load_preset
from fepilot.rover.preferences import Preference
from fepilot.sim.vehicle import VehicleConfig

__all__ = ["OPERATORS", "VARIANTS", "TrustSpec", "operator_metrics", "run_trust"]

#: (name, trust, RoverParams overrides) of each variant.
VARIANTS: tuple[tuple[str, str, dict[str, float]], ...] = (
    ("fixed", "fixed", {}), ("learned", "learned", {}),
    *((f"weak-{trust}", trust, {"gamma_barrier": 2.0, "gamma_d": 0.7, "gamma_phi": 0.2,
                                "gamma_c": 0.25}) for trust in ("fixed", "learned")),
)
OPERATORS: tuple[str, ...] = ("cooperative", "adversarial")
PUSH_S, PAUSE_S = (1.0, 2.5), (0.3, 1.0)  # the adversary's pushes and pauses, s


@dataclass(frozen=True)
class TrustSpec:
    """What ``fepilot experiment trust`` runs.

    Attributes
    ----------
    seeds : tuple of int
        One run per seed and variant (the adversary's pushes are drawn from the seed too).
    duration : float
        Simulated seconds per run.
    delay : float
        The robot's actuation delay, s.
    preset : str
        Rover preset (``pooling`` and ``trust`` are set per variant).
    pooling : str
        ``"geometric"`` or ``"arithmetic"``.
    """

    seeds: tuple[int, ...] = tuple(range(10))
    duration: float = 60.0
    delay: float = 0.1
    preset: str = "full_lap"
    pooling: str = "geometric"

    def __post_init__(self) -> None:
        if not self.seeds or not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError("TrustSpec needs seeds and a positive duration")


def schedules(seed: int, duration: float) -> dict[str, Schedule]:
    """The two operators' schedules of one run."""
    push = pushing_schedule(np.random.default_rng(20_000 + seed), duration, burst=PUSH_S,
                            hold=PAUSE_S)
    return {"cooperative": Schedule.constant("F", name="forward"), "adversarial": push}


def operator_metrics(r: RunResult) -> dict[str, dict[str, Any]]:
    """Per operator of a run: their trust at the end, the share of their steps (preference F, L
    or R in force) whose chosen action equals their u_ref up to half a grid step
    (``agreement``), the share whose chosen action turns their way (``direction``: omega of the
    sign of their Left/Right, |omega| below the tolerance for Forward), and how hard the robot
    turns their way while they ask for a turn (``pull``: the mean of omega, sign-flipped for
    Right, over their Left/Right steps, rad/s)."""
    tol_v, tol_w = grid_tolerance(r)
    v, w = r.arrays["chosen_v"], r.arrays["chosen_omega"]
    out: dict[str, dict[str, Any]] = {}
    for name, a in r.operators.items():  # per operator: two
        prefs = a["preference"]
        driving = np.isin(prefs, [p.value for p in (Preference.FORWARD, Preference.LEFT,
                                                    Preference.RIGHT)])
        ref = np.array([r.controller.u_ref(p) if p in ("F", "L", "R") else (np.nan, np.nan)
                        for p in prefs])
        exact = (np.abs(v - ref[:, 0]) <= tol_v) & (np.abs(w - ref[:, 1]) <= tol_w)
        way = np.where(prefs == "L", w > tol_w, np.where(prefs == "R", w < -tol_w,
                                                         np.abs(w) <= tol_w))
        seen = np.flatnonzero(np.isfinite(a["weight"]))
        last = int(seen[-1]) if seen.size else -1
        n = int(np.sum(driving))
        turn = np.isin(prefs, ["L", "R"])
        signed = np.where(prefs == "R", -w, w)
        out[name] = {
            "steps": n,
            "sigma_v_end": float(a["sigma_v"][last]) if last >= 0 else None,
            "sigma_omega_end": float(a["sigma_omega"][last]) if last >= 0 else None,
            "weight_end": float(a["weight"][last]) if last >= 0 else None,
            "agreement": float(np.mean(exact[driving])) if n else None,
            "direction": float(np.mean(way[driving])) if n else None,
            "pull": float(np.mean(signed[turn])) if np.any(turn) else None,
        }
    return out


def _run_metrics(r: RunResult) -> dict[str, Any]:
    m = compute_metrics(r)
    margin = r.track.lane_width / 2 - np.abs(r.path_d)
    return {**m, "min_margin_m": float(np.min(margin)), "operators": operator_metrics(r)}


def _operators_summary(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name in OPERATORS:
        entry: dict[str, Any] = {}
        for key in ("sigma_v_end", "sigma_omega_end", "weight_end", "agreement", "direction",
                    "pull"):
            vals = [r["operators"][name][key] for r in runs
                    if r["operators"][name][key] is not None]
            entry[key] = float(np.mean(vals)) if vals else None
            entry[f"{key}_std"] = float(np.std(vals)) if vals else None
        out[name] = entry
    return out


def run_trust(spec: TrustSpec, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run every variant on every seed; write each variant's folder and ``OUT/trust.png``.

    Returns
    -------
    dict
        ``{"variants": {name: metrics}, "text": the printed summary}``.
    """
    from tqdm import tqdm

    from fepilot.experiments import trust_figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tb = Testbed(vehicle=VehicleConfig(wheel_noise_std=0.01, delay=spec.delay),
                 sensing=REALISTIC_SENSING)
    variants: dict[str, dict[str, Any]] = {}
    with tqdm(total=len(VARIANTS) * len(spec.seeds), desc="trust", unit="run",
              disable=not progress) as bar:
        for variant, trust, weights in VARIANTS:
            ctrl = Controller(load_preset(spec.preset, trust=trust, pooling=spec.pooling,
                                          **weights))
            results: list[RunResult] = []
            for seed in spec.seeds:
                ops = schedules(seed, spec.duration)
                results.append(run_experiment(ctrl, ops["cooperative"], kind="lap",
                                              duration=spec.duration, seed=seed, testbed=tb,
                                              operators=ops))
                bar.update(1)
            runs = [_run_metrics(r) for r in results]
            folder = out / variant
            folder.mkdir(parents=True, exist_ok=True)
            p = ctrl.params
            metrics = {
                "experiment": "trust", "variant": variant, "trust": trust,
                "cost_weights": {k: getattr(p, k) for k in ("gamma_d", "gamma_phi", "gamma_c",
                                                            "gamma_barrier")},
                "pooling": spec.pooling, "preset": spec.preset, "duration_s": spec.duration,
                "delay_s": spec.delay,
                "trust_bounds": {"sigma_v": [p.trust_sigma_v_min, p.trust_sigma_v_max],
                                 "sigma_omega": [p.trust_sigma_omega_min,
                                                 p.trust_sigma_omega_max],
                                 "weight_min": p.trust_weight_min, "window": p.trust_window},
                **aggregate(runs),
                "min_margin_m": float(min(r["min_margin_m"] for r in runs)),
                "runs_with_departure": int(sum(r["lane_departures"] > 0 for r in runs)),
                "operators": _operators_summary(runs),
                "per_run": [{k: r[k] for k in ("seed", "lane_departures", "min_margin_m",
                                               "in_lane_fraction", "distance_m", "operators")}
                            for r in runs],
            }
            (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n",
                                                 encoding="utf-8")
            trust_figures.write_variant(results, metrics, folder)
            variants[variant] = metrics
    trust_figures.plot_comparison(variants, out / "trust.png")
    return {"variants": variants, "text": describe(variants, out)}


def describe(variants: dict[str, dict[str, Any]], out: Path) -> str:
    """The printed table: per variant and operator, the trust at the end and the agreement."""
    lines = [f"{'variant':<13} {'operator':<12} {'sigma_v':>8} {'sigma_w':>8} {'weight':>7} "
             f"{'agree':>6} {'way':>5} {'pull':>6}   lane departures / min margin"]
    for name, m in variants.items():
        for i, op in enumerate(OPERATORS):
            o = m["operators"][op]

            def f(key: str, fmt: str, o: dict[str, Any] = o) -> str:
                return "-" if o[key] is None else format(o[key], fmt)
            tail = (f"   {m['total_lane_departures']} in {m['runs_with_departure']}/"
                    f"{m['runs']} runs, {100 * m['min_margin_m']:.1f} cm" if i == 0 else "")
            lines.append(f"{name:<13} {op:<12} {f('sigma_v_end', '.3f'):>8} "
                         f"{f('sigma_omega_end', '.2f'):>8} {f('weight_end', '.2f'):>7} "
                         f"{f('agreement', '.0%'):>6} {f('direction', '.0%'):>5} "
                         f"{f('pull', '+.2f'):>6}{tail}")
    lines.append(f"outputs in {out}/: {', '.join(v + '/' for v in variants)} (metrics.json, "
                 "trust.png, lane_pose.png, agreement.png), trust.png")
    return "\n".join(lines)
