"""Previews and walking animations for the app, drawn off the UI thread and prepared as terminal lines.

render/ keeps one reusable offscreen OpenGL context, and a GL context belongs
to the thread that made it, so every drawing call runs on one dedicated
thread; the app awaits it, so the UI keeps running while a picture is drawn.
A failure to draw (``render.RenderError``, e.g. no OSMesa) is raised to
the caller, which shows it instead of the picture; the study goes on.
``PreviewRenderer(enabled=False)`` draws nothing (the views then show a text
summary only), which keeps snapshot tests independent of OSMesa.

A picture is drawn at exactly the terminal's pixel grid for its cells and
turned into Textual ``Strip`` lines once: a preview on the render thread
(three times supersampled), a walk's frames on the walk thread, one at a time
and in order (``TerminalWalk``): the first is handed over as soon as it is
drawn and plays while the rest are drawn, so the walk starts within tens of
milliseconds of the fitness instead of after every frame. A walk's frames are
drawn without supersampling and their colours rounded to multiples of
``WALK_COLOUR_STEP`` (cells then repeat colours and each style is made once,
kept from walk to walk); after its first second a walk is drawn at
``WALK_DRAW_FPS``, three times as fast as it plays, so a simulation started
meanwhile finds the CPU free (``bench/bench_render.py --walk`` measures all
of it against the old path). Playing or replaying a walk only swaps prepared
lines. How a picture becomes cells (quadrant blocks, the 16-colour palette) is
``tui.cells``; how the frames are kept out of the garbage collector's scans is
``tui.memory``.

Where the terminal has a graphics protocol (Sixel, Kitty), textual-image shows
the pictures instead, drawn at ``CELL_PIXELS`` per cell.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image
from textual.strip import Strip

from evorobogami.sim.design import Design
from evorobogami.sim.errors import DesignError
from evorobogami.tui.cells import (
    StyleCache,
    ansi16_lines,
    ansi16_picture,
    glyph_grid_pixels,
    picture_pixels,
    terminal_lines,
)
from evorobogami.tui.memory import frozen_in_batches

if TYPE_CHECKING:
    # Only named in annotations: the simulator (DART, scipy) is imported by the worker and by a walk's drawing,
    # not by the app's first screen (bench/bench_startup.py).
    from evorobogami.sim.morphology import Morphology
    from evorobogami.sim.simulation import Result

# One press of a turn key turns the view this far about the vertical.
TURN_STEP_DEG = 45.0
# Animation playback: the 30 s walk is shown sped up, this many frames a second.
ANIMATION_FPS = 10.0
# Previews are drawn at this many times the square-pixel grid and averaged: thin legs keep their colour.
TERMINAL_SUPERSAMPLE = 3
# A walk's frames are drawn at the square-pixel grid itself: a picture that changes ten times a second does not
# need the supersampling (it tripled the frames' cost), and their colours are rounded to multiples of this step
# (at most 4 of 255 off a channel), so cells repeat colours and their styles are made once, not once a cell.
WALK_SUPERSAMPLE = 1
WALK_COLOUR_STEP = 8
# A walk's first second is drawn at full speed; then its frames are drawn at most this many a second (three times
# as fast as they play): the drawing takes a few per cent of a core at any moment, so a simulation started meanwhile
# (this participant's, or another's on the same server) is not kept waiting for the CPU. (A lower thread priority
# was tried: a thread that holds the GIL and is kept off the CPU stalls the app's event loop, 0.6 s with four
# participants.)
WALK_BURST_FRAMES = 10
WALK_DRAW_FPS = 3 * ANIMATION_FPS
# The walks' styles, kept from one walk to the next (their colours are rounded: they repeat across walks).
_WALK_STYLES = StyleCache()
# Pixels per cell assumed for a graphics protocol; textual-image scales to the cells.
CELL_PIXELS = (10, 20)
MAX_PROTOCOL_WIDTH_PX = 640

@dataclass(frozen=True)
class Picture:
    """One picture ready for the screen: ``lines`` (one Strip per row of cells) or, for a graphics
    protocol, ``image``; ``cells`` is its (columns, rows). A preview also has ``part_ids``: (H, W) int,
    the part each of its pixels shows (-1 none), at any size of the picture's aspect, for a click."""

    cells: tuple[int, int]
    lines: tuple[Strip, ...] = ()
    image: Image.Image | None = None
    part_ids: np.ndarray | None = field(default=None, compare=False)

    def part_at(self, column: int, row: int) -> int | None:
        """The part shown in cell (``column``, ``row``): the one most of the cell's pixels show, legs first.

        A leg is a few pixels wide at a terminal's size: where a cell holds a leg
        and the body, the leg is the likelier aim.
        """
        if self.part_ids is None or not (0 <= column < self.cells[0] and 0 <= row < self.cells[1]):
            return None
        rows = _cell_span(row, self.cells[1], self.part_ids.shape[0])
        columns = _cell_span(column, self.cells[0], self.part_ids.shape[1])
        block = self.part_ids[rows, columns]
        shown = block[block >= 0]
        legs = shown[shown > 0]
        for candidates in (legs, shown):
            if candidates.size:
                return int(np.bincount(candidates).argmax())
        return None


