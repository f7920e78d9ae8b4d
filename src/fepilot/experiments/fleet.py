"""Several robots on the lap (docs/fleet.md): a heterogeneous fleet with conflicting scripted
operators and a slower leader, each robot with its own controller, its front time-of-flight
sensor and the gap to the robot ahead in its policy; with the gap cost and without it.

The robots step together: every control period the lane poses (truth plus sensing noise) and the
ranges of all robots are measured as arrays, each distinct controller decides for all its robots
in one ``act_batch`` (robots as the batch axis), and the fleet moves and checks collisions.

``OUT/<variant>/metrics.json`` has ``collisions`` (total over the seeds), ``robots: [{name,
in_lane_fraction, min_gap_m, lane_departures, distance_m, collided, agreement}]`` (means over the
seeds; ``min_gap_m`` the smallest) and the per-seed runs; ``fleet.png`` (every trajectory on the
map, the gaps over time) per variant, ``OUT/fleet.png`` the comparison.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.experiments.runner import REALISTIC_SENSING
from fepilot.human.scripted import Schedule, load_scenario, random_conflicting_schedule
from fepilot.rover.controller import Controller
from fepilot.rover.gap import Obstacle
from fepilot.rover.params import load_preset
from fepilot.rover.preferences import Preference
from fepilot.sim.fleet import Fleet
from fepilot.sim.tof import TofSensor
from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise, VehicleConfig

__all__ = ["DEFAULT_ROBOTS", "FleetRun", "FleetSpec", "RobotSpec", "controllers", "robot_metrics",
           "run_fleet", "simulate"]

FloatArray = NDArray[np.float64]
SCHEDULES: tuple[str, ...] = ("lap", "forward", "conflicting", "none")


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the fleet.

    Attributes
    ----------
    name : str
    preset : str
        Rover preset (heterogeneous fleets: different speeds, sigmas, weights).
    start_s : float
        Start station along the loop, m.
    schedule : str
        Its scripted operator: ``"lap"`` (the paper's), ``"forward"`` (Forward all along),
        ``"conflicting"`` (random, mostly Left/Right, drawn per seed) or ``"none"`` (the agent
        alone).
    overrides : tuple of (name, value)
        RoverParams overrides.
    speed_gain, turn_gain : float
        The robot's own actuation (``VehicleConfig``).
    direction : {"ccw", "cw"}
        Which way round the loop it drives: counter-clockwise (the loop's own direction, the
        outer lane) or clockwise (the other lane, towards the others); ``start_s`` is along its
        own direction.
    """

    name: str
    preset: str = "full_lap"
    start_s: float = 0.0
    schedule: str = "forward"
    overrides: tuple[tuple[str, Any], ...] = ()
    speed_gain: float = 1.0
    turn_gain: float = 1.0
    direction: str = "ccw"

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.direction not in ("ccw", "cw"):
            raise ValueError(f"direction must be 'ccw' or 'cw', got {self.direction!r}")


#: The experiment's fleet: a slower leader, a follower pushing Forward, a conflicting one.
DEFAULT_ROBOTS: tuple[RobotSpec, ...] = (
    RobotSpec("leader", "full_lap", 1.6, "lap", (("v_ref", 0.1), ("v_max", 0.15))),
    RobotSpec("forward", "full_lap", 0.8, "forward"),
    RobotSpec("conflicting", "full_lap_progress", 0.0, "conflicting",
              (("sigma_omega", 1.5),)),
)


