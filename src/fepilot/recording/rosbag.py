"""A recorded run as a ROS 1 bag or a ROS 2 bag, with Duckietown's message types and topics.

A run folder's ``run.mcap`` (preferred: it has the camera frames) or ``log.csv`` becomes, for a
robot NAME, the topics a Duckiebot running fepilot's node would have recorded:

- ``/NAME/lane_filter_node/lane_pose``, ``duckietown_msgs/LanePose``: the pose the controller
  saw (``status`` NORMAL, ``in_lane`` true, ``curvature`` from ``log.csv`` where it has one);
- ``/NAME/joy_mapper_node/car_cmd``, ``duckietown_msgs/Twist2DStamped``: the command (v, omega);
- ``/NAME/camera_node/image/compressed``, ``sensor_msgs/CompressedImage``: the camera's JPEG
  frames (MCAP only), ``format`` "jpeg", frame id ``NAME/camera_optical_frame``;
- ``/gesture_command``, ``std_msgs/String``: the preference symbol (F, L, R, S, none).

The topic names are :class:`fepilot.ros.config.NodeConfig`'s, so the bag replays into the node.
The Duckietown types are registered in ``rosbags``' type store from the ``.msg`` files shipped in
``fepilot/ros/msg/`` (the node's own definitions); ``sensor_msgs`` and ``std_msgs`` come from
the type store itself. ROS 1 connections carry the message definition and the ROS 1 md5 sum that
``rosbags`` computes (the same as genpy's: the tests check it with Debian's rosbag).

What is left out: a lane pose that is not finite (a step without an estimate: Duckietown's lane
filter never publishes NaN) and a non-finite command are skipped and counted; a ``log.csv`` row
that cannot be read (wrong number of cells, a number that is not one, an unknown preference: a
run cut short mid-row) is skipped and counted too. The preference is published on
``/gesture_command`` when it changes (and at the start), as the gesture program sends it.

Time: a run on the simulator's clock (times from 0 s) is shifted to :data:`SIM_EPOCH_S`, so the
export is reproducible and ROS tools see plausible dates; a run on wall time (``fepilot ros``,
times after 2001) keeps its times. Header stamps equal the bag's record times.

Needs the optional ``rosbags`` package (``pip install 'fepilot[rosbag]'``).
"""

from __future__ import annotations

import base64
import csv
import math
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from fepilot.recording.mcap import TOPICS, read_messages
from fepilot.ros.config import NodeConfig
from fepilot.ros.messages import MSG_DIR

__all__ = ["DUCKIETOWN_TYPES", "MSGTYPES", "SIM_EPOCH_S", "STORAGES", "BagExport", "Command",
           "Frame", "Gesture", "Pose", "RosbagsUnavailableError", "RunSamples", "bag_topics",
           "export_rosbag", "read_run", "write_bag"]

#: Start time (s since the epoch: 2023-11-14 22:13:20 UTC) given to runs on the simulator clock.
SIM_EPOCH_S: int = 1_700_000_000
#: Run times at or after this (s, 2001-09-09) are taken to be wall time and kept as they are.
_WALL_CLOCK_S = 1e9
#: The kind of each exported topic and its ROS message type (rosbags' names).
MSGTYPES: dict[str, str] = {
    "lane_pose": "duckietown_msgs/msg/LanePose",
    "car_cmd": "duckietown_msgs/msg/Twist2DStamped",
    "camera": "sensor_msgs/msg/CompressedImage",
    "gesture": "std_msgs/msg/String",
}
#: The duckietown_msgs definitions registered from ``fepilot/ros/msg/``.
DUCKIETOWN_TYPES: tuple[str, ...] = ("LanePose", "Twist2DStamped")
#: ROS 2 storage plugins: sqlite3 (every ROS 2 distribution's reader) or mcap (the default
#: since Iron).
STORAGES: tuple[str, ...] = ("sqlite3", "mcap")
_ROSBAG2_VERSION: Literal[8] = 8
_CSV_REQUIRED: tuple[str, ...] = ("time", "d", "phi", "chosen_v", "chosen_omega")
_INSTALL_HINT = ("the 'rosbags' package is needed to write ROS bags: "
                 "pip install 'fepilot[rosbag]' (or pip install 'rosbags>=0.11,<0.12')")


