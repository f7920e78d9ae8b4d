"""The one drive loop: pose and preference in, one command per control period out.

Every front end — the experiments' batch runs (:func:`fepilot.experiments.runner.run_experiment`),
the live system (:class:`fepilot.live.system.LiveSystem`) and the ROS node
(:mod:`fepilot.ros.node`) — feeds this loop and sends its commands to an actuator (the simulated
vehicle or a ROS publisher); they only choose the parts and how time passes. The safety rules
live here, once:

- a lane pose is accepted only if d and phi are finite and plausible (|d| <= ``d_limit_m``,
  |phi| <= ``phi_limit_rad``); a NaN or absurd pose never reaches the controller, it counts as
  no pose;
- no accepted pose for longer than ``pose_timeout_s`` -> (0, 0); with ``tof``, the same for the
  front range (:meth:`DriveLoop.on_range`), whose gap to the robot ahead enters the policy
  (docs/fleet.md);
- a pose source that reports "unknown" (:meth:`DriveLoop.on_pose_unknown`) -> the
  ``on_unknown`` reaction (stop, or the command at the last pose slowed down), until the next
  accepted pose;
- the preference in force comes from a preference source (a
  :class:`~fepilot.link.inbox.PreferenceInbox` fed by gestures, the link or the console, or a
  scripted :class:`~fepilot.human.scripted.Schedule`); an unknown gesture string is Stop, as in
  the authors' node; Stop bypasses the policy;
- several operators at once (a shared inbox, :class:`ScheduledTeam`) are pooled into one
  q(u|x) with their trust (:class:`~fepilot.drive.team.Team`, docs/pooling.md, docs/trust.md);
  a Stop from any of them stops the robot (a veto, logged with who); with ``trust =
  "learned"`` even a single operator's spreads are learned;
- a controller failure or a non-finite command becomes (0, 0);
- shutdown yields ``shutdown_stops`` zero commands.

With ``learn = "online"`` the loop also feeds each transition (pose, command, context) -> next
pose to the controller's learnable environment model (docs/learning.md), and every step records
the model's one-step prediction for the chosen command (``pred_d``, ``pred_phi``) and its
current parameters (``theta_*``).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fepilot.core.sampling import sample_index
from fepilot.drive.config import DriveConfig
from fepilot.drive.team import OperatorState, Team
from fepilot.human.scripted import Schedule
from fepilot.recording.csvlog import RunLog
from fepilot.recording.sinks import RecordSink
from fepilot.rover.controller import Controller, RoverPolicy
from fepilot.rover.env_model import (
    EnvContext,
    LearnableLaneModel,
    LearnedLaneModelConfig,
    load_environment_model,
    make_environment_model,
    nominal_theta_dict,
)
from fepilot.rover.gap import Obstacle
from fepilot.rover.preferences import Preference

__all__ = [
    "LEARNED_GENERATIVE_STATE",
    "STEP_COLUMNS",
    "DriveLoop",
    "PreferenceSource",
    "ScheduledPreferences",
    "ScheduledTeam",
    "Step",
    "environment_model",
    "learnable",
    "log_columns",
    "theta_of",
]

_log = logging.getLogger("fepilot.drive")

#: Columns every loop's log.csv has beyond the authors' and ours (RunLog.COLUMNS).
STEP_COLUMNS: tuple[str, ...] = ("pose_age_s", "known", "reason", "pred_d", "pred_phi",
                                  "operators", "veto", "gap")
_ZERO_REASONS = ("no_pose", "stale_pose", "unknown_pose", "stale_range")


def environment_model(dt: float, learn: str = "off", path: str | Path | None = None,
                      estimator: str | None = None) -> LearnableLaneModel | None:
    """The environment model a run starts from: the posterior saved at ``path`` (read by the
    learner that wrote it; ``estimator``, if given, must be that one), a fresh learnable model
    of ``estimator`` (``learn = "online"``; "filter", the default, or "regression";
    docs/learning.md), or None (the fixed unicycle of the paper)."""
    if path is not None and str(path) != "":
        model = load_environment_model(path)
        if estimator is not None and estimator != model.estimator:
            raise ValueError(f"environment model {path} was learned by the {model.estimator} "
                             f"learner, not the {estimator} one: drop --estimator or learn anew")
        if abs(model.config.dt - dt) > 1e-12:
            raise ValueError(f"environment model {path} was learned at dt = {model.config.dt} s, "
                             f"the controller runs at dt = {dt} s")
        return model
    if learn == "online":
        return make_environment_model(LearnedLaneModelConfig(dt=dt,
                                                             estimator=estimator or "filter"))
    return None


def learnable(learn: str, path: str | Path | None) -> bool:
    """Whether a run with these options has a learnable environment model."""
    return learn == "online" or (path is not None and str(path) != "")


#: A learned p brings q's state model along unless asked otherwise (docs/learning.md).
LEARNED_GENERATIVE_STATE = "environment"


def theta_of(model: object) -> dict[str, float]:
    """The environment model's parameters ``theta_*`` (the fixed unicycle: its nominal values,
    one point of the learnable model's parameter space)."""
    fn = getattr(model, "theta_dict", None)
    return nominal_theta_dict() if fn is None else dict(fn())


