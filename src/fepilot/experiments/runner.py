"""The closed loop of the paper's experiments: sensor -> controller -> vehicle, one run at a time.

Per control period k (t = k dt): the sensor estimates (d, phi) from the simulated world and
pushes it into the one drive loop (:class:`~fepilot.drive.loop.DriveLoop`, with its safety
rules and, with ``learn = "online"``, the learning of the environment model), the scripted
operator gives the preference in force, the loop picks (v, omega) and the vehicle holds it for
dt. The controller sees only the estimate and the preference; the ground truth is recomputed
from the logged poses after the run (one vectorized ``lane_pose`` call).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from fepilot.drive.config import DriveConfig, SafeReaction
from fepilot.drive.loop import DriveLoop, ScheduledPreferences, ScheduledTeam, Step
from fepilot.drive.simulated import SimulatedRobot
from fepilot.experiments.sensors import LaneSensor, make_sensor
from fepilot.human.scripted import Schedule
from fepilot.rover.controller import Controller, RoverPolicy
from fepilot.rover.env_model import LearnableLaneModel
from fepilot.rover.preferences import Preference
from fepilot.sim.track import Track, TrackGeometry
from fepilot.sim.vehicle import SensingNoise, Vehicle, VehicleConfig

if TYPE_CHECKING:
    from fepilot.recording.foxglove import FoxgloveLive

Kind = Literal["straight", "lap"]
KINDS: tuple[str, ...] = ("straight", "lap")
#: The paper's presets and shipped scenarios for each experiment.
DEFAULT_PRESET: dict[str, str] = {"straight": "straight", "lap": "full_lap"}
#: A testbed with a little noise: lane-filter-like sensing, wheel speed jitter.
REALISTIC_SENSING = SensingNoise(d_std=0.01, phi_std=0.05)
REALISTIC_VEHICLE = VehicleConfig(wheel_noise_std=0.01)


@dataclass(frozen=True)
class Testbed:
    """The simulated world of a run (independent of the controller's parameters).

    Attributes
    ----------
    vehicle : VehicleConfig
    sensing : SensingNoise
    geometry : TrackGeometry
    clockwise : bool
        Drive the loop clockwise (right lane on the inside).
    start_d, start_phi : float
        Initial lane pose, m and rad.
    """

    __test__ = False  # not a pytest test class, despite its name

    vehicle: VehicleConfig = REALISTIC_VEHICLE
    sensing: SensingNoise = REALISTIC_SENSING
    geometry: TrackGeometry = field(default_factory=TrackGeometry)
    clockwise: bool = False
    start_d: float = 0.0
    start_phi: float = 0.0

    def __post_init__(self) -> None:
        for name in ("start_d", "start_phi"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Testbed.{name} must be finite")

    @classmethod
    def ideal(cls) -> Testbed:
        """No noise, no trim, no delay."""
        return cls(vehicle=VehicleConfig(), sensing=SensingNoise())

    def track(self, kind: Kind, duration: float, v_max: float) -> Track:
        """The loop, or a straight road long enough for ``duration`` at ``v_max``."""
        if kind == "lap":
            return Track.loop(self.geometry, clockwise=self.clockwise)
        return Track.straight(1.2 * v_max * duration + 1.0, self.geometry)

    def to_dict(self) -> dict[str, Any]:
        """Nested plain data (for config.toml)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["vehicle"], out["sensing"] = asdict(self.vehicle), asdict(self.sensing)
        out["geometry"] = asdict(self.geometry)
        out["geometry"]["outer_size"] = list(self.geometry.outer_size)
        return out


@dataclass
class RunResult:
    """Everything one run produced: per-step arrays (length K) and the fine sub-step path.

    Attributes
    ----------
    arrays : dict of str to array (K,)
        The RunLog columns (``time, step, d, phi, gesture_v, ...``) plus ``s`` (unwrapped
        progress along the road centre line, m), ``confidence``, ``known`` (False: no
        estimate, the safe reaction shaped the command), the environment model's one-step
        prediction ``pred_d, pred_phi`` and parameters ``theta_*`` (with learning also
        ``gain_*`` and ``gain_std_*``).
    path : array (K * n_sub + 1, 3)
        Poses (x, y, theta) at every integration sub-step.
    path_d : array (K * n_sub + 1,)
        True d along ``path``.
    track, schedule, controller, testbed, kind, seed, duration
        What the run used.
    policies : dict of int to RoverPolicy
        pi*(u|x) at the steps asked for with ``policy_steps``.
    operators : dict of str to dict of str to array (K,)
        With several scripted operators (``operators=``), per operator and step: their
        ``preference`` (str), ``sigma_v``, ``sigma_omega``, ``weight`` and ``free_energy``.
    """

    arrays: dict[str, NDArray[Any]]
    path: NDArray[np.float64]
    path_d: NDArray[np.float64]
    track: Track
    schedule: Schedule
    controller: Controller
    testbed: Testbed
    kind: str
    seed: int
    duration: float
    perception: str = "truth"
    invalid_measurements: int = 0
    safe_reaction: SafeReaction = field(default_factory=SafeReaction)
    policies: dict[int, RoverPolicy] = field(default_factory=dict)
    operators: dict[str, dict[str, NDArray[Any]]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.arrays["time"].shape[0])


def run_experiment(
    controller: Controller,
    schedule: Schedule,
    *,
    kind: Kind = "lap",
    duration: float = 60.0,
    seed: int = 0,
    testbed: Testbed | None = None,
    sensor: LaneSensor | None = None,
    track: Track | None = None,
    safe: SafeReaction | None = None,
    learn: str = "off",
    progress: Callable[[int], None] | None = None,
    policy_steps: Collection[int] = (),
    operators: Mapping[str, Schedule] | None = None,
    stream: FoxgloveLive | None = None,
    realtime: float | None = None,
) -> RunResult:
    """Run the closed loop for ``duration`` seconds on the one drive loop
    (:class:`~fepilot.drive.loop.DriveLoop`).

    Parameters
    ----------
    controller : Controller
    schedule : Schedule
        The scripted operator's preferences.
    kind : "straight" or "lap"
    duration : float
        Simulated time, s (rounded down to whole control periods).
    seed : int
        Seeds every random draw of the run (noise, random sampler).
    testbed : Testbed, optional
        Default: ``Testbed()`` (a little sensing and actuation noise).
    sensor : LaneSensor, optional
        Default: the truth sensor with ``testbed.sensing`` (and the curvature preview with
        ``preview``).
    track : Track, optional
        Default: ``testbed.track(kind, ...)``.
    safe : SafeReaction, optional
        What the command becomes in a step without an estimate (the sensor's pose is
        unknown): stopped (default) or slowed down. Logged as ``known`` (False) per step.
    learn : "off" or "online"
        Update the controller's learnable environment model from each transition.
    progress : callable, optional
        Called with the number of steps done after each step (a progress bar).
    policy_steps : collection of int
        Steps whose whole policy pi*(u|x) is kept in ``RunResult.policies`` (with a learning
        model the policy depends on the model of that moment).
    operators : mapping of str to Schedule, optional
        Several scripted operators present at once, pooled with their trust (docs/pooling.md,
        docs/trust.md); ``schedule`` is then only the run's label.
    stream : FoxgloveLive, optional
        A live Foxglove stream the run publishes into as it goes (docs/live.md, "Live
        Foxglove"): the drive loop's records with the whole policy, the ground truth, the
        world pose, the track and (while someone watches it) the onboard camera.
    realtime : float, optional
        Pace the run so that simulated time runs ``realtime`` times as fast as wall time
        (1: real time); None runs as fast as it can.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive, got {duration!r}")
    if realtime is not None and not (math.isfinite(realtime) and realtime > 0):
        raise ValueError(f"realtime must be a positive factor, got {realtime!r}")
    tb = testbed or Testbed()
    p = controller.params
    if abs(tb.vehicle.period - p.dt) > 1e-9:
        raise ValueError(f"vehicle period {tb.vehicle.period} s differs from the controller's "
                         f"dt {p.dt} s")
    trk = track or tb.track(kind, duration, p.v_max)
    sen = sensor or make_sensor("truth", noise=tb.sensing, params=p)
    sen.reset()
    react = safe or SafeReaction()
    rng = np.random.default_rng(seed)
    sense_rng, act_rng, policy_rng = rng.spawn(3)
    vehicle = Vehicle(tb.vehicle, trk.pose_at(0.0, tb.start_d, tb.start_phi), act_rng)
    robot = SimulatedRobot(trk, vehicle, sen, sense_rng)
    source = ScheduledPreferences(schedule) if operators is None else ScheduledTeam(operators)
    loop = DriveLoop(controller, DriveConfig(on_unknown=react, learn=learn,
                                             policy=stream is not None),
                     source, policy_rng, mcap=stream, clock=lambda: 0.0)
    watch = _Watch(stream, trk) if stream is not None else None
    pace_t0 = time.perf_counter()
    team: dict[str, list[tuple[str, float, float, float, float]]] = {
        n: [] for n in (operators or {})}
    absent = ("none", math.nan, math.nan, math.nan, math.nan)
    learning = loop.learner is not None
    K = math.floor(duration / p.dt + 1e-9)
    rows: list[tuple[float, ...]] = []  # time d phi g_v g_omega v omega barrier conf known pred
    poses: list[tuple[float, float, float]] = []
    prefs: list[str] = []
    thetas: list[dict[str, float]] = []
    policies: dict[int, RoverPolicy] = {}
    keep = set(policy_steps)
    path = [vehicle.path[:1]]
    u_ref_of = {pr: controller.u_ref(pr) for pr in Preference}
    nan2 = (math.nan, math.nan)
    for k in range(K):
        t = k * p.dt
        if realtime is not None:  # simulated time t at wall time t / realtime
            _sleep_until(pace_t0 + t / realtime)
        pose = vehicle.pose
        known = robot.sense(loop, t)
        s = loop.step(t) if watch is None else watch.step(loop, t, pose)
        held = s.held or (0.0, 0.0)
        g = u_ref_of[s.preference]
        conf = robot.confidence
        rows.append((t, held[0], held[1], float(g[0]), float(g[1]), s.v, s.omega,
                     float(s.barrier), math.nan if conf is None else float(conf), float(known),
                     *(s.pred or nan2)))
        poses.append(pose)
        prefs.append(s.preference.value)
        if isinstance(model := controller.environment_model, LearnableLaneModel) and learning:
            thetas.append({**loop.theta(), **{f"gain_{n}": g for n, g in model.gains().items()},
                           **{f"gain_std_{n}": g for n, g in model.gain_std().items()}})
        if team:
            now = {o.name: o for o in s.operators}
            for name, rows_i in team.items():  # per operator: a handful
                o = now.get(name)
                rows_i.append(absent if o is None else (o.preference.value, o.sigma_v,
                                                        o.sigma_omega, o.weight, o.free_energy))
        if k in keep and s.pose is not None:
            policies[k] = controller.policy(np.array(s.pose), s.preference, s.context)
        robot.actuate(s)
        path.append(vehicle.path[1:])
        if progress is not None:
            progress(k + 1)
    if realtime is not None:
        _sleep_until(pace_t0 + K * p.dt / realtime)
    num = np.array(rows, dtype=np.float64).reshape(K, 12)
    pose_arr = np.array(poses, dtype=np.float64).reshape(K, 3)
    fine = np.concatenate(path)
    truth = trk.lane_pose(pose_arr[:, 0], pose_arr[:, 1], pose_arr[:, 2])
    fine_truth = trk.lane_pose(fine[:, 0], fine[:, 1], fine[:, 2])
    s = truth.s.astype(np.float64)
    if trk.closed and K > 1:  # unwrap the station across the lap seam
        ds = np.diff(s)
        ds -= trk.length * np.round(ds / trk.length)
        s = np.concatenate([[s[0]], s[0] + np.cumsum(ds)])
    arrays: dict[str, NDArray[Any]] = {
        "time": num[:, 0], "step": np.arange(K), "d": num[:, 1], "phi": num[:, 2],
        "gesture_v": num[:, 3], "gesture_omega": num[:, 4], "chosen_v": num[:, 5],
        "chosen_omega": num[:, 6], "barrier": num[:, 7].astype(bool),
        "preference": np.array(prefs, dtype=str), "segment": np.asarray(truth.segment, dtype=str),
        "curvature": np.asarray(truth.curvature, dtype=np.float64),
        "x": pose_arr[:, 0], "y": pose_arr[:, 1], "theta": pose_arr[:, 2],
        "d_true": np.asarray(truth.d, dtype=np.float64),
        "phi_true": np.asarray(truth.phi, dtype=np.float64),
        "s": s, "confidence": num[:, 8], "known": num[:, 9].astype(bool),
        "pred_d": num[:, 10], "pred_phi": num[:, 11],
    }
    theta0 = loop.theta()
    for name in thetas[0] if learning and thetas else theta0:  # per step when learning
        arrays[name] = (np.array([th[name] for th in thetas]) if learning
                        else np.full(K, theta0[name]))
    ops = {name: {"preference": np.array([r[0] for r in rows_i], dtype=str),
                  **{key: np.array([r[j] for r in rows_i], dtype=np.float64)
                     for j, key in enumerate(("sigma_v", "sigma_omega", "weight",
                                              "free_energy"), start=1)}}
           for name, rows_i in team.items()}
    return RunResult(arrays, fine, np.asarray(fine_truth.d, dtype=np.float64), trk, schedule,
                     controller, tb, kind, seed, K * p.dt, getattr(sen, "name", "custom"),
                     int(K - np.count_nonzero(num[:, 9])), react, policies, ops)


def _sleep_until(deadline: float) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``deadline`` (no-op when it has)."""
    delay = deadline - time.perf_counter()
    if delay > 0:
        time.sleep(delay)


class _Watch:
    """What a run shows a live Foxglove stream beyond the drive loop's records: the track, the
    ground truth and world pose of each step, and the onboard camera while someone watches."""

    def __init__(self, stream: FoxgloveLive, track: Track) -> None:
        from fepilot.recording.mcap import TOPICS

        self.stream, self.track = stream, track
        self.image_topic = TOPICS["image"]
        self._camera: Any = None
        stream.track(track)

    def step(self, loop: DriveLoop, t: float, pose: tuple[float, float, float]) -> Step:
        """The loop's step at simulated time ``t`` from world pose ``pose``, published."""
        truth = self.track.lane_pose(*pose)
        jpeg = self._jpeg(pose) if self.stream.subscribed(self.image_topic) else None
        s = loop.step(t, truth=(float(truth.d), float(truth.phi)), jpeg=jpeg)
        self.stream.world_pose(loop.log_time(t), *pose)
        return s

    def _jpeg(self, pose: tuple[float, float, float]) -> bytes | None:
        import cv2

        if self._camera is None:
            from fepilot.sim.camera import Camera, Effects

            self._camera = Camera(effects=Effects.none())
        frame = self._camera.render(self.track, *pose)
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.stream.jpeg_quality])
        return bytes(buf.tobytes()) if ok else None
