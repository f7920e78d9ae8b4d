"""``fepilot ros --foxglove``: the node streams its records live (no world on a real robot)."""

from __future__ import annotations

from typing import Any

import pytest

from fepilot import Controller
from tests.recording.foxglove_client import FoxgloveClient
from tests.ros.conftest import REPO
from tests.ros.test_node import Bus, _expected, _f32, bus, oracle  # noqa: F401 (fixtures)
from tests.support import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(180),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def test_the_node_streams_its_records_to_foxglove(start_node: Any, bus: Bus,  # noqa: F811
                                                 oracle: Controller) -> None:  # noqa: F811
    node = start_node("--foxglove", "127.0.0.1:0", env={"PYTHONPATH": str(REPO / "src")})
    url = node.wait_for("Foxglove server on").split()[-1]
    assert url.startswith("ws://127.0.0.1:")
    bus.connected()
    with FoxgloveClient(url) as client:
        client.wait_advertised("/command", "/lane_pose", "/policy", "/preference", "/log")
        assert not {"/tf", "/track", "/lane_pose/truth"} & set(client.channels)  # no world
        client.subscribe("/command", "/lane_pose", "/policy")
        pose = (0.02, -0.1)
        bus.drive(2.0, pose, "F")
        assert wait_until(lambda: len(client.on("/command")) >= 5, timeout=10)
        want = _expected(oracle, pose, "F")
        last = [(_f32(m.data["v"]), _f32(m.data["omega"])) for m in client.on("/command")[-3:]]
        assert last == [want] * 3  # what the node sends on car_cmd
        seen = client.on("/lane_pose")[-1].data
        assert (seen["d"], seen["phi"]) == (_f32(pose[0]), _f32(pose[1]))  # float32 on the wire
        policy = client.on("/policy")[-1].data
        assert abs(sum(policy["prob"]) - 1.0) < 1e-9
        assert (_f32(policy["chosen_v"]), _f32(policy["chosen_omega"])) == want
    node.interrupt()
    assert node.proc.wait(30) == 0
