"""duckietown_msgs classes: md5 sums recomputed from the ROS definition, round trips."""

from __future__ import annotations

import hashlib
import io
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from fepilot.ros.messages import MESSAGE_NAMES, MSG_DIR, SENSOR_MESSAGE_NAMES
from fepilot.ros.rosenv import RosUnavailableError, import_ros_module, ros_available

_BUILTINS = {"bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
             "float32", "float64", "string", "time", "duration", "byte", "char"}

# std_msgs definitions (the fields of std_msgs/Header.msg and ColorRGBA.msg, comments dropped).
_STD = {"std_msgs/Header": "uint32 seq\ntime stamp\nstring frame_id\n",
        "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n"}


def _md5(text: str, package: str, known: dict[str, str]) -> str:
    """ROS 1's md5 of a .msg text: the canonical text (constants first as ``type NAME=value``,
    then fields as ``type name``, each non-builtin type replaced by its own md5, array brackets
    dropped), hashed."""
    constants, fields = [], []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        ftype, rest = line.split(None, 1)
        if "=" in rest:
            name, value = rest.split("=", 1)
            constants.append(f"{ftype} {name.strip()}={value.strip()}")
            continue
        base = re.sub(r"\[\d*\]$", "", ftype)
        if base in _BUILTINS:
            fields.append(f"{ftype} {rest.strip()}")
        else:
            full = "std_msgs/Header" if base == "Header" else (
                base if "/" in base else f"{package}/{base}")
            fields.append(f"{known[full]} {rest.strip()}")
    return hashlib.md5("\n".join(constants + fields).encode()).hexdigest()


def _expected() -> dict[str, str]:
    known = {name: _md5(text, "std_msgs", {}) for name, text in _STD.items()}
    for name in MESSAGE_NAMES:
        text = (MSG_DIR / f"{name}.msg").read_text()
        known[f"duckietown_msgs/{name}"] = _md5(text, "duckietown_msgs", known)
    return known


#: The md5 sum every ROS 1 distribution ships for sensor_msgs/CompressedImage.
COMPRESSED_IMAGE_MD5 = "8f7a12909da2c9d3332d540a0977563f"


def test_shipped_compressed_image_has_the_published_md5() -> None:
    known = _expected()
    text = (MSG_DIR / "CompressedImage.msg").read_text()
    assert _md5(text, "sensor_msgs", known) == COMPRESSED_IMAGE_MD5
    assert SENSOR_MESSAGE_NAMES == ("CompressedImage", "Range")


def test_shipped_range_has_the_md5_of_an_independent_type_store() -> None:
    """sensor_msgs/Range (the time-of-flight topic): our md5 of the shipped text against the
    ROS 1 md5 the ``rosbags`` type store computes from its own copy of the definition."""
    from rosbags.typesys import Stores, get_typestore

    _, md5 = get_typestore(Stores.ROS1_NOETIC).generate_msgdef("sensor_msgs/msg/Range")
    assert _md5((MSG_DIR / "Range.msg").read_text(), "sensor_msgs", _expected()) == md5


def test_independent_md5_reproduces_the_published_std_msgs_sums() -> None:
    known = _expected()
    # The md5 sums every ROS 1 distribution ships for these two std_msgs types.
    assert known["std_msgs/Header"] == "2176decaecbce78abc3b96ef049fabed"
    assert known["std_msgs/ColorRGBA"] == "a29a96539573343b1310c73607334b00"


#: Duckietown's published definitions (dt-ros-commons; origin and licence in SOURCE.md there).
REFERENCE_DIR = Path(__file__).resolve().parents[1] / "data" / "duckietown_msgs"


def test_shipped_msg_files_are_the_reference_definitions() -> None:
    ref = REFERENCE_DIR
    assert (ref / "SOURCE.md").is_file()
    for name in MESSAGE_NAMES:
        assert (MSG_DIR / f"{name}.msg").read_bytes() == (ref / f"{name}.msg").read_bytes()


_skip_without_ros = pytest.mark.skipif(
    not ros_available(), reason="ROS (rospy/genpy/genmsg) is not installed: apt-get install "
    "python3-rospy python3-genpy python3-genmsg python3-std-msgs")


def requires_genpy(fn: Callable[[], None]) -> Any:
    """Mark a test as needing ROS's genpy (skipped only where ROS is not installed)."""
    return pytest.mark.ros(_skip_without_ros(fn))


@requires_genpy
def test_generated_classes_have_the_ros_md5_sums() -> None:
    from fepilot.ros.messages import duckietown_msgs

    msgs = duckietown_msgs()
    expected = _expected()
    for name in MESSAGE_NAMES:
        cls = getattr(msgs, name)
        assert cls._type == f"duckietown_msgs/{name}"
        assert cls._md5sum == expected[f"duckietown_msgs/{name}"], name
    std = import_ros_module("std_msgs.msg")
    assert std.Header._md5sum == expected["std_msgs/Header"]


@requires_genpy
def test_compressed_image_class_round_trip() -> None:
    from fepilot.ros.messages import sensor_msgs

    CompressedImage = sensor_msgs().CompressedImage
    assert CompressedImage._type == "sensor_msgs/CompressedImage"
    assert CompressedImage._md5sum == COMPRESSED_IMAGE_MD5
    msg = CompressedImage(format="jpeg", data=b"\xff\xd8\xff\xe0jpeg")
    msg.header.stamp.secs, msg.header.stamp.nsecs = 12, 345
    buf = io.BytesIO()
    msg.serialize(buf)
    back = CompressedImage().deserialize(buf.getvalue())
    assert back.format == "jpeg" and back.data == b"\xff\xd8\xff\xe0jpeg"
    assert (back.header.stamp.secs, back.header.stamp.nsecs) == (12, 345)


@requires_genpy
def test_lane_pose_serialization_round_trip() -> None:
    import struct

    from fepilot.ros.messages import duckietown_msgs

    LanePose = duckietown_msgs().LanePose
    msg = LanePose(d=0.05, phi=-0.25, in_lane=True, status=LanePose.ERROR)
    msg.header.frame_id = "lane"
    msg.d_phi_covariance = [1.0, 0.0, 0.0, 2.0]
    buf = io.BytesIO()
    msg.serialize(buf)
    wire = buf.getvalue()
    # Wire layout: header (seq, secs, nsecs, len + "lane"), then d as little-endian float32.
    assert struct.unpack_from("<I", wire, 12)[0] == 4 and wire[16:20] == b"lane"
    assert struct.unpack_from("<f", wire, 20)[0] == pytest.approx(0.05, rel=1e-7)
    back = LanePose().deserialize(wire)
    assert back.d == pytest.approx(0.05, rel=1e-7) and back.phi == pytest.approx(-0.25)
    assert back.status == 1 and back.in_lane is True
    assert list(back.d_phi_covariance) == [1.0, 0.0, 0.0, 2.0]


def test_missing_ros_module_gives_a_clear_error() -> None:
    with pytest.raises(RosUnavailableError, match="python3-rospy"):
        import_ros_module("no_such_ros_module_xyz")
