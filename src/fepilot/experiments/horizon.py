"""What the look-ahead changes (docs/horizon.md, "What the look-ahead changes"): the one-step
policy of the paper (H = 1) against the cost-to-go of the backward recursion (H = 3, 10, ...)
on two scenarios, over many seeds.

- **A rejected turn** (``turn``): on the straight road the rover starts offset towards the
  left lane edge (``turn_start_d``) and the operator holds Left for ``turn_hold`` s, then
  Forward. Run with the straight-lane preset at the paper's cost weights and at weakened ones
  (task weights / 10, as in the safety experiment). Per H: max |d|, the minimum margin to the
  lane edge, the time in the barrier zone |d| > d_th d_scale, how often the command turned the
  way the operator asked (omega > 0 under Left; 0 does not count), lane departures, and the
  true heading when the operator lets go of Left.
- **The lap** (``lap``): the paper's lap and schedule with the full-lap preset. Per H: the
  (d, phi) statistics, laps, in-lane fraction, and the signed d and omega within ``window`` m
  before and after each curve entry, to see whether the look-ahead anticipates a curve (the
  state (d, phi) has no preview of the road, so it cannot).

Outputs: ``metrics.json`` (per scenario, variant and H: every metric as mean, std and the
per-seed list), ``summary.txt``, ``traces.npz`` (per run ``{turn_<weights>|lap}_H<H>_seed<N>_``
+ ``time, d_true, phi_true, chosen_v, chosen_omega, s``, and for the turn ``path_d`` per
0.01 s sub-step), ``turn.png`` and ``lap.png``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import RunResult, Testbed, run_experiment
from fepilot.human.scripted import Schedule, load_scenario
from fepilot.rover.controller import Controller
from fepilot.rover.params import load_preset
from fepilot.rover.preferences import Preference
from fepilot.sim.track import Track

__all__ = ["LAP_KEYS", "TURN_KEYS", "WEIGHTS", "HorizonSpec", "curve_offsets", "run_horizon",
           "turn_schedule"]

FloatArray = NDArray[np.float64]

#: (name, RoverParams overrides) of the cost weights of the rejected turn; "weak" divides the
#: task weights by 10, as the safety experiment does.
WEIGHTS: tuple[tuple[str, dict[str, float]], ...] = (
    ("paper", {}),
    ("weak", {"gamma_barrier": 2.0, "gamma_d": 0.7, "gamma_phi": 0.2, "gamma_c": 0.25}),
)
#: The per-run metrics of the rejected turn (metrics.json, ``turn``).
TURN_KEYS: tuple[str, ...] = ("max_abs_d_m", "mean_abs_d_m", "min_margin_m", "barrier_time_s",
                              "turn_agreement", "lane_departures", "phi_release_rad")
#: The per-run metrics of the lap (metrics.json, ``lap``).
LAP_KEYS: tuple[str, ...] = (
    "d_mean", "d_std", "phi_std", "d_true_mean", "d_true_std", "phi_true_std",
    "max_abs_d_true", "laps", "in_lane_fraction", "lane_departures", "curve_entries",
    "d_before_curve_m", "d_in_curve_m", "omega_before_curve", "omega_in_curve",
    "v_before_curve", "v_in_curve",
)
#: Bin edges (m, from a curve entry, negative before it) of the d and omega profiles.
PROFILE_EDGES: FloatArray = np.round(np.linspace(-0.5, 0.5, 21), 6)


@dataclass(frozen=True)
class HorizonSpec:
    """What ``fepilot experiment horizon`` runs.

    Attributes
    ----------
    horizons : tuple of int
        The look-ahead H of each compared controller (1 = the paper).
    seeds : tuple of int
        One run per seed, scenario, variant and H (the noise of sensing and wheels).
    lap_duration : float
        Seconds of the lap (the ``lap`` scenario is timed for 60 s).
    turn_duration, turn_hold : float
        Seconds of the rejected turn, and of Left from t = 0 (Forward after).
    turn_start_d : float
        Initial d of the rejected turn, m (positive: towards the left edge).
    turn_preset, lap_preset : str
        Rover presets of the two scenarios.
    horizon_grid : int
        Grid points per axis of the cost-to-go (``RoverParams.horizon_grid``).
    window : float
        Length before and after a curve entry whose signed d and omega are averaged, m.
    preview : bool
        Drive the lap with the curvature preview (``RoverParams.preview``: the road's
        curvature in the environment model, and ahead in the look-ahead; docs/horizon.md).
    """

    horizons: tuple[int, ...] = (1, 3, 10)
    seeds: tuple[int, ...] = tuple(range(10))
    lap_duration: float = 60.0
    turn_duration: float = 8.0
    turn_hold: float = 2.0
    turn_start_d: float = 0.06
    turn_preset: str = "straight"
    lap_preset: str = "full_lap"
    horizon_grid: int = 41
    window: float = 0.25
    preview: bool = False

    def __post_init__(self) -> None:
        if not self.horizons or any(h < 1 for h in self.horizons) or len(
                set(self.horizons)) != len(self.horizons):
            raise ValueError(f"HorizonSpec needs distinct horizons >= 1, got {self.horizons}")
        if not self.seeds:
            raise ValueError("HorizonSpec needs at least one seed")
        for name in ("lap_duration", "turn_duration", "turn_hold", "window"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"HorizonSpec.{name} must be positive, got {value!r}")
        if self.turn_hold >= self.turn_duration:
            raise ValueError("HorizonSpec.turn_hold must be shorter than turn_duration")
        if not (math.isfinite(self.turn_start_d) and abs(self.turn_start_d) < 0.105):
            raise ValueError(f"HorizonSpec.turn_start_d must lie in the lane, got "
                             f"{self.turn_start_d!r}")


def turn_schedule(hold: float, side: Preference | str = Preference.LEFT) -> Schedule:
    """The operator of the rejected turn: ``side`` for ``hold`` s from t = 0, then Forward."""
    return Schedule((0.0, float(hold)), (Preference.parse(side), Preference.FORWARD),
                    name="rejected-turn",
                    description=f"{Preference.parse(side).value} for {hold:g} s, then Forward")


def curve_offsets(track: Track, s: FloatArray) -> FloatArray:
    """Signed distance along the road from the nearest curve entry, m (negative before it).

    Parameters
    ----------
    track : Track
    s : array (K,)
        Progress along the road centre line (unwrapped on a loop), m.

    Returns
    -------
    array (K,)
        NaN on a road without curves.
    """
    s = np.asarray(s, dtype=np.float64)
    entries = track.s0[track.k != 0.0]  # (E,) where each arc begins
    if entries.size == 0:
        return np.full(s.shape, np.nan)
    rel = s[:, None] - entries[None, :]  # (K, E)
    if track.closed:  # the nearest entry on the loop, in (-length/2, length/2]
        rel = rel - track.length * np.round(rel / track.length)
    return np.asarray(rel[np.arange(len(s)), np.argmin(np.abs(rel), axis=1)], dtype=np.float64)


def _turn_metrics(r: RunResult, zone: float, hold: float) -> dict[str, Any]:
    """The rejected turn's metrics of one run (``TURN_KEYS``)."""
    a = r.arrays
    release = min(int(np.searchsorted(a["time"], hold - 1e-9)), len(r) - 1)
    half = r.track.lane_width / 2
    abs_d = np.abs(r.path_d)
    asked = a["preference"]
    sign = np.where(asked == Preference.LEFT.value, 1.0,
                    np.where(asked == Preference.RIGHT.value, -1.0, 0.0))
    turning = sign != 0
    agree = (float(np.mean(np.sign(a["chosen_omega"][turning]) == sign[turning]))
             if np.any(turning) else None)
    return {"seed": r.seed, "max_abs_d_m": float(abs_d.max()), "mean_abs_d_m": float(abs_d.mean()),
            "min_margin_m": float(half - abs_d.max()),
            "barrier_time_s": float(np.mean(abs_d > zone) * r.duration),
            "turn_agreement": agree,
            "lane_departures": int(compute_metrics(r)["lane_departures"]),
            "phi_release_rad": float(a["phi_true"][release])}


