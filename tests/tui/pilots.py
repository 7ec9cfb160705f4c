"""Helpers for driving the app through Textual's Pilot: wait for a condition, or for a screen."""

from __future__ import annotations

import time
from collections.abc import Callable

from textual.pilot import Pilot
from textual.screen import Screen


async def wait_for(pilot: Pilot, condition: Callable[[], object], timeout_s: float = 30.0) -> None:
    """Let the app run until ``condition()`` holds; fail after ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met in {timeout_s:.0f} s")
        await pilot.pause(0.02)


async def wait_for_screen(pilot: Pilot, screen_class: type[Screen], timeout_s: float = 30.0) -> None:
    """Until a ``screen_class`` screen is on top and mounted (its widgets can be clicked)."""
    app = pilot.app
    await wait_for(pilot, lambda: isinstance(app.screen, screen_class) and app.screen.is_mounted
                   and bool(app.screen.children), timeout_s)
    await pilot.pause()
