"""Figures of the fleet experiment (:mod:`fepilot.experiments.fleet`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fepilot.experiments.figures import draw_track
from fepilot.sim.track import Track

if TYPE_CHECKING:
    from fepilot.experiments.fleet import FleetRun

__all__ = ["plot_comparison", "plot_run"]

_COLORS = ("#e17055", "#0984e3", "#00b894", "#6c5ce7", "#fdcb6e", "#d63031", "#00cec9", "#636e72")


def plot_run(run: FleetRun, metrics: dict[str, Any], path: Path,
             track: Track | None = None) -> Path:
    """Every robot's path on the map (collisions marked) and the gaps over time."""
    trk = track or Track.loop()
    fig, (ax_m, ax_g) = plt.subplots(1, 2, figsize=(14, 5.6), constrained_layout=True,
                                     gridspec_kw={"width_ratios": [1, 1.3]})
    draw_track(ax_m, trk)
    for i, name in enumerate(run.names):  # a handful of robots
        c = _COLORS[i % len(_COLORS)]
        ax_m.plot(run.poses[:, i, 0], run.poses[:, i, 1], color=c, lw=1.6, label=name, zorder=3)
        ax_m.plot(*run.poses[0, i, :2], "o", color=c, ms=6, zorder=4)
        gap = np.where(np.isfinite(run.gap_true[:, i]), run.gap_true[:, i], np.nan)
        ax_g.plot(run.time, 100 * gap, color=c, lw=1.4, label=name)
    dt = float(run.time[1] - run.time[0]) if len(run.time) > 1 else 1.0
    for a, _, t in run.collisions:
        k = min(round(t / dt), len(run.poses) - 1)
        i = run.names.index(a)
        ax_m.plot(*run.poses[k, i, :2], "X", color="white", mec="k", ms=12, zorder=5)
        ax_g.axvline(t, color="#d63031", ls=":", lw=1.2)
    ax_m.set_aspect("equal")
    ax_m.set_title(f"seed {metrics['seeds'][0]}: paths (dots: starts, crosses: collisions)",
                   fontsize=10)
    ax_m.legend(loc="upper right", fontsize=8)
    ax_g.set_xlabel("time [s]")
    ax_g.set_ylabel("gap to the robot ahead [cm] (true; blank: none within 1.2 m)")
    ax_g.grid(alpha=0.3)
    ax_g.legend(fontsize=8)
    ax_g.set_ylim(bottom=0)
    fig.suptitle(f"fleet, {metrics['variant']}: {metrics['collisions']} collisions in "
                 f"{metrics['runs_with_collision']}/{len(metrics['seeds'])} runs", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(variants: dict[str, dict[str, Any]], path: Path) -> Path:
    """Collisions per variant, and per robot the smallest gap and the distance driven."""
    names = list(variants)
    robots = [r["name"] for r in next(iter(variants.values()))["robots"]]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    axes[0].bar(names, [variants[v]["collisions"] for v in names], color="#d63031")
    axes[0].set_title("collisions (all seeds)", fontsize=10)
    x = np.arange(len(robots))
    width = 0.8 / len(names)
    for j, v in enumerate(names):
        rs = variants[v]["robots"]
        axes[1].bar(x + (j - 0.5 * (len(names) - 1)) * width,
                    [100 * (r["min_gap_m"] if r["min_gap_m"] is not None else 0.0) for r in rs],
                    width, label=v)
        axes[2].bar(x + (j - 0.5 * (len(names) - 1)) * width, [r["distance_m"] for r in rs],
                    width, label=v)
    axes[1].set_title("smallest gap to the robot ahead [cm]", fontsize=10)
    axes[2].set_title("distance driven [m] (mean over seeds)", fontsize=10)
    for ax in axes[1:]:
        ax.set_xticks(x, robots)
        ax.legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle("A fleet of three on the lap: with and without the gap cost", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
