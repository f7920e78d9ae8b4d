"""Figures of the adaptation experiment (:mod:`fepilot.experiments.adapt`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fepilot.experiments.adapt import one_step_errors
from fepilot.experiments.figures import PREF_COLORS
from fepilot.experiments.runner import RunResult
from fepilot.human.scripted import Snapshot
from fepilot.rover.env_model import GAINS

COLORS = {"fixed": "#636e72", "learned_q_nominal": "#fdcb6e", "learned": "#0984e3",
          "explore": "#e17055"}
_GAIN_LABELS = {"speed_gain": "speed gain", "turn_gain": "turn gain",
                "trim_rate": "trim turn rate per speed [rad/m]",
                "curvature_coupling": "curvature coupling"}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_gains(runs: dict[str, list[RunResult]], truth: dict[str, float], path: Path) -> Path:
    """The learned gains over time: each seed, the first with its 95 % credible band."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True, constrained_layout=True)
    for ax, name in zip(axes.ravel(), GAINS, strict=True):
        for variant in ("learned", "explore"):
            for i, r in enumerate(runs.get(variant, [])):
                a = r.arrays
                t, g = a["time"], a[f"gain_{name}"]
                ax.plot(t, g, color=COLORS[variant], lw=1.8 if i == 0 else 0.7,
                        alpha=1.0 if i == 0 else 0.5,
                        label=f"{variant} (seed {r.seed} with 95 % band)" if i == 0 else None)
                if i == 0:
                    s = a[f"gain_std_{name}"]
                    ax.fill_between(t, g - 1.96 * s, g + 1.96 * s, color=COLORS[variant],
                                    alpha=0.15, lw=0)
        ax.axhline(truth[name], color="k", ls="--", lw=1.2, label="the robot's true value")
        ax.set_title(_GAIN_LABELS[name])
        lo, hi = truth[name] - 1.0, truth[name] + 1.0
        ax.set_ylim(min(lo, 0.0 if name != "curvature_coupling" else lo), max(hi, 1.2))
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Environment model learned online: gains against the simulated robot's")
    return _save(fig, path)


def _rolling_rms(err: np.ndarray, n: int) -> np.ndarray:
    kernel = np.ones(n) / n
    return np.asarray(np.sqrt(np.convolve(err**2, kernel, mode="same")), dtype=np.float64)


def plot_prediction_error(runs: dict[str, list[RunResult]], path: Path,
                          window_s: float = 2.0) -> Path:
    """One-step prediction error of the environment model over time (rolling RMS, mean over
    seeds)."""
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, constrained_layout=True)
    for variant, rs in runs.items():
        if not rs:
            continue
        dt = rs[0].controller.params.dt
        n = max(1, round(window_s / dt))
        errs = np.stack([one_step_errors(r) for r in rs])  # (S, K-1, 2)
        t = rs[0].arrays["time"][1:]
        for j, ax in enumerate(axes):
            curves = np.stack([_rolling_rms(e[:, j], n) for e in errs])
            ax.plot(t, curves.mean(axis=0) * (100.0 if j == 0 else 1.0), color=COLORS[variant],
                    lw=1.6, label=variant)
    axes[0].set_ylabel("d' error [cm]")
    axes[1].set_ylabel("phi' error [rad]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    fig.suptitle(f"One-step prediction error (rolling RMS over {window_s:g} s, mean over seeds)")
    return _save(fig, path)


def plot_lane_pose(runs: dict[str, list[RunResult]], path: Path) -> Path:
    """True d and phi over time, first seed of each variant."""
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, constrained_layout=True)
    for variant, rs in runs.items():
        if not rs:
            continue
        a = rs[0].arrays
        axes[0].plot(a["time"], a["d_true"], color=COLORS[variant], lw=1.3, label=variant)
        axes[1].plot(a["time"], a["phi_true"], color=COLORS[variant], lw=1.3)
    half = next(iter(runs.values()))[0].track.lane_width / 2
    for y in (-half, half):
        axes[0].axhline(y, color="k", ls=":", lw=1)
    axes[0].set_ylabel("d [m] (dotted: lane edges)")
    axes[1].set_ylabel("phi [rad]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Lane pose on the mismatched robot (ground truth, first seed)")
    return _save(fig, path)


def plot_policies(runs: dict[str, list[RunResult]], snapshots: Sequence[Snapshot],
                  steps: Sequence[int], path: Path) -> Path:
    """pi*(u|x) at the paper's snapshot moments for the fixed and the learned model."""
    variants = [v for v in ("fixed", "learned") if runs.get(v)]
    n = len(steps)
    fig, axes = plt.subplots(len(variants), n, figsize=(4.6 * n, 3.9 * len(variants)),
                             squeeze=False, constrained_layout=True)
    for row, variant in enumerate(variants):
        r = runs[variant][0]
        p = r.controller.params
        for col, (k, sn) in enumerate(zip(steps, snapshots, strict=True)):
            ax = axes[row, col]
            pol = r.policies.get(k)
            if pol is None:
                ax.set_axis_off()
                continue
            a = r.arrays
            pref = str(a["preference"][k])
            sc = ax.scatter(pol.actions[:, 1], pol.actions[:, 0], c=pol.probs, cmap="viridis",
                            s=55, marker="s", vmin=0.0, vmax=max(float(pol.probs.max()), 1e-12))
            u_ref = pol.u_ref
            ax.scatter([u_ref[1]], [u_ref[0]], marker="*", s=300, facecolor=PREF_COLORS[pref],
                       edgecolor="k", lw=1.0, zorder=5, label="u_ref")
            ax.scatter([a["chosen_omega"][k]], [a["chosen_v"][k]], marker="o", s=150,
                       facecolor="none", edgecolor="#e84393", lw=2.2, zorder=6, label="chosen")
            ax.set_xlim(-p.omega_max - 0.25, p.omega_max + 0.25)
            ax.set_ylim(-0.02, p.v_max + 0.03)
            ax.set_title(f"{variant}, t = {a['time'][k]:.1f} s: {sn.label}", fontsize=9)
            ax.set_xlabel("omega [rad/s]")
            ax.set_ylabel("v [m/s]")
            fig.colorbar(sc, ax=ax, shrink=0.8)
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("pi*(u|x) at the paper's snapshot moments: fixed unicycle vs learned model")
    return _save(fig, path)


def write_figures(runs: dict[str, list[RunResult]], snapshots: Sequence[Snapshot],
                  steps: Sequence[int], truth: dict[str, float], out: Path) -> list[Path]:
    """All four figures into ``out``."""
    return [plot_gains(runs, truth, out / "gains.png"),
            plot_prediction_error(runs, out / "prediction_error.png"),
            plot_lane_pose(runs, out / "lane_pose.png"),
            plot_policies(runs, snapshots, steps, out / "policies.png")]
