"""What a run leaves in its directory: log.csv, metrics.json, config.toml, schedule.toml, PNGs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import RunResult
from fepilot.recording.csvlog import COLUMNS, RunLog


def write_log(result: RunResult, path: str | Path) -> Path:
    """The per-step RunLog of a run: the authors' columns, ours, the environment model's
    one-step prediction (``pred_d``, ``pred_phi``) and parameters (``theta_*``)."""
    a = result.arrays
    extra = tuple(c for c in ("known", "pred_d", "pred_phi") if c in a) + tuple(
        sorted((c for c in a if c.startswith("theta_")), key=list(a).index))
    cols = COLUMNS + extra
    with RunLog(path, extra_columns=extra) as log:
        for k in range(len(result)):
            log.write({c: a[c][k] for c in cols})
    return Path(path)


def write_mcap(result: RunResult, path: str | Path, images: bool = True) -> Path:
    """The run as an MCAP file for Foxglove: per control step the lane pose the controller saw
    and the ground truth, the preference, pi*(u|x) over the grid, the command and (``images``)
    the onboard camera frame at that pose.

    The policy is recomputed from the logged (d, phi) and preference: with a fixed
    environment model the controller is stateless, so it is the policy the run used (a learning
    run shows the policy of its final model; its ``/env_model`` channel has the prediction and
    the parameters of every step).
    """
    from fepilot.recording.mcap import McapLog

    a, ctrl = result.arrays, result.controller
    camera = None
    if images:
        from fepilot.sim.camera import Camera, Effects

        camera = Camera(effects=Effects.none())
    meta = {"run": result.kind, "seed": str(result.seed), "perception": result.perception,
            "preset_sampler": ctrl.params.sampler}
    with McapLog(path, metadata=meta) as log:
        log.attach(0.0, "config.toml", config_toml(result))
        for k in range(len(result)):
            t = float(a["time"][k])
            x = np.array([a["d"][k], a["phi"][k]], dtype=np.float64)
            pref = str(a["preference"][k])
            pol = ctrl.policy(x, pref) if np.all(np.isfinite(x)) else None
            jpeg = None
            if camera is not None:
                frame = camera.render(result.track, a["x"][k], a["y"][k], a["theta"][k])
                ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 80])
                jpeg = buf.tobytes() if ok else None
            log.control_step(
                t, d=float(x[0]), phi=float(x[1]), preference=pref,
                actions=ctrl.actions if pol is None else pol.actions,
                probs=np.full(ctrl.M, np.nan) if pol is None else pol.probs,
                v=float(a["chosen_v"][k]), omega=float(a["chosen_omega"][k]),
                barrier=bool(a["barrier"][k]), truth=(float(a["d_true"][k]),
                                                     float(a["phi_true"][k])), jpeg=jpeg)
            if "pred_d" in a:
                log.env_model(t, (float(a["pred_d"][k]), float(a["pred_phi"][k])),
                              {c: float(a[c][k]) for c in a if c.startswith("theta_")})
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


def write_run(
    result: RunResult, out: str | Path, figures: bool = True, mcap: bool = False
) -> dict[str, Any]:
    """Write every output of a run into ``out`` (and ``run.mcap`` with ``mcap``); return its
    metrics."""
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
    if mcap:
        write_mcap(result, d / "run.mcap")
    return metrics
