"""Bridges the live system's thread-side boards to the console's asyncio event loop.

The control and camera threads publish on :class:`~fepilot.live.board.Board` objects; here a
cheap listener only schedules a wake-up on the event loop (``call_soon_threadsafe``), where every
waiting viewer is released at once. Each state is serialized to JSON once per version and each
frame is sent as the same bytes to every viewer.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any, Generic, TypeVar

from fepilot.live.board import Board

T = TypeVar("T")


class AsyncFeed(Generic[T]):
    """The latest item of a :class:`Board`, awaitable from one asyncio event loop.

    Parameters
    ----------
    board : Board
        The thread-side source.
    """

    def __init__(self, board: Board[T]) -> None:
        self.board = board
        self._loop: asyncio.AbstractEventLoop | None = None
        self._event: asyncio.Event | None = None
        self.closed = False
        self._json_cache: tuple[int, str] = (-1, "")

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Start relaying publications to ``loop`` (call from that loop)."""
        self._loop = loop
        self._event = asyncio.Event()
        self.board.subscribe(self._on_publish)

    def detach(self) -> None:
        """Stop relaying and release every waiter (streams then end)."""
        self.board.unsubscribe(self._on_publish)
        self.closed = True
        self._wake()

    def close_threadsafe(self) -> None:
        """Like :meth:`detach`, from any thread (ends the streams before a shutdown)."""
        self.closed = True
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self.detach)
            except RuntimeError:
                pass

    def _on_publish(self, item: T, version: int) -> None:  # publisher's thread
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._wake)
            except RuntimeError:  # the loop closed meanwhile
                pass

    def _wake(self) -> None:  # event loop's thread
        old = self._event
        self._event = asyncio.Event()
        if old is not None:
            old.set()

    async def next(self, version: int, timeout: float = 5.0) -> tuple[T, int]:
        """Wait until a version newer than ``version`` exists (or ``timeout`` s pass)."""
        item, current = self.board.latest()
        if current > version or self.closed or self._event is None:
            return item, current
        event = self._event
        try:
            await asyncio.wait_for(event.wait(), timeout)
        except TimeoutError:
            pass
        return self.board.latest()

    def latest_json(self) -> tuple[str, int]:
        """The latest item as JSON text, serialized once per version."""
        item, version = self.board.latest()
        cached_version, text = self._json_cache
        if cached_version != version:
            text = json.dumps(item, separators=(",", ":"))
            self._json_cache = (version, text)
        return text, version


def history_rows(history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The light rows the plots need from the state history (t, d, phi, preference, ...)."""
    keys = ("step", "time", "wall_time", "d", "phi", "preference", "barrier", "episode")
    return [{k: s.get(k) for k in keys} for s in history if s.get("d") is not None]
