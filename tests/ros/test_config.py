"""The ROS node's configuration: names, validation, and the safety rules it hands to the loop."""

from __future__ import annotations

import pytest

from fepilot.drive.config import DriveConfig
from fepilot.drive.loop import Step
from fepilot.ros.config import LED_BARRIER, LED_NORMAL, LedIndicator, NodeConfig
from fepilot.rover.preferences import Preference


def test_topics_follow_the_duckietown_names() -> None:
    c = NodeConfig(robot="duckie7")
    assert c.lane_pose_topic == "/duckie7/lane_filter_node/lane_pose"
    assert c.car_cmd_topic == "/duckie7/joy_mapper_node/car_cmd"
    assert c.led_topic == "/duckie7/led_emitter_node/led_pattern"
    assert c.gesture_topic == "/gesture_command"
    assert c.camera_topic == "/duckie7/camera_node/image/compressed"
    assert c.perception == "lane-filter"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"robot": "7up"}, "robot name"),
        ({"robot": "a/b"}, "robot name"),
        ({"robot": "bot", "pose_timeout_s": 0.0}, "pose_timeout_s"),
        ({"robot": "bot", "pose_timeout_s": float("nan")}, "pose_timeout_s"),
        ({"robot": "bot", "safe_mode": "panic"}, "safe_mode"),
        ({"robot": "bot", "shutdown_stops": 0}, "shutdown_stops"),
        ({"robot": "bot", "gesture_topic": "no spaces"}, "gesture_topic"),
        ({"robot": "bot", "perception": "lidar"}, "perception"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NodeConfig(**kwargs)  # type: ignore[arg-type]


def test_config_rejects_unknown_keys() -> None:
    with pytest.raises(TypeError, match="pose_timeout"):
        NodeConfig(robot="bot", pose_timeout=1.0)  # type: ignore[call-arg]


def test_drive_config_carries_the_node_safety_rules() -> None:
    c = NodeConfig(robot="bot", pose_timeout_s=0.3, d_limit_m=0.2, shutdown_stops=3)
    d = c.drive_config(learn="off")
    assert isinstance(d, DriveConfig)
    assert (d.pose_timeout_s, d.d_limit_m, d.shutdown_stops, d.learn) == (0.3, 0.2, 3, "off")


def test_leds_follow_the_barrier() -> None:
    led = LedIndicator()

    def step(barrier: bool) -> Step:
        return Step(0.0, 0, 0.1, 0.0, Preference.FORWARD, barrier, "control")

    assert led.change(step(False)) == LED_NORMAL and led.change(step(False)) is None
    assert led.change(step(True)) == LED_BARRIER and led.change(step(True)) is None
    assert led.change(step(False)) == LED_NORMAL
