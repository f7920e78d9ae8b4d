"""Rendering of the Gymnasium environment: the camera and map views, human mode, vector envs,
RecordVideo and the Gymnasium baseline example."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils.env_checker import check_env

import fepilot.sim
import fepilot.sim.camera as camera_mod
from fepilot.experiments.vision import vision_env
from fepilot.sim.camera import Camera, Effects
from fepilot.sim.env import MAP_ROBOT_RGB, MAP_TRAIL_RGB, LaneFollowingEnv
from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise

ROOT = Path(__file__).resolve().parents[2]
RES, MARGIN = 0.004, 0.1  # the map view's documented scale and margin
HAS_DISPLAY = not sys.platform.startswith("linux") or bool(
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
STRAIGHT = np.array([0.2, 0.0], dtype=np.float32)


@pytest.fixture(scope="module")
def loop() -> Track:
    return Track.loop()


@pytest.fixture(scope="module")
def camera() -> Camera:
    return Camera()  # shared with a shared track: one texture for the module


def map_pixel(track: Track, x: float, y: float) -> tuple[int, int]:
    """(row, column) of world (x, y) on the whole map, from the track's bounds."""
    xmin, _, _, ymax = track.bounds()
    return math.floor((ymax + MARGIN - y) / RES), math.floor((x - xmin + MARGIN) / RES)


def video_frames(path: Path) -> tuple[int, tuple[int, ...]]:
    """Number of frames OpenCV decodes from a video and the shape of the first."""
    cap = cv2.VideoCapture(str(path))
    n, shape = 0, ()
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        shape = shape or frame.shape
        n += 1
    cap.release()
    return n, shape


