"""The safety experiment: an operator who pushes the rover towards the lane edges, on the lap,
with the soft barrier of the paper, the hard CBF constraint, or both (docs/safety.md), each with
the paper's cost weights and with weakened ones, under sensing noise and actuation delay, over
many seeds. Per variant: lane departures, the minimum margin to the lane edge, in-lane
fraction, and how often the chosen action equalled the operator's u_ref (agreement).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import REALISTIC_SENSING, RunResult, Testbed, run_experiment
from fepilot.human.scripted import pushing_schedule
from fepilot.rover.controller import Controller
from fepilot.rover.params import load_preset
from fepilot.sim.vehicle import VehicleConfig

__all__ = ["VARIANTS", "SafetySpec", "run_safety"]

#: (name, RoverParams overrides) of each variant; "weak" divides the task weights by 10. The
#: CBF is the chance constraint (epsilon 0.05, d' std ``cbf_sigma_d``; docs/safety.md).
VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = tuple(
    (f"{safety}-{weights}", {"safety": safety, **({"cbf_epsilon": 0.05} if safety != "soft"
                                                  else {}), **scale})
    for weights, scale in (("paper", {}), ("weak", {"gamma_barrier": 2.0, "gamma_d": 0.7,
                                                    "gamma_phi": 0.2, "gamma_c": 0.25}))
    for safety in ("soft", "cbf", "both"))


@dataclass(frozen=True)
class SafetySpec:
    """What ``fepilot experiment safety`` runs (seeds, seconds each, delay of the robot, s)."""

    seeds: tuple[int, ...] = tuple(range(20))
    duration: float = 60.0
    delay: float = 0.1
    preset: str = "full_lap"

    def __post_init__(self) -> None:
        if not self.seeds or not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError("SafetySpec needs seeds and a positive duration")


def _run_metrics(r: RunResult) -> dict[str, Any]:
    m = compute_metrics(r)
    margin = r.track.lane_width / 2 - np.abs(r.path_d)
    agree = [v["agreement"] for v in m["agreement"].values() if v["agreement"] is not None]
    return {"seed": r.seed, "lane_departures": m["lane_departures"],
            "min_margin_m": float(np.min(margin)), "in_lane_fraction": m["in_lane_fraction"],
            "agreement": float(np.mean(agree)) if agree else None}


def run_safety(spec: SafetySpec, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run every variant on every seed; write metrics.json and safety.png into ``out``."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tb = Testbed(vehicle=VehicleConfig(wheel_noise_std=0.01, delay=spec.delay),
                 sensing=REALISTIC_SENSING)
    results: dict[str, list[dict[str, Any]]] = {}
    with tqdm(total=len(VARIANTS) * len(spec.seeds), desc="safety", unit="run",
              disable=not progress) as bar:
        for name, overrides in VARIANTS:
            ctrl = Controller(load_preset(spec.preset, **overrides))
            rows = []
            for seed in spec.seeds:
                sched = pushing_schedule(np.random.default_rng(10_000 + seed), spec.duration)
                r = run_experiment(ctrl, sched, kind="lap", duration=spec.duration, seed=seed,
                                   testbed=tb)
                rows.append(_run_metrics(r))
                bar.update(1)
            results[name] = rows
    summary = {name: _summary(rows) for name, rows in results.items()}
    metrics = {"experiment": "safety", "seeds": list(spec.seeds), "duration_s": spec.duration,
               "delay_s": spec.delay, "variants": {n: {"runs": results[n], "summary": summary[n]}
                                                    for n in results}}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    _figure(summary, out / "safety.png")
    metrics["text"] = describe(summary, out)
    return metrics


def _summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    dep = np.array([r["lane_departures"] for r in rows])
    margin = np.array([r["min_margin_m"] for r in rows])
    agree = [r["agreement"] for r in rows if r["agreement"] is not None]
    return {"runs_with_departure": int(np.sum(dep > 0)), "departures_total": int(dep.sum()),
            "min_margin_m": float(margin.min()), "median_min_margin_m": float(np.median(margin)),
            "in_lane_fraction": float(np.mean([r["in_lane_fraction"] for r in rows])),
            "agreement": float(np.mean(agree)) if agree else None}


def describe(summary: dict[str, dict[str, Any]], out: Path) -> str:
    """The printed table."""
    lines = [f"{'variant':<12} {'runs off lane':>13} {'departures':>10} {'min margin':>11} "
             f"{'median':>8} {'in lane':>8} {'agreement':>9}"]
    for name, s in summary.items():
        agree = "-" if s["agreement"] is None else f"{s['agreement']:.0%}"
        lines.append(f"{name:<12} {s['runs_with_departure']:>13} {s['departures_total']:>10} "
                     f"{s['min_margin_m'] * 100:>8.1f} cm "
                     f"{s['median_min_margin_m'] * 100:>5.1f} cm "
                     f"{s['in_lane_fraction']:>8.1%} {agree:>9}")
    lines.append(f"outputs in {out}/: metrics.json, safety.png")
    return "\n".join(lines)


def _figure(summary: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    colors = ["#636e72" if n.startswith("soft") else "#0984e3" if n.startswith("cbf")
              else "#00b894" for n in names]
    axes[0].bar(names, [summary[n]["runs_with_departure"] for n in names], color=colors)
    axes[0].set_title("runs that left the lane")
    axes[1].bar(names, [summary[n]["min_margin_m"] * 100 for n in names], color=colors)
    axes[1].axhline(0, color="k", lw=1)
    axes[1].set_title("minimum margin to the lane edge [cm]")
    axes[2].bar(names, [100 * (summary[n]["agreement"] or 0) for n in names], color=colors)
    axes[2].set_title("chosen action = u_ref [%]")
    for ax in axes:
        ax.tick_params(axis="x", rotation=30)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle("A pushing operator on the lap: soft barrier vs CBF vs both")
    fig.savefig(path, dpi=110)
    plt.close(fig)
