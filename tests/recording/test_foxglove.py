"""FoxgloveLive: a real WebSocket client speaking the Foxglove protocol subscribes, receives and
decodes what a simulated run publishes, and checks it against the run itself."""

from __future__ import annotations

import base64
import json
import math
import socket
import time
from typing import Any

import cv2
import numpy as np
import pytest

from fepilot import Controller
from fepilot.cli.foxglove import parse_address
from fepilot.experiments.runner import run_experiment
from fepilot.human.scripted import load_scenario
from fepilot.recording import mcap as mcap_module
from fepilot.recording.foxglove import (
    LIVE_SCHEMAS,
    LIVE_TOPICS,
    TRUTH_TOPIC,
    FoxgloveLive,
)
from fepilot.recording.mcap import SCHEMAS, TOPICS
from fepilot.sim.track import Track
from tests.recording.foxglove_client import SUBPROTOCOL, FoxgloveClient, stalled_subscriber
from tests.recording.test_mcap import _conforms
from tests.support import wait_until

pytestmark = pytest.mark.timeout(120)

STREAMED = ("/lane_pose", TRUTH_TOPIC, "/command", "/preference", "/policy", "/camera/image",
            "/tf", "/track")


@pytest.fixture
def live() -> Any:
    with FoxgloveLive("127.0.0.1", 0) as server:
        yield server


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_a_simulated_run_arrives_decoded_as_it_was_published(live: FoxgloveLive) -> None:
    with FoxgloveClient(live.url) as client:
        assert client.subprotocol == SUBPROTOCOL
        assert client.server_info["op"] == "serverInfo" and client.server_info["name"] == "fepilot"
        client.wait_advertised(*STREAMED)
        for ch in client.channels.values():  # JSON over the wire, our JSON schemas
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            assert json.loads(ch["schema"]) == {**SCHEMAS, **LIVE_SCHEMAS}[ch["schemaName"]]
        assert client.channels["/policy"]["schemaName"] == "fepilot.Policy"
        assert client.channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
        assert client.channels["/track"]["schemaName"] == "foxglove.SceneUpdate"
        assert set(TOPICS.values()) <= set(client.channels)  # every MCAP channel is there
        client.subscribe(*STREAMED)
        assert wait_until(lambda: all(live.subscribed(t) for t in STREAMED))

        ctrl = Controller.from_preset("full_lap")
        result = run_experiment(ctrl, load_scenario("lap"), duration=2.0, seed=1, stream=live)
        K = len(result)
        assert K == 10
        assert wait_until(lambda: len(client.on("/camera/image")) == K
                          and len(client.on("/tf")) == K and len(client.on("/command")) == K)
        got = {t: client.on(t) for t in STREAMED}
    a = result.arrays
    for topic, msgs in got.items():  # every payload conforms to its channel's schema
        schema = {**SCHEMAS, **LIVE_SCHEMAS}[client.channels[topic]["schemaName"]]
        assert all(_conforms(m.data, schema) for m in msgs), topic

    cmds = got["/command"]
    np.testing.assert_array_equal([m.data["v"] for m in cmds], a["chosen_v"])
    np.testing.assert_array_equal([m.data["omega"] for m in cmds], a["chosen_omega"])
    assert [m.data["barrier"] for m in cmds] == list(a["barrier"])
    for m in cmds:  # the frame's timestamp is the message's log time
        assert m.timestamp_ns == round(m.data["t"] * 1e9)
    stamps = [m.timestamp_ns for m in cmds]
    assert stamps == sorted(stamps)
    np.testing.assert_allclose(np.diff(stamps) * 1e-9, 0.2, atol=1e-6)  # simulated dt

    seen = got["/lane_pose"]
    np.testing.assert_allclose([m.data["d"] for m in seen], a["d"])
    np.testing.assert_allclose([m.data["phi"] for m in seen], a["phi"])
    truth = got[TRUTH_TOPIC]
    np.testing.assert_allclose([m.data["d"] for m in truth], a["d_true"], atol=1e-12)
    np.testing.assert_allclose([m.data["phi"] for m in truth], a["phi_true"], atol=1e-12)
    assert [m.data["preference"] for m in got["/preference"]] == ["F"]

    pols = got["/policy"]
    assert len(pols) == K
    for m, cmd in zip(pols, cmds, strict=True):  # pi*(u|x) over the whole grid
        assert len(m.data["prob"]) == len(m.data["v"]) == len(m.data["omega"]) == ctrl.M
        assert abs(sum(m.data["prob"]) - 1.0) < 1e-9
        assert (m.data["chosen_v"], m.data["chosen_omega"]) == (cmd.data["v"],
                                                                cmd.data["omega"])
        best = int(np.argmax(m.data["prob"]))  # argmax sampler: the most probable action
        assert (m.data["v"][best], m.data["omega"][best]) == (cmd.data["v"], cmd.data["omega"])

    for m in got["/camera/image"]:
        assert m.data["format"] == "jpeg" and m.data["frame_id"] == "camera"
        img = cv2.imdecode(np.frombuffer(base64.b64decode(m.data["data"]), np.uint8),
                           cv2.IMREAD_COLOR)
        assert img.shape == (480, 640, 3)
        assert m.data["timestamp"]["sec"] * 10**9 + m.data["timestamp"]["nsec"] == m.timestamp_ns

    tfs = got["/tf"]
    for m, x, y, th, cmd in zip(tfs, a["x"], a["y"], a["theta"], cmds, strict=True):
        (tf,) = m.data["transforms"]
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "base_link")
        assert tf["translation"] == {"x": x, "y": y, "z": 0.0}
        q = tf["rotation"]
        assert abs(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 - 1) < 1e-12
        assert abs(_wrap(2 * math.atan2(q["z"], q["w"]) - th)) < 1e-9
        assert m.timestamp_ns == cmd.timestamp_ns  # the pose of the step's command

    (scene,) = [m.data for m in got["/track"]]  # sent once: at the start of the run
    _check_scene(scene, result.track)


