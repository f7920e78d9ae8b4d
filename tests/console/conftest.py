"""Fixtures of the console tests: a live system served by a real uvicorn server."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from fepilot.console import ConsoleServer, create_app
from fepilot.live import LiveConfig, LiveSystem


@dataclass
class Served:
    system: LiveSystem
    server: ConsoleServer

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def ws_url(self) -> str:
        return self.server.url.replace("http://", "ws://") + "ws"


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Served]]:
    """Start a LiveSystem and its console on free loopback ports."""
    made: list[Served] = []

    def make(control: bool = True, token: str | None = None, **kw: object) -> Served:
        kw.setdefault("out", tmp_path / f"run{len(made)}")
        kw.setdefault("link_port", 0)
        system = LiveSystem(LiveConfig.from_mapping(dict(kw))).start(control=control)
        server = ConsoleServer(create_app(system, token), "127.0.0.1", 0).start()
        served = Served(system, server)
        made.append(served)
        return served

    yield make
    for s in made:
        s.server.stop()
        s.system.stop()