def _lap_metrics(r: RunResult, window: float) -> dict[str, Any]:
    """The lap's metrics of one run (``LAP_KEYS``) and its d / omega profiles at curve entries."""
    m = compute_metrics(r)
    a = r.arrays
    rel = curve_offsets(r.track, a["s"])
    before = (rel >= -window) & (rel < 0)
    inside = (rel >= 0) & (rel < window)
    d, w, v = a["d_true"], a["chosen_omega"], a["chosen_v"]

    def mean(x: FloatArray, mask: NDArray[np.bool_]) -> float | None:
        return float(np.mean(x[mask])) if np.any(mask) else None

    # a curve entry counts once the run has driven through it
    entries = int(np.sum((rel[:-1] < 0) & (rel[1:] >= 0)))
    b = np.digitize(rel, PROFILE_EDGES) - 1  # (K,) bin of each step, -1 / n outside
    n_bins = len(PROFILE_EDGES) - 1
    ok = (b >= 0) & (b < n_bins)
    count = np.bincount(b[ok], minlength=n_bins).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        d_prof = np.bincount(b[ok], d[ok], n_bins) / count  # mean d per bin, NaN when empty
        w_prof = np.bincount(b[ok], w[ok], n_bins) / count
    row: dict[str, Any] = {"seed": r.seed, **{k: m[k] for k in LAP_KEYS if k in m}}
    row.update(curve_entries=entries, d_before_curve_m=mean(d, before),
               d_in_curve_m=mean(d, inside), omega_before_curve=mean(w, before),
               omega_in_curve=mean(w, inside), v_before_curve=mean(v, before),
               v_in_curve=mean(v, inside))
    row["profile"] = {"d_m": d_prof.tolist(), "omega": w_prof.tolist()}
    return row


