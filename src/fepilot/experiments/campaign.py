"""One command's worth of runs: build everything from a spec, run N seeds, write, aggregate."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fepilot.drive.config import LEARN_MODES, SafeReaction
from fepilot.drive.loop import environment_model
from fepilot.experiments.metrics import aggregate, compare_paper
from fepilot.experiments.output import write_run
from fepilot.experiments.runner import DEFAULT_PRESET, KINDS, REALISTIC_SENSING, Testbed
from fepilot.experiments.runner import run_experiment as _run
from fepilot.experiments.sensors import make_sensor
from fepilot.human.scripted import Schedule, load_scenario
from fepilot.rover.controller import Controller
from fepilot.rover.env_model import ESTIMATORS
from fepilot.rover.params import load_preset
from fepilot.sim.vehicle import SensingNoise, VehicleConfig

if TYPE_CHECKING:
    from fepilot.recording.foxglove import FoxgloveLive


@dataclass(frozen=True)
class CampaignSpec:
    """What ``fepilot experiment`` was asked to do (see its ``--help``)."""

    kind: str = "lap"
    out: str | None = None
    seed: int = 0
    preset: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    schedule: str | None = None
    duration: float | None = None
    runs: int = 1
    perception: str = "truth"
    on_unknown: str = "stop"
    sensing_noise: tuple[float, float] | None = None
    wheel_noise: float | None = None
    ideal: bool = False
    clockwise: bool = False
    figures: str | None = None
    progress: bool = True
    mcap: bool = False
    learn: str = "off"
    env_model: str | None = None
    vehicle: dict[str, float] = field(default_factory=dict)
    realtime: float | None = None
    estimator: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"experiment must be one of {KINDS}, got {self.kind!r}")
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"--duration must be positive, got {self.duration}")
        if self.learn not in LEARN_MODES:
            raise ValueError(f"--learn must be one of {LEARN_MODES}, got {self.learn!r}")
        if self.estimator is not None and self.estimator not in ESTIMATORS:
            raise ValueError(f"--estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.realtime is not None and not (math.isfinite(self.realtime)
                                              and self.realtime > 0):
            raise ValueError(f"--realtime must be a positive factor, got {self.realtime}")
        if self.figures not in (None, "all", "first", "none"):
            raise ValueError(f"figures must be all, first or none, got {self.figures!r}")

    def testbed(self) -> Testbed:
        """The simulated world these options describe."""
        actuation = dict(self.vehicle)  # trim, delay, gains, lags of the simulated robot
        if self.ideal:
            vehicle, sensing = VehicleConfig.from_dict(actuation), SensingNoise()
        else:
            sn = self.sensing_noise or (REALISTIC_SENSING.d_std, REALISTIC_SENSING.phi_std)
            sensing = SensingNoise(d_std=sn[0], phi_std=sn[1])
            noise = 0.01 if self.wheel_noise is None else self.wheel_noise
            vehicle = VehicleConfig.from_dict({"wheel_noise_std": noise, **actuation})
        return Testbed(vehicle=vehicle, sensing=sensing, clockwise=self.clockwise)

    def load_schedule(self) -> Schedule:
        """The scripted operator's schedule: a file, a shipped scenario, or the default."""
        if self.schedule is None:
            return load_scenario(self.kind)
        path = Path(self.schedule)
        if path.suffix.lower() in (".toml", ".csv"):
            if not path.is_file():
                raise FileNotFoundError(f"schedule file {self.schedule!r} not found")
            return Schedule.load(path)
        return load_scenario(self.schedule)


@dataclass
class CampaignReport:
    """The outcome of ``run_campaign``."""

    out: Path
    metrics: list[dict[str, Any]]
    summary: dict[str, Any]
    text: str

    def compare_paper(self) -> str:
        """Our statistics next to the paper's (``--compare-paper``)."""
        return compare_paper(self.summary if len(self.metrics) > 1 else self.metrics[0])