class RosbagsUnavailableError(RuntimeError):
    """Raised when the optional ``rosbags`` package cannot be imported."""


class Pose(NamedTuple):
    """A lane pose: time (ns, run clock), d (m), phi (rad), road curvature (1/m, 0 unknown)."""

    t_ns: int
    d: float
    phi: float
    curvature: float


class Command(NamedTuple):
    """A command sent to the robot: time (ns, run clock), v (m/s), omega (rad/s)."""

    t_ns: int
    v: float
    omega: float


class Gesture(NamedTuple):
    """A change of the preference in force: time (ns, run clock) and its wire symbol (F, L, R, S,
    none)."""

    t_ns: int
    symbol: str


class Frame(NamedTuple):
    """A camera frame: time (ns, run clock) and its JPEG bytes."""

    t_ns: int
    jpeg: bytes


@dataclass(frozen=True)
class RunSamples:
    """What a run folder holds that a Duckiebot would have published, in time order.

    Attributes
    ----------
    source : Path
        The file read (``run.mcap`` or ``log.csv``).
    poses, commands, gestures, frames : tuple
        The finite lane poses, finite commands, preference changes and camera frames.
    malformed_rows : int
        ``log.csv`` rows skipped as unreadable (0 for MCAP).
    skipped_poses : int
        Lane poses skipped as non-finite or unknown.
    skipped_commands : int
        Commands skipped as non-finite.
    """

    source: Path
    poses: tuple[Pose, ...]
    commands: tuple[Command, ...]
    gestures: tuple[Gesture, ...]
    frames: tuple[Frame, ...] = ()
    malformed_rows: int = 0
    skipped_poses: int = 0
    skipped_commands: int = 0

    def times_ns(self) -> list[int]:
        """Every sample's time (ns, run clock)."""
        return [s.t_ns for group in (self.poses, self.commands, self.gestures, self.frames)
                for s in group]


@dataclass(frozen=True)
class BagExport:
    """What :func:`write_bag` wrote.

    Attributes
    ----------
    path : Path
        The bag file (ROS 1) or directory (ROS 2).
    ros_version : int
        1 or 2.
    topics : dict
        Topic -> (message type, message count), for the topics written.
    start_ns, end_ns : int
        First and last record time (ns since the epoch; 0 for an empty bag).
    offset_s : float
        What was added to the run's times (s).
    samples : RunSamples
        The samples exported (with the skip counts).
    storage : str
        ROS 2 storage plugin (``""`` for ROS 1).
    """

    path: Path
    ros_version: int
    topics: dict[str, tuple[str, int]]
    start_ns: int
    end_ns: int
    offset_s: float
    samples: RunSamples = field(repr=False)
    storage: str = ""


def bag_topics(robot: str) -> dict[str, str]:
    """The topic of each kind in :data:`MSGTYPES` for robot ``robot`` (the node's names).

    Raises
    ------
    ValueError
        If ``robot`` is not a valid ROS name.
    """
    cfg = NodeConfig(robot=robot)
    return {"lane_pose": cfg.lane_pose_topic, "car_cmd": cfg.car_cmd_topic,
            "camera": cfg.camera_topic, "gesture": cfg.gesture_topic}


# -- reading a run ---------------------------------------------------------------------------
def read_run(run: str | Path, *, images: bool = True) -> RunSamples:
    """The samples of a run folder (its ``run.mcap`` if present, else its ``log.csv``), or of
    one such file.

    Parameters
    ----------
    run
        A run folder, or a ``.mcap`` / ``.csv`` file.
    images
        Read the camera frames (MCAP only; ``log.csv`` has none).

    Raises
    ------
    FileNotFoundError
        If ``run`` does not exist or a folder holds neither file.
    ValueError
        If the file is not a fepilot log (a CSV without the needed columns, an MCAP file
        without lane poses or commands, or not MCAP at all).
    """
    p = Path(run)
    if p.is_dir():
        if (p / "run.mcap").is_file():
            p = p / "run.mcap"
        elif (p / "log.csv").is_file():
            p = p / "log.csv"
        else:
            raise FileNotFoundError(f"{run}: no run.mcap or log.csv in this folder")
    elif not p.exists():
        raise FileNotFoundError(f"run folder not found: {run}")
    suffix = p.suffix.lower()
    if suffix == ".mcap":
        return _from_mcap(p, images)
    if suffix == ".csv":
        return _from_csv(p)
    raise ValueError(f"{run}: expected a run folder, a run.mcap or a log.csv")


