"""The console's HTTP API, MJPEG stream and WebSocket, over a real uvicorn server."""

from __future__ import annotations

import asyncio
import json

import cv2
import httpx
import numpy as np
import pytest
import websockets

from fepilot.live import is_loopback
from fepilot.recording.csvlog import COLUMNS
from tests.support import wait_until


def test_state_and_config(serve):
    s = serve()
    assert wait_until(lambda: s.system.step_index >= 1)
    state = httpx.get(s.url + "api/state").json()
    for key in ("time", "d", "phi", "preference", "chosen", "barrier", "pose"):
        assert key in state
    assert set(state["chosen"]) == {"v", "omega"} and set(state["pose"]) == {"x", "y", "theta"}
    assert len(state["probs"]) == s.system.controller.M
    assert abs(sum(state["probs"]) - 1.0) < 1e-3  # pi* is a distribution over the grid
    cfg = httpx.get(s.url + "api/config").json()
    assert len(cfg["actions"]) == s.system.controller.M
    assert cfg["dt"] == 0.2 and cfg["token_required"] is False
    assert {m["color"] for m in cfg["track"]["markings"]} == {"white", "yellow"}


def test_page_and_assets_are_served_locally(serve):
    s = serve(control=False)
    page = httpx.get(s.url).text
    assert "<canvas" in page and "/static/console.js" in page
    assert "http" not in page.replace("http-equiv", "")  # no CDN or remote asset
    for asset in ("console.js", "common.js", "console.css", "headset.js", "headset.css"):
        r = httpx.get(s.url + "static/" + asset)
        assert r.status_code == 200 and "https://" not in r.text
    assert "stream.mjpg" in httpx.get(s.url + "headset").text


def test_post_preference_reaches_the_controller(serve):
    s = serve(control=False)
    r = httpx.post(s.url + "api/preference", json={"preference": "L"})
    assert r.status_code == 200 and r.json()["ok"] is True
    snap = s.system.step_once()
    assert snap["preference"] == "L"
    assert httpx.get(s.url + "api/state").json()["preference"] == "L"


@pytest.mark.parametrize("body", [{"preference": "X"}, {"preference": 3}, {}])
def test_post_preference_rejects_bad_input(serve, body):
    s = serve(control=False)
    r = httpx.post(s.url + "api/preference", json=body)
    assert r.status_code == 400 and "preference" in r.json()["error"]
    r = httpx.post(s.url + "api/preference", content=b"{not json")
    assert r.status_code == 400


def test_token_guards_driving_but_not_watching(serve):
    s = serve(control=False, token="s3cret")
    assert httpx.get(s.url + "api/state").status_code == 200
    assert httpx.get(s.url + "frame.jpg").status_code == 200  # the camera is open to all
    r = httpx.post(s.url + "api/preference", json={"preference": "F"})
    assert r.status_code == 403
    r = httpx.post(s.url + "api/preference", json={"preference": "F", "token": "wrong"})
    assert r.status_code == 403
    r = httpx.post(s.url + "api/preference", json={"preference": "F", "token": "s3cret"})
    assert r.status_code == 200
    r = httpx.post(s.url + "api/pause", json={"paused": True},
                   headers={"Authorization": "Bearer s3cret"})
    assert r.status_code == 200 and s.system.paused
    assert httpx.post(s.url + "api/reset").status_code == 403
    assert httpx.get(s.url + "api/config").json()["token_required"] is True


def test_loopback_rule():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")


def read_parts(url: str, n: int) -> list[tuple[int, bytes]]:
    """The first n (seq, jpeg) parts of an MJPEG stream."""
    parts: list[tuple[int, bytes]] = []
    buf = b""
    with httpx.stream("GET", url, timeout=10) as r:
        assert r.headers["content-type"].startswith("multipart/x-mixed-replace")
        for chunk in r.iter_bytes():
            buf += chunk
            while True:
                head_end = buf.find(b"\r\n\r\n")
                if head_end < 0:
                    break
                head = buf[:head_end].decode()
                length = int(head.split("Content-Length: ")[1].split("\r\n")[0])
                seq = int(head.split("X-Frame-Seq: ")[1].split("\r\n")[0])
                start = head_end + 4
                if len(buf) < start + length + 2:
                    break
                parts.append((seq, buf[start:start + length]))
                buf = buf[start + length + 2:]
            if len(parts) >= n:
                return parts[:n]
    return parts