def run_campaign(spec: CampaignSpec, stream: FoxgloveLive | None = None) -> CampaignReport:
    """Run ``spec.runs`` seeded runs, write each one's outputs and the aggregate.

    With ``stream`` every run is published live to Foxglove, one after the other (each run's
    start is announced on ``/log``, its times continue after the previous run's);
    ``spec.realtime`` paces them.
    """
    from tqdm import tqdm

    preset = spec.preset or DEFAULT_PRESET[spec.kind]
    params = load_preset(preset, **spec.overrides)
    schedule = spec.load_schedule()
    duration = spec.duration or schedule.duration or 60.0
    testbed = spec.testbed()
    out = Path(spec.out or f"runs/{spec.kind}")
    figures = spec.figures or ("all" if spec.runs == 1 else "first")
    metrics = []
    seeds = range(spec.seed, spec.seed + spec.runs)
    bar = tqdm(seeds, desc=f"{spec.kind} runs", unit="run",
               disable=not spec.progress or spec.runs == 1)
    for i, seed in enumerate(bar):
        sensor = make_sensor(spec.perception, noise=testbed.sensing, params=params)
        # every run starts from the same environment model (the prior or the loaded posterior)
        controller = Controller(params, environment_model=environment_model(
            params.dt, spec.learn, spec.env_model, spec.estimator))
        if stream is not None:
            stream.new_run()
            stream.log(time.time(), f"run {i + 1} of {spec.runs}: {spec.kind}, seed {seed}")
        result = _run(controller, schedule, kind=spec.kind, duration=duration,  # type: ignore[arg-type]
                      seed=seed, testbed=testbed, sensor=sensor,
                      safe=SafeReaction(spec.on_unknown), learn=spec.learn, stream=stream,
                      realtime=spec.realtime)
        run_dir = out if spec.runs == 1 else out / f"run_{i:03d}"
        draw = figures == "all" or (figures == "first" and i == 0)
        metrics.append(write_run(result, run_dir, figures=draw, mcap=spec.mcap))
        if hasattr(controller.environment_model, "save"):  # the posterior, for the next run
            controller.environment_model.save(run_dir / "env_model.npz")
    summary = aggregate(metrics)
    summary.update(experiment=spec.kind, preset=preset, schedule=schedule.name,
                   duration_s=metrics[0]["duration_s"], perception=spec.perception,
                   snapshots=len(schedule.snapshots))
    if spec.runs > 1:
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return CampaignReport(out, metrics, summary, _describe(spec, out, metrics, summary, figures))


def _describe(spec: CampaignSpec, out: Path, metrics: list[dict[str, Any]],
              summary: dict[str, Any], figures: str) -> str:
    def fmt(key: str, unit: str, sign: str = "+") -> str:
        s = summary[key]
        return (f"{s['mean']:{sign}.4f}" + (f" ± {s['std']:.4f}" if len(metrics) > 1 else "")
                + unit)

    agree = ", ".join(f"{p}: {v['mean']:.0%}" for p, v in summary["agreement"].items())
    lines = [
        f"{spec.kind}: {len(metrics)} run(s) of {summary['duration_s']:.0f} s, preset "
        f"{summary['preset']}, schedule {summary['schedule']}, perception {spec.perception}, "
        f"cost reading '{summary['cost_reading']}', sampler "
        f"{metrics[0].get('sampler', 'argmax')}",
        f"  d   = {fmt('d_mean', ' m')} (std {fmt('d_std', ' m', '')})",
        f"  phi = {fmt('phi_mean', ' rad')} (std {fmt('phi_std', ' rad', '')})",
        f"  in lane {fmt('in_lane_fraction', '', '')}, lane departures "
        f"{summary['total_lane_departures']} in total, distance {fmt('distance_m', ' m', '')}, "
        f"laps {fmt('laps', '', '')}",
        f"  chosen action = u_ref: {agree}",
    ]
    where = out if len(metrics) == 1 else out / "run_000"
    files = "log.csv, metrics.json, config.toml, schedule.toml" + (
        ", run.mcap" if spec.mcap else "") + (
        ", env_model.npz" if spec.learn == "online" or spec.env_model else "")
    lines.append(f"outputs in {out}/: " + (files if len(metrics) == 1
                 else f"run_NNN/ (one per seed: {files}) and summary.json"))
    if figures != "none":
        names = ["timeseries.png", "trajectory.png"]
        if summary.get("snapshots"):
            names.append("snapshots.png")
        lines.append(f"figures: {', '.join(str(where / n) for n in names)}")
    return "\n".join(lines)
