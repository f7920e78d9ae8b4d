"""``fepilot experiment --mcap``: the run as MCAP, read back with the mcap reader."""

from __future__ import annotations

import json

import cv2
import numpy as np
from mcap.reader import make_reader

from fepilot.cli import main
from fepilot.recording.csvlog import read_log


def test_experiment_writes_an_mcap_that_matches_its_log(tmp_path):
    out = tmp_path / "lap"
    rc = main(["experiment", "lap", "--out", str(out), "--duration", "4", "--mcap",
               "--figures", "none", "--quiet"])
    assert rc == 0
    log = read_log(out / "log.csv")
    topics: dict[str, list[dict]] = {}
    with (out / "run.mcap").open("rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
    n = len(log["step"])
    assert n == 20
    np.testing.assert_allclose([c["v"] for c in topics["/command"]], log["chosen_v"])
    np.testing.assert_allclose([p["d"] for p in topics["/lane_pose"]], log["d"])
    np.testing.assert_allclose([p["d"] for p in topics["/lane_pose/truth"]], log["d_true"])
    assert [p["preference"] for p in topics["/preference"]] == list(log["preference"])
    rows = zip(topics["/policy"], log["chosen_v"], log["chosen_omega"], log["preference"],
               strict=True)
    for pol, v, w, pref in rows:
        if pref == "S":  # Stop bypasses the policy
            continue
        probs = np.array(pol["prob"])
        np.testing.assert_allclose(probs.sum(), 1.0, rtol=1e-4)
        best = int(np.argmax(probs))  # argmax sampler: the logged command is the mode
        assert (pol["v"][best], pol["omega"][best]) == (v, w)
    import base64

    frames = topics["/camera/image"]
    assert len(frames) == n
    img = cv2.imdecode(np.frombuffer(base64.b64decode(frames[0]["data"]), np.uint8),
                       cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