def _cell_span(cell: int, cells: int, pixels: int) -> slice:
    """The pixels of cell number ``cell`` of ``cells`` across ``pixels`` (at least one)."""
    start = cell * pixels // cells
    return slice(start, max((cell + 1) * pixels // cells, start + 1))


@dataclass(eq=False)
class TerminalWalk:
    """A simulation's walk as the terminal shows it: a caption per frame, what it shows, and its frames, which
    arrive one by one while they are drawn (``drawn`` of ``len(walk)``; ``complete`` once the last is in).

    ``PreviewRenderer.animation`` hands it over with its first frame, so it can play while the rest are drawn.
    (``sim.simulation.Walk`` is the simulation itself; this is its pictures.)
    """

    result: Result
    design: Design
    env: str
    captions: tuple[str, ...]
    fitness_text: str = ""  # the recorded fitness in words, as the last frame's caption gives it
    fell_over: bool = False
    frames: list[Picture] = field(default_factory=list)
    complete: bool = False
    failure: Exception | None = None  # why drawing stopped before the last frame
    _stop: threading.Event = field(default_factory=threading.Event, repr=False)
    _done: Future[None] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        """The frames the walk has when complete (one per caption)."""
        return len(self.captions)

    def __bool__(self) -> bool:
        return bool(self.captions)

    @property
    def drawn(self) -> int:
        return len(self.frames)

    def has_frame(self, index: int) -> bool:
        return index < len(self.frames)

    def cancel(self) -> None:
        """Stop drawing the frames not drawn yet (the walk is no longer wanted)."""
        self._stop.set()

    @property
    def cancelled(self) -> bool:
        return self._stop.is_set()

    async def finished(self) -> None:
        """Return once every frame is drawn, drawing stopped (``cancel``) or it failed (``failure``)."""
        if self._done is not None:
            await asyncio.wrap_future(self._done)


@dataclass(frozen=True)
class View:
    """How the robot is shown: turned ``turns`` steps of ``TURN_STEP_DEG`` about the vertical (positive: the
    camera goes round to the robot's left), from straight above when ``from_above``, with the part at
    ``highlight`` (a ``Morphology.parts_at`` path) drawn in the highlight colour."""

    turns: int = 0
    from_above: bool = False
    highlight: str | None = None

    def camera(self) -> dict[str, float | None]:
        """The preview's camera direction (``render.preview``'s keywords; no elevation: the preview's choice)."""
        from evorobogami.render.stills import PREVIEW_AZIMUTH_DEG

        return self._turned(PREVIEW_AZIMUTH_DEG, None)

    def walk_camera(self) -> dict[str, float | None]:
        """The walk's camera direction (``render.animation_frames``'s keywords)."""
        from evorobogami.render.animation import CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG

        return self._turned(CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG)

    def _turned(self, azimuth_deg: float, elevation_deg: float | None) -> dict[str, float | None]:
        from evorobogami.render.stills import TOP_VIEW_ELEVATION_DEG

        elevation = TOP_VIEW_ELEVATION_DEG if self.from_above else elevation_deg
        return {"azimuth_deg": azimuth_deg + self.turns * TURN_STEP_DEG, "elevation_deg": elevation}

    def parts(self, morphology: Morphology) -> tuple[int, ...]:
        """The highlighted parts' indices; none when the path names a part this design no longer has."""
        if self.highlight is None:
            return ()
        try:
            return morphology.parts_at(self.highlight)
        except DesignError:
            return ()



def terminal_has_graphics_protocol() -> bool:
    """Whether textual-image found Sixel or the Kitty protocol on this process's terminal (asked at its import)."""
    from textual_image import renderable

    return renderable.Image in (renderable.SixelImage, renderable.TGPImage)


def _to_image(array: np.ndarray) -> Image.Image:
    return Image.fromarray(np.ascontiguousarray(array, dtype=np.uint8), mode="RGB")


def _protocol_pixels(cells: tuple[int, int]) -> tuple[int, int]:
    width, height = cells[0] * CELL_PIXELS[0], cells[1] * CELL_PIXELS[1]
    if width > MAX_PROTOCOL_WIDTH_PX:
        height, width = max(1, round(height * MAX_PROTOCOL_WIDTH_PX / width)), MAX_PROTOCOL_WIDTH_PX
    return width, height


class PreviewRenderer:
    """Draws design previews and walks as terminal pictures on one worker thread.

    ``graphics_protocol``: draw PIL images for textual-image instead;
    ``warm_up``: start ``start_warm_up`` now (else the caller does, when it suits it).
    """

    def __init__(
        self,
        *,
        enabled: bool = True,
        graphics_protocol: bool | None = None,
        warm_up: bool = True,
    ) -> None:
        self.enabled = enabled
        self.graphics_protocol = terminal_has_graphics_protocol() if graphics_protocol is None else graphics_protocol
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render") if enabled else None
        # Walks are drawn on a thread of their own, paced (``WALK_DRAW_FPS``): a preview is not queued behind a walk.
        self._walk_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="walk") if enabled else None
        self._warming = False
        self._latest: dict[object, int] = {}  # per lane, the number of the newest preview asked for
        if warm_up:
            self.start_warm_up()

    def start_warm_up(self) -> None:
        """Import the renderer and make its context and shaders (about 0.5 s, more on a busy machine) on the render
        thread, once: the app asks for it once its first screen is drawn, so that screen is not kept waiting."""
        if self._executor is not None and not self._warming:
            self._warming = True
            self._executor.submit(_warm_up)

    async def preview(
        self,
        design: Design,
        env: str,
        *,
        width: int,
        height: int,
        view: View | None = None,
        colours16: bool = False,
        lane: object = None,
    ) -> Picture | None:
        """The design on ``env`` as a picture ``width`` x ``height`` cells (None when drawing is off).

        ``colours16``: for a terminal of 16 colours (``ANSI16_COLOURS``). ``lane``: the caller's (a view's) own
        queue: a preview still waiting for the render thread when a newer one of its lane is asked for is not drawn
        (None), so a quick run of focus changes on a busy machine shows the last one's highlight, not each in turn.
        """
        if self._executor is None:
            return None
        number = self._latest.get(lane, 0) + 1
        self._latest[lane] = number
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(
            self._executor, self._draw_preview_if_newest, lane, number, design, env, (width, height),
            view or View(), colours16,
        )

    def _draw_preview_if_newest(
        self, lane: object, number: int, design: Design, env: str, cells: tuple[int, int], view: View,
        colours16: bool,
    ) -> Picture | None:
        if self._latest.get(lane) != number:
            return None  # superseded while it waited: the newer one follows in the queue
        return self._draw_preview(design, env, cells, view, colours16)

    async def animation(
        self,
        result: Result,
        design: Design,
        env: str,
        *,
        width: int,
        height: int,
        view: View | None = None,
        colours16: bool = False,
        paced: bool = True,
    ) -> TerminalWalk:
        """The walk of ``result`` as frames ``width`` x ``height`` cells (no frames when drawing is off).

        Returns as soon as the first frame is drawn; the others follow on the walk thread (``TerminalWalk.drawn``,
        ``finished``), after the first ``WALK_BURST_FRAMES`` at most ``WALK_DRAW_FPS`` a second when ``paced``
        (a walk to play; one to rest on its last frame is drawn at full speed). A failure before the first frame
        is raised; a later one stops the frames (``failure``).
        """
        from evorobogami import render

        captions = tuple(caption.replace("\n", " · ") for caption in render.frame_captions(result, fps=ANIMATION_FPS))
        fell = not result.failed and render.fell_over(result)
        walk = TerminalWalk(result, design, env, captions, render.recorded_fitness_text(result), fell)
        if self._walk_executor is None:
            walk.captions, walk.complete = (), True
            return walk
        loop = asyncio.get_running_loop()
        first: asyncio.Future[None] = loop.create_future()

        def first_frame_drawn() -> None:
            loop.call_soon_threadsafe(_settle, first, None)

        walk._done = self._walk_executor.submit(
            self._draw_walk, walk, (width, height), view or View(), colours16, first_frame_drawn, paced
        )
        walk._done.add_done_callback(lambda done: loop.call_soon_threadsafe(_settle, first, done.exception()))
        try:
            await first
        except asyncio.CancelledError:
            walk.cancel()
            raise
        return walk

    def close(self) -> None:
        for executor in (self._walk_executor, self._executor):
            if executor is not None:
                executor.shutdown(wait=True, cancel_futures=True)

    # ------------------------------------------------------------ on the render thread

    def _draw_preview(
        self, design: Design, env: str, cells: tuple[int, int], view: View | None = None, colours16: bool = False
    ) -> Picture:
        from evorobogami.render.stills import preview_scene
        from evorobogami.sim.morphology import build_morphology

        view = view or View()
        morphology = build_morphology(design)
        highlight = view.parts(morphology)
        options: dict[str, Any] = {"env": env, "highlight": highlight, **view.camera()}
        if self.graphics_protocol:
            width, height = _protocol_pixels(cells)
            scene = preview_scene(morphology, width=width, height=height, **options)
            return Picture(cells, image=_to_image(scene.render()), part_ids=scene.render_part_ids())
        width, height = picture_pixels(cells)
        scene = preview_scene(morphology, width=width, height=height, supersample=TERMINAL_SUPERSAMPLE, **options)
        ids = scene.render_part_ids()
        if colours16:
            grid_ids = scene.render_part_ids(*glyph_grid_pixels(cells), ground=True)
            lines = ansi16_lines(ansi16_picture(grid_ids, morphology, highlight))
        else:
            lines = terminal_lines(scene.render())
        return Picture(cells, lines=lines, part_ids=ids)

    def _draw_walk(
        self,
        walk: TerminalWalk,
        cells: tuple[int, int],
        view: View,
        colours16: bool,
        first_frame_drawn: Callable[[], None],
        paced: bool = True,
    ) -> None:
        """Draw ``walk``'s frames in order into ``walk.frames``, calling ``first_frame_drawn`` after the first;
        stops early when the walk is cancelled. A failure after the first frame is kept in ``walk.failure``.

        ``paced``: after ``WALK_BURST_FRAMES``, frame n is not drawn before ``(n - WALK_BURST_FRAMES) /
        WALK_DRAW_FPS`` s from the start (a wait that holds neither the CPU nor the GIL).
        """
        started = time.monotonic()
        try:
            for picture in self.walk_pictures(walk, cells, view, colours16):
                walk.frames.append(picture)
                drawn = len(walk.frames)
                if drawn == 1:
                    first_frame_drawn()
                if paced and drawn >= WALK_BURST_FRAMES:
                    walk._stop.wait(started + (drawn + 1 - WALK_BURST_FRAMES) / WALK_DRAW_FPS - time.monotonic())
                if walk._stop.is_set():
                    return
        except Exception as exc:
            walk.failure = exc
            if not walk.frames:
                raise  # to the caller, which has no frame to show
            return
        walk.complete = True

    def walk_pictures(
        self,
        walk: TerminalWalk,
        cells: tuple[int, int],
        view: View | None = None,
        colours16: bool = False,
        *,
        supersample: int = WALK_SUPERSAMPLE,
        colour_step: int = WALK_COLOUR_STEP,
    ) -> Iterator[Picture]:
        """``walk``'s frames as pictures, one at a time (on the thread that holds the walk's drawing).

        ``supersample``, ``colour_step``: as ``WALK_SUPERSAMPLE`` and ``WALK_COLOUR_STEP`` (a benchmark draws the
        frames as they were drawn before: 3 and 1). The objects made are left out of the collector's full scans
        (``tui.memory.long_lived_objects``) a batch of frames at a time.
        """
        from evorobogami import render

        view = view or View()
        options = {"fps": ANIMATION_FPS, "caption": False, **view.walk_camera()}
        result, design, env = walk.result, walk.design, walk.env
        if self.graphics_protocol:
            width, height = _protocol_pixels(cells)
            for image in render.iter_animation_frames(result, design, env, width=width, height=height, **options):
                yield Picture(cells, image=_to_image(image))
            return
        width, height = picture_pixels(cells)
        styles = _WALK_STYLES if colour_step > 1 else StyleCache()
        if colours16:
            from evorobogami.sim.morphology import build_morphology

            morphology = build_morphology(design)
            grid = glyph_grid_pixels(cells)
            ids = render.iter_animation_frames(
                result, design, env, width=width, height=height, supersample=1,
                draw=lambda scene: scene.render_part_ids(*grid, ground=True), **options,
            )
            pictures = (
                Picture(cells, lines=ansi16_lines(ansi16_picture(frame, morphology, ()), styles))
                for frame in ids
            )
        else:
            images = render.iter_animation_frames(
                result, design, env, width=width, height=height, supersample=supersample, **options
            )
            pictures = (
                Picture(cells, lines=terminal_lines(image, styles, colour_step)) for image in images
            )
        yield from frozen_in_batches(pictures)


def _settle(future: asyncio.Future[None], exception: BaseException | None) -> None:
    if future.done():
        return
    if exception is None:
        future.set_result(None)
    else:
        future.set_exception(exception)


def _warm_up() -> None:
    from evorobogami import render

    # A failure here is reported by the first real drawing, where the participant sees it.
    with contextlib.suppress(render.RenderError):
        render.warm_up()
