"""Fixtures of the live-system tests: a LiveSystem on free loopback ports."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fepilot.live import LiveConfig, LiveSystem


@pytest.fixture
def make_system(tmp_path: Path) -> Iterator[Callable[..., LiveSystem]]:
    """Build and start LiveSystems (stopped at the end of the test)."""
    made: list[LiveSystem] = []

    def make(control: bool = False, **kw: object) -> LiveSystem:
        kw.setdefault("out", tmp_path / f"run{len(made)}")
        kw.setdefault("link_port", 0)
        kw.setdefault("camera_fps", 15.0)
        system = LiveSystem(LiveConfig.from_mapping(dict(kw)))
        made.append(system)
        return system.start(control=control)

    yield make
    for s in made:
        s.stop()
