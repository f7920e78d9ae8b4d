"""The live system: the simulated rover, the integrated controller and the link, in real time.

Threads
-------
- **control** (``fepilot-control``): wakes every ``dt`` = 0.2 s on a deadline schedule
  (:class:`~fepilot.live.clock.Ticker`), reads the lane pose the robot would measure and the
  preference held by the :class:`~fepilot.link.inbox.PreferenceInbox`, computes pi*(u|x)
  (Eq. optimal_integrated_policy), logs the row (flushed), hands the command to the vehicle
  (which integrates it at its fine sub-step) and publishes a state snapshot.
- **camera** (``fepilot-camera``): renders the onboard view at the pose the vehicle reaches
  along its sub-step path at that instant, encodes it once and publishes it
  (:class:`~fepilot.live.frames.FrameStream`).
- **link** (``fepilot-link``): the TCP operator link (:class:`~fepilot.link.server.LinkServer`).
- **Foxglove** (optional, ``foxglove_port``): the SDK's WebSocket server on its own threads
  (:class:`~fepilot.recording.foxglove.FoxgloveLive`); the control thread only queues the
  step's messages for it, and only for channels a viewer subscribed to.

Several robots (``robots`` > 1, docs/fleet.md): robot 0 as above, the others spread along the
road, each with its own vehicle, inbox and drive loop (the gap of its front time-of-flight
sensor in its policy); their footprints are checked for collisions every step (the robots that
touch stop). The console selects which robot it watches and drives (the camera, the policy, the
plots and the headset follow); a JSON link message's ``robot`` names the robot it drives (the
byte protocol drives robot 0); ``log.csv`` is robot 0's.

Safety: a stop request (SIGINT/SIGTERM in ``fepilot serve``), the end of ``duration`` or a fault
in the loop ends the run with a final logged command (0, 0) (``halt = 1``); the log is flushed
after every row, so a killed process loses nothing already written.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.drive.config import DriveConfig, SafeReaction
from fepilot.drive.loop import (
    LEARNED_GENERATIVE_STATE,
    DriveLoop,
    Step,
    environment_model,
    learnable,
    log_columns,
)
from fepilot.drive.simulated import SimulatedRobot
from fepilot.experiments.metrics import compute_metrics
from fepilot.experiments.runner import RunResult, Testbed
from fepilot.experiments.sensors import LaneSensor, make_sensor
from fepilot.human.scripted import Schedule
from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.live.board import Board, jsonable
from fepilot.live.clock import Ticker
from fepilot.live.config import LiveConfig
from fepilot.live.frames import FrameStream, Pose, RenderFn
from fepilot.recording.csvlog import TEXT_COLUMNS, RunLog
from fepilot.recording.foxglove import FoxgloveLive
from fepilot.recording.mcap import TOPICS, McapLog
from fepilot.recording.sinks import fan_out
from fepilot.rover.controller import Controller
from fepilot.rover.env_model import LearnableLaneModel
from fepilot.rover.params import load_preset
from fepilot.rover.preferences import Preference
from fepilot.sim.fleet import overlapping
from fepilot.sim.tof import TofSensor
from fepilot.sim.track import Track
from fepilot.sim.vehicle import Vehicle

log = logging.getLogger("fepilot.live")


@dataclasses.dataclass
class LiveRobot:
    """One robot of the live system: its vehicle, sensor, inbox and drive loop."""

    vehicle: Vehicle
    sim: SimulatedRobot
    inbox: PreferenceInbox
    loop: DriveLoop
    start: Pose
    motion: tuple[float, NDArray[np.float64]]
    collided: bool = False


#: Columns of log.csv beyond the experiments' (RunLog.COLUMNS).
LIVE_COLUMNS: tuple[str, ...] = ("wall_time", "episode", "safe", "halt", "compute_ms", "known")


def _camera_renderer(track: Track,
                     others: Callable[[], NDArray[np.float64] | None] | None = None) -> RenderFn:
    from fepilot.sim.camera import Camera, Effects

    camera = Camera(effects=Effects.none())  # a steady picture: no per-frame lighting draws

    def render(pose: Pose) -> NDArray[np.uint8]:
        return camera.render(track, pose[0], pose[1], pose[2],
                             others=None if others is None else others())

    return render


class LiveSystem:
    """The simulated rover driven in real time by the integrated controller.

    Parameters
    ----------
    config : LiveConfig
    controller : Controller, optional
        Default: ``Controller.from_preset(config.preset, seed=config.seed)``.
    testbed : Testbed, optional
        The simulated world (default: the experiments' ``Testbed()``, or ``Testbed.ideal()``
        when ``config.ideal``).
    render : callable, optional
        ``render((x, y, theta)) -> (480, 640, 3) uint8`` (default: the onboard ``Camera``).
    """

    def __init__(self, config: LiveConfig, controller: Controller | None = None,
                 testbed: Testbed | None = None, render: RenderFn | None = None) -> None:
        self.config = config
        if controller is None:  # a learned p brings q's state model along (docs/learning.md)
            params = load_preset(config.preset, **(
                {"generative_state": LEARNED_GENERATIVE_STATE}
                if learnable(config.learn, config.env_model) else {}))
            controller = Controller(params, seed=config.seed, environment_model=environment_model(
                params.dt, config.learn, config.env_model))
        self.controller = controller
        p = self.params = self.controller.params
        tb = testbed or (Testbed.ideal() if config.ideal else Testbed())
        self.testbed = dataclasses.replace(
            tb, vehicle=dataclasses.replace(tb.vehicle, period=p.dt, substep=config.substep))
        self.track = (Track.loop(tb.geometry, clockwise=tb.clockwise) if config.track == "loop"
                      else Track.straight(config.straight_length, tb.geometry))
        rng = np.random.default_rng(config.seed)
        self._sense_rng, act_rng, self._policy_rng = rng.spawn(3)
        self.start_pose = self.track.pose_at(0.0, tb.start_d, tb.start_phi)
        self.vehicle = Vehicle(self.testbed.vehicle, self.start_pose, act_rng)
        sensor = make_sensor(config.perception, noise=self.testbed.sensing, params=p)
        self.robot = SimulatedRobot(self.track, self.vehicle, sensor, self._sense_rng)
        self.inbox = PreferenceInbox(config.timeout_s, config.safe_mode,
                                     operators=config.operators)
        many = config.robots > 1
        if many and config.learn != "off":
            raise ValueError("several robots need --learn off (one learned model per robot is "
                             "not there yet)")
        drive = DriveConfig(on_unknown=SafeReaction(config.on_unknown), learn=config.learn,
                            tof=many)
        # the one drive loop, on the monotonic clock of the inbox (its timeouts are real time)
        self.loop = DriveLoop(self.controller, drive, self.inbox, self._policy_rng)
        now0 = time.perf_counter()
        self.robots: list[LiveRobot] = [LiveRobot(
            self.vehicle, self.robot, self.inbox, self.loop, self.start_pose,
            (now0, np.array([self.start_pose])))]
        spacing = (self.track.length if self.track.closed else 0.6 * config.robots) / max(
            config.robots, 1)
        for i, gen in enumerate(rng.spawn(config.robots - 1), start=1):  # set-up only
            s_rng, a_rng, p_rng = gen.spawn(3)
            start = self.track.pose_at(i * spacing, tb.start_d, tb.start_phi)
            car = Vehicle(self.testbed.vehicle, start, a_rng)
            inbox = PreferenceInbox(config.timeout_s, config.safe_mode,
                                    operators=config.operators)
            self.robots.append(LiveRobot(
                car, SimulatedRobot(self.track, car, make_sensor(
                    config.perception, noise=self.testbed.sensing, params=p), s_rng),
                inbox, DriveLoop(self.controller, drive, inbox, p_rng), start,
                (now0, np.array([start]))))
        self._tof_rng = rng.spawn(1)[0]
        self.tof = TofSensor() if many else None
        self.selected = 0
        self.link = LinkServer(self.inbox, config.link_host, config.link_port, config.link_token,
                               inboxes=[r.inbox for r in self.robots] if many else None)
        self.frames = FrameStream(render or _camera_renderer(self.track, self._others_seen),
                                  self.pose_now, config.camera_fps, config.jpeg_quality)
        self.state: Board[dict[str, Any]] = Board(
            {}, history=math.ceil(config.history_s / p.dt))
        self._stop = threading.Event()
        self._done = threading.Event()
        self.ticker = Ticker(p.dt, self._stop)
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._paused = False
        self._reset_requested = False
        self.step_index = 0
        self.episode = 0
        self.command: tuple[float, float] = (0.0, 0.0)
        self.fault: str | None = None
        self.stop_reason: str | None = None
        self._t_start = time.perf_counter()
        self._rows: list[dict[str, Any]] = []
        self._path: list[NDArray[np.float64]] = [np.array([self.start_pose])]
        self.log: RunLog | None = None
        self.mcap: McapLog | None = None
        self.foxglove: FoxgloveLive | None = None
        self.out = config.out
        self.metrics: dict[str, Any] | None = None
        self._finalized = False
        self._started = False
        self._metrics_written_at = 0.0

    @property
    def sensor(self) -> LaneSensor:
        """The simulated robot's lane sensor."""
        return self.robot.sensor

    @sensor.setter
    def sensor(self, sensor: LaneSensor) -> None:
        self.robot.sensor = sensor

    # --- life cycle -------------------------------------------------------------------------
    @property
    def log_path(self) -> Path | None:
        """Where log.csv is written (None without ``out``)."""
        return None if self.out is None else self.out / "log.csv"

    def open_logs(self) -> None:
        """Create the output folder, config.toml and log.csv, the MCAP file and the Foxglove
        stream (called by :meth:`start`)."""
        if self.config.mcap is not None and self.mcap is None:
            self.mcap = McapLog(self.config.mcap, metadata={"run": "live",
                                                            "preset": self.config.preset})
            self.mcap.attach(0.0, "config.toml", self.config_toml())
        if self.config.foxglove_port is not None and self.foxglove is None:
            self.foxglove = FoxgloveLive(self.config.foxglove_host, self.config.foxglove_port,
                                         jpeg_quality=self.config.jpeg_quality)
            self.foxglove.track(self.track, time.time())
        self.loop.mcap = fan_out(self.mcap, self.foxglove)
        if self.out is None or self.log is not None:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        self.log = RunLog(self.out / "log.csv",
                          extra_columns=LIVE_COLUMNS + log_columns(self.controller))
        (self.out / "config.toml").write_text(self.config_toml(), encoding="utf-8")

    def config_toml(self) -> str:
        """The configuration actually used: ``[rover]`` parameters and ``[live]`` settings."""
        lines = ["[rover]", self.params.to_toml().rstrip(), "", "[live]"]
        for key, value in self.config.to_dict().items():
            if value is None:
                continue
            lines.append(f"{key} = {json.dumps(value)}")
        return "\n".join(lines) + "\n"

    def start(self, control: bool = True) -> LiveSystem:
        """Open the logs, start the link, the camera stream and (``control``) the control loop.

        With ``control=False`` nothing steps the robot until :meth:`step_once` is called (tests
        use it to drive the loop deterministically).
        """
        if self._started:
            raise RuntimeError("LiveSystem already started")
        self._started = True
        self.open_logs()
        self.link.start()
        self._publish_idle()
        self.frames.start()
        self._t_start = time.perf_counter()
        if control:
            self._thread = threading.Thread(target=self._run, name="fepilot-control", daemon=True)
            self._thread.start()
        return self

    def request_stop(self, reason: str = "stopped") -> None:
        """Ask the loop to end (safe from signal handlers and any thread)."""
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the loop has ended (True) or ``timeout`` s passed (False)."""
        if self._thread is None:
            return self._stop.wait(timeout)
        return self._done.wait(timeout)

    def stop(self, reason: str = "stopped") -> None:
        """End the run: halt the robot (logged command (0, 0)), close logs and servers."""
        self.request_stop(reason)
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._finalize()
        self.frames.stop()
        self.link.stop()

    def __enter__(self) -> LiveSystem:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- operator actions (any thread) ------------------------------------------------------
    def submit(self, preference: Preference | str, source: str) -> bool:
        """Offer a preference (console, API) to the selected robot; False while another source
        drives it."""
        return self.robots[self.selected].inbox.submit(Preference.parse(preference), source)

    def release(self, source: str) -> None:
        """``source`` is gone (its safe mode applies wherever it was driving)."""
        for r in self.robots:  # a handful of robots
            r.inbox.disconnect(source)

    def select(self, robot: int) -> None:
        """Watch and drive robot ``robot`` (the camera, the state, console preferences).

        Raises
        ------
        ValueError
            For a robot that does not exist.
        """
        if isinstance(robot, bool) or not isinstance(robot, int) or not (
                0 <= robot < len(self.robots)):
            raise ValueError(f"robot must be 0..{len(self.robots) - 1}, got {robot!r}")
        with self._lock:
            self.selected = robot
        self._publish_idle()

    def _others_seen(self) -> NDArray[np.float64] | None:
        """The poses of the robots the selected one's camera can see (None: alone)."""
        if len(self.robots) < 2:
            return None
        k = self.selected
        return np.array([r.vehicle.pose for i, r in enumerate(self.robots) if i != k])

    @property
    def selected_inbox(self) -> PreferenceInbox:
        """The inbox of the robot the console drives."""
        return self.robots[self.selected].inbox

    @property
    def paused(self) -> bool:
        """Whether the simulation is frozen."""
        return self._paused

    def set_paused(self, paused: bool) -> None:
        """Freeze (the robot holds still, nothing is logged) or resume the simulation."""
        with self._lock:
            if self._paused and not paused:
                self.ticker.reset()
            self._paused = bool(paused)
        self._publish_idle()

    def request_reset(self) -> None:
        """Put the robot back at the start at the next control step (a new episode)."""
        with self._lock:
            self._reset_requested = True

    # --- the loop ---------------------------------------------------------------------------
    def pose_now(self) -> Pose:
        """The selected robot's pose along the current period's sub-step path at this instant
        (for the camera)."""
        t0, path = self.robots[self.selected].motion
        k = int((time.perf_counter() - t0) / self.testbed.vehicle.substep)
        row = path[min(max(k, 0), len(path) - 1)]
        return float(row[0]), float(row[1]), float(row[2])

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self.config.duration != math.inf and self.step_index >= self.n_steps:
                    self.request_stop("duration reached")
                    break
                now = self.ticker.wait()
                if now is None:
                    break
                if self._paused:
                    continue
                self.step_once(now)
        except Exception as exc:  # a fault stops the robot
            self.fault = f"{type(exc).__name__}: {exc}"
            log.exception("fault in the control loop: the robot is stopped")
            self.request_stop("fault")
        finally:
            self._done.set()

    @property
    def n_steps(self) -> int:
        """Control steps of a finite run (``duration / dt``), else a very large number."""
        if self.config.duration == math.inf:
            return 2**62
        return math.floor(self.config.duration / self.params.dt + 1e-9)

    def step_once(self, now: float | None = None) -> dict[str, Any]:
        """One control step at wall time ``now`` (default: now); returns the published state."""
        now = time.perf_counter() if now is None else now
        with self._lock:
            if self._reset_requested:
                self._reset_requested = False
                for r in self.robots:  # a handful of robots
                    r.sim.reset(r.start)
                    r.collided = False
                self.episode += 1
            selected = self.selected
        t_in = time.perf_counter()
        t = self.step_index * self.params.dt
        if self.tof is not None:  # every robot's front range at once
            ranges = self.tof.measure(np.array([r.vehicle.pose for r in self.robots]),
                                      self._tof_rng)
            for r, g in zip(self.robots, ranges, strict=True):
                r.loop.on_range(float(g))
        steps = []
        every = np.array([r.vehicle.pose for r in self.robots])
        for i, r in enumerate(self.robots):  # each robot's own drive loop (1-8, at 5 Hz)
            pose = r.vehicle.pose
            if len(self.robots) > 1 and hasattr(r.sim.sensor, "others"):  # its camera sees them
                r.sim.sensor.others = np.delete(every, i, axis=0)
            status = r.inbox.status()
            truth = self.track.lane_pose(*pose)
            r.sim.sense(r.loop, t, real_time=True)
            frame = self.frames.latest() if i == 0 and self._wants_frames() else None
            s = r.loop.step(truth=(truth.d, truth.phi),
                            jpeg=None if frame is None else frame.jpeg)
            row = {
                **r.loop.row(s), "time": round(t, 9), "step": self.step_index,
                "segment": truth.segment, "curvature": truth.curvature,
                "x": pose[0], "y": pose[1], "theta": pose[2], "d_true": truth.d,
                "phi_true": truth.phi, "wall_time": now - self._t_start, "episode": self.episode,
                "safe": int(status.safe), "halt": 0, "compute_ms": 0.0,
            }
            steps.append((status, truth, s, row))
        if self.foxglove is not None:
            self.foxglove.world_pose(self.loop.log_time(), *self.vehicle.pose)
        compute_ms = 1e3 * (time.perf_counter() - t_in)
        for _, _, _, row in steps:
            row["compute_ms"] = compute_ms
        self._log_row(steps[0][3], steps[0][1].s)
        for r, (_, _, s, _) in zip(self.robots, steps, strict=True):
            held = s if not r.collided else dataclasses.replace(s, v=0.0, omega=0.0)
            r.sim.actuate(held)  # held for dt, integrated at the vehicle's sub-step
            r.motion = (now, r.vehicle.path.copy())
        self.command = (steps[0][2].v, steps[0][2].omega)
        self._path.append(self.vehicle.path[1:].copy())
        if len(self.robots) > 1:
            self._collisions()
        self.step_index += 1
        status, _, s, row = steps[selected]
        snap = self._snapshot(row, status, s, now, self.robots[selected].vehicle,
                              [st for st, _, _, _ in steps])
        self.state.publish(snap)
        return snap

    def _collisions(self) -> None:
        """Stop the robots whose footprints touch (and say so, once)."""
        hit = overlapping(np.array([r.vehicle.pose for r in self.robots]))
        for i, j in zip(*np.nonzero(np.triu(hit)), strict=True):  # the pairs that touch
            for k in (int(i), int(j)):
                if not self.robots[k].collided:
                    self.robots[k].collided = True
                    log.warning("robot %d collided with robot %d: it is stopped", k,
                                int(j) if k == i else int(i))
                    if self.loop.mcap is not None:
                        self.loop.mcap.log(self.loop.log_time(), f"robot {k} collided: stopped",
                                           level="warning")

    def _robots_state(self, statuses: list[Any] | None = None) -> dict[str, Any]:
        """Every robot for the map: pose, preference in force, driver, collided (``statuses``:
        the inboxes' of this step, when the caller has them)."""
        out = []
        for i, r in enumerate(self.robots):  # a handful of robots
            x, y, th = r.vehicle.pose
            st = r.inbox.status() if statuses is None else statuses[i]
            out.append({"index": i, "pose": {"x": x, "y": y, "theta": th},
                        "preference": st.preference.value, "driver": st.driver,
                        "collided": r.collided})
        return {"robots": out, "selected": self.selected, "n_robots": len(self.robots)}

    def _wants_frames(self) -> bool:
        """Whether this step's camera frame goes anywhere (the MCAP file, a Foxglove viewer)."""
        return self.mcap is not None or (self.foxglove is not None
                                         and self.foxglove.subscribed(TOPICS["image"]))

    def _log_row(self, row: dict[str, Any], s: float) -> None:
        if self.log is not None:
            self.log.write(row)
        self._rows.append({**row, "s": s})
        if self.out is not None and row["wall_time"] - self._metrics_written_at > 5.0:
            self._metrics_written_at = row["wall_time"]
            self.write_metrics()

    def _snapshot(self, row: dict[str, Any], status: Any, s: Step, now: float,
                  vehicle: Vehicle | None = None,
                  statuses: list[Any] | None = None) -> dict[str, Any]:
        pol = s.policy
        probs: NDArray[np.float64] = np.zeros(0) if pol is None else pol.probs
        index = -1
        if pol is not None and not pol.bypassed:  # the grid cell of the command sent, if any
            hit = np.flatnonzero((pol.actions[:, 0] == s.v) & (pol.actions[:, 1] == s.omega))
            index = int(hit[0]) if hit.size else -1
        bypassed = pol is None or pol.bypassed
        return jsonable({
            "type": "state",
            "step": row["step"], "time": row["time"], "wall_time": row["wall_time"],
            "d": row["d"], "phi": row["phi"], "d_true": row["d_true"],
            "phi_true": row["phi_true"], "segment": row["segment"],
            "pose": {"x": row["x"], "y": row["y"], "theta": row["theta"]},
            "next_pose": dict(zip(("x", "y", "theta"),
                                  map(float, (vehicle or self.vehicle).pose), strict=True)),
            "preference": row["preference"], "driver": status.driver, "safe": status.safe,
            "reason": status.reason,
            "u_ref": {"v": row["gesture_v"], "omega": row["gesture_omega"]},
            "chosen": {"v": row["chosen_v"], "omega": row["chosen_omega"]},
            "barrier": bool(row["barrier"]), "bypassed": bypassed, "index": index,
            "probs": [round(float(q), 5) for q in probs],
            "paused": self._paused, "episode": self.episode, "running": not self._stop.is_set(),
            "fault": self.fault, "compute_ms": row["compute_ms"],
            "camera_fps": round(self.frames.fps, 2),
            "q": [] if pol is None else [round(float(q), 5) for q in np.exp(pol.log_q_u)],
            **self._operators(status, s),
            **self._robots_state(statuses),
        })

    def _operators(self, status: Any, s: Step) -> dict[str, Any]:
        """The operators present with their preference, trust and weight, and the veto."""
        trust = {o.name: o.to_dict() for o in s.operators}
        p = self.params
        present = status.operators
        ops = []
        for name, pref, age in present:  # a handful of operators
            entry = trust.get(name) or {
                "name": name, "preference": pref.value, "sigma_v": p.sigma_v,
                "sigma_omega": p.sigma_omega, "weight": 1.0 / len(present),
                "free_energy": None, "steps": 0}
            ops.append({**entry, "age_s": round(float(age), 3)})
        return {"operators": ops, "veto": list(s.veto), "operator_mode": self.inbox.mode,
                "pooling": p.pooling, "trust": p.trust}

    def _publish_idle(self) -> None:
        """Publish the current state without stepping (start, pause, end)."""
        last, _ = self.state.latest()
        robot = self.robots[self.selected]
        status = robot.inbox.status()
        x, y, th = robot.vehicle.pose
        base: dict[str, Any] = dict(last) if last else {
            "type": "state", "step": self.step_index, "time": 0.0, "wall_time": 0.0,
            "d": None, "phi": None, "d_true": None, "phi_true": None, "segment": None,
            "u_ref": {"v": 0.0, "omega": 0.0}, "chosen": {"v": 0.0, "omega": 0.0},
            "barrier": False, "bypassed": True, "index": -1, "probs": [],
            "compute_ms": None,
        }
        base.update({
            "pose": {"x": x, "y": y, "theta": th}, "next_pose": {"x": x, "y": y, "theta": th},
            "preference": status.preference.value, "driver": status.driver,
            "safe": status.safe, "reason": status.reason, "paused": self._paused,
            "episode": self.episode, "running": self._started and not self._stop.is_set(),
            "fault": self.fault, "camera_fps": round(self.frames.fps, 2),
            "operator_mode": self.inbox.mode,
            **self._robots_state(),
        })
        if self._stop.is_set():
            base["chosen"] = {"v": 0.0, "omega": 0.0}
        self.state.publish(jsonable(base))

    # --- the end ----------------------------------------------------------------------------
    def _finalize(self) -> None:
        if self._finalized:
            return
        self._finalized = True
        if self._started:
            self._halt_row()
        self.command = (0.0, 0.0)
        self._publish_idle()
        if self.log is not None:
            self.log.close()
        if self.loop.mcap is not None:  # the final command (0, 0), to the file and viewers
            self.loop.mcap.command(self.loop.log_time(), 0.0, 0.0, barrier=False)
        if self.mcap is not None:
            self.mcap.close()
        if self.foxglove is not None:
            self.foxglove.close()
        model = self.controller.environment_model
        if self.out is not None and self.config.learn == "online" and isinstance(
                model, LearnableLaneModel):  # the posterior, for the next run
            model.save(self.out / "env_model.npz")
        self.write_metrics()

    def _halt_row(self) -> None:
        """Log the final command (0, 0) sent to the robot."""
        pose = self.vehicle.pose
        truth = self.track.lane_pose(*pose)
        status = self.inbox.status()
        u_ref = self.controller.u_ref(status.preference)
        prev = self._rows[-1] if self._rows else {"d": truth.d, "phi": truth.phi}
        row = {
            **{k: v for k, v in prev.items() if k != "s"},
            "pred_d": None, "pred_phi": None, "pose_age_s": None, "reason": "shutdown",
            "time": round(self.step_index * self.params.dt, 9), "step": self.step_index,
            "d": prev["d"], "phi": prev["phi"], "gesture_v": float(u_ref[0]),
            "gesture_omega": float(u_ref[1]), "chosen_v": 0.0, "chosen_omega": 0.0,
            "barrier": False, "preference": status.preference.value, "segment": truth.segment,
            "curvature": truth.curvature, "x": pose[0], "y": pose[1], "theta": pose[2],
            "d_true": truth.d, "phi_true": truth.phi,
            "wall_time": time.perf_counter() - self._t_start, "episode": self.episode,
            "safe": int(status.safe), "halt": 1, "compute_ms": 0.0, "known": 1,
        }
        if self.log is not None:
            self.log.write(row)
        self._rows.append({**row, "s": truth.s})

    def run_result(self) -> RunResult | None:
        """The run so far as the experiments' ``RunResult`` (None before the first step)."""
        rows = self._rows
        if not rows:
            return None
        text = TEXT_COLUMNS
        cols = {k: np.array([r.get(k) for r in rows]) if k in text else
                np.array([math.nan if r.get(k) is None else r[k] for r in rows], dtype=float)
                for k in rows[0]}
        arrays: dict[str, NDArray[Any]] = {k: v for k, v in cols.items()}
        arrays["barrier"] = cols["barrier"].astype(bool)
        arrays["preference"] = cols["preference"].astype(str)
        arrays["segment"] = cols["segment"].astype(str)
        s = cols["s"].astype(np.float64)
        if self.track.closed and len(s) > 1:  # unwrap the station across the lap seam
            ds = np.diff(s)
            ds -= self.track.length * np.round(ds / self.track.length)
            s = np.concatenate([[s[0]], s[0] + np.cumsum(ds)])
        arrays["s"] = s
        arrays["confidence"] = np.full(len(rows), np.nan)
        fine = np.concatenate(self._path)
        fine_d = np.asarray(self.track.lane_pose(fine[:, 0], fine[:, 1], fine[:, 2]).d)
        prefs = arrays["preference"]
        change = np.flatnonzero(np.concatenate([[True], prefs[1:] != prefs[:-1]]))
        schedule = Schedule(tuple(float(arrays["time"][i]) for i in change),
                            tuple(Preference(str(prefs[i])) for i in change), name="live")
        return RunResult(arrays, fine, fine_d, self.track, schedule, self.controller,
                         self.testbed, "live", self.config.seed, len(rows) * self.params.dt)

    def write_metrics(self) -> dict[str, Any] | None:
        """Write metrics.json (atomically) from the rows so far; returns its content."""
        result = self.run_result()
        if result is None:
            metrics: dict[str, Any] = {"experiment": "live", "steps": 0}
        else:
            metrics = compute_metrics(result)
        metrics["live"] = {
            "stop_reason": self.stop_reason, "fault": self.fault, "episodes": self.episode + 1,
            "timing": self.ticker.stats(), "camera_fps": self.frames.fps,
            "final_command": list(self.command) if self._finalized else None,
        }
        self.metrics = jsonable(metrics)
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            tmp = self.out / "metrics.json.tmp"
            tmp.write_text(json.dumps(self.metrics, indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, self.out / "metrics.json")
        return self.metrics

    # --- for viewers ------------------------------------------------------------------------
    def config_dict(self) -> dict[str, Any]:
        """Static facts for viewers: parameters, action grid, track, ports."""
        p = self.params
        acts = self.controller.actions
        return jsonable({
            "rover": dataclasses.asdict(p),
            "live": self.config.to_dict(),
            "dt": p.dt,
            "actions": acts.tolist(),
            "v_values": np.unique(np.round(acts[:, 0], 9)).tolist(),
            "omega_values": np.unique(np.round(acts[:, 1], 9)).tolist(),
            "u_ref": {pr.value: self.controller.u_ref(pr).tolist() for pr in Preference},
            "link": {"host": self.config.link_host, "port": self.link.port},
            "timeout_s": self.config.timeout_s, "safe_mode": self.config.safe_mode,
            "track": self.track_dict(),
        })

    def track_dict(self) -> dict[str, Any]:
        """The track's markings (world metres) and bounds, for a top-down map."""
        return {
            "name": self.track.name, "lane_width": self.track.lane_width,
            "bounds": list(self.track.bounds()),
            "markings": [{"color": m.color, "polygon": np.round(m.polygon, 4).tolist()}
                         for m in self.track.markings()],
        }
