"""Argmax on the grid versus Langevin actions on the full lap (issue 7, item 4).

Each sampler drives the same lap (the ``lap`` scenario: Forward, a conflicting Right, Forward
into a curve) in the same simulated testbed, for the same seeds:

- ``argmax``: the paper's choice, the most probable action of the 107-action grid;
- ``grid-random``: one draw from pi* on the grid (the discrete analogue of a Langevin draw);
- ``langevin-mode``: MALA on the continuous box, the kept sample of highest density;
- ``langevin-sample``: MALA on the continuous box, one chain's last state (a draw from pi*).

Lane keeping (in-lane fraction, std and max of the true d, departures) and preference agreement
(the runner's metric: chosen action within half a grid step of u_ref; and the mean chosen
(v, omega) per preference) are put side by side, with one figure.

    .venv/bin/fepilot experiment samplers --out runs/samplers --runs 3

The Langevin runs use the Controller's ``sampler = "langevin"`` (one kept state per chain: the
``steps`` of the config are also its ``thin``).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fepilot.core.langevin import LangevinConfig
from fepilot.experiments.metrics import aggregate, compute_metrics
from fepilot.experiments.runner import RunResult, Testbed, run_experiment
from fepilot.human.scripted import Schedule, load_scenario
from fepilot.rover.controller import Controller

SAMPLERS: tuple[str, ...] = ("argmax", "grid-random", "langevin-mode", "langevin-sample")
#: The scalar lane-keeping metrics of the comparison table.
LANE_METRICS: tuple[str, ...] = (
    "in_lane_fraction", "d_true_std", "max_abs_d_true", "phi_true_std", "lane_departures",
    "laps",
)


def direction_agreement(result: RunResult) -> dict[str, float]:
    """Per preference, the share of steps whose command goes the preferred way.

    A looser reading than the runner's (which asks for u_ref within half a grid step, hard to
    meet for a continuous action): Forward = v >= v_ref / 2 and |omega| <= omega_ref / 2,
    Left = omega >= omega_ref / 2, Right = omega <= -omega_ref / 2.
    """
    a, p = result.arrays, result.controller.params
    v, w = a["chosen_v"], a["chosen_omega"]
    rules = {"F": (v >= 0.5 * p.v_ref) & (np.abs(w) <= 0.5 * p.omega_ref),
             "L": w >= 0.5 * p.omega_ref, "R": w <= -0.5 * p.omega_ref}
    out = {}
    for pref, ok in rules.items():
        m = a["preference"] == pref
        if np.any(m):
            out[pref] = float(np.mean(ok[m]))
    return out


def make_controller(sampler: str, preset: str = "full_lap",
                    config: LangevinConfig | None = None) -> Controller:
    """The controller of one column of the comparison."""
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    if sampler == "argmax":
        return Controller.from_preset(preset, sampler="argmax")
    if sampler == "grid-random":
        return Controller.from_preset(preset, sampler="random")
    cfg = config or LangevinConfig(chains=1000, steps=5, thin=5)
    return Controller.from_preset(
        preset, sampler="langevin", langevin_pick=sampler.split("-")[1],
        langevin_method=cfg.method, langevin_step=cfg.step, langevin_steps=cfg.steps,
        langevin_burn_in=cfg.burn_in, langevin_chains=cfg.chains)


@dataclass
class SamplerComparison:
    """Per-sampler metrics of every run, their aggregates and the first run of each."""

    metrics: dict[str, list[dict[str, Any]]]
    summary: dict[str, dict[str, Any]]
    first: dict[str, RunResult]

    def table(self) -> str:
        """A text table, one column per sampler."""
        names = list(self.summary)
        lines = [f"{'metric':<22}" + "".join(f"{n:>18}" for n in names)]
        for key in LANE_METRICS:
            cells = [self.summary[n][key] for n in names]
            lines.append(f"{key:<22}" + "".join(
                f"{c['mean']:>11.4f} ±{c['std']:<6.3f}" for c in cells))
        prefs = sorted({p for n in names for p in self.summary[n]["agreement"]})
        for p in prefs:
            cells = [self.summary[n]["agreement"].get(p) for n in names]
            lines.append(f"{'agreement ' + p:<22}" + "".join(
                f"{c['mean']:>11.1%} ±{c['std']:<6.3f}" if c else f"{'-':>18}" for c in cells))
        for p in prefs:
            cells = [self.summary[n]["direction_agreement"].get(p) for n in names]
            lines.append(f"{'direction ' + p:<22}" + "".join(
                f"{c['mean']:>11.1%} ±{c['std']:<6.3f}" if c else f"{'-':>18}" for c in cells))
        for p in prefs:
            for sym in ("v", "omega"):
                cells = [np.mean([m["agreement"][p]["mean_" + sym] for m in self.metrics[n]
                                  if p in m["agreement"]]) for n in names]
                lines.append(f"{'mean ' + sym + ' | ' + p:<22}" + "".join(
                    f"{c:>18.3f}" for c in cells))
        return "\n".join(lines)

    def to_csv(self, path: str | Path) -> Path:
        """One row per (sampler, seed) with the scalar metrics and the agreements."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        prefs = sorted({p for ms in self.metrics.values() for m in ms for p in m["agreement"]})
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["sampler", "seed", *LANE_METRICS, *[f"agreement_{p}" for p in prefs],
                        *[f"direction_{p}" for p in prefs]])
            for name, ms in self.metrics.items():
                for m in ms:
                    ag = [m["agreement"].get(p, {}).get("agreement") for p in prefs]
                    da = [m.get("direction_agreement", {}).get(p) for p in prefs]
                    w.writerow([name, m["seed"], *[m[k] for k in LANE_METRICS],
                                *["" if a is None else a for a in (*ag, *da)]])
        return path

    def plot(self, path: str | Path) -> Path:
        """Trajectories (argmax vs langevin-mode), |d| over time, lane keeping, agreement."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from fepilot.experiments.figures import draw_track

        names = list(self.summary)
        colors = dict(zip(SAMPLERS, ("#1f77b4", "#9467bd", "#d62728", "#ff7f0e"), strict=True))
        fig, axes = plt.subplots(2, 2, figsize=(13, 9.5), constrained_layout=True)
        ax = axes[0, 0]
        any_run = next(iter(self.first.values()))
        draw_track(ax, any_run.track)
        for n in names:
            xy = self.first[n].path[:, :2]
            ax.plot(xy[:, 0], xy[:, 1], color=colors[n], lw=1.6, label=n)
        xmin, ymin, xmax, ymax = any_run.track.bounds()
        ax.set_xlim(xmin - 0.08, xmax + 0.08)
        ax.set_ylim(ymin - 0.08, ymax + 0.08)
        ax.set_aspect("equal")
        ax.set_title(f"Paths on the loop (seed {any_run.seed})", fontsize=10)
        ax.legend(fontsize=8, loc="upper right")
        ax = axes[0, 1]
        half = 0.5 * any_run.track.lane_width
        for n in names:
            r = self.first[n]
            ax.plot(r.arrays["time"], r.arrays["d_true"], color=colors[n], lw=1.2, label=n)
        ax.axhline(half, color="k", ls=":", lw=1)
        ax.axhline(-half, color="k", ls=":", lw=1)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("true d [m]")
        ax.set_title("Lateral deviation (dotted: lane edges)", fontsize=10)
        ax.legend(fontsize=8)
        ax = axes[1, 0]
        keys = ("d_true_std", "max_abs_d_true")
        width = 0.8 / len(names)
        for i, n in enumerate(names):
            means = [self.summary[n][k]["mean"] for k in keys]
            stds = [self.summary[n][k]["std"] for k in keys]
            inside = self.summary[n]["in_lane_fraction"]["mean"]
            ax.bar(np.arange(len(keys)) + i * width, means, width, yerr=stds, color=colors[n],
                   label=f"{n} (in lane {inside:.1%}, "
                         f"{self.summary[n]['total_lane_departures']} departures)", capsize=2)
        ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2,
                      ["std of true d [m]", "max |true d| [m]"])
        ax.set_title(f"Lane keeping, mean ± std over {len(self.metrics[names[0]])} seeds",
                     fontsize=10)
        ax.legend(fontsize=8)
        ax = axes[1, 1]
        prefs = sorted({p for n in names for p in self.summary[n]["agreement"]})
        groups = [("agreement", p) for p in prefs] + [("direction_agreement", p) for p in prefs]
        for i, n in enumerate(names):
            vals = [self.summary[n][g].get(p) for g, p in groups]
            ax.bar(np.arange(len(groups)) + i * width, [v["mean"] if v else 0.0 for v in vals],
                   width, yerr=[v["std"] if v else 0.0 for v in vals], color=colors[n],
                   label=n, capsize=2)
        ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2,
                      [f"{p}: u_ref ± half grid step" if g == "agreement" else f"{p}: direction"
                       for g, p in groups], fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title("Preference agreement (share of steps with that preference)", fontsize=10)
        ax.legend(fontsize=8)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def compare_samplers(
    seeds: Sequence[int] = (0, 1, 2),
    samplers: Sequence[str] = SAMPLERS,
    duration: float | None = None,
    schedule: Schedule | None = None,
    testbed: Testbed | None = None,
    config: LangevinConfig | None = None,
    progress: bool = False,
) -> SamplerComparison:
    """Run the lap once per sampler and seed (same testbed, schedule and seeds for all)."""
    from tqdm import tqdm

    sched = schedule or load_scenario("lap")
    dur = duration or sched.duration or 60.0
    metrics: dict[str, list[dict[str, Any]]] = {}
    first: dict[str, RunResult] = {}
    bar = tqdm(total=len(samplers) * len(seeds), desc="sampler runs", unit="run",
               disable=not progress)
    for name in samplers:
        ctrl = make_controller(name, config=config)
        metrics[name] = []
        for seed in seeds:
            bar.update()
            res = run_experiment(ctrl, sched, kind="lap", duration=dur, seed=seed,
                                 testbed=testbed)
            m = compute_metrics(res)
            m["direction_agreement"] = direction_agreement(res)
            metrics[name].append(m)
            first.setdefault(name, res)
    bar.close()
    summary = {n: aggregate(ms) for n, ms in metrics.items()}
    for n, ms in metrics.items():
        prefs = sorted({p for m in ms for p in m["direction_agreement"]})
        summary[n]["direction_agreement"] = {
            p: {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
            for p in prefs
            for vals in [[m["direction_agreement"][p] for m in ms if p in m["direction_agreement"]]]
        }
    return SamplerComparison(metrics, summary, first)


def write_comparison(
    out: str | Path,
    seeds: Sequence[int] = (0, 1, 2),
    duration: float | None = None,
    config: LangevinConfig | None = None,
    progress: bool = True,
) -> str:
    """Run the comparison and write ``sampler_compare.csv``, ``summary.json`` and
    ``sampler_compare.png`` into ``out``; returns the printed report."""
    cmp_ = compare_samplers(seeds, duration=duration, config=config, progress=progress)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    cmp_.to_csv(folder / "sampler_compare.csv")
    (folder / "summary.json").write_text(json.dumps(cmp_.summary, indent=2) + "\n",
                                         encoding="utf-8")
    fig = cmp_.plot(folder / "sampler_compare.png")
    return (f"{cmp_.table()}\noutputs: {folder / 'sampler_compare.csv'}, "
            f"{folder / 'summary.json'}, {fig}")