@dataclass(frozen=True)
class FleetSpec:
    """What ``fepilot experiment fleet`` runs."""

    robots: tuple[RobotSpec, ...] = DEFAULT_ROBOTS
    seeds: tuple[int, ...] = tuple(range(10))
    duration: float = 60.0
    wheel_noise: float = 0.01
    perception: str = "truth"
    randomize: bool = False

    def __post_init__(self) -> None:
        if self.perception not in ("truth", "vision"):
            raise ValueError(f"perception must be 'truth' or 'vision', got {self.perception!r}")
        if not 1 <= len(self.robots) <= 8:
            raise ValueError(f"a fleet has 1 to 8 robots, got {len(self.robots)}")
        if len({r.name for r in self.robots}) != len(self.robots):
            raise ValueError("robot names must be distinct")
        if not self.seeds or not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError("FleetSpec needs seeds and a positive duration")


@dataclass
class FleetRun:
    """One run: per-step arrays (K, N) and what happened."""

    names: tuple[str, ...]
    time: FloatArray  # (K,)
    poses: FloatArray  # (K + 1, N, 3)
    d_true: FloatArray  # (K, N)
    gap_true: FloatArray  # (K, N), noise-free range to the robot ahead (inf: none in range)
    commands: FloatArray  # (K, N, 2)
    preferences: NDArray[np.str_]  # (K, N)
    collisions: list[tuple[str, str, float]]
    stopped: NDArray[np.bool_]  # (N,)
    lane_width: float
    u_ref: dict[str, FloatArray] = field(default_factory=dict)  # name -> (K, 2)


def _schedule(spec: RobotSpec, rng: np.random.Generator, duration: float) -> Schedule:
    if spec.schedule == "lap":
        return load_scenario("lap")
    if spec.schedule == "conflicting":
        return random_conflicting_schedule(rng, duration)
    return Schedule.constant("F" if spec.schedule == "forward" else "none", name=spec.schedule)


def randomized(robots: Sequence[RobotSpec], rng: np.random.Generator,
               length: float) -> tuple[RobotSpec, ...]:
    """A held-out layout of the same fleet: the robots' order along the loop kept, their gaps
    drawn (at least 0.4 m between robots), every robot's cruise speed v_ref drawn in
    [0.08, 0.2] m/s (so the leader need not be the slowest)."""
    N = len(robots)
    free = length - 0.4 * N
    cuts = np.sort(rng.uniform(0.0, free, N))
    starts = np.cumsum(np.diff(np.concatenate([[0.0], cuts])) + 0.4)
    starts = (starts - starts[-1] + length) % length  # robot 0 ahead, as in the default
    order = np.argsort(-np.array([r.start_s for r in robots]))
    out = list(robots)
    for rank, i in enumerate(order):  # a handful of robots
        r = robots[i]
        v_ref = float(rng.uniform(0.08, 0.2))
        over = dict(r.overrides)
        over.update(v_ref=v_ref, v_max=max(float(over.get("v_max", 0.25)), v_ref + 0.05))
        out[i] = dataclasses.replace(r, start_s=float(starts[N - 1 - rank]),
                                     overrides=tuple(sorted(over.items())))
    return tuple(out)


def controllers(robots: Sequence[RobotSpec], gap: bool = True) -> list[Controller]:
    """One controller per robot (robots with the same preset and overrides share one)."""
    made: dict[tuple[str, tuple[tuple[str, Any], ...]], Controller] = {}
    extra = () if gap else (("gamma_gap", 0.0), ("gamma_gap_barrier", 0.0))
    out = []
    for r in robots:  # set-up: a handful of robots
        key = (r.preset, tuple(sorted(r.overrides + extra)))
        if key not in made:
            made[key] = Controller(load_preset(r.preset, **dict(key[1])))
        out.append(made[key])
    return out


