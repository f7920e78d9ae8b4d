"""Figures of the trust experiment (:mod:`fepilot.experiments.trust`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fepilot.experiments.figures import shade_preferences
from fepilot.experiments.runner import RunResult

__all__ = ["plot_comparison", "write_variant"]

_COLORS = {"cooperative": "#00b894", "adversarial": "#d63031"}


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trust(results: Sequence[RunResult], title: str, path: Path) -> Path:
    """sigma_v, sigma_omega and the pooling weight of each operator over time (every seed thin,
    the first one thick)."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, constrained_layout=True)
    keys = (("sigma_v", "sigma_v [m/s]"), ("sigma_omega", "sigma_omega [rad/s]"),
            ("weight", "pooling weight"))
    for i, r in enumerate(results):
        t = r.arrays["time"]
        for name, a in r.operators.items():
            for ax, (key, _) in zip(axes, keys, strict=True):
                ax.plot(t, a[key], color=_COLORS.get(name, "0.3"), lw=1.8 if i == 0 else 0.6,
                        alpha=1.0 if i == 0 else 0.35, label=name if i == 0 else None)
    for ax, (key, label) in zip(axes, keys, strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if key != "weight":
            ax.set_yscale("log")
    axes[2].set_ylim(0, 1)
    axes[2].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=9)
    axes[0].set_title(title, fontsize=10)
    return _save(fig, path)


def plot_lane_pose(results: Sequence[RunResult], title: str, path: Path) -> Path:
    """d and phi (ground truth) over time, every seed; the background shows the adversary's
    preference in the first run."""
    fig, (ax_d, ax_p) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    r0 = results[0]
    t0, dt = r0.arrays["time"], r0.controller.params.dt
    push = r0.operators.get("adversarial", {}).get("preference")
    for ax in (ax_d, ax_p):
        if push is not None:
            shade_preferences(ax, t0, push, dt)
        ax.grid(alpha=0.3)
    for i, r in enumerate(results):
        kw = {"color": "k" if i == 0 else "0.4", "lw": 1.4 if i == 0 else 0.5,
              "alpha": 1.0 if i == 0 else 0.4}
        ax_d.plot(r.arrays["time"], r.arrays["d_true"], **kw)
        ax_p.plot(r.arrays["time"], r.arrays["phi_true"], **kw)
    half = 0.5 * r0.track.lane_width
    for s in (-half, half):
        ax_d.axhline(s, color="#c0392b", ls="--", lw=1.0)
    ax_d.set_ylabel("d (truth) [m]")
    ax_p.set_ylabel("phi (truth) [rad]")
    ax_p.set_xlabel("time [s]  (background: the adversary's preference, first seed)")
    ax_d.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_agreement(metrics: dict[str, Any], title: str, path: Path) -> Path:
    """Agreement per operator (mean ± std over seeds) and lane departures per seed."""
    fig, (ax_a, ax_d) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    ops = metrics["operators"]
    names = list(ops)
    x = np.arange(len(names))
    for j, (key, label) in enumerate((("agreement", "chosen = u_ref"),
                                      ("direction", "turns their way"))):
        vals = [100 * (ops[n][key] or 0.0) for n in names]
        err = [100 * (ops[n][f"{key}_std"] or 0.0) for n in names]
        ax_a.bar(x + (j - 0.5) * 0.38, vals, 0.36, yerr=err, capsize=3, label=label,
                 color=[_COLORS.get(n, "0.5") for n in names], alpha=1.0 if j == 0 else 0.55,
                 hatch=None if j == 0 else "//", edgecolor="white")
    ax_a.set_xticks(x, names)
    ax_a.set_ylim(0, 100)
    ax_a.set_ylabel("% of the operator's steps")
    ax_a.legend(fontsize=9)
    ax_a.grid(alpha=0.3, axis="y")
    runs = metrics["per_run"]
    ax_d.bar([str(r["seed"]) for r in runs], [r["lane_departures"] for r in runs],
             color="#636e72")
    ax_d.set_xlabel("seed")
    ax_d.set_ylabel("lane departures")
    ax_d.yaxis.get_major_locator().set_params(integer=True)
    ax_d.grid(alpha=0.3, axis="y")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def write_variant(results: Sequence[RunResult], metrics: dict[str, Any], folder: Path) -> None:
    """trust.png, lane_pose.png and agreement.png of one variant."""
    head = (f"{metrics['variant']}: trust {metrics['trust']}, {metrics['pooling']} pooling, "
            f"{len(results)} seeds of {metrics['duration_s']:.0f} s")
    plot_trust(results, head, folder / "trust.png")
    plot_lane_pose(results, head + f": {metrics['total_lane_departures']} lane departures, "
                   f"min margin {100 * metrics['min_margin_m']:.1f} cm", folder / "lane_pose.png")
    plot_agreement(metrics, head, folder / "agreement.png")


def plot_comparison(variants: dict[str, dict[str, Any]], path: Path) -> Path:
    """Fixed vs learned trust: weight and sigma_omega at the end and the turn rate their way
    while they ask to turn, per operator; the minimum margin and the lane departures."""
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.0), constrained_layout=True)
    names = list(variants)
    ops = list(next(iter(variants.values()))["operators"])
    x = np.arange(len(names))
    for ax, key, label, scale in (
            (axes[0], "weight_end", "pooling weight at the end", 1.0),
            (axes[1], "sigma_omega_end", "sigma_omega at the end [rad/s]", 1.0),
            (axes[2], "pull", "turn rate their way while they ask to turn [rad/s]", 1.0)):
        for j, op in enumerate(ops):
            vals = [scale * (variants[v]["operators"][op][key] or 0.0) for v in names]
            err = [scale * (variants[v]["operators"][op][f"{key}_std"] or 0.0) for v in names]
            ax.bar(x + (j - 0.5) * 0.38, vals, 0.36, yerr=err, capsize=3, label=op,
                   color=_COLORS.get(op, "0.5"))
        ax.set_xticks(x, names)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=9)
    margins = [100 * variants[v]["min_margin_m"] for v in names]
    axes[3].bar(names, margins, color="#0984e3")
    for i, v in enumerate(names):
        m = variants[v]
        axes[3].annotate(f"{m['total_lane_departures']} dep.\n{m['runs_with_departure']}/"
                         f"{m['runs']} runs",
                         (i, max(margins[i], 0.0)), ha="center", va="bottom", fontsize=9)
    axes[3].axhline(0, color="k", lw=1)
    axes[3].set_ylim(min(0.0, min(margins)) * 1.2 - 0.5, max(margins) * 1.45 + 0.5)
    axes[3].set_title("minimum margin to the lane edge [cm]", fontsize=10)
    axes[3].grid(alpha=0.3, axis="y")
    fig.suptitle("A cooperative and an adversarial operator pooled on the lap: fixed vs learned "
                 "trust", fontsize=11)
    return _save(fig, path)