def _check_scene(scene: dict[str, Any], track: Track) -> None:
    entities = {e["id"]: e for e in scene["entities"]}
    assert set(entities) == {"track", "robot"}
    road = entities["track"]
    assert road["frame_id"] == "map" and not road["frame_locked"]
    assert entities["robot"]["frame_id"] == "base_link" and entities["robot"]["frame_locked"]
    surface, right, left, dashes = road["lines"]
    g = track.geometry
    e = 0.5 * g.yellow_width + g.lane_width + 0.5 * g.white_width
    for line, offset in ((surface, 0.0), (right, -e), (left, e)):
        assert line["type"] == 0  # line strips, along the whole road
        pts = np.array([[p["x"], p["y"]] for p in line["points"]])
        start, _ = track.centre_point(0.0, offset)
        np.testing.assert_allclose(pts[0], start, atol=1e-4)
        np.testing.assert_allclose(pts[-1], start, atol=1e-4)  # the loop closes
        # every point lies on the line's lateral offset from the road centre line
        lp = track.lane_pose(pts[:, 0], pts[:, 1], np.zeros(len(pts)))
        np.testing.assert_allclose(lp.d, offset - g.lane_offset, atol=1e-4)
    assert right["thickness"] == left["thickness"] == g.white_width
    assert dashes["type"] == 2 and len(dashes["points"]) % 2 == 0  # a line list of dashes
    n = len(np.arange(0.0, track.length, g.dash_on + g.dash_off))
    assert len(dashes["points"]) == 2 * n


def test_the_track_is_latched_to_every_new_subscriber(live: FoxgloveLive) -> None:
    track = Track.loop()
    live.track(track, 12.5)  # nobody listens yet
    assert live.messages_sent == 0
    for _ in range(2):  # each new client gets it on subscribing, with nothing published since
        with FoxgloveClient(live.url) as client:
            client.subscribe("/track")
            assert wait_until(lambda c=client: len(c.on("/track")) == 1)  # type: ignore[misc]
            (msg,) = client.on("/track")
            assert msg.timestamp_ns == 12_500_000_000
            _check_scene(msg.data, track)


