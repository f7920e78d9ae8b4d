"""Fixtures shared by every test package."""

from __future__ import annotations

import pytest

from fepilot import Controller


@pytest.fixture(scope="module")
def ctrl() -> Controller:
    """The controller under test (the paper's full-lap preset)."""
    return Controller.from_preset("full_lap")


@pytest.fixture(scope="module")
def oracle() -> Controller:
    """A second, independent controller instance to compute expected commands."""
    return Controller.from_preset("full_lap")
