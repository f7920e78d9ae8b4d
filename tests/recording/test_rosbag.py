"""``fepilot export``: ROS bags of a simulated run, read back with Debian's ROS 1 tools.

The ROS 1 bag is read by Debian's ``rosbag`` Python API in the system Python (a subprocess
that sees none of fepilot or its environment: what a Duckiebot's ROS would see) and by the
``rosbag info`` tool; the md5 sums are genpy's, computed from the definitions in the bag and
from the definitions fepilot ships. The ROS 2 bag is read with rosbags' reader, its CDR
decoded by hand for two types, and its MCAP variant with the mcap library.
"""

from __future__ import annotations

import base64
import csv
import functools
import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from fepilot import Controller
from fepilot.cli import main
from fepilot.experiments.output import write_run
from fepilot.experiments.runner import run_experiment
from fepilot.human.scripted import Schedule
from fepilot.recording.csvlog import RunLog, read_log
from fepilot.recording.mcap import McapLog, read_messages
from fepilot.recording.rosbag import SIM_EPOCH_S, export_rosbag, read_run
from fepilot.rover.preferences import Preference

SYSTEM_PYTHON = "/usr/bin/python3"
DATA = Path(__file__).resolve().parents[1] / "data" / "duckietown_msgs"
#: The md5 sums every ROS 1 distribution ships for these types (ROS common_msgs, std_msgs).
COMPRESSED_IMAGE_MD5 = "8f7a12909da2c9d3332d540a0977563f"
STRING_MD5 = "992ce8a1687cec8c8bd883ec73ca41d1"
ROBOT = "testbot"
TOPICS = {
    "lane_pose": f"/{ROBOT}/lane_filter_node/lane_pose",
    "car_cmd": f"/{ROBOT}/joy_mapper_node/car_cmd",
    "camera": f"/{ROBOT}/camera_node/image/compressed",
    "gesture": "/gesture_command",
}

# Runs in Debian's python3 with Debian's rosbag and genpy: every message and connection as JSON.
_READER = textwrap.dedent(r"""
    import hashlib, json, sys
    import genpy.dynamic, rosbag
    out = {"connections": [], "messages": [], "info": {}}
    with rosbag.Bag(sys.argv[1]) as bag:
        info = bag.get_type_and_topic_info()
        out["info"] = {"types": dict(info.msg_types),
                       "topics": {t: [i.msg_type, i.message_count]
                                  for t, i in info.topics.items()}}
        for c in bag._connections.values():
            cls = genpy.dynamic.generate_dynamic(c.datatype, c.msg_def)[c.datatype]
            out["connections"].append({"topic": c.topic, "type": c.datatype, "md5": c.md5sum,
                                       "genpy_md5": cls._md5sum, "msgdef": c.msg_def})
        for topic, msg, t in bag.read_messages():
            m = {"topic": topic, "t": t.to_nsec(), "type": msg._type, "md5": msg._md5sum}
            if hasattr(msg, "header"):
                m.update(seq=msg.header.seq, stamp=msg.header.stamp.to_nsec(),
                         frame_id=msg.header.frame_id)
            for f in ("d", "phi", "d_ref", "phi_ref", "curvature", "curvature_ref", "v_ref",
                      "status", "in_lane", "v", "omega", "format"):
                if hasattr(msg, f):
                    m[f] = getattr(msg, f)
            if msg._type == "duckietown_msgs/LanePose":
                m["d_phi_covariance"] = list(msg.d_phi_covariance)
                m["NORMAL"] = msg.NORMAL
            if msg._type == "sensor_msgs/CompressedImage":
                m["sha256"] = hashlib.sha256(bytes(msg.data)).hexdigest()
            if msg._type == "std_msgs/String":
                m["data"] = msg.data
            out["messages"].append(m)
    json.dump(out, sys.stdout)
""")


@functools.cache
def _debian_rosbag_reason() -> str | None:
    if not Path(SYSTEM_PYTHON).is_file():
        return f"{SYSTEM_PYTHON} not found (Debian's ROS packages live there)"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import rosbag, genpy.dynamic"],
                           capture_output=True, text=True, env=_system_env(), timeout=120)
    if probe.returncode != 0:
        return ("Debian's rosbag is not installed (apt-get install python3-rosbag): "
                + probe.stderr.strip().splitlines()[-1])
    return None


