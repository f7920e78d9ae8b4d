"""Time rendering + lane-pose estimation of a 640 x 480 frame on one core.

Frames follow a drive around the lap (0.01 m apart: 0.2 m/s at 20 frames/s), without and with
the camera's lighting / blur / noise effects, and without the online pitch and lane-width
searches (their cost: an extra vote every third and every sixth frame). Baseline for
comparison: a naive renderer that projects every pixel with numpy (no precomputed rays, no
cv2.remap). Prints medians (ms) and the ratio. Each time is the median call of the fastest
of several interleaved rounds (see ``timing.interleaved_ms``). Run:
``.venv/bin/python benchmarks/bench_perception.py``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from fepilot.perception.estimator import LanePoseEstimator
from fepilot.perception.pitch_search import LaneWidthSearchConfig, PitchSearchConfig
from fepilot.sim.camera import Appearance, Camera, Effects
from fepilot.sim.track import Track
from timing import interleaved_ms


def camera_steps(tr: Track, poses: list, cam: Camera, effects: bool, search: bool = True
                 ) -> tuple[Callable[[], object], Callable[[], object]]:
    """A render and a render+estimate call, each at the next pose around the lap."""
    est = LanePoseEstimator(
        cam.calibration, pitch_search=None if search else PitchSearchConfig(span_deg=0.0),
        lane_width_search=None if search else LaneWidthSearchConfig(span_m=0.0))
    rng = np.random.default_rng(0) if effects else None
    i = [0]

    def pose() -> tuple[float, float, float]:
        i[0] += 1
        return poses[i[0] % len(poses)]

    def render() -> None:
        cam.render(tr, *pose(), rng)

    def step() -> None:
        est.process(cam.render(tr, *pose(), rng), 0.05, 0.2, 0.0)

    return render, step


def main() -> None:
    cv2.setNumThreads(1)
    tr = Track.loop()
    # a drive around the lap at 0.2 m/s, 20 frames/s (the estimator's state follows the road)
    poses = [tr.pose_at(s, 0.04 * np.sin(s * 3.7), 0.25 * np.sin(s * 5.7 + 1.0))
             for s in np.arange(0.0, tr.length, 0.01)]
    full_near = Appearance(half_res_near=False)  # every row at full resolution, for reference
    fns: dict[str, Callable[[], object]] = {}
    names = ("clean", "effects", "clean, full-resolution near rows", "clean, no searches")
    cams = (Camera(effects=Effects.none()), Camera(),
            Camera(appearance=full_near, effects=Effects.none()), Camera(effects=Effects.none()))
    for name, cam in zip(names, cams, strict=True):
        fns[name + " render"], fns[name + " total"] = camera_steps(
            tr, poses, cam, name == "effects", search=name != "clean, no searches")
    ms = interleaved_ms(fns)
    for name in names:
        print(f"{name:8s} render {ms[name + ' render']:.2f} ms  "
              f"render+estimate {ms[name + ' total']:.2f} ms")
    # baseline: per-frame numpy projection of every pixel + nearest-texel lookup
    cam = Camera(effects=Effects.none())
    tex = cam.texture(tr)
    H, W = 480, 640
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pix = np.column_stack([uu.ravel(), vv.ravel()])
    x, y, th = poses[0]

    def naive() -> None:
        g, _ok = cam.calibration.image_to_ground(pix)
        wx = np.cos(th) * g[:, 0] - np.sin(th) * g[:, 1] + x
        wy = np.sin(th) * g[:, 0] + np.cos(th) * g[:, 1] + y
        res = cam.appearance.texture_res
        c = np.clip(((wx - tex.x0) / res).astype(int), 0, tex.image.shape[1] - 1)
        r = np.clip(((tex.y1 - wy) / res).astype(int), 0, tex.image.shape[0] - 1)
        tex.image[r, c].reshape(H, W, 3)

    t = interleaved_ms({"fast": lambda: cam.render(tr, x, y, th), "naive": naive}, 10, 3)
    fast, slow = t["fast"], t["naive"]
    print(f"render: ours {fast:.2f} ms, naive numpy {slow:.2f} ms, speed-up x{slow / fast:.1f}")


if __name__ == "__main__":
    main()
