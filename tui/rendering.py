"""Previews and walking animations for the app, drawn off the UI thread.

render/ keeps one reusable offscreen OpenGL context, and a GL context belongs
to the thread that made it, so every drawing call runs on one dedicated
thread; the app awaits it, so the UI keeps running while a picture is drawn.
A failure to draw (``render.RenderError``, e.g. no OSMesa) is raised to
the caller, which shows it instead of the picture; the study goes on.
``PreviewRenderer(enabled=False)`` draws nothing (the views then show a text
summary only), which keeps snapshot tests independent of the GPU/OSMesa.
"""

from __future__ import annotations

import asyncio
import contextlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from evorobogami.sim.design import Design
from evorobogami.sim.simulate import Result
from PIL import Image

# Animation playback: the 30 s walk is shown sped up, this many frames a second.
ANIMATION_FPS = 10.0


def _to_image(array: np.ndarray) -> Image.Image:
    return Image.fromarray(np.ascontiguousarray(array, dtype=np.uint8), mode="RGB")


class PreviewRenderer:
    """Draws design previews and walk animations as PIL images on one worker thread."""

    def __init__(self, *, enabled: bool = True) -> None:
        self.enabled = enabled
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render") if enabled else None
        if self._executor is not None:
            # The context and its shaders take about 0.5 s: make them while the participant reads the welcome.
            self._executor.submit(_warm_up)

    async def preview(self, design: Design, env_name: str, *, width: int, height: int) -> Image.Image | None:
        if self._executor is None:
            return None
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, _draw_preview, design, env_name, width, height)

    async def animation(
        self, result: Result, design: Design, env_name: str, *, width: int, height: int
    ) -> list[Image.Image]:
        if self._executor is None:
            return []
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(
            self._executor, _draw_animation, result, design, env_name, width, height
        )

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)


def _warm_up() -> None:
    from evorobogami import render

    # A failure here is reported by the first real drawing, where the participant sees it.
    with contextlib.suppress(render.RenderError):
        render.warm_up()


def _draw_preview(design: Design, env_name: str, width: int, height: int) -> Image.Image:
    from evorobogami import render

    return _to_image(render.preview(design, env=env_name, width=width, height=height))


def _draw_animation(result: Result, design: Design, env_name: str, width: int, height: int) -> list[Image.Image]:
    from evorobogami import render

    frames = render.animation_frames(result, design, env_name, width=width, height=height, fps=ANIMATION_FPS)
    return [_to_image(frame) for frame in frames]