# ---------------------------------------------------------------------------- API
def test_metadata_and_arguments() -> None:
    env = LaneFollowingEnv()
    assert env.metadata["render_modes"] == ["rgb_array", "human"]
    assert env.metadata["render_fps"] == 5  # one frame per 0.2 s control period
    assert LaneFollowingEnv.metadata["render_fps"] == 5
    assert env.render_mode is None
    with pytest.raises(ValueError, match="render_mode"):
        LaneFollowingEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="render_view"):
        LaneFollowingEnv(render_view="side")
    with pytest.raises(RuntimeError, match="reset"):
        LaneFollowingEnv(render_mode="rgb_array").render()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_no_render_mode_renders_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a render mode (or without render() calls) no camera or map is ever built."""
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("rendered without render()")

    monkeypatch.setattr(camera_mod.Camera, "__init__", boom)
    monkeypatch.setattr(camera_mod, "build_texture", boom)
    for kw in ({}, {"render_mode": "rgb_array"}, {"render_mode": "rgb_array",
                                                  "render_view": "map"}):
        env = LaneFollowingEnv(max_steps=5, **kw)
        env.reset(seed=0)
        for _ in range(5):
            env.step(STRAIGHT)
        env.close()


def test_rendering_does_not_change_the_episode() -> None:
    def rollout(**kw: Any) -> list[list[float]]:
        env = LaneFollowingEnv(sensing=SensingNoise(0.01, 0.05), **kw)
        obs, _ = env.reset(seed=3)
        out = [obs.tolist()]
        for k in range(15):
            obs, *_ = env.step([0.2, 0.4 * math.sin(k)])
            if env.render_mode is not None:
                env.render()
            out.append(obs.tolist())
        return out

    assert rollout() == rollout(render_mode="rgb_array", render_view="map")


# ---------------------------------------------------------------------------- map view
@pytest.mark.parametrize("clockwise", [False, True])
@pytest.mark.parametrize("pose", [(1.2, 0.153, 0.0), (0.6, 1.1, 2.3), (2.2, 0.9, -1.4)])
def test_map_marker_where_the_pose_projects(clockwise: bool,
                                            pose: tuple[float, float, float]) -> None:
    track = Track.loop(clockwise=clockwise)
    env = LaneFollowingEnv(track=track, render_mode="rgb_array", render_view="map")
    env.reset(seed=0, options={"pose": pose})
    frame = env.render()
    assert frame is not None and frame.dtype == np.uint8
    xmin, ymin, xmax, ymax = track.bounds()
    # the whole loop at 4 mm per pixel plus 10 cm each side, padded to multiples of 16
    w, h = math.ceil((xmax - xmin + 2 * MARGIN) / RES), math.ceil((ymax - ymin + 2 * MARGIN) / RES)
    assert frame.shape == (-(-h // 16) * 16, -(-w // 16) * 16, 3)
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)

    def at(ahead: float, left: float) -> tuple[int, ...]:
        r, col = map_pixel(track, x + ahead * c - left * s, y + ahead * s + left * c)
        return tuple(int(v) for v in frame[r, col])

    assert at(0.0, 0.0) == MAP_ROBOT_RGB
    assert at(0.04, 0.0) == MAP_ROBOT_RGB  # the triangle points along the heading
    for ahead, left in ((-0.07, 0.0), (0.0, 0.05), (0.0, -0.05), (0.1, 0.0)):
        assert at(ahead, left) != MAP_ROBOT_RGB
    # the marker's pixels are centred on the triangle's centroid, 1/300 m behind the pose
    rows, cols = np.nonzero(np.all(frame == MAP_ROBOT_RGB, axis=2))
    assert 200 < len(rows) < 400  # 0.11 m x 0.09 m / 2 at 4 mm per pixel: 309 pixels
    cx = xmin - MARGIN + (cols.mean() + 0.5) * RES
    cy = ymax + MARGIN - (rows.mean() + 0.5) * RES
    assert math.hypot(cx - (x - c / 300), cy - (y - s / 300)) < 0.5 * RES


def test_map_trail_and_nothing_else_changes(loop: Track) -> None:
    env = LaneFollowingEnv(track=loop, render_mode="rgb_array", render_view="map")
    _, info = env.reset(seed=0, options={"s": 0.2, "d": 0.0, "phi": 0.0})
    before = env.render()
    assert before is not None
    xy = [(info["x"], info["y"])]
    for _ in range(12):  # 12 x 4 cm along the bottom straight
        _, _, _, _, info = env.step(STRAIGHT)
        xy.append((info["x"], info["y"]))
    after = env.render()
    assert after is not None and after.shape == before.shape
    assert not np.array_equal(before, after)  # the robot moved
    r, col = map_pixel(loop, *xy[4])  # passed, now under the trail
    assert np.abs(after[r, col].astype(int) - MAP_TRAIL_RGB).max() <= 30
    # far from the driven path the map is unchanged
    rows, cols = np.mgrid[: after.shape[0], : after.shape[1]]
    wx = cols * RES + (loop.bounds()[0] - MARGIN)
    wy = (loop.bounds()[3] + MARGIN) - rows * RES
    near = np.zeros(after.shape[:2], bool)
    for px, py in xy:
        near |= np.hypot(wx - px, wy - py) < 0.1
    changed = np.any(before != after, axis=2)
    assert changed.any() and not (changed & ~near).any()


def test_map_window_follows_the_robot_on_a_long_road() -> None:
    env = LaneFollowingEnv(track="straight", render_mode="rgb_array", render_view="map")
    assert env.track.length > 30
    sizes = set()
    for s in (0.0, 4.0, env.track.length - 0.5):
        env.reset(seed=0, options={"s": s, "d": 0.0, "phi": 0.0})
        frame = env.render()
        assert frame is not None
        sizes.add(frame.shape)
        robot = np.all(frame == MAP_ROBOT_RGB, axis=2)
        assert robot.sum() > 50
        cy, cx = (float(v.mean()) for v in np.nonzero(robot))
        if s == 4.0:  # far from both ends: in the middle of the window
            assert abs(cx - frame.shape[1] / 2) < 8
        r, _ = map_pixel(env.track, 0.0, 0.0)  # the lane centre y = 0 fits the height
        assert abs(cy - r) < 4
    assert len(sizes) == 1
    (shape,) = sizes
    assert shape[1] == LaneFollowingEnv.MAP_MAX_SIZE[0] and shape[0] < 300
    assert shape[0] % 16 == 0 and shape[1] % 16 == 0


# ---------------------------------------------------------------------------- camera view
def test_camera_view_is_the_projects_camera(loop: Track) -> None:
    env = LaneFollowingEnv(track=loop, render_mode="rgb_array")
    pose = (1.0, 0.16, 0.05)
    env.reset(seed=0, options={"pose": pose})
    frame = env.render()
    steady = Camera(effects=Effects.none())
    reference = steady.render(loop, *pose)  # BGR
    assert frame is not None and frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, reference[..., ::-1])
    _, _, _, _, info = env.step(STRAIGHT)
    moved = env.render()
    assert moved is not None and not np.array_equal(frame, moved)
    np.testing.assert_array_equal(
        moved, steady.render(loop, info["x"], info["y"], info["theta"])[..., ::-1])


def test_camera_view_is_the_observed_frame(loop: Track, camera: Camera) -> None:
    env = LaneFollowingEnv(track=loop, camera=camera, render_mode="rgb_array")
    obs, _ = env.reset(seed=1)
    frame = env.render()
    assert frame is not None
    np.testing.assert_array_equal(frame, obs["image"][..., ::-1])  # BGR observation, RGB frame
    obs, *_ = env.step(STRAIGHT)
    frame2 = env.render()
    assert frame2 is not None and not np.array_equal(frame, frame2)
    np.testing.assert_array_equal(frame2, obs["image"][..., ::-1])


# ---------------------------------------------------------------------------- human mode
def test_human_mode_needs_a_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DependencyNotInstalled, match="DISPLAY"):
        LaneFollowingEnv(render_mode="human")
    with pytest.raises(DependencyNotInstalled, match="display"):
        gym.make(fepilot.sim.ENV_ID, render_mode="human")


def test_human_mode_shows_each_frame(monkeypatch: pytest.MonkeyPatch, loop: Track) -> None:
    shown: list[tuple[str, Any]] = []
    destroyed: list[str] = []
    waits: list[int] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(cv2, "imshow", lambda name, img: shown.append((name, img.copy())))
    monkeypatch.setattr(cv2, "waitKey", lambda ms: waits.append(ms) or -1)
    monkeypatch.setattr(cv2, "destroyWindow", destroyed.append)
    env = LaneFollowingEnv(track=loop, render_mode="human", render_view="map")
    ref = LaneFollowingEnv(track=loop, render_mode="rgb_array", render_view="map")
    env.reset(seed=2)
    ref.reset(seed=2)
    env.step(STRAIGHT)
    ref.step(STRAIGHT)
    assert env.render() is None  # human mode shows, returns nothing
    assert len(shown) == 3 and {name for name, _ in shown} == {LaneFollowingEnv.WINDOW_NAME}
    expected = ref.render()
    assert expected is not None
    np.testing.assert_array_equal(shown[-1][1], expected[..., ::-1])  # imshow takes BGR
    assert all(1 <= ms <= 200 for ms in waits)  # paced at render_fps, never blocking
    env.close()
    assert destroyed == [LaneFollowingEnv.WINDOW_NAME]


@pytest.fixture(scope="module")
def display() -> Iterator[str | None]:
    """A display to open windows on: None for the session's own (X or Wayland), else a
    virtual X server (Xvfb, which ``./dev test`` installs) started for this module and
    stopped after it."""
    if HAS_DISPLAY:
        yield None
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.fail("no display and no Xvfb: install it (apt-get install xvfb)")
    read_fd, write_fd = os.pipe()  # Xvfb writes the display number it took to -displayfd
    server = subprocess.Popen([xvfb, "-displayfd", str(write_fd), "-screen", "0", "800x600x24",
                               "-nolisten", "tcp"], pass_fds=(write_fd,),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write_fd)
    with os.fdopen(read_fd) as numbers:
        number = numbers.readline().strip()
    if not number:
        server.kill()
        pytest.fail("Xvfb did not start")
    try:
        yield f":{number}"
    finally:
        server.terminate()
        server.wait(timeout=10)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_check_env_human(loop: Track, display: str | None,
                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole Gymnasium check in human mode, on a real window (a virtual display here)."""
    if display is not None:
        monkeypatch.setenv("DISPLAY", display)
    env = LaneFollowingEnv(track=loop, render_mode="human", render_view="map")
    check_env(env)
    env.step(STRAIGHT)
    assert env.render() is None
    env.close()


