"""The live system's MCAP recording, read back with the mcap reader."""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader

from fepilot.recording.csvlog import read_log
from tests.support import wait_until


def test_live_run_records_every_step_in_mcap(make_system, tmp_path):
    path = tmp_path / "live.mcap"
    system = make_system(mcap=path)
    assert wait_until(lambda: system.frames.latest() is not None)
    system.submit("F", "test")
    for _ in range(5):
        system.step_once()
    system.stop()
    topics: dict[str, list[dict]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if schema.encoding == "jsonschema":
                topics.setdefault(channel.topic, []).append(json.loads(message.data))
        attachments = [a.name for a in reader.iter_attachments()]
    log = read_log(system.log_path)
    commands = topics["/command"]
    # Five control steps and the final zero command, as in log.csv.
    assert len(commands) == 6 == len(log["step"])
    np.testing.assert_allclose([c["v"] for c in commands], log["chosen_v"])
    np.testing.assert_allclose([c["omega"] for c in commands], log["chosen_omega"])
    assert commands[-1]["v"] == 0.0 and commands[-1]["omega"] == 0.0
    poses = topics["/lane_pose"]
    np.testing.assert_allclose([p["d"] for p in poses], log["d"][:5])
    assert len(topics["/lane_pose/truth"]) == 5
    assert {p["preference"] for p in topics["/preference"]} == {"F"}
    for pol in topics["/policy"]:
        assert abs(sum(pol["prob"]) - 1.0) < 1e-3 and len(pol["v"]) == system.controller.M
    images = topics["/camera/image"]
    assert len(images) == 5 and all(i["format"] == "jpeg" for i in images)
    assert "config.toml" in attachments