def simulate(robots: Sequence[RobotSpec], ctrls: Sequence[Controller], seed: int,
             duration: float, track: Track | None = None, wheel_noise: float = 0.01,
             sensing: SensingNoise = REALISTIC_SENSING,
             progress: Callable[[int], None] | None = None,
             perception: str = "truth") -> FleetRun:
    """Run the fleet for ``duration`` s on ``track`` (default the paper's loop).

    Every period: lane poses and ranges of all robots as arrays; one ``act_batch`` per distinct
    controller with each robot's gap (docs/fleet.md); Stop is (0, 0); a collided robot stays
    stopped. With ``perception = "vision"`` each robot's lane pose comes from its own camera
    (which draws the other robots) and the lane-pose estimator, robot by robot (rendering is the
    cost); a robot whose estimate is unknown stands for the step.
    """
    trk = track or Track.loop()
    # the robots driving the other way see the road through its other lane (the same world)
    back = Track.loop(trk.geometry, clockwise=True) if track is None else trk
    cw = np.array([r.direction == "cw" for r in robots])
    if track is not None and cw.any():
        raise ValueError("robots driving clockwise need the loop (track=None)")
    N = len(robots)
    dt = ctrls[0].params.dt
    if any(abs(c.params.dt - dt) > 1e-12 for c in ctrls):
        raise ValueError("every controller of a fleet needs the same control period")
    rng = np.random.default_rng(seed)
    sched_rng, sense_rng, tof_rng, wheel_rng, act_rng = rng.spawn(5)
    schedules = [_schedule(r, sched_rng, duration) for r in robots]
    configs = [VehicleConfig(period=dt, wheel_noise_std=wheel_noise, speed_gain=r.speed_gain,
                             turn_gain=r.turn_gain) for r in robots]
    fleet = Fleet(np.array([(back if r.direction == "cw" else trk).pose_at(r.start_s)
                            for r in robots]), configs, wheel_rng)
    tof = TofSensor()
    cams: list[Any] = []
    if perception == "vision":
        from fepilot.experiments.vision import VisionSensor

        cams = [VisionSensor() for _ in robots]  # set-up: one camera per robot
    groups: dict[int, tuple[Controller, NDArray[np.intp]]] = {}
    for i, c in enumerate(ctrls):  # set-up: robots grouped by their controller
        g = groups.get(id(c))
        groups[id(c)] = (c, np.append(g[1], i) if g else np.array([i]))
    K = math.floor(duration / dt + 1e-9)
    # every operator's preference at every step, (K, N), before the loop
    prefs = np.stack([s.at_many(np.arange(K) * dt) for s in schedules], axis=1).astype("<U4")
    as_pref = {v.value: v for v in Preference}
    pref_objs = np.vectorize(as_pref.__getitem__, otypes=[object])(prefs)  # (K, N)
    poses = np.empty((K + 1, N, 3))
    poses[0] = fleet.poses
    d_true = np.empty((K, N))
    gap_true = np.empty((K, N))
    cmds = np.zeros((K, N, 2))
    last_range = np.full(N, np.inf)
    rate = np.zeros(N)
    v_prev = np.zeros(N)
    names = tuple(r.name for r in robots)
    for k in range(K):  # the control periods; robots are the arrays' second axis
        p = fleet.poses
        lp = trk.lane_pose(p[:, 0], p[:, 1], p[:, 2])
        if cw.any():  # their own lane, two calls for the two directions
            lb = back.lane_pose(p[cw, 0], p[cw, 1], p[cw, 2])
            lp_d, lp_phi = lp.d.copy(), lp.phi.copy()
            lp_d[cw], lp_phi[cw] = lb.d, lb.phi
        else:
            lp_d, lp_phi = lp.d, lp.phi
        noise = sense_rng.standard_normal((N, 2)) * [sensing.d_std, sensing.phi_std]
        x = np.stack([lp_d + sensing.d_bias, lp_phi + sensing.phi_bias], -1) + noise
        blind = np.zeros(N, dtype=bool)
        for i, cam in enumerate(cams):  # vision: each robot's own camera sees the others
            cam.others = np.delete(p, i, axis=0)
            own = back if robots[i].direction == "cw" else trk
            d, phi, _ = cam.measure(own, tuple(p[i]), sense_rng, t=k * dt,
                                    command=tuple(cmds[k - 1, i]) if k else (0.0, 0.0))
            blind[i] = not (math.isfinite(d) and math.isfinite(phi))
            x[i] = (0.0, 0.0) if blind[i] else (d, phi)
        true_gap = tof.true_ranges(p)
        rng_now = tof.read(true_gap, tof_rng)  # the front sensors' readings
        both = np.isfinite(rng_now) & np.isfinite(last_range)
        with np.errstate(invalid="ignore"):  # inf - inf where nothing is ahead
            rate = np.where(both, 0.5 * rate + 0.5 * (rng_now - last_range) / dt, 0.0)
        last_range = rng_now
        pk = pref_objs[k]  # each robot's operator now
        u = np.zeros((N, 2))
        for ctrl, idx in groups.values():  # one batch per distinct controller
            sub = Obstacle(rng_now[idx], rate[idx], v_prev[idx])
            u[idx] = ctrl.act_batch(x[idx], list(pk[idx]), act_rng, obstacle=sub)
        u[fleet.stopped | blind] = 0.0
        u = np.where(np.isfinite(u), u, 0.0)  # a command is never NaN
        v_prev = u[:, 0] * np.cos(x[:, 1])
        d_true[k], gap_true[k] = lp_d, true_gap
        cmds[k] = u
        fleet.step(u)
        poses[k + 1] = fleet.poses
        if progress is not None:
            progress(k + 1)
    u_ref = {}
    for i, r in enumerate(robots):  # u_ref per step, looked up in each robot's table
        table = {q: ctrls[i].u_ref(Preference(q)) for q in set(prefs[:, i].tolist())}
        u_ref[r.name] = np.array([table[q] for q in prefs[:, i].tolist()])
    hits = [(names[c.i], names[c.j], c.t) for c in fleet.collisions]
    return FleetRun(names, np.arange(K) * dt, poses, d_true, gap_true, cmds, prefs, hits,
                    fleet.stopped.copy(), trk.lane_width, u_ref)