def _finite(*xs: float | None) -> bool:
    return all(x is not None and math.isfinite(x) for x in xs)


#: The first bytes of every MCAP file.
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _from_mcap(path: Path, images: bool) -> RunSamples:
    with open(path, "rb") as fh:
        if fh.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            raise ValueError(f"{path}: not a readable MCAP file (no MCAP magic)")
    poses: list[Pose] = []
    commands: list[Command] = []
    gestures: list[Gesture] = []
    frames: list[Frame] = []
    skipped_poses = skipped_commands = 0
    last = None
    for m in read_messages(path):
        t = m.log_time_ns
        if m.topic == TOPICS["lane_pose"]:
            d, phi = m.data.get("d"), m.data.get("phi")
            if _finite(d, phi):
                poses.append(Pose(t, float(d), float(phi), 0.0))  # type: ignore[arg-type]
            else:
                skipped_poses += 1
        elif m.topic == TOPICS["command"]:
            v, w = m.data.get("v"), m.data.get("omega")
            if _finite(v, w):
                commands.append(Command(t, float(v), float(w)))  # type: ignore[arg-type]
            else:
                skipped_commands += 1
        elif m.topic == TOPICS["preference"]:
            symbol = str(m.data.get("preference"))
            if symbol != last:
                gestures.append(Gesture(t, symbol))
                last = symbol
        elif (images and m.topic == TOPICS["image"]
              and m.data.get("format") == "jpeg"):
            frames.append(Frame(t, base64.b64decode(m.data["data"])))
    if not poses and not commands and not skipped_poses and not skipped_commands:
        raise ValueError(f"{path}: no {TOPICS['lane_pose']} or {TOPICS['command']} messages "
                         "(not a fepilot MCAP run?)")
    return RunSamples(path, tuple(poses), tuple(commands), tuple(gestures), tuple(frames),
                      0, skipped_poses, skipped_commands)


def _number(cell: str) -> float:
    """A CSV cell as a number: empty is NaN; text that is no number raises ValueError."""
    return math.nan if cell.strip() == "" else float(cell)


def _from_csv(path: Path) -> RunSamples:
    from fepilot.rover.preferences import Preference

    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path}: empty file (not a fepilot log.csv)")
        missing = [c for c in _CSV_REQUIRED if c not in header]
        if missing:
            raise ValueError(f"{path}: not a fepilot log.csv (no column {missing[0]!r})")
        col = {name: j for j, name in enumerate(header)}
        poses: list[Pose] = []
        commands: list[Command] = []
        gestures: list[Gesture] = []
        malformed = skipped_poses = skipped_commands = 0
        last = None
        for row in reader:
            if not row:
                continue
            try:
                if len(row) != len(header):
                    raise ValueError("wrong number of cells")
                t_s = float(row[col["time"]])
                if not math.isfinite(t_s):
                    raise ValueError("no time")
                t = round(t_s * 1e9)
                d, phi = _number(row[col["d"]]), _number(row[col["phi"]])
                v, w = _number(row[col["chosen_v"]]), _number(row[col["chosen_omega"]])
                kappa = _number(row[col["curvature"]]) if "curvature" in col else 0.0
                known = _number(row[col["known"]]) if "known" in col else 1.0
                symbol = (Preference.parse(row[col["preference"]]).value
                          if "preference" in col else None)
            except ValueError:
                malformed += 1
                continue
            if _finite(d, phi) and known != 0:
                poses.append(Pose(t, d, phi, kappa if math.isfinite(kappa) else 0.0))
            else:
                skipped_poses += 1
            if _finite(v, w):
                commands.append(Command(t, v, w))
            else:
                skipped_commands += 1
            if symbol is not None and symbol != last:
                gestures.append(Gesture(t, symbol))
                last = symbol
    return RunSamples(path, tuple(poses), tuple(commands), tuple(gestures), (), malformed,
                      skipped_poses, skipped_commands)