def log_columns(controller: Controller) -> tuple[str, ...]:
    """The columns a loop adds to log.csv: :data:`STEP_COLUMNS` and ``theta_*``."""
    return STEP_COLUMNS + tuple(theta_of(controller.environment_model))


class PreferenceSource(Protocol):
    """Where the preference in force comes from: an inbox, a schedule, several operators."""

    def current(self, now: float | None = None) -> Preference:
        """The preference at time ``now`` (s, the loop's clock)."""
        ...


class ScheduledPreferences:
    """A scripted operator's :class:`~fepilot.human.scripted.Schedule` as a preference source
    (``now`` is simulated time, s)."""

    def __init__(self, schedule: Schedule, name: str = "operator") -> None:
        self.schedule = schedule
        self.name = name

    def current(self, now: float | None = None) -> Preference:
        """The scheduled preference at ``now`` (0 when omitted)."""
        return self.schedule.at(0.0 if now is None else float(now))

    def operators(self, now: float | None = None) -> dict[str, Preference]:
        """The one scripted operator and their preference at ``now``."""
        return {self.name: self.current(now)}


class ScheduledTeam:
    """Several scripted operators, each with a schedule, all present at once (a shared
    generative model, docs/pooling.md).

    Parameters
    ----------
    schedules : mapping of str to Schedule
        Operator name -> their schedule.
    """

    def __init__(self, schedules: Mapping[str, Schedule]) -> None:
        if not schedules:
            raise ValueError("ScheduledTeam needs at least one schedule")
        self.schedules = dict(schedules)

    def operators(self, now: float | None = None) -> dict[str, Preference]:
        """Every operator's scheduled preference at ``now`` (0 when omitted)."""
        t = 0.0 if now is None else float(now)
        return {name: s.at(t) for name, s in self.schedules.items()}

    def current(self, now: float | None = None) -> Preference:
        """Stop if anyone asks for it, else the first operator's (by name) preference."""
        ops = self.operators(now)
        if Preference.STOP in ops.values():
            return Preference.STOP
        return ops[min(ops)]


