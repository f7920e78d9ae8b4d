"""The adaptation experiment: the lap on a robot that does not move like the unicycle.

The simulated robot has a Duckiebot's mismatch against the nominal model (speed gain 0.7, turn
gain 0.45, 0.15 s actuation delay, first-order lags of 0.2 / 0.25 s, a wheel trim that makes it
drift; ``MISMATCH``). The same seeds drive the paper's lap four times:

- ``fixed``: the paper's controller, p(x'|x,u) the nominal unicycle;
- ``learned_q_nominal``: the environment model learned online from the closed loop, the
  generative state model q(x'|x,u) still the paper's regression of the nominal unicycle (its
  KL then penalizes every action by the robot's mismatch);
- ``learned``: learned p, and q's state model follows it (``generative_state =
  "environment"``: certainty equivalence with the predictive covariance, docs/learning.md);
- ``explore``: as ``learned``, plus the exploration term ``-explore * IG(x, u)``.

Outputs: ``metrics.json`` and a table (one-step prediction RMS in the last 30 s, in-lane
fraction, d and phi statistics, how close the learned gains are to the robot's at 30 s and
60 s), and figures: the gains over time with 95 % credible bands against the true values, the
one-step prediction error over time, d and phi over time, and pi*(u|x) at the paper's three
snapshot moments for the fixed and the learned model.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.drive.loop import environment_model
from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import REALISTIC_SENSING, RunResult, Testbed, run_experiment
from fepilot.human.scripted import load_scenario
from fepilot.rover.controller import Controller
from fepilot.rover.env_model import ESTIMATORS, GAINS, LearnableLaneModel
from fepilot.rover.params import load_preset
from fepilot.sim.vehicle import VehicleConfig

__all__ = ["MISMATCH", "VARIANTS", "AdaptReport", "AdaptSpec", "run_adaptation", "true_gains"]

#: The simulated robot of the experiment: a Duckiebot on its default kinematics calibration.
MISMATCH = VehicleConfig(speed_gain=0.7, turn_gain=0.45, delay=0.15, lag_v=0.2, lag_omega=0.25,
                         trim=0.05, wheel_noise_std=0.01)
VARIANTS: tuple[str, ...] = ("fixed", "learned_q_nominal", "learned", "explore")
_OVERRIDES: dict[str, dict[str, Any]] = {
    "fixed": {}, "learned_q_nominal": {}, "learned": {"generative_state": "environment"},
    "explore": {"generative_state": "environment"}}
#: The moments of the convergence report, s.
CHECKPOINTS: tuple[float, ...] = (30.0, 60.0)
#: A gain has converged once it stays this close to the robot's value until the end.
TOLERANCE: dict[str, float] = {"speed_gain": 0.1, "turn_gain": 0.1, "trim_rate": 0.2,
                               "curvature_coupling": 0.2}


def true_gains(vehicle: VehicleConfig) -> dict[str, float]:
    """The robot's gains in the learnable model's terms (docs/learning.md, "Features").

    Body speed g_v v, turn rate g_w omega + 2 trim g_v v / L (the trim's turn rate per unit of
    commanded speed), and a lane heading that turns by -kappa times the distance driven.
    """
    g_v, g_w = vehicle.speed_gain, vehicle.turn_gain
    return {"speed_gain": g_v, "turn_gain": g_w,
            "trim_rate": 2.0 * vehicle.trim * g_v / vehicle.wheel_base,
            "curvature_coupling": -g_v}


@dataclass(frozen=True)
class AdaptSpec:
    """What ``fepilot experiment adapt`` runs.

    Attributes
    ----------
    seeds : sequence of int
    duration : float
        Simulated seconds per run.
    explore : float
        The exploration weight of the ``explore`` variant.
    vehicle : VehicleConfig
        The simulated robot (default ``MISMATCH``).
    preset, schedule : str
        The controller preset and the operator's scenario (the paper's lap).
    estimator : str
        How the learned variants learn p(x'|x,u): "filter" (the joint filter of the latent pose
        and the gains) or "regression" (docs/learning.md).
    """

    seeds: tuple[int, ...] = (0, 1, 2)
    duration: float = 60.0
    explore: float = 5.0
    vehicle: VehicleConfig = MISMATCH
    preset: str = "full_lap"
    schedule: str = "lap"
    estimator: str = "filter"

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("AdaptSpec.seeds must not be empty")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"AdaptSpec.duration must be positive, got {self.duration!r}")
        if not (math.isfinite(self.explore) and self.explore > 0):
            raise ValueError(f"AdaptSpec.explore must be > 0, got {self.explore!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"AdaptSpec.estimator must be one of {ESTIMATORS}, "
                             f"got {self.estimator!r}")


@dataclass
class AdaptReport:
    """Runs, metrics and the printed table of the experiment."""

    out: Path
    runs: dict[str, list[RunResult]]
    metrics: dict[str, Any]
    text: str
    figures: list[Path] = field(default_factory=list)


def one_step_errors(result: RunResult) -> NDArray[np.float64]:
    """|prediction - true next pose| per step, (K - 1, 2): the environment model's mean for
    the command of step k against the true (d, phi) at step k + 1."""
    a = result.arrays
    pred = np.c_[a["pred_d"], a["pred_phi"]][:-1]
    truth = np.c_[a["d_true"], a["phi_true"]][1:]
    err = pred - truth
    err[:, 1] = (err[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return np.asarray(np.abs(err), dtype=np.float64)


def run_metrics(result: RunResult, truth: dict[str, float]) -> dict[str, Any]:
    """One run's numbers: lane keeping, d/phi, one-step RMS error, gains at the checkpoints."""
    m = compute_metrics(result)
    a = result.arrays
    err = one_step_errors(result)
    t = a["time"][1:]
    last = t >= t[-1] - 30.0 + 1e-9
    out: dict[str, Any] = {
        "seed": result.seed,
        "in_lane_fraction": m["in_lane_fraction"],
        "lane_departures": m["lane_departures"],
        "d_true_mean": m["d_true_mean"], "d_true_std": m["d_true_std"],
        "phi_true_mean": m["phi_true_mean"], "phi_true_std": m["phi_true_std"],
        "rms_d_last30": float(np.sqrt(np.nanmean(err[last, 0] ** 2))),
        "rms_phi_last30": float(np.sqrt(np.nanmean(err[last, 1] ** 2))),
        "distance_m": m["distance_m"],
    }
    if "gain_speed_gain" in a:
        gains: dict[str, Any] = {}
        for t_c in CHECKPOINTS:
            k = int(np.searchsorted(a["time"], t_c - 1e-9)) - 1
            if k < 0 or a["time"][-1] < t_c - result.controller.params.dt - 1e-9:
                continue
            gains[f"{t_c:g}s"] = {
                name: {"value": float(a[f"gain_{name}"][k]),
                       "std": float(a[f"gain_std_{name}"][k]),
                       "error": float(a[f"gain_{name}"][k] - truth[name])}
                for name in GAINS}
        out["gains"] = gains
        out["converged_at_s"] = {}
        for name in GAINS:  # the first time after which the gain stays within tolerance
            bad = np.flatnonzero(np.abs(a[f"gain_{name}"] - truth[name]) > TOLERANCE[name])
            k = 0 if bad.size == 0 else int(bad[-1]) + 1
            out["converged_at_s"][name] = None if k >= len(a["time"]) else float(a["time"][k])
    return out


