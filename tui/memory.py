"""The garbage collector and the app's long-lived objects: a walk's frames are made where no collection runs,
then frozen out of the collector's full scans (their pauses were the app's longest).

Used by the renderer (``tui.rendering``) for the frames it makes and by ``bench/bench_render.py``; the app
freezes what its first screen made the same way (``gc.freeze``, tui/app.py).
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator
from typing import TypeVar

T = TypeVar("T")


def frozen_in_batches(pictures: Iterator[T], batch: int = 16) -> Iterator[T]:
    """``pictures`` (a walk's frames), each batch of them made inside ``long_lived_objects`` (the first alone:
    it is awaited)."""
    size = 1
    while True:
        with long_lived_objects():
            made = [picture for _, picture in zip(range(size), pictures, strict=False)]
        yield from made
        if len(made) < size:
            return
        size = batch


@contextlib.contextmanager
def long_lived_objects() -> Iterator[None]:
    """Objects made inside are kept out of the garbage collector's full scans from then on.

    A walk is about 100,000 small objects (its frames' segments), kept until the
    next simulation. Each full collection scans every object the collector has
    not been told to leave alone, and one ran every few seconds in the app at
    100-250 ms: the app's longest pauses (`bench/bench_study_load.py`). No
    collection runs while they are made; then the young ones are collected and
    everything left alive is frozen (``gc.freeze``). Frozen objects are still
    freed by reference counting (a walk's frames when the next walk replaces
    them); only a cycle among them would outlive its use.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.collect(1)
        gc.freeze()
        if enabled:
            gc.enable()