@dataclass(frozen=True)
class Step:
    """What one control step decided.

    ``reason`` is ``"control"`` (the policy chose), ``"stop"`` (Stop preference), ``"no_pose"``
    (no accepted pose yet), ``"stale_pose"`` (older than the timeout), ``"unknown_pose"`` (the
    pose source said it does not know; the ``on_unknown`` reaction shaped the command),
    ``"invalid"`` (the controller failed or gave a non-finite command), ``"stale_range"``
    (with ``tof``: no front range younger than the pose timeout) or ``"shutdown"``.

    Attributes
    ----------
    t : float
        Loop time of the step, s.
    step : int
    v, omega : float
        The command, m/s and rad/s: always finite.
    preference : Preference
    barrier : bool
    reason : str
    pose : (d, phi) or None
        The pose the controller used (None when it used none).
    held : (d, phi) or None
        The last accepted pose (what the loop knows, whether or not it was used).
    pose_age_s : float or None
    pred : (d', phi') or None
        The environment model's mean next pose for the command, from the pose used.
    learned : bool
        Whether this step's transition updated the environment model.
    context : EnvContext or None
        The environment model's context of the step (previous commands, road curvature).
    policy : RoverPolicy or None
        pi*(u|x) with its terms (with ``DriveConfig.policy``, and always with several
        operators or learned trust).
    operators : tuple of OperatorState
        The operators present with their trust (empty when nobody is, or one operator with
        fixed trust).
    veto : tuple of str
        Who asked for Stop (the robot stops if anyone does).
    """

    t: float
    step: int
    v: float
    omega: float
    preference: Preference
    barrier: bool
    reason: str
    pose: tuple[float, float] | None = None
    pose_age_s: float | None = None
    policy: RoverPolicy | None = field(default=None, repr=False)
    held: tuple[float, float] | None = None
    pred: tuple[float, float] | None = None
    learned: bool = False
    context: EnvContext | None = field(default=None, repr=False)
    operators: tuple[OperatorState, ...] = ()
    veto: tuple[str, ...] = ()
    gap: float | None = None

    @property
    def moving(self) -> bool:
        """Whether the command is not (0, 0)."""
        return self.v != 0.0 or self.omega != 0.0

    @property
    def known(self) -> bool:
        """Whether a usable lane pose drove this step."""
        return self.reason not in _ZERO_REASONS and self.reason != "shutdown"