def robot_metrics(run: FleetRun, ctrls: Sequence[Controller]) -> list[dict[str, Any]]:
    """Per robot: in-lane fraction, minimum true gap, lane departures, distance, collided,
    agreement (the share of its F/L/R steps whose command equals its u_ref, half a grid step)."""
    half = 0.5 * run.lane_width
    inside = np.abs(run.d_true) <= half  # (K, N)
    steps = np.linalg.norm(np.diff(run.poses[:, :, :2], axis=0), axis=-1)  # (K, N)
    out = []
    for i, name in enumerate(run.names):  # metrics: a loop over a handful of robots
        acts = ctrls[i].actions
        tol = [0.5 * float(np.min(np.diff(np.unique(acts[:, j])))) + 1e-6 for j in range(2)]
        drive = np.isin(run.preferences[:, i], ["F", "L", "R"])
        same = np.all(np.abs(run.commands[:, i] - run.u_ref[name]) <= tol, axis=1)
        gap = run.gap_true[:, i]
        out.append({
            "name": name,
            "in_lane_fraction": float(np.mean(inside[:, i])),
            "min_gap_m": float(np.min(gap)) if np.any(np.isfinite(gap)) else None,
            "lane_departures": int(np.sum(inside[:-1, i] & ~inside[1:, i])
                                   + int(not inside[0, i])),
            "distance_m": float(np.sum(steps[:, i])),
            "collided": bool(any(name in (a, b) for a, b, _ in run.collisions)),
            "agreement": float(np.mean(same[drive])) if np.any(drive) else None,
        })
    return out


VARIANTS: tuple[tuple[str, bool], ...] = (("gap", True), ("no-gap", False))