def test_publishing_without_a_client_is_a_no_op(live: FoxgloveLive,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    def no_heatmap(*args: object) -> bytes:
        raise AssertionError("the heat map was encoded for nobody")

    monkeypatch.setattr(mcap_module, "_policy_png", no_heatmap)
    ctrl = Controller.from_preset("full_lap")
    result = run_experiment(ctrl, load_scenario("lap"), duration=1.0, seed=2, stream=live)
    assert len(result) == 5 and live.messages_sent == 0
    assert not any(live.subscribed(t) for t in STREAMED)


def test_a_client_that_vanishes_never_disturbs_publishing(live: FoxgloveLive) -> None:
    first = FoxgloveClient(live.url)
    first.subscribe("/command", "/camera/image")
    assert wait_until(lambda: live.subscribed("/command"))
    live.command(1.0, 0.1, 0.0)
    assert wait_until(lambda: len(first.on("/command")) == 1)
    first.drop()  # no closing handshake
    jpeg = cv2.imencode(".jpg", np.zeros((480, 640, 3), np.uint8))[1].tobytes()
    for k in range(200):  # publishing goes on while the server notices (never raises)
        live.command(2.0 + k * 0.01, 0.2, 0.1)
        live.jpeg(2.0 + k * 0.01, jpeg)
    assert wait_until(lambda: not live.subscribed("/command"))
    with FoxgloveClient(live.url) as second:  # the server still serves
        second.subscribe("/command")
        assert wait_until(lambda: live.subscribed("/command"))
        live.command(5.0, 0.3, -0.5)
        assert wait_until(lambda: len(second.on("/command")) == 1)
        assert second.on("/command")[0].data == {"t": 5.0, "v": 0.3, "omega": -0.5,
                                                 "barrier": None}


def test_a_stalled_client_is_not_waited_for() -> None:
    with FoxgloveLive("127.0.0.1", 0, backlog=8) as live, FoxgloveClient(live.url) as reader:
        reader.wait_advertised("/camera/image")
        stalled = stalled_subscriber(live.port, reader.channels["/camera/image"]["id"])
        try:
            assert wait_until(lambda: live.subscribed("/camera/image"))
            reader.subscribe("/camera/image")
            time.sleep(0.2)
            noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
            big = cv2.imencode(".jpg", noise)[1].tobytes()  # a few hundred kB
            for k in range(100):  # each call queues and returns (bench_foxglove times them)
                live.jpeg(1.0 + 0.05 * k, big)
            # the reading client is served although the stalled one never reads
            assert wait_until(lambda: len(reader.on("/camera/image")) >= 1, timeout=10)
        finally:
            stalled.close()


def test_a_new_run_never_goes_back_in_time(live: FoxgloveLive) -> None:
    with FoxgloveClient(live.url) as client:
        client.subscribe("/command")
        assert wait_until(lambda: live.subscribed("/command"))
        live.command(100.0, 0.1, 0.0)
        live.new_run()  # a run paced faster than real time ended ahead of the clock
        live.command(50.0, 0.2, 0.0)
        live.command(50.2, 0.3, 0.0)
        assert wait_until(lambda: len(client.on("/command")) == 3)
        ts = [m.timestamp_ns for m in client.on("/command")]
    assert ts[0] < ts[1] < ts[2]
    assert ts[2] - ts[1] == 200_000_000  # the run's own steps keep their spacing


def test_the_real_robot_stream_has_no_world() -> None:
    with FoxgloveLive("127.0.0.1", 0, world=False) as live, FoxgloveClient(live.url) as client:
        client.wait_advertised("/command", "/lane_pose", "/policy")
        time.sleep(0.2)
        assert not set(LIVE_TOPICS.values()) & set(client.channels)
        assert TRUTH_TOPIC not in client.channels
        with pytest.raises(ValueError, match="no world"):
            live.world_pose(1.0, 0.0, 0.0, 0.0)


def test_close_is_idempotent_and_later_records_are_dropped() -> None:
    live = FoxgloveLive("127.0.0.1", 0)
    port = live.port
    live.close()
    live.close()
    live.command(1.0, 0.0, 0.0)  # after the end of a run: no error, nothing sent
    assert live.closed and live.messages_sent == 0

    def free() -> bool:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
            return True

    assert wait_until(free)  # the server let go of its port (it stops on its own thread)


def test_a_busy_port_is_a_clear_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match=f"cannot start the Foxglove server on "
                           f"127.0.0.1:{port}"):
            FoxgloveLive("127.0.0.1", port)


@pytest.mark.parametrize(("text", "expected"), [
    ("8765", ("127.0.0.1", 8765)),
    ("0", ("127.0.0.1", 0)),
    ("127.0.0.1:0", ("127.0.0.1", 0)),
    ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("robot.local", ("robot.local", 8765)),
    ("[::1]:8766", ("::1", 8766)),
])
def test_foxglove_addresses(text: str, expected: tuple[str, int]) -> None:
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", [":8765", "host:port", "70000", "host:-1"])
def test_bad_foxglove_addresses(text: str) -> None:
    with pytest.raises(ValueError):
        parse_address(text)


