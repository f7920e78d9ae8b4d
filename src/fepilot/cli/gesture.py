"""``fepilot gesture``: webcam or video -> gestures -> the robot; or classify still images."""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``gesture`` sub-command."""
    p = subparsers.add_parser(
        "gesture",
        help="recognize hand gestures (webcam, video or images) and send them to the robot",
        description="Webcam/video mode: fepilot gesture --robot HOST:PORT [--camera INDEX|FILE] "
        "[--show]. Image mode: fepilot gesture --image FILE [FILE ...] [--json].",
    )
    p.add_argument("--robot", metavar="HOST:PORT", help="the robot's link server")
    p.add_argument("--camera", default="0", metavar="INDEX|FILE",
                   help="webcam index or video file (default 0)")
    p.add_argument("--show", action="store_true", help="show the camera image with landmarks")
    p.add_argument("--image", nargs="+", metavar="FILE", help="classify still images and exit")
    p.add_argument("--json", action="store_true", help="with --image: one JSON object per file")
    p.add_argument("--protocol", choices=("json", "byte"), default="json",
                   help="wire format (byte = the authors' one ASCII byte per frame)")
    p.add_argument("--token", default=None, help="shared secret (JSON protocol)")
    p.add_argument("--no-hand", choices=("stop", "keep"), default=None,
                   help="what no visible hand means (default stop)")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file with a [gesture] table (GestureConfig fields)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    p.set_defaults(func=run)


def _config(args: argparse.Namespace) -> Any:
    from fepilot.human.gestures import GestureConfig
    values: dict[str, Any] = {}
    if args.config is not None:
        doc = tomllib.loads(args.config.read_text(encoding="utf-8"))
        extra = set(doc) - {"gesture"}
        if extra:
            raise ValueError(f"unknown table {sorted(extra)[0]!r} in {args.config}")
        values = dict(doc.get("gesture", {}))
    cfg = GestureConfig.from_dict(values)
    if args.no_hand is not None:
        cfg = replace(cfg, mapping=replace(cfg.mapping, no_hand=args.no_hand))
    return cfg


def _images(args: argparse.Namespace) -> int:
    import cv2

    from fepilot.human.gestures import GestureRecognizer

    rc = 0
    with GestureRecognizer(_config(args), static_image_mode=True) as rec:
        for name in args.image:
            img = cv2.imread(name)
            if img is None:
                print(f"fepilot gesture: error: cannot read image {name!r}", file=sys.stderr)
                rc = 2
                continue
            r = rec.detect(img)
            if args.json:
                print(json.dumps({"file": name, **r.to_json()}), flush=True)
            else:
                bits = "".join(map(str, r.fingers.as_bits())) if r.fingers else "-----"
                via = f" via={r.source}" if r.source else ""
                print(f"{name}: hand={'yes' if r.hand else 'no'} {r.handedness or '-'} "
                      f"fingers={bits} command={r.command.value}{via}", flush=True)
    return rc


def _live(args: argparse.Namespace) -> int:
    import cv2

    from fepilot.human.gestures import GestureRecognizer
    from fepilot.link.client import LinkClient, parse_host_port

    host, port = parse_host_port(args.robot)
    source: int | str = int(args.camera) if args.camera.isdigit() else args.camera
    if isinstance(source, str) and not Path(source).exists():
        raise FileNotFoundError(f"no video file {source!r}")
    cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise ValueError(f"cannot open camera/video {args.camera!r}")
    client = LinkClient(host, port, protocol=args.protocol, token=args.token).start()
    last = None
    n = 0
    t0 = time.monotonic()
    try:
        with GestureRecognizer(_config(args)) as rec:
            while args.max_frames is None or n < args.max_frames:
                ok, frame = cap.read()
                if not ok:
                    break
                n += 1
                r = rec.process(frame)
                client.send(r.command)
                if r.command != last:
                    bits = "".join(map(str, r.fingers.as_bits())) if r.fingers else "-----"
                    print(f"[gesture] t={time.monotonic() - t0:7.2f}s frame {n}: "
                          f"{r.command.label} (fingers {bits}, {r.handedness or 'no hand'})",
                          flush=True)
                    last = r.command
                if args.show:
                    _draw(frame, r)
                    cv2.imshow("fepilot gesture", frame)
                    if cv2.waitKey(1) & 0xFF in (ord("q"), 27):
                        break
    except KeyboardInterrupt:
        pass
    finally:
        cap.release()
        client.close()  # sends Stop first
        if args.show:
            cv2.destroyAllWindows()
    print(f"[gesture] {n} frames, {client.n_sent} messages sent"
          + (f"; last link error: {client.last_error}" if client.last_error else ""), flush=True)
    return 0


def _draw(frame: Any, r: Any) -> None:
    import cv2

    if r.landmarks is not None:
        for x, y, _ in r.landmarks:
            cv2.circle(frame, (int(x), int(y)), 3, (0, 255, 0), -1)
    cv2.putText(frame, f"{r.command.label}", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 1.0,
                (0, 0, 255), 2)


def run(args: argparse.Namespace) -> int:
    """Run ``fepilot gesture``."""
    if args.image:
        return _images(args)
    if not args.robot:
        raise ValueError("give --robot HOST:PORT (or --image FILE ... to classify images)")
    return _live(args)