def run_fleet(spec: FleetSpec, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Every variant (with and without the gap cost) on every seed; metrics and figures."""
    from tqdm import tqdm

    from fepilot.experiments import fleet_figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    variants: dict[str, dict[str, Any]] = {}
    with tqdm(total=len(VARIANTS) * len(spec.seeds), desc="fleet", unit="run",
              disable=not progress) as bar:
        for name, gap in VARIANTS:
            ctrls = controllers(spec.robots, gap)
            runs: list[dict[str, Any]] = []
            first: FleetRun | None = None
            for seed in spec.seeds:
                robots = spec.robots
                if spec.randomize:  # a held-out layout per seed
                    robots = randomized(spec.robots, np.random.default_rng(30_000 + seed),
                                        Track.loop().length)
                    ctrls = controllers(robots, gap)
                run = simulate(robots, ctrls, seed, spec.duration,
                               wheel_noise=spec.wheel_noise, perception=spec.perception)
                first = first or run
                runs.append({"seed": seed, "collisions": [list(c) for c in run.collisions],
                             "robots": robot_metrics(run, ctrls)})
                bar.update(1)
            metrics = {"experiment": "fleet", "variant": name, "gap_cost": gap,
                       "perception": spec.perception, "randomized_layout": spec.randomize,
                       "seeds": list(spec.seeds), "duration_s": spec.duration,
                       "collisions": int(sum(len(r["collisions"]) for r in runs)),
                       "runs_with_collision": int(sum(bool(r["collisions"]) for r in runs)),
                       "robots": _summary(runs), "per_run": runs,
                       "fleet": [{"name": r.name, "preset": r.preset, "schedule": r.schedule,
                                  "start_s": r.start_s, "overrides": dict(r.overrides)}
                                 for r in spec.robots]}
            folder = out / name
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n",
                                                 encoding="utf-8")
            assert first is not None
            fleet_figures.plot_run(first, metrics, folder / "fleet.png")
            variants[name] = metrics
    fleet_figures.plot_comparison(variants, out / "fleet.png")
    return {"variants": variants, "text": describe(variants, out)}


def _summary(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    names = [r["name"] for r in runs[0]["robots"]]
    out = []
    for i, name in enumerate(names):  # a handful of robots
        rows = [r["robots"][i] for r in runs]
        gaps = [r["min_gap_m"] for r in rows if r["min_gap_m"] is not None]
        agree = [r["agreement"] for r in rows if r["agreement"] is not None]
        out.append({"name": name,
                    "in_lane_fraction": float(np.mean([r["in_lane_fraction"] for r in rows])),
                    "min_gap_m": float(min(gaps)) if gaps else None,
                    "lane_departures": int(sum(r["lane_departures"] for r in rows)),
                    "distance_m": float(np.mean([r["distance_m"] for r in rows])),
                    "collided": int(sum(r["collided"] for r in rows)),
                    "agreement": float(np.mean(agree)) if agree else None})
    return out


def describe(variants: dict[str, dict[str, Any]], out: Path) -> str:
    """The printed table."""
    lines = [f"{'variant':<8} {'robot':<12} {'in lane':>8} {'min gap':>9} {'departures':>10} "
             f"{'distance':>9} {'collided':>9} {'agreement':>9}"]
    for name, m in variants.items():
        for r in m["robots"]:
            gap = "-" if r["min_gap_m"] is None else f"{100 * r['min_gap_m']:.1f} cm"
            agree = "-" if r["agreement"] is None else f"{r['agreement']:.0%}"
            lines.append(f"{name:<8} {r['name']:<12} {r['in_lane_fraction']:>8.1%} {gap:>9} "
                         f"{r['lane_departures']:>10} {r['distance_m']:>7.2f} m "
                         f"{r['collided']:>9} {agree:>9}")
        lines.append(f"{'':<8} {m['collisions']} collisions in {m['runs_with_collision']}/"
                     f"{len(m['seeds'])} runs")
    lines.append(f"outputs in {out}/: {', '.join(v + '/' for v in variants)} (metrics.json, "
                 "fleet.png), fleet.png")
    return "\n".join(lines)