def run_adaptation(spec: AdaptSpec, out: str | Path, *, figures: bool = True,
                   progress: bool = True) -> AdaptReport:
    """Run every variant on every seed, write metrics.json and the figures into ``out``."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    schedule = load_scenario(spec.schedule)
    tb = Testbed(vehicle=spec.vehicle, sensing=REALISTIC_SENSING)
    base = load_preset(spec.preset)
    truth = true_gains(spec.vehicle)
    K = math.floor(spec.duration / base.dt + 1e-9)
    snaps = [min(K - 1, round(sn.t / base.dt)) for sn in schedule.snapshots]
    runs: dict[str, list[RunResult]] = {v: [] for v in VARIANTS}
    total = len(VARIANTS) * len(spec.seeds) * K
    with tqdm(total=total, desc="adapt", unit="step", disable=not progress) as bar:
        done = 0

        def tick(k: int) -> None:
            bar.update(done + k - bar.n)

        for variant in VARIANTS:
            for seed in spec.seeds:
                params = base.replace(**_OVERRIDES[variant])
                if variant == "explore":
                    params = params.replace(explore=spec.explore)
                learn = "off" if variant == "fixed" else "online"
                ctrl = Controller(params, environment_model=environment_model(
                    params.dt, learn, estimator=spec.estimator))
                result = run_experiment(ctrl, schedule, kind="lap", duration=spec.duration,
                                        seed=seed, testbed=tb, learn=learn, progress=tick,
                                        policy_steps=snaps)
                runs[variant].append(result)
                done += K
                if isinstance(ctrl.environment_model, LearnableLaneModel):
                    ctrl.environment_model.save(out / f"env_model_{variant}_seed{seed}.npz")
    per_run = {v: [run_metrics(r, truth) for r in rs] for v, rs in runs.items()}
    metrics: dict[str, Any] = {
        "experiment": "adapt", "seeds": list(spec.seeds), "duration_s": K * base.dt,
        "explore": spec.explore, "estimator": spec.estimator,
        "vehicle": _vehicle_dict(spec.vehicle), "true_gains": truth,
        "variants": {v: {"runs": rows, "summary": _summary(rows)} for v, rows in per_run.items()},
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    paths: list[Path] = []
    if figures:
        from fepilot.experiments.adapt_figures import write_figures

        paths = write_figures(runs, schedule.snapshots, snaps, truth, out)
    return AdaptReport(out, runs, metrics, describe(metrics, out, paths), paths)


def _vehicle_dict(vehicle: VehicleConfig) -> dict[str, float]:
    return {k: float(v) for k, v in asdict(vehicle).items()}


def _summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    keys = ("in_lane_fraction", "d_true_mean", "d_true_std", "phi_true_mean", "phi_true_std",
            "rms_d_last30", "rms_phi_last30", "distance_m")
    out: dict[str, Any] = {}
    for key in keys:
        vals = np.array([r[key] for r in rows], dtype=np.float64)
        out[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
    if rows and "gains" in rows[0]:
        out["gains"] = {}
        for t_c in rows[0]["gains"]:
            out["gains"][t_c] = {
                name: {"abs_error_mean": float(np.mean([abs(r["gains"][t_c][name]["error"])
                                                        for r in rows])),
                       "value_mean": float(np.mean([r["gains"][t_c][name]["value"]
                                                    for r in rows])),
                       "std_mean": float(np.mean([r["gains"][t_c][name]["std"]
                                                  for r in rows]))}
                for name in GAINS}
        out["converged_at_s"] = {}  # mean over the runs; None when a run never converged
        for name in GAINS:
            times = [r["converged_at_s"][name] for r in rows]
            out["converged_at_s"][name] = (None if any(t is None for t in times)
                                           else float(np.mean(times)))
    return out


def describe(metrics: dict[str, Any], out: Path, figures: Sequence[Path] = ()) -> str:
    """The printed table."""
    truth = metrics["true_gains"]
    lines = [
        f"adapt: {len(metrics['seeds'])} seed(s) x {metrics['duration_s']:.0f} s on a robot "
        f"with speed gain {truth['speed_gain']:.2f}, turn gain {truth['turn_gain']:.2f}, "
        f"delay {metrics['vehicle']['delay']:.2f} s, lags {metrics['vehicle']['lag_v']:.2f}/"
        f"{metrics['vehicle']['lag_omega']:.2f} s, trim {metrics['vehicle']['trim']:.2f}; "
        f"learner: {metrics.get('estimator', 'filter')}",
        f"{'variant':<17} {'RMS d (last 30 s)':>18} {'RMS phi':>9} {'in lane':>8} "
        f"{'d mean':>8} {'d std':>7} {'phi mean':>9} {'phi std':>8}",
    ]
    for v, block in metrics["variants"].items():
        s = block["summary"]
        lines.append(
            f"{v:<17} {s['rms_d_last30']['mean'] * 100:>15.2f} cm"
            f" {s['rms_phi_last30']['mean']:>9.4f}"
            f" {s['in_lane_fraction']['mean']:>8.1%} {s['d_true_mean']['mean']:>+8.4f}"
            f" {s['d_true_std']['mean']:>7.4f} {s['phi_true_mean']['mean']:>+9.4f}"
            f" {s['phi_true_std']['mean']:>8.4f}")
    for v in ("learned_q_nominal", "learned", "explore"):
        gains = metrics["variants"][v]["summary"].get("gains", {})
        for t_c, g in gains.items():
            parts = ", ".join(f"{name} {g[name]['value_mean']:+.3f} ± {g[name]['std_mean']:.3f} "
                              f"(true {truth[name]:+.3f})" for name in GAINS)
            lines.append(f"{v} at {t_c}: {parts}")
        conv = metrics["variants"][v]["summary"].get("converged_at_s")
        if conv:
            tol = ", ".join(f"{TOLERANCE[n]:g}" for n in GAINS)
            at = ", ".join(f"{n} {'not in every run' if c is None else f'{c:.0f} s'}"
                           for n, c in conv.items())
            lines.append(f"{v}: converged (within {tol}) at {at}")
    lines.append(f"outputs in {out}/: metrics.json, env_model_*.npz"
                 + ("".join(f", {p.name}" for p in figures)))
    return "\n".join(lines)