# ---------------------------------------------------------------------------- checker
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("options", [
    {},
    {"render_mode": "rgb_array"},
    {"render_mode": "rgb_array", "render_view": "map"},
    {"render_mode": "rgb_array", "camera": True},
    {"render_mode": "rgb_array", "render_view": "map", "camera": True},
    {"render_mode": "rgb_array", "estimator": True},
    {"render_mode": "rgb_array", "render_view": "map", "estimator": True, "image": True},
], ids=["none", "camera-view", "map-view", "image-obs", "image-obs-map", "estimator",
        "estimator-image-map"])
def test_check_env(options: dict[str, Any], loop: Track, camera: Camera) -> None:
    kw = dict(options)
    estimator, image, with_camera = (kw.pop(k, False) for k in ("estimator", "image", "camera"))
    if estimator:
        env: LaneFollowingEnv = vision_env(camera, image=bool(image), track=loop, max_steps=50,
                                           **kw)
    else:
        env = LaneFollowingEnv(track=loop, camera=camera if with_camera else None,
                               max_steps=50, **kw)
    check_env(env.unwrapped)
    if env.render_mode is not None:
        env.reset(seed=0)
        frame = env.render()
        assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
        assert frame.ndim == 3 and frame.shape[2] == 3
    env.close()


# ---------------------------------------------------------------------------- vector envs
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_make_vec_sync() -> None:
    vec = gym.make_vec(fepilot.sim.ENV_ID, num_envs=2, vectorization_mode="sync", max_steps=5)
    obs, info = vec.reset(seed=0)
    assert obs.shape == (2, 2) and obs.dtype == np.float32
    assert info["x"].shape == (2,)
    obs, reward, terminated, truncated, info = vec.step(np.tile(STRAIGHT, (2, 1)))
    assert obs.shape == (2, 2) and reward.shape == (2,) and reward.dtype == np.float64
    assert terminated.shape == truncated.shape == (2,)
    assert np.all(reward > 0.03)  # 4 cm of progress each
    vec.close()

    vec = gym.make_vec(fepilot.sim.ENV_ID, num_envs=2, vectorization_mode="sync", max_steps=5,
                       render_mode="rgb_array", render_view="map")
    assert vec.render_mode == "rgb_array"
    vec.reset(seed=[4, 5])
    vec.step(np.tile(STRAIGHT, (2, 1)))
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.shape == (512, 656, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # two robots at two random stations
    vec.close()


# ---------------------------------------------------------------------------- video
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("view", ["map", "camera"])
def test_record_video(tmp_path: Path, view: str) -> None:
    pytest.importorskip("moviepy")
    steps = 15
    env = gym.make(fepilot.sim.ENV_ID, max_steps=steps, render_mode="rgb_array",
                   render_view=view)
    env = gym.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda k: True,
                                   disable_logger=True)
    env.reset(seed=0)
    done, n = False, 0
    while not done:
        _, _, terminated, truncated, _ = env.step(STRAIGHT)
        done, n = terminated or truncated, n + 1
    env.close()
    assert n == steps
    videos = sorted(tmp_path.glob("*.mp4"))
    assert [v.name for v in videos] == ["rl-video-episode-0.mp4"]
    frames, shape = video_frames(videos[0])
    # reset + one per step; moviepy drops the last frame of some lengths (its frame times)
    assert steps <= frames <= steps + 1
    assert shape == ((480, 640, 3) if view == "camera" else (512, 656, 3))


# ---------------------------------------------------------------------------- example
def test_gym_baseline_example(tmp_path: Path) -> None:
    out = tmp_path / "baseline"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "gym_baseline.py"), "--episodes", "2",
         "--steps", "12", "--out", str(out)],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    for name in ("full_lap", "pd"):
        assert any(line.split()[:1] == [name] for line in lines), proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["steps"] == 12
    for name in ("full_lap", "pd"):
        r = summary["policies"][name]
        assert len(r["episodes"]) == 2 and all(e["steps"] == 12 for e in r["episodes"])
        assert 0.3 < r["mean_return"] < 0.7  # 12 x 0.2 s at about 0.2 m/s, in the lane
        assert r["in_lane"] == 1.0 and r["left_road"] == 0
    video = out / summary["video"]
    frames, shape = video_frames(video)
    assert 12 <= frames <= 13 and shape == (512, 656, 3)