def _summary(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, Any]:
    """Per key: mean and std (ddof = 0) over the seeds with a value, and the per-seed list."""
    out: dict[str, Any] = {}
    for key in keys:
        per_seed = [r[key] for r in rows]
        vals = np.array([v for v in per_seed if v is not None], dtype=np.float64)
        out[key] = {"mean": float(vals.mean()) if vals.size else None,
                    "std": float(vals.std()) if vals.size else None, "per_seed": per_seed}
    return out


def _profile(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The mean over seeds of each run's binned d and omega around curve entries."""
    out: dict[str, Any] = {"edges_m": PROFILE_EDGES.tolist()}
    for name in ("d_m", "omega"):
        stack = np.array([r["profile"][name] for r in rows], dtype=np.float64)  # (seeds, bins)
        seen = np.any(np.isfinite(stack), axis=0)
        mean = np.full(stack.shape[1], np.nan)
        mean[seen] = np.nanmean(stack[:, seen], axis=0)
        out[name] = [None if not math.isfinite(v) else float(v) for v in mean]
    return out


def _trace(r: RunResult, fine: bool) -> dict[str, FloatArray]:
    """The arrays of a run kept in traces.npz (per step; ``path_d`` per sub-step if ``fine``)."""
    a = r.arrays
    keep = {"time": a["time"], "d_true": a["d_true"], "phi_true": a["phi_true"],
            "chosen_v": a["chosen_v"], "chosen_omega": a["chosen_omega"], "s": a["s"]}
    return {**keep, "path_d": r.path_d} if fine else keep


def run_horizon(spec: HorizonSpec, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run both scenarios for every H and seed; write the outputs listed in the module
    docstring into ``out`` and return the metrics with the printed ``text``."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sched_turn, sched_lap = turn_schedule(spec.turn_hold), load_scenario("lap")
    tb_turn, tb_lap = Testbed(start_d=spec.turn_start_d), Testbed()
    traces: dict[str, FloatArray] = {}
    turn: dict[str, dict[str, list[dict[str, Any]]]] = {name: {} for name, _ in WEIGHTS}
    lap: dict[str, list[dict[str, Any]]] = {}
    zone = math.nan
    total = len(spec.horizons) * len(spec.seeds) * (len(WEIGHTS) + 1)
    with tqdm(total=total, desc="horizon", unit="run", disable=not progress) as bar:
        for H in spec.horizons:  # a loop over the compared controllers and seeds only
            for name, weights in WEIGHTS:
                ctrl = Controller(load_preset(spec.turn_preset, horizon=H,
                                              horizon_grid=spec.horizon_grid, **weights))
                zone = ctrl.params.d_th * ctrl.params.d_scale  # the barrier zone |d| > zone, m
                rows = []
                for seed in spec.seeds:
                    r = run_experiment(ctrl, sched_turn, kind="straight",
                                       duration=spec.turn_duration, seed=seed, testbed=tb_turn)
                    rows.append(_turn_metrics(r, zone, spec.turn_hold))
                    traces.update({f"turn_{name}_H{H}_seed{seed}_{k}": v
                                   for k, v in _trace(r, True).items()})
                    bar.update(1)
                turn[name][str(H)] = rows
            ctrl = Controller(load_preset(spec.lap_preset, horizon=H,
                                          horizon_grid=spec.horizon_grid,
                                          preview=spec.preview))
            rows = []
            for seed in spec.seeds:
                r = run_experiment(ctrl, sched_lap, kind="lap", duration=spec.lap_duration,
                                   seed=seed, testbed=tb_lap)
                rows.append(_lap_metrics(r, spec.window))
                traces.update({f"lap_H{H}_seed{seed}_{k}": v
                               for k, v in _trace(r, False).items()})
                bar.update(1)
            lap[str(H)] = rows
    loop = Track.loop(tb_lap.geometry)
    metrics: dict[str, Any] = {
        "experiment": "horizon", "horizons": list(spec.horizons), "seeds": list(spec.seeds),
        "horizon_grid": spec.horizon_grid,
        "turn": {
            "preset": spec.turn_preset, "duration_s": spec.turn_duration,
            "hold_s": spec.turn_hold, "start_d_m": spec.turn_start_d, "side": "L",
            "barrier_zone_m": zone, "lane_half_width_m": tb_turn.geometry.lane_width / 2,
            "weights": dict(WEIGHTS),
            "variants": {name: {h: _summary(rows, TURN_KEYS) for h, rows in per_h.items()}
                         for name, per_h in turn.items()},
        },
        "lap": {
            "preset": spec.lap_preset, "schedule": sched_lap.name, "preview": spec.preview,
            "duration_s": spec.lap_duration, "window_m": spec.window,
            "curve_entries_s_m": loop.s0[loop.k != 0.0].tolist(),
            "horizons": {h: {**_summary(rows, LAP_KEYS), "profile": _profile(rows)}
                         for h, rows in lap.items()},
        },
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    np.savez_compressed(out / "traces.npz", **traces)
    _turn_figure(metrics, traces, spec, out / "turn.png")
    _lap_figure(metrics, traces, spec, loop, out / "lap.png")
    text = describe(metrics, out)
    (out / "summary.txt").write_text(text + "\n", encoding="utf-8")
    metrics["text"] = text
    return metrics


def _fmt(s: Mapping[str, Any], scale: float = 1.0, digits: int = 1, sign: bool = False) -> str:
    """``mean ± std`` of a summary entry (``-`` when no seed had a value)."""
    if s["mean"] is None:
        return "-"
    f = f"{'+' if sign else ''}.{digits}f"
    return f"{s['mean'] * scale:{f}} ± {s['std'] * scale:.{digits}f}"


def describe(metrics: Mapping[str, Any], out: Path) -> str:
    """The printed tables (also ``summary.txt``)."""
    t, lp = metrics["turn"], metrics["lap"]
    n = len(metrics["seeds"])
    lines = [f"rejected turn: straight road, start d = {t['start_d_m'] * 100:+.1f} cm, Left for "
             f"{t['hold_s']:g} s then Forward, {t['duration_s']:g} s, preset {t['preset']}, "
             f"{n} seeds; barrier zone |d| > {t['barrier_zone_m'] * 100:.1f} cm, lane edge "
             f"{t['lane_half_width_m'] * 100:.1f} cm",
             f"{'weights':<8} {'H':>3} {'max |d| [cm]':>13} {'mean |d| [cm]':>13} "
             f"{'min margin':>10} {'zone [s]':>11} {'turned left':>13} {'departures':>10} "
             f"{'phi at release':>15}"]
    for name, per_h in t["variants"].items():
        for h, s in per_h.items():
            dep = int(sum(s["lane_departures"]["per_seed"]))
            margins = np.array(s["min_margin_m"]["per_seed"])
            lines.append(
                f"{name:<8} {h:>3} {_fmt(s['max_abs_d_m'], 100):>13} "
                f"{_fmt(s['mean_abs_d_m'], 100):>13} {margins.min() * 100:>7.1f} cm "
                f"{_fmt(s['barrier_time_s'], 1, 2):>11} {_fmt(s['turn_agreement'], 100, 0):>11} % "
                f"{dep:>10} {_fmt(s['phi_release_rad'], 1, 2, True):>15}")
    lines += ["", f"lap: scenario {lp['schedule']}, {lp['duration_s']:g} s, preset "
              f"{lp['preset']}, {n} seeds, curvature preview "
              f"{'on' if lp.get('preview') else 'off'}; true d and phi; d, omega and v within "
              f"{lp['window_m']:g} m before / after each curve entry",
              f"{'H':>3} {'d mean [cm]':>13} {'d std [cm]':>11} {'phi std':>13} {'laps':>11} "
              f"{'in lane':>8} {'d before [cm]':>13} {'d in [cm]':>13} {'omega before':>13} "
              f"{'omega in':>13} {'v before':>13} {'v in':>13}"]
    for h, s in lp["horizons"].items():
        lines.append(
            f"{h:>3} {_fmt(s['d_true_mean'], 100, 2, True):>13} "
            f"{_fmt(s['d_true_std'], 100, 2):>11} {_fmt(s['phi_true_std'], 1, 3):>13} "
            f"{_fmt(s['laps'], 1, 2):>11} {s['in_lane_fraction']['mean']:>8.1%} "
            f"{_fmt(s['d_before_curve_m'], 100, 2, True):>13} "
            f"{_fmt(s['d_in_curve_m'], 100, 2, True):>13} "
            f"{_fmt(s['omega_before_curve'], 1, 2, True):>13} "
            f"{_fmt(s['omega_in_curve'], 1, 2, True):>13} "
            f"{_fmt(s['v_before_curve'], 1, 3):>13} {_fmt(s['v_in_curve'], 1, 3):>13}")
    lines.append(f"outputs in {out}/: metrics.json, summary.txt, traces.npz, turn.png, lap.png")
    return "\n".join(lines)


def _colors(horizons: Sequence[int]) -> dict[int, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return {h: cmap(0.85 * i / max(len(horizons) - 1, 1)) for i, h in enumerate(horizons)}


def _turn_figure(metrics: Mapping[str, Any], traces: Mapping[str, FloatArray],
                 spec: HorizonSpec, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = metrics["turn"]
    seed, col = spec.seeds[0], _colors(spec.horizons)
    names = list(t["variants"])
    fig, axes = plt.subplots(len(names), 4, figsize=(17, 3.8 * len(names)),
                             constrained_layout=True, squeeze=False)
    for row, name in zip(axes, names, strict=True):
        for H in spec.horizons:
            key = f"turn_{name}_H{H}_seed{seed}_"
            fine = traces[key + "path_d"]
            tf = np.linspace(0.0, spec.turn_duration, len(fine))
            row[0].plot(tf, fine * 100, color=col[H], label=f"H = {H}")
            row[1].step(traces[key + "time"], traces[key + "chosen_omega"], where="post",
                        color=col[H], label=f"H = {H}")
        for ax in row[:2]:
            ax.axvspan(0, spec.turn_hold, color="#fdcb6e", alpha=0.25, lw=0)
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
        for y, style in ((t["barrier_zone_m"], ":"), (t["lane_half_width_m"], "--")):
            row[0].axhline(y * 100, color="k", ls=style, lw=1)
        row[0].set_ylabel("d [cm]")
        row[0].set_title(f"{name} weights: true d(t), seed {seed}")
        row[0].legend(loc="lower left")
        row[1].axhline(0, color="k", lw=0.8)
        row[1].set_ylabel("omega [rad/s]")
        row[1].set_title(f"{name} weights: chosen omega, seed {seed}")
        per_h = t["variants"][name]
        hs = [str(H) for H in spec.horizons]
        box = [np.array(per_h[h]["max_abs_d_m"]["per_seed"]) * 100 for h in hs]
        row[2].boxplot(box, tick_labels=[f"H = {h}" for h in hs])
        for i, (h, vals) in enumerate(zip(hs, box, strict=True)):
            row[2].scatter(np.full(len(vals), i + 1.0), vals, s=12, color=col[int(h)], zorder=3)
        for y, style in ((t["barrier_zone_m"], ":"), (t["lane_half_width_m"], "--")):
            row[2].axhline(y * 100, color="k", ls=style, lw=1)
        row[2].set_title(f"max |d| over {len(spec.seeds)} seeds [cm]")
        x = np.arange(len(hs))
        agree = [100 * (per_h[h]["turn_agreement"]["mean"] or 0.0) for h in hs]
        zone_t = [per_h[h]["barrier_time_s"]["mean"] for h in hs]
        row[3].bar(x - 0.2, agree, 0.4, color="#0984e3", label="Left followed (omega > 0) [%]")
        ax2 = row[3].twinx()
        ax2.bar(x + 0.2, zone_t, 0.4, color="#d63031", label="time in barrier zone [s]")
        ax2.set_ylabel("time in barrier zone [s]", color="#d63031")
        ax2.set_ylim(0, max(1.15 * max(zone_t), 0.1))
        row[3].set_xticks(x, [f"H = {h}" for h in hs])
        row[3].set_ylabel("Left followed [%]", color="#0984e3")
        row[3].set_title("Left followed / time in the zone (means)")
        for ax in row[2:]:
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"A rejected turn: start {spec.turn_start_d * 100:+.0f} cm towards the left "
                 f"edge, Left for {spec.turn_hold:g} s (shaded) then Forward; dotted: the "
                 f"barrier zone |d| > d_th d_scale, dashed: the lane edge")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _lap_figure(metrics: Mapping[str, Any], traces: Mapping[str, FloatArray],
                spec: HorizonSpec, loop: Track, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lp = metrics["lap"]
    seed, col = spec.seeds[0], _colors(spec.horizons)
    fig, axes = plt.subplots(2, 2, figsize=(14, 8), constrained_layout=True)
    ax = axes[0, 0]
    s_max = max(float(np.max(traces[f"lap_H{H}_seed{seed}_s"])) for H in spec.horizons)
    for n in range(int(s_max // loop.length) + 1):
        for s0, length, k in zip(loop.s0, loop.L, loop.k, strict=True):
            if k != 0.0 and n * loop.length + s0 < s_max:
                ax.axvspan(n * loop.length + s0, n * loop.length + s0 + length,
                           color="#b2bec3", alpha=0.35, lw=0)
    for H in spec.horizons:
        key = f"lap_H{H}_seed{seed}_"
        ax.plot(traces[key + "s"], traces[key + "d_true"] * 100, color=col[H], label=f"H = {H}")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("progress along the road [m] (curves shaded)")
    ax.set_ylabel("true d [cm] (+ = left, the inside of the curves)")
    ax.set_title(f"d along the lap, seed {seed}")
    ax.legend()
    edges = np.array(lp["horizons"][str(spec.horizons[0])]["profile"]["edges_m"])
    mid = 0.5 * (edges[:-1] + edges[1:])
    for ax, name, label in ((axes[0, 1], "d_m", "mean true d [cm]"),
                            (axes[1, 0], "omega", "mean chosen omega [rad/s]")):
        for H in spec.horizons:
            prof = np.array([np.nan if v is None else v
                             for v in lp["horizons"][str(H)]["profile"][name]], dtype=np.float64)
            ax.plot(mid, prof * (100 if name == "d_m" else 1), "o-", ms=3, color=col[H],
                    label=f"H = {H}")
        ax.axvline(0, color="k", lw=1)
        ax.axvspan(-spec.window, 0, color="#fdcb6e", alpha=0.2, lw=0)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel("distance from the curve entry [m] (< 0: still on the straight)")
        ax.set_ylabel(label)
        ax.set_title(f"{label} around curve entries, {len(spec.seeds)} seeds")
        ax.legend()
    ax = axes[1, 1]
    hs = [str(H) for H in spec.horizons]
    x = np.arange(len(hs))
    for i, (key, label) in enumerate((("d_true_std", "d std [cm]"),
                                      ("d_before_curve_m", "d before entry [cm]"),
                                      ("d_in_curve_m", "d in curve [cm]"))):
        vals = [100 * (lp["horizons"][h][key]["mean"] or 0.0) for h in hs]
        err = [100 * (lp["horizons"][h][key]["std"] or 0.0) for h in hs]
        ax.bar(x + (i - 1) * 0.27, vals, 0.27, yerr=err, capsize=3, label=label)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, [f"H = {h}" for h in hs])
    ax.set_title("mean ± std over seeds")
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle("The paper's lap with the curvature preview: the model knows the road, the "
                 "look-ahead sees it coming" if metrics["lap"].get("preview") else
                 "The paper's lap: what the look-ahead changes, and that it does not see curves")
    fig.savefig(path, dpi=100)
    plt.close(fig)
