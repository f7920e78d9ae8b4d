"""The drive loop with several operators: the pooled policy against an independent argmax, the
Stop veto logged with who, silent operators dropping out, and the logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fepilot import Controller
from fepilot.drive.config import DriveConfig
from fepilot.drive.loop import DriveLoop, ScheduledTeam, log_columns
from fepilot.human.scripted import Schedule
from fepilot.link.inbox import PreferenceInbox
from fepilot.recording.csvlog import RunLog, read_log
from fepilot.recording.mcap import TOPICS, McapLog, read_messages
from fepilot.rover.preferences import Preference
from tests.support import gaussian_log_q

P = Preference


def _shared(ctrl: Controller, **kw: object) -> tuple[DriveLoop, PreferenceInbox]:
    inbox = PreferenceInbox(1.0, "stop", operators="shared")
    return DriveLoop(ctrl, DriveConfig(), inbox, clock=lambda: 0.0, **kw), inbox  # type: ignore[arg-type]


def test_two_operators_drive_the_argmax_of_the_pooled_policy(ctrl: Controller,
                                                            oracle: Controller) -> None:
    """pi* ∝ q_pooled exp(-l~): l~ does not depend on q, so the oracle's loss under no
    preference and the geometric mean of the two Gaussians give the command."""
    loop, inbox = _shared(ctrl)
    x = np.array([0.02, -0.05])
    inbox.submit("F", "ana", t=0.0)
    inbox.submit("L", "ben", t=0.0)
    loop.on_lane_pose(*x, now=0.0)
    s = loop.step(now=0.1)
    p = oracle.params
    u = oracle.actions
    logs = [gaussian_log_q(u, oracle.u_ref(pref), p.sigma_v, p.sigma_omega)
            for pref in (P.FORWARD, P.LEFT)]
    pooled = 0.5 * logs[0] + 0.5 * logs[1]
    loss = oracle.policy(x, P.NONE).loss
    want = u[int(np.argmax(pooled - loss))]
    assert (s.v, s.omega) == (float(want[0]), float(want[1]))
    assert [o.name for o in s.operators] == ["ana", "ben"]
    assert s.policy is not None
    np.testing.assert_allclose(np.exp(s.policy.log_q_u).sum(), 1.0)


def test_a_stop_from_anyone_is_a_logged_veto(ctrl: Controller, tmp_path: Path) -> None:
    mcap = McapLog(tmp_path / "run.mcap")
    csv = RunLog(tmp_path / "log.csv", extra_columns=log_columns(ctrl))
    loop, inbox = _shared(ctrl, mcap=mcap, csv=csv)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    inbox.submit("F", "ana", t=0.0)
    inbox.submit("S", "ben", t=0.0)
    s = loop.step(now=0.1)
    assert (s.v, s.omega, s.reason, s.veto) == (0.0, 0.0, "stop", ("ben",))
    inbox.submit("F", "ben", t=0.2)
    loop.on_lane_pose(0.0, 0.0, now=0.2)
    s2 = loop.step(now=0.3)
    assert s2.veto == () and s2.v > 0
    mcap.close()
    csv.close()
    msgs = list(read_messages(tmp_path / "run.mcap"))
    logs = [m.data["message"] for m in msgs if m.topic == TOPICS["log"]]
    assert "Stop veto by ben" in logs
    ops = [m.data for m in msgs if m.topic == TOPICS["operators"]]
    assert ops[0]["veto"] == ["ben"] and {o["name"] for o in ops[0]["operators"]} == {"ana", "ben"}
    rows = read_log(tmp_path / "log.csv")
    assert str(rows["veto"][0]) == "ben"
    assert {o["name"] for o in json.loads(str(rows["operators"][1]))} == {"ana", "ben"}


def test_silent_operators_drop_out_then_the_safe_mode(ctrl: Controller,
                                                     oracle: Controller) -> None:
    loop, inbox = _shared(ctrl)
    x = np.array([0.01, 0.02])
    inbox.submit("L", "ana", t=0.0)
    for k in range(8):  # ben keeps talking, ana is silent
        inbox.submit("R", "ben", t=0.25 * k)
    loop.on_lane_pose(*x, now=1.7)
    s = loop.step(now=1.75)  # ana silent 1.75 s > 1 s: ben alone, exactly the one-driver policy
    assert s.operators == ()
    assert s.preference is P.RIGHT and (s.v, s.omega) == oracle.act(x, P.RIGHT)
    loop.on_lane_pose(*x, now=3.0)
    s = loop.step(now=3.0)  # nobody heard for > 1 s
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "stop")
    assert inbox.status(3.0).safe


def test_learned_trust_also_drives_one_operator(ctrl: Controller) -> None:
    c = Controller(ctrl.params.replace(trust="learned"))
    team = ScheduledTeam({"solo": Schedule.constant("F")})
    loop = DriveLoop(c, DriveConfig(policy=False), team, clock=lambda: 0.0)
    for k in range(5):
        loop.on_lane_pose(0.0, 0.0, now=0.2 * k)
        s = loop.step(now=0.2 * k)
    assert [o.name for o in s.operators] == ["solo"]
    assert s.operators[0].weight == 1.0 and s.operators[0].steps == 4  # after each step


def test_pooling_needs_the_grid(ctrl: Controller) -> None:
    for over in ({"sampler": "langevin"}, {"horizon": 3}):
        c = Controller(ctrl.params.replace(trust="learned", **over))
        with pytest.raises(ValueError, match="grid"):
            DriveLoop(c, DriveConfig(), PreferenceInbox())