def test_realtime_paces_simulated_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """The run waits for wall-clock deadlines k dt / realtime after its start (the deadlines
    are recorded instead of slept through)."""
    from fepilot.experiments import runner

    deadlines: list[float] = []
    monkeypatch.setattr(runner, "_sleep_until", deadlines.append)
    ctrl = Controller.from_preset("full_lap")
    result = run_experiment(ctrl, load_scenario("lap"), duration=1.0, seed=0, realtime=4.0)
    assert len(result) == 5
    # one deadline per step and one for the end: 0, 0.05, ..., 0.25 s after the start
    np.testing.assert_allclose(np.subtract(deadlines, deadlines[0]),
                               np.arange(6) * 0.2 / 4.0, atol=1e-12)
    with pytest.raises(ValueError, match="realtime"):
        run_experiment(ctrl, load_scenario("lap"), duration=1.0, realtime=0.0)


def _panels(node: Any) -> list[str]:
    """The panel ids of a layout's mosaic tree."""
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column")
    return _panels(node["first"]) + _panels(node["second"])


def _references(config: dict[str, Any]) -> list[str]:
    """Every message path a panel's configuration names (topics, topic.field)."""
    out = [s["value"] for s in config.get("paths", [])]
    out += list(config.get("topics", {}))
    for key in ("topicPath", "topicToRender"):
        if key in config:
            out.append(config[key])
    if "imageMode" in config:
        out.append(config["imageMode"]["imageTopic"])
    return out


def test_the_shipped_layout_shows_what_we_publish() -> None:
    import re

    from tests.support import REPO

    layout = json.loads((REPO / "docs" / "foxglove-layout.json").read_text(encoding="utf-8"))
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])  # every panel placed and configured
    kinds = {p.split("!")[0] for p in panels}
    assert {"Image", "3D", "Plot", "RawMessages", "StateTransitions"} <= kinds
    with FoxgloveLive("127.0.0.1", 0) as live:
        schemas = {t: ch.schema_name() for t, ch in live._channels.items()}
    images = [c["imageMode"]["imageTopic"] for p, c in layout["configById"].items()
              if p.startswith("Image!")]
    assert sorted(images) == ["/camera/image", "/policy/heatmap"]
    assert layout["configById"]["RawMessages!policy"]["topicPath"] == "/policy"
    assert "/track" in layout["configById"]["3D!map"]["topics"]
    seen = set()
    for panel, config in layout["configById"].items():
        for ref in _references(config):
            m = re.fullmatch(r"(/[A-Za-z0-9_/]+?)(?:\.([A-Za-z_]+)(\[:\])?)?", ref)
            assert m is not None, (panel, ref)
            topic, field = m.group(1), m.group(2)
            assert topic in schemas, (panel, ref)  # a topic we publish
            if field is not None:  # a field of its schema
                schema = {**SCHEMAS, **LIVE_SCHEMAS}[schemas[topic]]
                assert field in schema["properties"], (panel, ref)
            seen.add(topic)
    assert {"/lane_pose", "/lane_pose/truth", "/command", "/policy", "/preference",
            "/camera/image", "/track"} <= seen


def test_fan_out_forwards_every_record_to_every_sink(tmp_path: Any) -> None:
    from fepilot.live.config import LiveConfig
    from fepilot.recording.mcap import McapLog, read_messages
    from fepilot.recording.sinks import Sinks, fan_out

    assert fan_out(None, None) is None
    with McapLog(tmp_path / "a.mcap") as a, McapLog(tmp_path / "b.mcap") as b:
        assert fan_out(None, a) is a
        both = fan_out(a, None, b)
        assert isinstance(both, Sinks) and both.sinks == (a, b)
        both.lane_pose(1.0, 0.01, -0.02)
        both.lane_pose(1.0, 0.0, 0.0, topic=TRUTH_TOPIC)
        both.command(1.0, 0.1, 0.2, barrier=True)
        both.preference(1.0, "L")
        both.policy(1.0, [[0.0, 0.0], [0.1, 1.0]], [0.25, 0.75], chosen=(0.1, 1.0))
        both.env_model(1.0, (0.01, 0.0), {"theta_v": 1.0})
        both.operators(1.0, [{"name": "ann", "weight": 1.0}], ["bob"])
        both.jpeg(1.0, cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
        both.log(1.0, "hello", level="warning")
    files = [[(m.topic, m.data) for m in read_messages(tmp_path / n)] for n in ("a.mcap",
                                                                              "b.mcap")]
    assert files[0] == files[1] and len(files[0]) == 10  # with the policy's heat map
    with pytest.raises(ValueError, match="foxglove_port"):
        LiveConfig(foxglove_port=70000)
