"""A study's figures and summary (docs/sweep.md): the mean and the seeds' spread (std,
ddof = 0) of the chosen metrics per combination of the plotted axes.

- two axes of a grid: heat maps (``sweep.png``), one per metric, each cell annotated with
  mean ± std, and the trade-off (``tradeoff.png``): the first metric of following the
  operator (``agreement``, ``turn_agreement``...) against each safety metric shown;
- two axes drawn at random: scatter plots coloured by the mean;
- one axis: lines with bands (mean ± std) and every run's dot.

Swept keys not plotted are averaged over (the title says which).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fepilot.experiments.sweep_spec import METRICS, SweepSpec, scalar

if TYPE_CHECKING:
    from fepilot.experiments.sweep import StudyReport

__all__ = ["axis_values", "draw_figures", "summarize", "summary_text", "write_summary"]

#: How a metric is shown: (scale, label).
DISPLAY: dict[str, tuple[float, str]] = {
    "agreement": (100.0, "chosen action = u_ref [%]"),
    "turn_agreement": (100.0, "turns the way asked (L/R steps) [%]"),
    "in_lane_fraction": (100.0, "in lane [%]"),
    "min_margin_m": (100.0, "minimum margin to the lane edge [cm]"),
    "max_abs_d_true": (100.0, "max |d| [cm]"),
    "barrier_fraction": (100.0, "barrier active [%]"),
}


#: Metrics of following the operator, and of safety (the trade-off figure's axes).
OBEDIENCE: tuple[str, ...] = ("agreement", "turn_agreement", "agreement_F", "agreement_L",
                              "agreement_R")
SAFETY: tuple[str, ...] = ("in_lane_fraction", "min_margin_m", "lane_departures",
                           "max_abs_d_true")


def _obedience(spec: SweepSpec) -> str | None:
    """The first metric of following the operator the spec shows, if any."""
    return next((m for m in spec.metrics if m in OBEDIENCE), None)


def _cmap(metric: str) -> str:
    """Green = safe for the safety metrics, viridis for the rest."""
    if metric in ("in_lane_fraction", "min_margin_m"):
        return "RdYlGn"
    if metric in ("lane_departures", "max_abs_d_true"):
        return "RdYlGn_r"
    return "viridis"


def _label(metric: str) -> str:
    return DISPLAY.get(metric, (1.0, metric))[1]


def _scale(metric: str) -> float:
    return DISPLAY.get(metric, (1.0, metric))[0]


def axis_values(spec: SweepSpec, rows: Sequence[dict[str, Any]], axis: str) -> list[Any]:
    """An axis' values in order: the grid's order, else sorted (numbers) or as they come."""
    if axis in spec.grid:
        return [scalar(v) for v in spec.grid[axis]]
    seen = list(dict.fromkeys(r.get(axis) for r in rows))
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in seen):
        return sorted(seen)
    return seen


def summarize(spec: SweepSpec, rows: Sequence[dict[str, Any]],
              metrics: Sequence[str] = METRICS) -> list[dict[str, Any]]:
    """One entry per combination of the plotted axes (finished rows only): the axes' values,
    ``runs`` and per metric ``<metric>_mean`` and ``<metric>_std`` (NaN: no value)."""
    axes = spec.plot_axes
    ok = [r for r in rows if not r.get("error")]
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in ok:
        groups.setdefault(tuple(r.get(a) for a in axes), []).append(r)
    order = [axis_values(spec, ok, a) for a in axes]

    def rank(key: tuple[Any, ...]) -> tuple[int, ...]:
        return tuple(o.index(k) if k in o else len(o) for o, k in zip(order, key, strict=True))

    out = []
    for key in sorted(groups, key=rank):
        g = groups[key]
        entry: dict[str, Any] = {**dict(zip(axes, key, strict=True)), "runs": len(g)}
        for m in metrics:
            vals = np.array([float(r[m]) for r in g if r.get(m) is not None], dtype=np.float64)
            entry[f"{m}_mean"] = float(np.mean(vals)) if len(vals) else math.nan
            entry[f"{m}_std"] = float(np.std(vals)) if len(vals) else math.nan
        out.append(entry)
    return out


def write_summary(spec: SweepSpec, rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """``summary.csv``: ``summarize`` over every metric."""
    entries = summarize(spec, rows)
    header = [*spec.plot_axes, "runs", *(f"{m}_{s}" for m in METRICS for s in ("mean", "std"))]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for e in entries:
            w.writerow([e.get(h) for h in header])
    return Path(path)


def _averaged(spec: SweepSpec) -> str:
    rest = [k for k in spec.swept if k not in spec.plot_axes]
    return f"; averaged over {', '.join(rest)}" if rest else ""


def draw_figures(spec: SweepSpec, rows: Sequence[dict[str, Any]], out: str | Path) -> list[Path]:
    """Draw the study's figures into ``out``; returns their paths (none without a swept key
    or a finished row)."""
    axes = spec.plot_axes
    if not axes or not any(not r.get("error") for r in rows):
        return []
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    entries = summarize(spec, rows, spec.metrics)
    if len(axes) == 1:
        return [_lines(spec, rows, entries, out / "sweep.png")]
    if all(a in spec.grid for a in axes):
        paths = [_heatmaps(spec, rows, entries, out / "sweep.png")]
        if _obedience(spec) and any(m in SAFETY for m in spec.metrics):
            paths.append(_tradeoff(spec, entries, out / "tradeoff.png"))
        return paths
    return [_scatter(spec, entries, out / "sweep.png")]


def _title(spec: SweepSpec, rows: Sequence[dict[str, Any]]) -> str:
    seeds = len(spec.seeds)
    return (f"{spec.name}: {spec.experiment}, {seeds} seed{'s' if seeds > 1 else ''} per "
            f"combination, mean ± std over seeds{_averaged(spec)}")


def _panels(n: int, width: float = 4.6, height: float = 4.0) -> tuple[Any, list[Any]]:
    """A figure with ``n`` panels: one row up to three, else rows of three."""
    import matplotlib.pyplot as plt

    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(width * cols, height * rows),
                            constrained_layout=True, squeeze=False)
    panels = list(axs.ravel())
    for ax in panels[n:]:
        ax.set_visible(False)
    return fig, panels[:n]


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _heatmaps(spec: SweepSpec, rows: Sequence[dict[str, Any]],
              entries: Sequence[dict[str, Any]], path: Path) -> Path:
    from matplotlib.colors import TwoSlopeNorm

    ax_x, ax_y = spec.plot_axes
    ok = [r for r in rows if not r.get("error")]
    xs, ys = axis_values(spec, ok, ax_x), axis_values(spec, ok, ax_y)
    fig, panels = _panels(len(spec.metrics))
    for ax, m in zip(panels, spec.metrics, strict=True):
        mean = np.full((len(ys), len(xs)), np.nan)
        std = np.full_like(mean, np.nan)
        for e in entries:
            if e[ax_x] in xs and e[ax_y] in ys:
                i, j = ys.index(e[ax_y]), xs.index(e[ax_x])
                mean[i, j], std[i, j] = e[f"{m}_mean"], e[f"{m}_std"]
        k = _scale(m)
        cmap = _cmap(m)
        norm = None
        finite = mean[np.isfinite(mean)] * k
        if m == "min_margin_m" and len(finite) and finite.min() < 0 < finite.max():
            norm = TwoSlopeNorm(0.0, finite.min(), finite.max())
        im = ax.imshow(mean * k, origin="lower", cmap=cmap, norm=norm, aspect="auto")
        fig.colorbar(im, ax=ax, shrink=0.85)
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(mean[i, j]):
                    ax.text(j, i, f"{mean[i, j] * k:.3g}\n±{std[i, j] * k:.2g}", ha="center",
                            va="center", fontsize=8, color="k",
                            bbox={"boxstyle": "round,pad=0.15", "fc": "w", "alpha": 0.6,
                                  "lw": 0})
        ax.set_xticks(range(len(xs)), [str(v) for v in xs])
        ax.set_yticks(range(len(ys)), [str(v) for v in ys])
        ax.set_xlabel(ax_x)
        ax.set_ylabel(ax_y)
        ax.set_title(_label(m))
    fig.suptitle(_title(spec, rows))
    return _save(fig, path)


def _tradeoff(spec: SweepSpec, entries: Sequence[dict[str, Any]], path: Path) -> Path:
    import matplotlib.pyplot as plt

    ax_x, ax_y = spec.plot_axes
    x_metric = _obedience(spec) or "agreement"
    others = [m for m in spec.metrics if m in SAFETY]
    fig, panels = _panels(len(others), 5.2, 4.4)
    xs = list(dict.fromkeys(e[ax_x] for e in entries))
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, max(len(xs), 1)))
    for ax, m in zip(panels, others, strict=True):
        ka, km = _scale(x_metric), _scale(m)
        for e in entries:
            c = colors[xs.index(e[ax_x])]
            ax.errorbar(e[f"{x_metric}_mean"] * ka, e[f"{m}_mean"] * km,
                        xerr=e[f"{x_metric}_std"] * ka, yerr=e[f"{m}_std"] * km, fmt="o",
                        color=c, ms=5, capsize=2, lw=1)
            ax.annotate(f"{e[ax_y]}", (e[f"{x_metric}_mean"] * ka, e[f"{m}_mean"] * km),
                        textcoords="offset points", xytext=(4, 3), fontsize=7)
        for c, x in zip(colors, xs, strict=False):
            ax.plot([], [], "o", color=c, label=f"{ax_x} = {x}")
        if m == "min_margin_m":
            ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(_label(x_metric))
        ax.set_ylabel(_label(m))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{spec.name}: following the operator against safety, mean ± std over seeds "
                 f"(labels: {ax_y}){_averaged(spec)}")
    return _save(fig, path)


def _positions(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values], None
    return [float(i) for i in range(len(values))], [str(v) for v in values]


def _lines(spec: SweepSpec, rows: Sequence[dict[str, Any]], entries: Sequence[dict[str, Any]],
           path: Path) -> Path:
    (axis,) = spec.plot_axes
    ok = [r for r in rows if not r.get("error")]
    values = [e[axis] for e in entries]
    x, ticks = _positions(values)
    fig, panels = _panels(len(spec.metrics))
    for ax, m in zip(panels, spec.metrics, strict=True):
        k = _scale(m)
        mean = np.array([e[f"{m}_mean"] for e in entries]) * k
        std = np.array([e[f"{m}_std"] for e in entries]) * k
        ax.fill_between(x, mean - std, mean + std, alpha=0.25, color="C0", lw=0,
                        label="± std over seeds")
        ax.plot(x, mean, "o-", color="C0", label="mean")
        px = [x[values.index(r[axis])] for r in ok if r.get(m) is not None and r[axis] in values]
        py = [float(r[m]) * k for r in ok if r.get(m) is not None and r[axis] in values]
        ax.plot(px, py, ".", color="k", alpha=0.3, ms=4, label="runs")
        if ticks is not None:
            ax.set_xticks(x, ticks)
        if m == "min_margin_m":
            ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(axis)
        ax.set_title(_label(m))
        ax.grid(alpha=0.3)
    panels[0].legend(fontsize=8)
    fig.suptitle(_title(spec, rows))
    return _save(fig, path)


def _scatter(spec: SweepSpec, entries: Sequence[dict[str, Any]], path: Path) -> Path:
    ax_x, ax_y = spec.plot_axes
    fig, panels = _panels(len(spec.metrics))
    x, xt = _positions([e[ax_x] for e in entries])
    y, yt = _positions([e[ax_y] for e in entries])
    for ax, m in zip(panels, spec.metrics, strict=True):
        c = np.array([e[f"{m}_mean"] for e in entries]) * _scale(m)
        sc = ax.scatter(x, y, c=c, cmap=_cmap(m), s=40)
        fig.colorbar(sc, ax=ax, shrink=0.85)
        if xt is not None:
            ax.set_xticks(x, xt)
        if yt is not None:
            ax.set_yticks(y, yt)
        ax.set_xlabel(ax_x)
        ax.set_ylabel(ax_y)
        ax.set_title(f"{_label(m)} (mean over seeds)")
    fig.suptitle(f"{spec.name}: {spec.experiment}, {spec.n_random} random draws{_averaged(spec)}")
    return _save(fig, path)


def summary_text(spec: SweepSpec, report: StudyReport, extra: int = 0) -> str:
    """The printed summary: counts, speed, the first failure, the metrics' means per
    combination, where the outputs are."""
    rows = report.rows
    speed = f" ({report.ran / report.seconds:.2f} runs/s)" if report.ran and report.seconds else ""
    lines = [f"{spec.name}: {len(rows)} cell(s) of {spec.experiment}: {report.ran} run now in "
             f"{report.seconds:.1f} s{speed}, {report.skipped} finished before, "
             f"{report.failed} failed"]
    if extra:
        lines.append(f"  (the table also keeps {extra} row(s) of cells not in this spec)")
    bad = [r for r in rows if r.get("error")]
    if bad:
        lines.append(f"  first failure, cell {bad[0]['index']} ({bad[0]['cell_id']}): "
                     f"{bad[0]['error']}")
    axes = spec.plot_axes
    entries = summarize(spec, rows, spec.metrics)
    if axes and entries:
        lines.append("  mean ± std over seeds" + _averaged(spec) + ":")
        head = " ".join(f"{a:>12}" for a in axes) + "".join(
            f" {m[:18]:>20}" for m in spec.metrics)
        lines.append("  " + head)
        for e in entries:
            vals = "".join(f" {e[f'{m}_mean']:>10.4g} ± {e[f'{m}_std']:<7.2g}"
                           for m in spec.metrics)
            lines.append("  " + " ".join(f"{e[a]!s:>12}" for a in axes) + vals)
    names = ["results.csv", "results.parquet", "summary.csv", "spec.toml",
             *(p.name for p in report.figures)]
    lines.append(f"outputs in {report.out}/: {', '.join(names)}"
                 + (", runs/" if spec.figures != "none" or spec.mcap else ""))
    return "\n".join(lines)
