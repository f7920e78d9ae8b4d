"""The documentation tests' summary: how many of the pages' commands were checked, and how."""

from __future__ import annotations

from typing import Any

from tests.docs import doc_commands as dc


def pytest_terminal_summary(terminalreporter: Any) -> None:
    STATS = dc.STATS
    if not STATS:
        return

    terminalreporter.write_line(
        f"docs commands: {STATS['parsed']} parsed, {STATS['run']} run "
        f"({STATS['run seconds']:.0f} s), {STATS['parse only']} parsed only and "
        f"{STATS['synopsis']} synopses checked for their options "
        f"({len(dc.ALLOWED)} allow-listed)")