def _system_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if Path(sys.prefix) not in Path(p).parents)
    return env


def _read_with_debian(bag: Path) -> dict[str, Any]:
    reason = _debian_rosbag_reason()
    if reason is not None:
        pytest.skip(reason)
    proc = subprocess.run([SYSTEM_PYTHON, "-c", _READER, str(bag)], capture_output=True,
                          text=True, env=_system_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout))


def _f32(x: float) -> float:
    return float(np.float32(x))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s simulated lap (15 steps) driven Forward, Left, Forward: log.csv and run.mcap."""
    out = tmp_path_factory.mktemp("run")
    sched = Schedule(times=(0.0, 1.0, 2.0),
                     preferences=(Preference.FORWARD, Preference.LEFT, Preference.FORWARD))
    r = run_experiment(Controller.from_preset("full_lap"), sched, kind="lap", duration=3.0,
                       seed=5)
    write_run(r, out, figures=False, mcap=True)
    return out


@pytest.fixture(scope="module")
def log(run_dir: Path) -> dict[str, Any]:
    return read_log(run_dir / "log.csv")


@pytest.fixture(scope="module")
def jpegs(run_dir: Path) -> list[tuple[int, bytes]]:
    return [(m.log_time_ns, base64.b64decode(m.data["data"]))
            for m in read_messages(run_dir / "run.mcap") if m.topic == "/camera/image"]


@pytest.fixture(scope="module")
def ros1(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    bag = tmp_path_factory.mktemp("bag") / "run.bag"
    assert main(["export", str(run_dir), "--rosbag", str(bag), "--robot", ROBOT]) == 0
    return bag, _read_with_debian(bag)


def _changes(prefs: np.ndarray) -> list[tuple[int, str]]:
    out: list[tuple[int, str]] = []
    for k, p in enumerate(prefs):
        if not out or out[-1][1] != p:
            out.append((k, str(p)))
    return out


def _t_ns(t: float) -> int:
    return round((t + SIM_EPOCH_S) * 1e9)


# -- ROS 1, read back by Debian's rosbag ------------------------------------------------------
def test_ros1_topics_types_and_counts_as_debian_rosbag_reads_them(
        ros1: tuple[Path, dict[str, Any]], log: dict[str, Any],
        jpegs: list[tuple[int, bytes]]) -> None:
    _, got = ros1
    n = len(log["time"])
    assert n == 15 and len(jpegs) == n
    assert got["info"]["topics"] == {
        TOPICS["lane_pose"]: ["duckietown_msgs/LanePose", n],
        TOPICS["car_cmd"]: ["duckietown_msgs/Twist2DStamped", n],
        TOPICS["camera"]: ["sensor_msgs/CompressedImage", n],
        TOPICS["gesture"]: ["std_msgs/String", 3],  # F, L, F
    }


def test_ros1_md5_sums_are_genpys(ros1: tuple[Path, dict[str, Any]]) -> None:
    from fepilot.ros.messages import duckietown_msgs, sensor_msgs

    _, got = ros1
    dt = duckietown_msgs()  # genpy's classes from the shipped .msg files (Debian's genpy)
    expected = {"duckietown_msgs/LanePose": dt.LanePose._md5sum,
                "duckietown_msgs/Twist2DStamped": dt.Twist2DStamped._md5sum,
                "sensor_msgs/CompressedImage": sensor_msgs().CompressedImage._md5sum,
                "std_msgs/String": STRING_MD5}
    assert expected["sensor_msgs/CompressedImage"] == COMPRESSED_IMAGE_MD5
    assert got["info"]["types"] == expected
    for c in got["connections"]:
        # rosbags' md5 == genpy's md5 of the definition stored in the bag == genpy's md5 of ours
        assert c["md5"] == c["genpy_md5"] == expected[c["type"]], c["type"]
    std_string = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import std_msgs.msg as m; print(m.String._md5sum)"],
        capture_output=True, text=True, env=_system_env(), timeout=120)
    assert std_string.stdout.strip() == STRING_MD5  # Debian's python3-std-msgs
    for m in got["messages"]:
        assert m["md5"] == expected[m["type"]]


def test_ros1_lane_poses_and_commands_are_the_logs(
        ros1: tuple[Path, dict[str, Any]], log: dict[str, Any]) -> None:
    _, got = ros1
    poses = [m for m in got["messages"] if m["topic"] == TOPICS["lane_pose"]]
    cmds = [m for m in got["messages"] if m["topic"] == TOPICS["car_cmd"]]
    for k, (p, c) in enumerate(zip(poses, cmds, strict=True)):
        t = _t_ns(float(log["time"][k]))
        assert p["t"] == p["stamp"] == c["t"] == c["stamp"] == t
        assert p["seq"] == c["seq"] == k
        assert p["d"] == _f32(log["d"][k]) and p["phi"] == _f32(log["phi"][k])
        assert c["v"] == _f32(log["chosen_v"][k]) and c["omega"] == _f32(log["chosen_omega"][k])
        assert p["in_lane"] is True and p["status"] == p["NORMAL"] == 0
        assert p["d_ref"] == p["phi_ref"] == p["v_ref"] == p["curvature"] == 0.0
        assert p["d_phi_covariance"] == [0.0] * 4
    assert any(c["omega"] > 0.3 for c in cmds)  # the Left segment turned: real values


def test_ros1_camera_frames_are_the_mcap_jpegs(
        ros1: tuple[Path, dict[str, Any]], jpegs: list[tuple[int, bytes]]) -> None:
    _, got = ros1
    frames = [m for m in got["messages"] if m["topic"] == TOPICS["camera"]]
    assert len(frames) == len(jpegs)
    for k, (m, (t_ns, jpeg)) in enumerate(zip(frames, jpegs, strict=True)):
        assert m["t"] == m["stamp"] == t_ns + SIM_EPOCH_S * 10**9
        assert m["format"] == "jpeg" and m["frame_id"] == f"{ROBOT}/camera_optical_frame"
        assert m["seq"] == k and m["sha256"] == hashlib.sha256(jpeg).hexdigest()
    img = cv2.imdecode(np.frombuffer(jpegs[0][1], np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)


def test_ros1_gestures_are_the_preference_changes(
        ros1: tuple[Path, dict[str, Any]], log: dict[str, Any]) -> None:
    _, got = ros1
    gestures = [(m["t"], m["data"]) for m in got["messages"] if m["topic"] == TOPICS["gesture"]]
    expected = [(_t_ns(float(log["time"][k])), p) for k, p in _changes(log["preference"])]
    assert gestures == expected and [g for _, g in gestures] == ["F", "L", "F"]


def test_rosbag_info_lists_the_bag(ros1: tuple[Path, dict[str, Any]], log: dict[str, Any]
                                   ) -> None:
    import yaml

    bag, _ = ros1
    tool = shutil.which("rosbag", path=_system_env()["PATH"])
    if tool is None:
        pytest.skip("the rosbag tool is not installed (apt-get install python3-rosbag)")
    proc = subprocess.run([tool, "info", "--yaml", str(bag)], capture_output=True, text=True,
                          env=_system_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    info = yaml.safe_load(proc.stdout)
    n = len(log["time"])
    assert info["messages"] == 3 * n + 3 and info["compression"] == "none"
    assert info["start"] == pytest.approx(SIM_EPOCH_S + float(log["time"][0]))
    assert info["end"] == pytest.approx(SIM_EPOCH_S + float(log["time"][-1]))
    assert {t["topic"]: (t["type"], t["messages"]) for t in info["topics"]} == {
        TOPICS["lane_pose"]: ("duckietown_msgs/LanePose", n),
        TOPICS["car_cmd"]: ("duckietown_msgs/Twist2DStamped", n),
        TOPICS["camera"]: ("sensor_msgs/CompressedImage", n),
        TOPICS["gesture"]: ("std_msgs/String", 3)}
    assert {t["type"]: t["md5"] for t in info["types"]}["std_msgs/String"] == STRING_MD5


def test_ros1_from_log_csv_alone(run_dir: Path, log: dict[str, Any], tmp_path: Path) -> None:
    shutil.copy(run_dir / "log.csv", tmp_path / "log.csv")
    bag = tmp_path / "csv.bag"
    assert main(["export", str(tmp_path), "--rosbag", str(bag), "--robot", ROBOT]) == 0
    got = _read_with_debian(bag)
    n = len(log["time"])
    assert got["info"]["topics"] == {
        TOPICS["lane_pose"]: ["duckietown_msgs/LanePose", n],
        TOPICS["car_cmd"]: ["duckietown_msgs/Twist2DStamped", n],
        TOPICS["gesture"]: ["std_msgs/String", 3]}
    poses = [m for m in got["messages"] if m["topic"] == TOPICS["lane_pose"]]
    # log.csv has the road curvature the simulator reported; MCAP has none
    assert [p["curvature"] for p in poses] == [_f32(c) for c in log["curvature"]]
    assert [p["d"] for p in poses] == [_f32(d) for d in log["d"]]


# -- ROS 2 ------------------------------------------------------------------------------------
def _ros2_store() -> Any:
    """A ROS 2 type store with Duckietown's reference definitions (tests/data)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    for name in ("LanePose", "Twist2DStamped"):
        store.register(get_types_from_msg((DATA / f"{name}.msg").read_text(),
                                          f"duckietown_msgs/msg/{name}"))
    return store