# -- writing a bag ---------------------------------------------------------------------------
def _typestore(ros_version: int) -> Any:
    """A rosbags type store of ROS 1 Noetic or ROS 2 Humble, with the Duckietown types."""
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError as exc:
        raise RosbagsUnavailableError(f"{_INSTALL_HINT} ({exc})") from exc
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name in DUCKIETOWN_TYPES:
        text = (MSG_DIR / f"{name}.msg").read_text(encoding="utf-8")
        types.update(get_types_from_msg(text, f"duckietown_msgs/msg/{name}"))
    store.register(types)
    return store


def _time_offset_ns(samples: RunSamples, epoch_s: float | None) -> int:
    if epoch_s is not None:
        if not math.isfinite(epoch_s):
            raise ValueError(f"epoch must be a finite number of seconds, got {epoch_s!r}")
        return round(epoch_s * 1e9)
    times = samples.times_ns()
    return 0 if times and min(times) >= _WALL_CLOCK_S * 1e9 else SIM_EPOCH_S * 10**9


def _builders(store: Any, ros_version: int, robot: str
              ) -> dict[str, Callable[[Any, int, int], Any]]:
    """Per kind, a function (sample, seq, t_ns) -> the rosbags message object."""
    types = store.types
    Time = types["builtin_interfaces/msg/Time"]
    Header = types["std_msgs/msg/Header"]
    LanePose, Twist = types[MSGTYPES["lane_pose"]], types[MSGTYPES["car_cmd"]]
    Image, String = types[MSGTYPES["camera"]], types[MSGTYPES["gesture"]]

    def header(seq: int, t_ns: int, frame_id: str = "") -> Any:
        stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        if ros_version == 1:
            return Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return Header(stamp=stamp, frame_id=frame_id)

    def lane_pose(s: Pose, seq: int, t_ns: int) -> Any:
        return LanePose(header=header(seq, t_ns), d=s.d, d_ref=0.0, phi=s.phi, phi_ref=0.0,
                        d_phi_covariance=np.zeros(4, dtype=np.float32), curvature=s.curvature,
                        curvature_ref=0.0, v_ref=0.0, status=LanePose.NORMAL, in_lane=True)

    def car_cmd(s: Command, seq: int, t_ns: int) -> Any:
        return Twist(header=header(seq, t_ns), v=s.v, omega=s.omega)

    def camera(s: Frame, seq: int, t_ns: int) -> Any:
        return Image(header=header(seq, t_ns, f"{robot}/camera_optical_frame"), format="jpeg",
                     data=np.frombuffer(s.jpeg, dtype=np.uint8))

    def gesture(s: Gesture, seq: int, t_ns: int) -> Any:
        return String(data=s.symbol)

    return {"lane_pose": lane_pose, "car_cmd": car_cmd, "camera": camera, "gesture": gesture}


def _records(samples: RunSamples, offset_ns: int) -> list[tuple[int, str, Any]]:
    """Every sample as (t_ns, kind, sample), sorted by time (stable within a time)."""
    groups: Iterable[tuple[str, tuple[Any, ...]]] = (
        ("lane_pose", samples.poses), ("car_cmd", samples.commands),
        ("camera", samples.frames), ("gesture", samples.gestures))
    out: list[tuple[int, str, Any]] = []
    for kind, group in groups:
        for s in group:
            t_ns = s.t_ns + offset_ns
            if not 0 <= t_ns < 2**32 * 10**9:
                raise ValueError(f"time {s.t_ns * 1e-9} s + offset {offset_ns * 1e-9} s is "
                                 "outside ROS time (1970 to 2106): pass another --epoch")
            out.append((t_ns, kind, s))
    out.sort(key=lambda r: r[0])
    return out


def _claim(out: Path, force: bool, ros_version: int) -> None:
    """Refuse an existing output unless ``force``; with ``force`` remove a previous bag."""
    if not (out.exists() or out.is_symlink()):
        if not out.parent.is_dir():
            raise FileNotFoundError(f"output folder not found: {out.parent}")
        return
    if not force:
        raise FileExistsError(f"{out} exists already (pass --force to overwrite it)")
    if ros_version == 1:
        if out.is_dir():
            raise FileExistsError(f"{out} is a folder, not a bag file: not overwritten")
        out.unlink()
    elif out.is_dir() and (not any(out.iterdir()) or (out / "metadata.yaml").is_file()):
        shutil.rmtree(out)  # an empty folder or a previous rosbag2 bag
    else:
        raise FileExistsError(f"{out} is not a ROS 2 bag folder (no metadata.yaml): "
                              "not overwritten")


