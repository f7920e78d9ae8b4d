"""Statistics of a run: the paper's (d, phi) mean and std, lane keeping, progress, agreement.

- ``d_mean, d_std, phi_mean, phi_std``: over the (d, phi) the controller saw, as the paper
  reports them from the lane filter (population std, ddof = 0); ``*_true_*`` the same over the
  ground truth.
- ``in_lane_fraction``: share of integration sub-steps with |d_true| <= lane_width / 2 (the
  robot's centre within its lane); ``lane_departures``: how many times it left the lane.
- ``distance_m``: path length driven; ``laps``: progress along the road / its length (loop).
- ``agreement``: per preference, the share of steps whose chosen action equals u_ref up to
  half a grid step in v and in omega, with the mean chosen (v, omega).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fepilot.experiments.runner import RunResult
from fepilot.rover.preferences import Preference


def grid_tolerance(result: RunResult) -> tuple[float, float]:
    """Half the action grid's spacing in v and omega (with a little slack)."""
    acts = result.controller.actions
    steps = []
    for j in range(2):
        u = np.unique(np.round(acts[:, j], 9))
        steps.append(float(np.min(np.diff(u))) if len(u) > 1 else 1.0)
    return 0.5 * steps[0] + 1e-6, 0.5 * steps[1] + 1e-6


def compute_metrics(result: RunResult) -> dict[str, Any]:
    """The metrics.json content of a run (see the module docstring)."""
    a = result.arrays
    half = 0.5 * result.track.lane_width
    inside = np.abs(result.path_d) <= half
    departures = int(np.sum(inside[:-1] & ~inside[1:]))
    steps_xy = np.diff(result.path[:, :2], axis=0)
    tol_v, tol_w = grid_tolerance(result)
    agreement: dict[str, Any] = {}
    for pref in Preference:
        m = a["preference"] == pref.value
        n = int(np.sum(m))
        if n == 0:
            continue
        ok = (np.abs(a["chosen_v"][m] - a["gesture_v"][m]) <= tol_v) & (
            np.abs(a["chosen_omega"][m] - a["gesture_omega"][m]) <= tol_w)
        agreement[pref.value] = {
            "steps": n,
            "agreement": float(np.mean(ok)) if pref is not Preference.NONE else None,
            "mean_v": float(np.mean(a["chosen_v"][m])),
            "mean_omega": float(np.mean(a["chosen_omega"][m])),
        }
    progress = float(a["s"][-1] - a["s"][0]) if len(result) else 0.0
    p = result.controller.params
    return {
        "experiment": result.kind,
        "seed": result.seed,
        "duration_s": result.duration,
        "steps": len(result),
        "perception": result.perception,
        "cost_reading": p.expectation,
        "sampler": p.sampler,
        "d_mean": float(np.mean(a["d"])),
        "d_std": float(np.std(a["d"])),
        "phi_mean": float(np.mean(a["phi"])),
        "phi_std": float(np.std(a["phi"])),
        "d_true_mean": float(np.mean(a["d_true"])),
        "d_true_std": float(np.std(a["d_true"])),
        "phi_true_mean": float(np.mean(a["phi_true"])),
        "phi_true_std": float(np.std(a["phi_true"])),
        "max_abs_d_true": float(np.max(np.abs(result.path_d))),
        "in_lane_fraction": float(np.mean(inside)),
        "lane_departures": departures + int(not inside[0]),
        "distance_m": float(np.sum(np.hypot(steps_xy[:, 0], steps_xy[:, 1]))),
        "progress_m": progress,
        "laps": progress / result.track.length if result.track.closed else 0.0,
        "barrier_fraction": float(np.mean(a["barrier"])),
        "invalid_measurements": result.invalid_measurements,
        "agreement_tolerance": {"v": tol_v, "omega": tol_w},
        "agreement": agreement,
    }


#: Scalar metrics aggregated over runs.
AGGREGATED: tuple[str, ...] = (
    "d_mean", "d_std", "phi_mean", "phi_std", "d_true_mean", "d_true_std", "phi_true_mean",
    "phi_true_std", "max_abs_d_true", "in_lane_fraction", "lane_departures", "distance_m",
    "progress_m", "laps", "barrier_fraction",
)


def aggregate(metrics: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and std (ddof = 0) over runs of every scalar metric and of each agreement."""
    if not metrics:
        raise ValueError("nothing to aggregate")
    out: dict[str, Any] = {"runs": len(metrics), "seeds": [m["seed"] for m in metrics],
                           "cost_reading": metrics[0]["cost_reading"]}
    for key in AGGREGATED:
        vals = np.array([float(m[key]) for m in metrics])
        out[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
    prefs = sorted({k for m in metrics for k in m["agreement"]})
    out["agreement"] = {}
    for pref in prefs:
        got = [m["agreement"][pref]["agreement"] for m in metrics if pref in m["agreement"]]
        vals = np.array([g for g in got if g is not None], dtype=np.float64)
        if len(vals):
            out["agreement"][pref] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
    out["total_lane_departures"] = int(sum(int(m["lane_departures"]) for m in metrics))
    return out


#: The paper's straight-lane statistics (Sec. "Experimental Results").
PAPER_STRAIGHT: dict[str, float] = {
    "d_mean": -0.0538, "d_std": 0.0407, "phi_mean": 0.0038, "phi_std": 0.4160,
}


def compare_paper(summary: Mapping[str, Any]) -> str:
    """A text table of our (d, phi) statistics next to the paper's straight-lane figures.

    ``summary`` is one run's metrics or an ``aggregate``.
    """
    reading = summary["cost_reading"]
    meaning = {"mean": "state cost at the predicted mean mu_p (the authors' code)",
               "gauss-hermite": "expectation E_p[c(X')] by Gauss-Hermite (Eq. twisted_cost)"}
    lines = [
        "statistic      ours                    paper (straight lane)",
    ]
    for key, ref in PAPER_STRAIGHT.items():
        val = summary[key]
        if isinstance(val, Mapping):
            ours = f"{val['mean']:+.4f} +- {val['std']:.4f}"
        else:
            ours = f"{float(val):+.4f}"
        unit = "m" if key.startswith("d") else "rad"
        lines.append(f"{key:<14} {ours:<23} {ref:+.4f} {unit}")
    n = summary.get("runs", 1)
    lines.append(f"runs: {n}; cost reading: {reading} = {meaning.get(reading, reading)}")
    return "\n".join(lines)