def _cdr_string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return buf[pos + 4:pos + 4 + n - 1].decode(), pos + 4 + n


def _cdr_twist(buf: bytes) -> tuple[int, int, str, float, float]:
    """Twist2DStamped from little-endian CDR by hand: header, stamp, frame_id, v, omega."""
    assert buf[:4] == b"\x00\x01\x00\x00"
    body = buf[4:]
    sec, nsec = struct.unpack_from("<iI", body, 0)
    frame, pos = _cdr_string(body, 8)
    pos += -pos % 4
    v, w = struct.unpack_from("<ff", body, pos)
    return sec, nsec, frame, v, w


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_reads_back(run_dir: Path, log: dict[str, Any], jpegs: list[tuple[int, bytes]],
                             tmp_path: Path, storage: str) -> None:
    import yaml
    from rosbags.rosbag2 import Reader

    out = tmp_path / "run_ros2"
    assert main(["export", str(run_dir), "--ros2bag", str(out), "--robot", ROBOT,
                 "--storage", storage]) == 0
    n = len(log["time"])
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == storage and meta["message_count"] == 3 * n + 3
    assert meta["relative_file_paths"] == [f"run_ros2.{'db3' if storage == 'sqlite3' else 'mcap'}"]
    store = _ros2_store()
    with Reader(out) as reader:
        types = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert types == {
            TOPICS["lane_pose"]: ("duckietown_msgs/msg/LanePose", n),
            TOPICS["car_cmd"]: ("duckietown_msgs/msg/Twist2DStamped", n),
            TOPICS["camera"]: ("sensor_msgs/msg/CompressedImage", n),
            TOPICS["gesture"]: ("std_msgs/msg/String", 3)}
        for c in reader.connections:
            assert c.digest == store.hash_rihs01(c.msgtype)
        got: dict[str, list[tuple[int, Any, bytes]]] = {t: [] for t in TOPICS.values()}
        for conn, t, raw in reader.messages():
            got[conn.topic].append((t, store.deserialize_cdr(raw, conn.msgtype), bytes(raw)))
    for k, ((tp, pose, _), (tc, cmd, raw)) in enumerate(
            zip(got[TOPICS["lane_pose"]], got[TOPICS["car_cmd"]], strict=True)):
        t = _t_ns(float(log["time"][k]))
        assert tp == tc == t
        assert pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec == t
        assert float(pose.d) == _f32(log["d"][k]) and float(pose.phi) == _f32(log["phi"][k])
        assert pose.in_lane and pose.status == 0
        sec, nsec, frame, v, w = _cdr_twist(raw)
        assert sec * 10**9 + nsec == t and frame == ""
        assert v == float(cmd.v) == _f32(log["chosen_v"][k])
        assert w == float(cmd.omega) == _f32(log["chosen_omega"][k])
    frames = got[TOPICS["camera"]]
    assert [bytes(m.data) for _, m, _ in frames] == [j for _, j in jpegs]
    assert {m.format for _, m, _ in frames} == {"jpeg"}
    gestures = [(t, _cdr_string(raw[4:], 0)[0]) for t, _, raw in got[TOPICS["gesture"]]]
    assert gestures == [(_t_ns(float(log["time"][k])), p) for k, p in _changes(log["preference"])]