def test_mjpeg_stream_is_640x480_and_shared(serve):
    s = serve()
    s.system.submit("F", "test")
    parts = read_parts(s.url + "stream.mjpg", 4)
    assert len(parts) == 4
    seqs = [q for q, _ in parts]
    assert seqs == sorted(seqs) and len(set(seqs)) == 4
    img = cv2.imdecode(np.frombuffer(parts[-1][1], np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
    # the frame a viewer gets is the very bytes encoded once by the camera thread
    frame = httpx.get(s.url + "frame.jpg")
    seq = int(frame.headers["x-frame-seq"])
    assert seq >= seqs[-1]
    assert cv2.imdecode(np.frombuffer(frame.content, np.uint8), cv2.IMREAD_COLOR).shape == (
        480, 640, 3)


def test_log_download(serve):
    s = serve()
    assert wait_until(lambda: s.system.step_index >= 2)
    r = httpx.get(s.url + "log.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    header = r.text.splitlines()[0].split(",")
    assert tuple(header[: len(COLUMNS)]) == COLUMNS


async def ws_messages(ws, kind: str, n: int = 1, timeout: float = 5.0) -> list[dict]:
    out: list[dict] = []
    while len(out) < n:
        msg = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        if msg.get("type") == kind:
            out.append(msg)
    return out


def test_websocket_pushes_state_and_drives(serve):
    s = serve()

    async def go() -> None:
        async with websockets.connect(s.ws_url) as ws:
            hello = json.loads(await ws.recv())
            assert hello["type"] == "hello"
            history = json.loads(await ws.recv())
            assert history["type"] == "history"
            states = await ws_messages(ws, "state", 2)
            assert states[1]["step"] > states[0]["step"]  # one push per control step
            await ws.send(json.dumps({"type": "preference", "preference": "R"}))
            ack = (await ws_messages(ws, "ack"))[0]
            assert ack["ok"] and ack["preference"] == "R"
            for _ in range(3):
                state = (await ws_messages(ws, "state"))[0]
                if state["preference"] == "R":
                    break
            assert state["preference"] == "R"
            await ws.send(json.dumps({"type": "preference", "preference": "sideways"}))
            bad = (await ws_messages(ws, "ack"))[0]
            assert not bad["ok"] and bad["status"] == 400
        # the page closed: its driving ends at once
        assert wait_until(lambda: s.system.inbox.status().safe)

    asyncio.run(go())


def test_a_second_viewer_cannot_take_over(serve):
    s = serve(control=False)

    async def go() -> None:
        async with websockets.connect(s.ws_url) as a, websockets.connect(s.ws_url) as b:
            await a.send(json.dumps({"type": "preference", "preference": "F"}))
            assert (await ws_messages(a, "ack"))[0]["ok"]
            await b.send(json.dumps({"type": "preference", "preference": "L"}))
            ack = (await ws_messages(b, "ack"))[0]
            assert not ack["ok"] and ack["status"] == 409 and "driving" in ack["error"]
        assert wait_until(lambda: s.system.inbox.status().safe)  # the server saw both leave
        assert s.system.step_once()["preference"] == "S"  # both left: safe mode

    asyncio.run(go())


def test_websocket_needs_the_token_to_drive(serve):
    s = serve(control=False, token="tok")

    async def go() -> None:
        async with websockets.connect(s.ws_url) as ws:
            await ws.send(json.dumps({"type": "preference", "preference": "F"}))
            ack = (await ws_messages(ws, "ack"))[0]
            assert not ack["ok"] and ack["status"] == 403
            await ws.send(json.dumps({"type": "preference", "preference": "F", "token": "tok"}))
            assert (await ws_messages(ws, "ack"))[0]["ok"]

    asyncio.run(go())


def test_the_console_selects_the_robot_it_watches_and_drives(serve):
    s = serve(control=False, robots=3)

    async def go() -> None:
        async with websockets.connect(s.ws_url) as ws:
            await ws.send(json.dumps({"type": "select", "robot": 2}))
            assert (await ws_messages(ws, "ack"))[0] == {"type": "ack", "ok": True, "robot": 2}
            await ws.send(json.dumps({"type": "preference", "preference": "L"}))
            assert (await ws_messages(ws, "ack"))[0]["ok"]
            await ws.send(json.dumps({"type": "select", "robot": 7}))
            bad = (await ws_messages(ws, "ack"))[0]
            assert not bad["ok"] and bad["status"] == 400
        assert s.system.robots[2].inbox.current().value in ("L", "S")  # L, or S once released
        snap = s.system.step_once()
        assert snap["selected"] == 2 and len(snap["robots"]) == 3

    asyncio.run(go())
