"""What a run leaves in its directory: log.csv, metrics.json, config.toml, schedule.toml, PNGs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import RunResult
from fepilot.recording.csvlog import COLUMNS, RunLog


def write_log(result: RunResult, path: str | Path) -> Path:
    """The per-step RunLog of a run."""
    a = result.arrays
    with RunLog(path) as log:
        for k in range(len(result)):
            log.write({c: a[c][k] for c in COLUMNS})
    return Path(path)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    return repr(float(v)) if isinstance(v, float) else repr(v)


def config_toml(result: RunResult, schedule_file: str = "schedule.toml") -> str:
    """The full configuration of a run: experiment, rover parameters, testbed."""
    tb = result.testbed.to_dict()
    lines = ["# fepilot experiment configuration (everything this run used)", "[experiment]"]
    for key, val in (("kind", result.kind), ("seed", result.seed),
                     ("duration", result.duration), ("perception", result.perception),
                     ("schedule", result.schedule.name), ("schedule_file", schedule_file),
                     ("track", result.track.name)):
        lines.append(f"{key} = {_toml_value(val)}")
    lines += ["", "[rover]", result.controller.params.to_toml().rstrip()]
    lines += ["", "[testbed]"]
    for key, val in tb.items():
        if not isinstance(val, dict):
            lines.append(f"{key} = {_toml_value(val)}")
    for section in ("vehicle", "sensing", "geometry"):
        lines += ["", f"[testbed.{section}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in tb[section].items()]
    return "\n".join(lines) + "\n"


def write_run(result: RunResult, out: str | Path, figures: bool = True) -> dict[str, Any]:
    """Write every output of a run into ``out``; return its metrics."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    write_log(result, d / "log.csv")
    metrics = compute_metrics(result)
    (d / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (d / "config.toml").write_text(config_toml(result), encoding="utf-8")
    (d / "schedule.toml").write_text(result.schedule.to_toml(), encoding="utf-8")
    if figures:
        from fepilot.experiments import figures as figs  # matplotlib only when drawing

        figs.plot_timeseries(result, d / "timeseries.png")
        figs.plot_trajectory(result, d / "trajectory.png")
        if result.schedule.snapshots:
            figs.plot_snapshots(result, result.schedule.snapshots, d / "snapshots.png")
    return metrics