class DriveLoop:
    """Feed it poses and preferences, call :meth:`step` every control period.

    Parameters
    ----------
    controller : Controller
        The integrated controller (its environment model may be learnable).
    config : DriveConfig, optional
        Safety rules, learning mode, whether to compute the whole policy.
    preferences : PreferenceSource, optional
        Default: a :class:`~fepilot.link.inbox.PreferenceInbox` (1 s timeout, safe mode Stop);
        :meth:`on_gesture` needs an inbox (a source with ``submit``).
    rng : numpy.random.Generator, optional
        For ``sampler = "random"`` and ``"langevin"``.
    mcap : RecordSink, optional
        Receives every pose, preference, command, policy, model prediction and safety event:
        an :class:`~fepilot.recording.mcap.McapLog`, a live
        :class:`~fepilot.recording.foxglove.FoxgloveLive` stream, or several of them
        (:class:`~fepilot.recording.sinks.Sinks`).
    csv : RunLog, optional
        Receives one row per step (columns :data:`STEP_COLUMNS` and the model's ``theta_*``
        must be among its columns).
    clock : callable, optional
        Monotonic clock (s) used when methods get no ``now``; default :func:`time.monotonic`.

    Notes
    -----
    Methods are thread-safe: ROS callbacks and network servers run on their own threads.
    """

    def __init__(
        self,
        controller: Controller,
        config: DriveConfig | None = None,
        preferences: PreferenceSource | None = None,
        rng: np.random.Generator | None = None,
        mcap: RecordSink | None = None,
        csv: RunLog | None = None,
        clock: Any = None,
    ) -> None:
        from fepilot.link.inbox import PreferenceInbox

        self.controller = controller
        self.config = config or DriveConfig()
        self.preferences: PreferenceSource = (
            preferences if preferences is not None else PreferenceInbox(1.0, "stop"))
        self.rng = rng if rng is not None else np.random.default_rng()
        self.mcap = mcap
        self.csv = csv
        self._clock = clock if callable(clock) else time.monotonic
        self._lock = threading.Lock()
        self._pose: tuple[float, float] | None = None
        self._t_pose: float | None = None
        self._kappa = 0.0
        self._kappa_ahead: tuple[float, ...] = ()
        self._range: float | None = None  # the front range (m; inf: nothing ahead)
        self._t_range: float | None = None
        self._range_rate = 0.0
        self.ranges_rejected = 0
        self._fresh = False  # a pose arrived since the last step
        self._unknown = False
        self._t0 = self._clock()
        self._wall0 = time.time()
        self._steps = 0
        model = controller.environment_model
        H = int(getattr(getattr(model, "config", None), "history", 1))
        self._u_hist = np.zeros((H, 2))  # the previous commands, most recent first (context)
        self._last: tuple[NDArray[np.float64], NDArray[np.float64], EnvContext | None] | None = (
            None)
        self._last_reason: str | None = None
        self._last_pref: Preference | None = None
        self._u_ref = {pr: controller.u_ref(pr) for pr in Preference}
        self.poses_accepted = 0
        self.poses_rejected = 0
        self.poses_unknown = 0
        self.gestures_unknown = 0
        self.updates_rejected = 0
        self.learner = (model if self.config.learn == "online"
                        and isinstance(model, LearnableLaneModel) else None)
        if self.config.learn == "online" and self.learner is None:
            raise ValueError("learn = 'online' needs a learnable environment model "
                             "(Controller(..., environment_model=make_environment_model(...)))")
        p = controller.params
        if ((p.trust == "learned" or getattr(self.preferences, "shared", False)
             or isinstance(self.preferences, ScheduledTeam))
                and (p.sampler == "langevin" or p.horizon > 1)):
            raise ValueError("several operators or learned trust pool q(u|x) on the action grid: "
                             "use sampler 'argmax' or 'random' and horizon = 1")
        #: The operators' trust and their pooled q(u|x) (docs/pooling.md, docs/trust.md).
        self.team = Team(controller)
        self._last_veto: tuple[str, ...] = ()

    # -- inputs --------------------------------------------------------------------------
    def _now(self, now: float | None) -> float:
        return float(self._clock()) if now is None else float(now)

    def log_time(self, now: float | None = None) -> float:
        """MCAP time: wall-clock seconds of a loop instant (default: now)."""
        return max(0.0, self._wall0 + (self._now(now) - self._t0))

    def on_lane_pose(self, d: float, phi: float, now: float | None = None,
                     kappa: float = math.nan, kappa_ahead: tuple[float, ...] = ()) -> bool:
        """A lane pose arrived; returns False (and ignores it) unless it is finite and plausible.

        ``kappa`` is the road curvature at the robot (1/m) when the pose source knows it (a
        map, the camera estimator's road shape); NaN when it does not. ``kappa_ahead`` is its
        preview at the next control steps' stations (empty when unknown).
        """
        t = self._now(now)
        ok = (abs(float(d)) <= self.config.d_limit_m  # False for NaN too
              and abs(float(phi)) <= self.config.phi_limit_rad)
        with self._lock:
            if ok:
                self._pose = (float(d), float(phi))
                self._t_pose = t
                self._kappa = float(kappa) if math.isfinite(kappa) else 0.0
                self._kappa_ahead = tuple(float(k) if math.isfinite(k) else 0.0
                                          for k in kappa_ahead)
                self._unknown = False
                self._fresh = True
                self.poses_accepted += 1
            else:
                self.poses_rejected += 1
        if self.mcap is not None:
            self.mcap.lane_pose(self.log_time(t), d, phi)
            if not ok:
                self.mcap.log(self.log_time(t), f"invalid lane pose ignored: d={d}, phi={phi}",
                              level="warning")
        return ok

    def on_range(self, r: float, now: float | None = None) -> bool:
        """A front range arrived (m; inf: nothing within range). NaN or a negative value is
        rejected (returns False) and counts as no reading."""
        t = self._now(now)
        r = float(r)
        if not (r >= 0.0):  # NaN too
            with self._lock:
                self.ranges_rejected += 1
            return False
        with self._lock:
            last, t_last = self._range, self._t_range
            if (last is not None and t_last is not None and math.isfinite(last)
                    and math.isfinite(r) and t > t_last):  # g_dot, smoothed by halves
                self._range_rate = 0.5 * self._range_rate + 0.5 * (r - last) / (t - t_last)
            elif not math.isfinite(r):
                self._range_rate = 0.0
            self._range, self._t_range = r, t
        return True

    def on_pose_unknown(self, now: float | None = None) -> None:
        """The pose source reports that it does not know the pose (e.g. the camera estimator's
        evidence is too weak): the ``on_unknown`` reaction from the next step until a pose is
        accepted."""
        t = self._now(now)
        with self._lock:
            self._unknown = True
            self._fresh = False
            self.poses_unknown += 1
        if self.mcap is not None:
            self.mcap.lane_pose(self.log_time(t), math.nan, math.nan)

    def on_gesture(self, text: str, now: float | None = None, source: str = "ros") -> Preference:
        """A gesture string arrived (``"F"``, ``"L"``, ``"R"``, ``"S"``, ``""`` = none, ...).

        An unknown string is treated as Stop, as in the authors' node. Returns the parsed
        preference (whether or not the inbox accepted it from this source).
        """
        submit = getattr(self.preferences, "submit", None)
        if submit is None:
            raise TypeError("on_gesture needs a preference inbox; this loop's preferences are "
                            f"a {type(self.preferences).__name__}")
        t = self._now(now)
        try:
            pref = Preference.parse(text)
        except ValueError:
            pref = Preference.STOP
            with self._lock:
                self.gestures_unknown += 1
            if self.mcap is not None:
                self.mcap.log(self.log_time(t), f"unknown gesture {text!r} treated as Stop",
                              level="warning")
        submit(pref, source, t=t)
        return pref

    # -- the control step ----------------------------------------------------------------
    def step(self, now: float | None = None, *, csv_extra: Mapping[str, Any] | None = None,
             truth: tuple[float, float] | None = None, jpeg: bytes | None = None) -> Step:
        """Decide the command of this control period.

        ``csv_extra`` adds columns to the CSV row (e.g. the simulator's ground truth);
        ``truth`` and ``jpeg`` go to the MCAP log with the step.
        """
        t = self._now(now)
        pref, ops, veto = self._preference(t)
        with self._lock:
            pose, t_pose, unknown, fresh = self._pose, self._t_pose, self._unknown, self._fresh
            kappa, ahead = self._kappa, self._kappa_ahead
            gap, t_gap, gap_rate = self._range, self._t_range, self._range_rate
            self._fresh = False
            k = self._steps
            self._steps += 1
        age = None if t_pose is None else t - t_pose
        ctx = (EnvContext(u_hist=self._u_hist, kappa=kappa, kappa_ahead=ahead)
               if self.controller.learnable or self.controller.params.preview else None)
        learned = False
        states: tuple[OperatorState, ...] = ()
        log_q: NDArray[np.float64] | None = None
        if self._pools(ops):  # several operators, or learned trust (docs/pooling.md)
            states, pooled_q = self.team.pooled(ops)
            if pref is not Preference.STOP:
                log_q = pooled_q
                pref = max(states, key=lambda o: o.weight).preference  # u_ref, barrier flag
        if self.learner is not None and pose is not None and fresh:
            learned = self._learn(np.array(pose), t)
        policy: RoverPolicy | None = None
        v = omega = 0.0
        barrier = False
        used: tuple[float, float] | None = None
        if pose is None:
            reason = "no_pose"
        elif age is not None and age > self.config.pose_timeout_s:
            reason = "stale_pose"
        elif unknown and self.config.on_unknown.mode == "stop":
            reason = "unknown_pose"
        elif self.config.tof and (gap is None or t_gap is None
                                  or t - t_gap > self.config.pose_timeout_s):
            reason = "stale_range"
        else:
            used = pose
            reason = "unknown_pose" if unknown else (
                "stop" if pref is Preference.STOP else "control")
            try:
                x = np.array(pose)
                obstacle = (None if not self.config.tof or gap is None else Obstacle.of(
                    gap, gap_rate, float(self._u_hist[0, 0]) * math.cos(x[1])))
                v, omega, policy = self._decide(x, pref, ctx, log_q, obstacle)
                if log_q is not None and policy is not None and reason == "control":
                    self.team.observe(ops, policy.loss)  # trust by free energy (docs/trust.md)
                barrier = (policy.barrier if policy is not None and (v, omega) == policy.chosen
                           else self.controller.barrier(x, pref, (v, omega), context=ctx))
            except ValueError:
                v = omega = 0.0
                reason = "invalid"
            if not (math.isfinite(v) and math.isfinite(omega)):
                v = omega = 0.0
                reason = "invalid"
            if unknown:
                v, omega = self.config.on_unknown.apply(v, omega, known=False)
        u = np.array([v, omega])
        pred = None
        if used is not None:
            mu = self.controller.environment_model.mean(np.array(used), u[None, :], ctx)
            pred = (float(mu[0, 0]), float(mu[0, 1]))
            if fresh and not unknown:
                self._last = (np.array(used), u, ctx)
            else:
                self._last = None
        else:
            self._last = None
        self._u_hist = np.vstack([u[None, :], self._u_hist[:-1]])
        result = Step(t - self._t0, k, float(v), float(omega), pref, bool(barrier), reason,
                      used, age, policy, pose, pred, learned, ctx, states, veto,
                      gap if self.config.tof else None)
        self._record(t, result, csv_extra, truth, jpeg)
        return result

    def _preference(self, t: float) -> tuple[Preference, dict[str, Preference],
                                             tuple[str, ...]]:
        """The preference in force, the operators present (none-preferences left out) and who
        vetoed with a Stop."""
        fn = getattr(self.preferences, "operators", None)
        if fn is None:
            return self.preferences.current(t), {}, ()
        heard: dict[str, Preference] = fn(t)
        if not heard:  # nobody active: the source's safe mode
            return self.preferences.current(t), {}, ()
        veto = tuple(sorted(n for n, pr in heard.items() if pr is Preference.STOP))
        ops: dict[str, Preference] = {n: pr for n, pr in heard.items()
                                      if pr is not Preference.NONE}
        if veto:
            return Preference.STOP, ops, veto
        if not ops:  # everyone present says "none": the agent's own task
            return Preference.NONE, ops, ()
        return (next(iter(ops.values())) if len(ops) == 1 else Preference.NONE), ops, ()

    def _pools(self, ops: Mapping[str, Preference]) -> bool:
        """Whether the operators' q(u|x) goes through the team (several, or learned trust)."""
        return len(ops) > 1 or (self.team.learned and len(ops) == 1)

    def _decide(self, x: NDArray[np.float64], pref: Preference, ctx: EnvContext | None,
                log_q: NDArray[np.float64] | None = None, obstacle: Obstacle | None = None,
                ) -> tuple[float, float, RoverPolicy | None]:
        """The command for pose x, and the policy when the config asks for it (always with a
        pooled ``log_q``); ``obstacle``: the front range's gap (docs/fleet.md)."""
        ctrl = self.controller
        if not self.config.policy and log_q is None:
            v, omega = ctrl.act(x, pref, rng=self.rng, context=ctx, obstacle=obstacle)
            return v, omega, None
        # pi*(u|x) (Eq. optimal_integrated_policy), with the pooled q(u|x) when given
        pol = ctrl.policy(x, pref, context=ctx, log_q_u=log_q, obstacle=obstacle)
        v, omega = pol.chosen
        if pol.bypassed:
            return v, omega, pol
        if ctrl.params.sampler == "random":  # u ~ pi*(u|x), the same draw as ``act``
            i = int(sample_index(pol.log_probs, self.rng))
            v, omega = float(pol.actions[i, 0]), float(pol.actions[i, 1])
        elif ctrl.params.sampler == "langevin" and log_q is None:  # docs/langevin.md
            v, omega = ctrl.act(x, pref, rng=self.rng, context=ctx, obstacle=obstacle)
        return v, omega, pol

    def _learn(self, x_next: NDArray[np.float64], now: float) -> bool:
        """Feed the transition of the previous step to the learnable model; a refused or
        failed update keeps the previous posterior, is logged, and never stops the loop."""
        if self._last is None or self.learner is None:
            return False
        x, u, ctx = self._last
        self._last = None
        try:
            ok = bool(self.learner.observe(x, u, ctx or EnvContext(), x_next))
            reason = self.learner.last_rejection
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            ok, reason = False, f"{type(exc).__name__}: {exc}"
        if not ok:
            self.updates_rejected += 1
            if reason is not None and not reason.startswith("not driving"):
                _log.warning("environment model update refused: %s", reason)
                if self.mcap is not None:
                    self.mcap.log(self.log_time(now),
                                  f"environment model update refused: {reason}",
                                  level="warning")
        return ok

    def shutdown_steps(self, now: float | None = None) -> list[Step]:
        """The zero commands to send on shutdown (``config.shutdown_stops`` of them)."""
        t = self._now(now)
        out = []
        for _ in range(self.config.shutdown_stops):
            with self._lock:
                k = self._steps
                self._steps += 1
            out.append(Step(t - self._t0, k, 0.0, 0.0, Preference.STOP, False, "shutdown"))
        self._u_hist = np.zeros_like(self._u_hist)
        self._last = None
        self._record(t, out[0], None, None, None)
        return out

    # -- logging -------------------------------------------------------------------------
    def theta(self) -> dict[str, float]:
        """The environment model's current parameters (``theta_*``)."""
        return theta_of(self.controller.environment_model)

    def _record(self, t: float, s: Step, csv_extra: Mapping[str, Any] | None,
                truth: tuple[float, float] | None, jpeg: bytes | None) -> None:
        if self.mcap is not None:
            lt = self.log_time(t)
            if s.reason != self._last_reason and s.reason not in ("control", "stop"):
                self.mcap.log(lt, f"zero command: {s.reason}", level="warning")
            if s.preference is not self._last_pref:
                self.mcap.preference(lt, s.preference)
            if s.veto and s.veto != self._last_veto:
                self.mcap.log(lt, f"Stop veto by {', '.join(s.veto)}", level="warning")
            if s.operators or s.veto:
                self.mcap.operators(lt, [o.to_dict() for o in s.operators], s.veto)
            if truth is not None:
                self.mcap.lane_pose(lt, truth[0], truth[1], topic="/lane_pose/truth")
            self.mcap.command(lt, s.v, s.omega, barrier=s.barrier)
            if s.policy is not None:
                self.mcap.policy(lt, s.policy.actions, s.policy.probs, chosen=(s.v, s.omega),
                                 barrier=s.barrier)
                if s.policy.cbf_fallback:
                    self.mcap.log(lt, "no action satisfies the safety constraint: the safest "
                                  "one was taken", level="warning")
            if s.pred is not None:
                self.mcap.env_model(lt, s.pred, self.theta())
            if jpeg is not None:
                self.mcap.jpeg(lt, jpeg)
        if s.veto and s.veto != self._last_veto:
            _log.info("Stop veto by %s", ", ".join(s.veto))
        self._last_reason = s.reason
        self._last_pref = s.preference
        self._last_veto = s.veto
        if self.csv is not None:
            self.csv.write({**self.row(s), **(csv_extra or {})})

    def row(self, s: Step) -> dict[str, Any]:
        """The CSV row of a step: the authors' columns, :data:`STEP_COLUMNS` and ``theta_*``."""
        u_ref = self._u_ref[s.preference]
        pose = s.held
        return {
            "time": s.t, "step": s.step,
            "d": None if pose is None else pose[0], "phi": None if pose is None else pose[1],
            "gesture_v": u_ref[0], "gesture_omega": u_ref[1],
            "chosen_v": s.v, "chosen_omega": s.omega, "barrier": s.barrier,
            "preference": s.preference, "pose_age_s": s.pose_age_s, "known": int(s.known),
            "reason": s.reason,
            "pred_d": None if s.pred is None else s.pred[0],
            "pred_phi": None if s.pred is None else s.pred[1],
            "operators": (json.dumps([o.to_dict() for o in s.operators], separators=(",", ":"))
                          if s.operators else None),
            "veto": " ".join(s.veto) if s.veto else None,
            "gap": s.gap,
            **self.theta(),
        }