def write_bag(
    samples: RunSamples,
    out: str | Path,
    *,
    ros_version: int = 1,
    robot: str = "duckiebot",
    epoch_s: float | None = None,
    storage: str = "sqlite3",
    force: bool = False,
) -> BagExport:
    """Write ``samples`` as a ROS 1 bag file or a ROS 2 bag folder.

    Parameters
    ----------
    samples
        From :func:`read_run`.
    out
        The ``.bag`` file (ROS 1) or the bag folder (ROS 2) to create.
    ros_version
        1 (rosbag 2.0 format, ROS 1 serialization) or 2 (rosbag2, CDR serialization).
    robot
        The Duckiebot's name: the namespace of the topics (:func:`bag_topics`).
    epoch_s
        Seconds added to the run's times; default :data:`SIM_EPOCH_S` for a run on the
        simulator clock, 0 for one on wall time.
    storage
        ROS 2 storage plugin, one of :data:`STORAGES` (ignored for ROS 1).
    force
        Replace an existing bag at ``out``.

    Returns
    -------
    BagExport

    Raises
    ------
    RosbagsUnavailableError
        If ``rosbags`` is not installed.
    FileExistsError
        If ``out`` exists (and not ``force``, or it is not a bag).
    ValueError
        For an invalid robot name, ROS version or storage.
    """
    if ros_version not in (1, 2):
        raise ValueError(f"ros_version must be 1 or 2, got {ros_version!r}")
    if storage not in STORAGES:
        raise ValueError(f"unknown ROS 2 storage {storage!r}: expected one of {STORAGES}")
    topics = bag_topics(robot)
    store = _typestore(ros_version)
    offset_ns = _time_offset_ns(samples, epoch_s)
    records = _records(samples, offset_ns)
    out = Path(out)
    _claim(out, force, ros_version)
    build = _builders(store, ros_version, robot)
    serialize = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
    # Written in a private folder beside ``out`` and moved into place when complete (a ROS 2
    # bag names its files after its folder, so the bag gets its final name from the start).
    work = out.with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    counts = dict.fromkeys(MSGTYPES, 0)
    try:
        with _writer(work / out.name, ros_version, storage) as writer:
            conns: dict[str, Any] = {}
            for t_ns, kind, sample in records:
                if kind not in conns:
                    conns[kind] = writer.add_connection(topics[kind], MSGTYPES[kind],
                                                        typestore=store)
                msg = build[kind](sample, counts[kind], t_ns)
                writer.write(conns[kind], t_ns, bytes(serialize(msg, MSGTYPES[kind])))
                counts[kind] += 1
        os.replace(work / out.name, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    written = {topics[k]: (_ros_name(MSGTYPES[k], ros_version), n)
               for k, n in counts.items() if n}
    return BagExport(out, ros_version, written, records[0][0] if records else 0,
                     records[-1][0] if records else 0, offset_ns * 1e-9, samples,
                     storage if ros_version == 2 else "")


def _ros_name(msgtype: str, ros_version: int) -> str:
    """``pkg/msg/Name`` as ROS 1 spells it (``pkg/Name``) for ROS 1, unchanged for ROS 2."""
    return msgtype.replace("/msg/", "/") if ros_version == 1 else msgtype


def _writer(path: Path, ros_version: int, storage: str) -> Any:
    if ros_version == 1:
        from rosbags.rosbag1 import Writer as Writer1

        return Writer1(path)
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    return Writer2(path, version=_ROSBAG2_VERSION, storage_plugin=plugin)


def export_rosbag(
    run: str | Path,
    out: str | Path,
    *,
    ros_version: int = 1,
    robot: str = "duckiebot",
    images: bool = True,
    epoch_s: float | None = None,
    storage: str = "sqlite3",
    force: bool = False,
) -> BagExport:
    """Read a run (:func:`read_run`) and write it as a bag (:func:`write_bag`).

    Examples
    --------
    >>> export_rosbag("runs/lap", "lap.bag", robot="duckiebot01")  # doctest: +SKIP
    """
    samples = read_run(run, images=images)
    return write_bag(samples, out, ros_version=ros_version, robot=robot, epoch_s=epoch_s,
                     storage=storage, force=force)