def test_ros2_mcap_storage_opens_with_the_mcap_library(run_dir: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    out = tmp_path / "bag"
    export_rosbag(run_dir, out, ros_version=2, robot=ROBOT, storage="mcap", images=False)
    files = list(out.glob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {s.id: s for s in summary.schemas.values()}
    channels = {c.topic: (schemas[c.schema_id].name, schemas[c.schema_id].encoding,
                          c.message_encoding) for c in summary.channels.values()}
    assert channels == {
        TOPICS["lane_pose"]: ("duckietown_msgs/msg/LanePose", "ros2msg", "cdr"),
        TOPICS["car_cmd"]: ("duckietown_msgs/msg/Twist2DStamped", "ros2msg", "cdr"),
        TOPICS["gesture"]: ("std_msgs/msg/String", "ros2msg", "cdr")}


# -- choices and errors -----------------------------------------------------------------------
def _csv_run(path: Path, rows: list[dict[str, Any]]) -> None:
    with RunLog(path / "log.csv") as log:
        for row in rows:
            log.write(row)


def _rows(n: int, t0: float = 0.0) -> list[dict[str, Any]]:
    return [{"time": t0 + 0.2 * k, "step": k, "d": 0.01 * k, "phi": -0.02 * k, "chosen_v": 0.1,
             "chosen_omega": 0.05 * k, "barrier": 0, "preference": "F" if k < 3 else "R"}
            for k in range(n)]


def test_nan_poses_and_malformed_rows_are_skipped_and_counted(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = _rows(6)
    rows[2]["d"] = float("nan")  # no estimate: written as an empty cell
    _csv_run(tmp_path, rows)
    header = (tmp_path / "log.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
    with open(tmp_path / "log.csv", "a", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        bad = dict.fromkeys(header, "")
        w.writerow([{**bad, "time": "1.2", "d": "abc", "phi": "0", "chosen_v": "0",
                     "chosen_omega": "0"}[c] for c in header])  # not a number
        w.writerow([{**bad, "time": "1.4", "d": "0", "phi": "0", "chosen_v": "0",
                     "chosen_omega": "0", "preference": "jump"}[c] for c in header])
        fh.write("1.6,8,0.01\n")  # cut short mid-row
    samples = read_run(tmp_path)
    assert (samples.malformed_rows, samples.skipped_poses, samples.skipped_commands) == (3, 1, 0)
    assert [p.t_ns for p in samples.poses] == [round(t * 1e9) for t in (0.0, 0.2, 0.6, 0.8, 1.0)]
    assert len(samples.commands) == 6
    assert [g.symbol for g in samples.gestures] == ["F", "R"]
    bag = tmp_path / "out.bag"
    assert main(["export", str(tmp_path), "--rosbag", str(bag)]) == 0
    text = capsys.readouterr().out
    assert "3 unreadable log.csv rows, 1 non-finite or unknown lane poses" in text
    got = _read_with_debian(bag)
    assert got["info"]["topics"]["/duckiebot/lane_filter_node/lane_pose"] == [
        "duckietown_msgs/LanePose", 5]
    assert got["info"]["topics"]["/duckiebot/joy_mapper_node/car_cmd"] == [
        "duckietown_msgs/Twist2DStamped", 6]


def test_mcap_nan_poses_are_skipped(tmp_path: Path) -> None:
    with McapLog(tmp_path / "run.mcap") as m:
        for k in range(4):
            m.lane_pose(0.2 * k, float("nan") if k == 1 else 0.01, 0.0)
            m.preference(0.2 * k, "F")
            m.command(0.2 * k, 0.1, 0.0)
    e = export_rosbag(tmp_path, tmp_path / "out.bag")
    assert e.samples.skipped_poses == 1
    assert e.topics["/duckiebot/lane_filter_node/lane_pose"] == ("duckietown_msgs/LanePose", 3)
    assert e.topics["/gesture_command"] == ("std_msgs/String", 1)


def test_wall_clock_runs_keep_their_times_and_epoch_overrides(tmp_path: Path) -> None:
    _csv_run(tmp_path, _rows(3, t0=1_750_000_000.0))
    e = export_rosbag(tmp_path, tmp_path / "a.bag")
    assert e.offset_s == 0.0 and e.start_ns == 1_750_000_000 * 10**9
    e = export_rosbag(tmp_path, tmp_path / "b.bag", epoch_s=-1_000_000_000.0)
    assert e.start_ns == 750_000_000 * 10**9


def test_wall_clock_mcap_times_are_kept_to_the_nanosecond(tmp_path: Path) -> None:
    t0 = 1_750_000_000.123457
    with McapLog(tmp_path / "run.mcap") as m:
        m.lane_pose(t0, 0.01, 0.0)
        m.command(t0 + 0.2, 0.1, 0.0)
    want = [msg.log_time_ns for msg in read_messages(tmp_path / "run.mcap")]
    e = export_rosbag(tmp_path, tmp_path / "out.bag")
    assert e.offset_s == 0.0 and (e.start_ns, e.end_ns) == (want[0], want[1])
    got = _read_with_debian(tmp_path / "out.bag")
    assert [(m["t"], m["stamp"]) for m in got["messages"]] == [(t, t) for t in want]


def test_no_images_leaves_the_camera_out(run_dir: Path, tmp_path: Path) -> None:
    e = export_rosbag(run_dir, tmp_path / "x.bag", images=False)
    assert "/duckiebot/camera_node/image/compressed" not in e.topics
    assert len(e.topics) == 3


def test_existing_output_is_refused_unless_forced(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"keep me")
    assert main(["export", str(run_dir), "--rosbag", str(bag), "--no-images"]) == 2
    assert "exists already" in capsys.readouterr().err and bag.read_bytes() == b"keep me"
    assert main(["export", str(run_dir), "--rosbag", str(bag), "--no-images", "--force"]) == 0
    assert bag.read_bytes().startswith(b"#ROSBAG V2.0\n")
    folder = tmp_path / "notabag"
    folder.mkdir()
    (folder / "precious.txt").write_text("data")
    assert main(["export", str(run_dir), "--ros2bag", str(folder), "--force"]) == 2
    assert "not a ROS 2 bag folder" in capsys.readouterr().err
    assert (folder / "precious.txt").read_text() == "data"
    ros2 = tmp_path / "ros2"
    assert main(["export", str(run_dir), "--ros2bag", str(ros2), "--no-images"]) == 0
    assert main(["export", str(run_dir), "--ros2bag", str(ros2), "--no-images"]) == 2
    assert main(["export", str(run_dir), "--ros2bag", str(ros2), "--no-images", "--force"]) == 0
    assert sorted(p.name for p in ros2.iterdir()) == ["metadata.yaml", "ros2.db3"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial left


@pytest.mark.parametrize(("setup", "message"), [
    ("missing", "run folder not found"),
    ("empty", "no run.mcap or log.csv"),
    ("no_column", "no column 'chosen_v'"),
    ("not_mcap", "not a readable MCAP file"),
    ("bad_robot", "not a valid ROS name"),
])
def test_errors_are_clear(tmp_path: Path, capsys: pytest.CaptureFixture[str], setup: str,
                          message: str) -> None:
    run = tmp_path / "run"
    args = ["--rosbag", str(tmp_path / "out.bag")]
    if setup != "missing":
        run.mkdir()
    if setup == "no_column":
        (run / "log.csv").write_text("time,d,phi\n0,0,0\n")
    elif setup == "not_mcap":
        (run / "run.mcap").write_bytes(b"this is no mcap file at all")
    elif setup == "bad_robot":
        _csv_run(run, _rows(2))
        args += ["--robot", "9lives"]
    assert main(["export", str(run), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fepilot export: error:") and message in err
    assert not (tmp_path / "out.bag").exists()


def test_without_rosbags_the_cli_says_what_to_install(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    _csv_run(tmp_path, _rows(2))
    monkeypatch.setitem(sys.modules, "rosbags.typesys", None)  # import fails as if absent
    assert main(["export", str(tmp_path), "--rosbag", str(tmp_path / "o.bag")]) == 3
    err = capsys.readouterr().err
    assert "pip install 'fepilot[rosbag]'" in err and not (tmp_path / "o.bag").exists()


def test_output_and_robot_are_required_choices(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["export", "runs/x"])
    assert exc.value.code == 2 and "--rosbag" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "runs/x", "--rosbag", "a.bag", "--ros2bag", "b"])
