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
lines. The cells are Unicode quadrant blocks, 2x2 pixels a cell in two
colours (the best split of the four into two groups, each drawn in its mean):
against a picture drawn at the finer grid they show 13-35% less mean colour
error than half blocks ("▀", 1x2 pixels a cell, kept in
``bench/bench_render.py --glyphs``, which measures the two), and thin legs
stay sharp.

A cell is about twice as tall as it is wide, so a quadrant pixel is half as
wide as it is tall: the picture is drawn with square pixels at twice its
height and averaged down in height, keeping the robot's proportions.

Where the terminal has a graphics protocol (Sixel, Kitty), textual-image shows
the pictures instead, drawn at ``CELL_PIXELS`` per cell.

In a terminal of 16 colours (``TERM=screen``, ``xterm`` without 256color)
Rich would match every shaded colour to the nearest of the 16: the body came
out white on a light-grey floor. There the picture is drawn from which part
each pixel shows (``RobotScene.render_part_ids``), one of the 16 colours a part
(``ANSI16_COLORS``: sky black, terrain grey (bright black), the marking of +x
green, body bright white, legs bright blue and bright cyan by link, the
front-left leg bright red and bright magenta, the highlight bright yellow),
in the very colours Rich matches against, so they reach the terminal as
those numbers.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image
from rich.color import Color
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip

from evorobogami.sim.design import Design
from evorobogami.sim.errors import DesignError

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
# Styles kept for walks at most (about 200 bytes each); the cache starts afresh when full.
MAX_CACHED_STYLES = 50_000
# Pixels per cell assumed for a graphics protocol; textual-image scales to the cells.
CELL_PIXELS = (10, 20)
MAX_PROTOCOL_WIDTH_PX = 640
# A quadrant cell's pixels (columns, rows), and the square pixels drawn for it, whose rows are averaged down to it.
GLYPH_PIXELS = (2, 2)
SQUARE_PIXELS = (2, 4)

# The 16-colour picture: ANSI colour numbers per role (links alternate between the pair, hip first).
ANSI16_COLORS: dict[str, int | tuple[int, int]] = {
    "none": 0, "ground": 8, "marking": 2, "body": 15, "leg": (12, 14), "front_left": (9, 13), "highlight": 11,
}

# Quadrant blocks indexed by which of the cell's pixels take the foreground: bit 0 top-left, 1 top-right,
# 2 bottom-left, 3 bottom-right.
QUADRANT_GLYPHS = " ▘▝▀▖▌▞▛▗▚▐▜▄▙▟█"
_QUADRANT_MASKS = np.array([[(mask >> bit) & 1 for bit in range(4)] for mask in range(16)], dtype=bool)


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


def _glyph_grid_pixels(cells: tuple[int, int]) -> tuple[int, int]:
    """(width, height) of a picture of ``cells`` at the quadrant blocks' own pixel grid."""
    per_x, per_y = GLYPH_PIXELS
    return cells[0] * per_x, cells[1] * per_y


def picture_pixels(cells: tuple[int, int]) -> tuple[int, int]:
    """(width, height) in square pixels to draw a picture of ``cells`` (columns, rows) at."""
    per_x, per_y = SQUARE_PIXELS
    return cells[0] * per_x, cells[1] * per_y


def to_glyph_grid(image: np.ndarray) -> np.ndarray:
    """A picture drawn at ``picture_pixels`` averaged down to the quadrant pixel grid (cells x ``GLYPH_PIXELS``)."""
    return np.asarray(Image.fromarray(image).reduce((1, SQUARE_PIXELS[1] // GLYPH_PIXELS[1])))


class _StyleCache(dict[int, Style]):
    """Rich styles by a cell's two colours packed in one int (``_colour_keys``): a picture repeats few colours."""

    def __missing__(self, key: int) -> Style:
        foreground = Color.from_rgb((key >> 40) & 255, (key >> 32) & 255, (key >> 24) & 255)
        background = Color.from_rgb((key >> 16) & 255, (key >> 8) & 255, key & 255)
        style = Style(color=foreground, bgcolor=background)
        if len(self) >= MAX_CACHED_STYLES:
            self.clear()
        self[key] = style
        return style


# The walks' styles, kept from one walk to the next (their colours are rounded: they repeat across walks).
_WALK_STYLES = _StyleCache()


def _colour_keys(foreground: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(R, C) int64: each cell's foreground and background RGB (R, C, 3) uint8 in one number."""
    channels = np.concatenate([foreground, background], axis=2).astype(np.int64)
    shifts = np.arange(40, -1, -8, dtype=np.int64)
    return (channels << shifts).sum(axis=2)


def quantised(colours: np.ndarray, step: int) -> np.ndarray:
    """uint8 colours rounded to the nearest multiple of ``step`` (255 at the top), per channel; step 1: as they are."""
    if step <= 1:
        return colours
    return np.minimum((colours.astype(np.uint16) + step // 2) // step * step, 255).astype(np.uint8)


def _strips(
    glyphs: np.ndarray, foreground: np.ndarray, background: np.ndarray, styles: _StyleCache
) -> tuple[Strip, ...]:
    """Lines of cells: ``glyphs`` (R, C) str, colours (R, C, 3) uint8; runs of one style become one segment.

    The runs are found with numpy for the whole picture at once; Python touches each run once, not each cell.
    """
    keys = _colour_keys(foreground, background)
    rows, columns = keys.shape
    starts_here = np.ones(keys.shape, dtype=bool)  # a run starts at each row's first cell and at each change
    starts_here[:, 1:] = keys[:, 1:] != keys[:, :-1]
    starts = np.flatnonzero(starts_here)
    # A run ends where the next one starts: the next run of its row, or the next row's first.
    bounds = [*starts.tolist(), rows * columns]
    text = "".join(glyphs.ravel().tolist())
    run_keys = keys.ravel()[starts].tolist()
    segments = [
        Segment(text[start:end], styles[key]) for start, end, key in zip(bounds, bounds[1:], run_keys, strict=False)
    ]
    row_ends = np.cumsum(starts_here.sum(axis=1)).tolist()
    return tuple(
        Strip(segments[start:end], columns) for start, end in zip([0, *row_ends], row_ends, strict=False)
    )


def quadrant_cells(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(2R, 2C, 3) uint8 RGB as quadrant cells: (mask index (R, C), foreground (R, C, 3), background (R, C, 3)).

    Each cell's four pixels are split into the two groups (of the 16 masks)
    that leave the least squared colour error; each group is drawn in its mean.
    """
    rows, columns = image.shape[0] // 2, image.shape[1] // 2
    cells = image[: rows * 2, : columns * 2].reshape(rows, 2, columns, 2, 3).transpose(0, 2, 1, 3, 4)
    pixels = cells.reshape(rows * columns, 4, 3)  # order: top-left, top-right, bottom-left, bottom-right
    best = np.zeros(rows * columns, dtype=np.intp)
    foreground = pixels[:, 0].astype(float)
    background = foreground.copy()
    # A cell of one colour is mask 0 (all background); only the others are split.
    mixed = np.flatnonzero((pixels != pixels[:, :1]).any(axis=(1, 2)))
    if mixed.size:
        split, foreground[mixed], background[mixed] = _best_splits(pixels[mixed].astype(np.int64))
        best[mixed] = split
    shape = (rows, columns)
    return (
        best.reshape(shape),
        np.rint(foreground).astype(np.uint8).reshape(*shape, 3),
        np.rint(background).astype(np.uint8).reshape(*shape, 3),
    )


def _best_splits(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 4, 3) int cells: (mask index (N,), foreground mean (N, 3), background mean (N, 3)) of the best split.

    A split's squared error is sum |p|^2 - |S_in|^2 / n_in - |S_out|^2 / n_out
    (S: a group's colour sum), and the first term is the same for every split:
    the best split maximises the rest, here times 12 so it is an exact integer.
    Masks m and 15 - m are the same split (the groups swapped): only the first 8
    are tried, and argmax keeps the lowest of ties, so no cell is drawn inverted
    for nothing.
    """
    masks = _QUADRANT_MASKS[:8].astype(np.int64)  # (8, 4)
    count_in = masks.sum(axis=1)
    count_out = 4 - count_in
    sum_in = np.matmul(masks, pixels)  # (N, 8, 3)
    sum_out = pixels.sum(axis=1, keepdims=True) - sum_in
    weight_in = np.where(count_in > 0, 12 // np.maximum(count_in, 1), 0)
    score = np.einsum("nmk,nmk->nm", sum_in, sum_in) * weight_in
    score += np.einsum("nmk,nmk->nm", sum_out, sum_out) * (12 // count_out)
    best = score.argmax(axis=1)
    chosen = np.arange(len(best))
    foreground = sum_in[chosen, best] / np.maximum(count_in[best], 1)[:, None]
    background = sum_out[chosen, best] / count_out[best][:, None]
    # An empty group's mean is 0: give it the other group's colour, so the cell's style repeats its neighbours'.
    empty = best == 0
    foreground[empty] = background[empty]
    return best, foreground, background


def quadrant_lines(
    image: np.ndarray,
    styles: _StyleCache | None = None,
    palette: np.ndarray | None = None,
    colour_step: int = 1,
) -> tuple[Strip, ...]:
    """(2R, 2C, 3) uint8 RGB as R lines of quadrant blocks; with a ``palette`` (K, 3), every cell's two
    colours are the nearest of its (a cell of three colours would otherwise show a mean of them); else
    rounded to multiples of ``colour_step`` (``quantised``)."""
    best, foreground, background = quadrant_cells(image)
    if palette is not None:
        foreground, background = (_nearest(colours, palette) for colours in (foreground, background))
    else:
        foreground, background = quantised(foreground, colour_step), quantised(background, colour_step)
    glyphs = np.asarray(list(QUADRANT_GLYPHS))[best]
    foreground = _unseen_foreground_repeated(best, foreground)
    return _strips(glyphs, foreground, background, _StyleCache() if styles is None else styles)


def _unseen_foreground_repeated(best: np.ndarray, foreground: np.ndarray) -> np.ndarray:
    """A blank cell (mask 0) shows no foreground: give it the one of the last cell before it in its row that has
    one, so a run of one style goes on through it (fewer segments, the same picture)."""
    columns = np.arange(best.shape[1])
    source = np.maximum.accumulate(np.where(best != 0, columns, -1), axis=1)
    source = np.where((best == 0) & (source >= 0), source, columns)
    return np.take_along_axis(foreground, source[..., None], axis=1)


def _nearest(colours: np.ndarray, palette: np.ndarray) -> np.ndarray:
    distances = ((colours[..., None, :].astype(int) - palette.astype(int)) ** 2).sum(axis=-1)
    return palette[distances.argmin(axis=-1)]


def ansi16_palette() -> np.ndarray:
    """(16, 3) uint8: the RGB Rich matches each of the 16 ANSI colours by (so it maps these to exactly them)."""
    from rich._palettes import STANDARD_PALETTE

    return np.asarray([tuple(STANDARD_PALETTE[number]) for number in range(16)], dtype=np.uint8)


def ansi16_picture(part_ids: np.ndarray, morphology: Morphology, highlight: tuple[int, ...]) -> np.ndarray:
    """(H, W, 3) uint8: ``part_ids`` (H, W) painted in ``ANSI16_COLORS`` (RGB from ``ansi16_palette``)."""
    numbers = []
    for index, (part, role) in enumerate(zip(morphology.parts, morphology.part_colors(), strict=True)):
        choice = ANSI16_COLORS["highlight" if index in highlight else role]
        numbers.append(choice[part.link % 2] if isinstance(choice, tuple) else choice)
    # Indices -3, -2 and -1 (render.scene's MARKING_ID, GROUND_ID, none): the marking of +x, the terrain, the sky.
    for name in ("marking", "ground", "none"):
        choice = ANSI16_COLORS[name]
        numbers.append(choice[0] if isinstance(choice, tuple) else choice)
    return ansi16_palette()[np.asarray(numbers)][part_ids]


def quadrant_reconstruction(image: np.ndarray) -> np.ndarray:
    """What the quadrant cells of ``image`` show, as a (2R, 2C, 3) picture (for measuring their error)."""
    best, foreground, background = quadrant_cells(image)
    masks = _QUADRANT_MASKS[best]  # (R, C, 4)
    shown = np.where(masks[..., None], foreground[:, :, None, :], background[:, :, None, :])
    rows, columns = best.shape
    return shown.reshape(rows, columns, 2, 2, 3).transpose(0, 2, 1, 3, 4).reshape(rows * 2, columns * 2, 3)


def terminal_lines(image: np.ndarray, styles: _StyleCache | None = None, colour_step: int = 1) -> tuple[Strip, ...]:
    """A picture drawn at ``picture_pixels`` as lines of cells (colours rounded to ``colour_step``)."""
    return quadrant_lines(to_glyph_grid(image), _StyleCache() if styles is None else styles, colour_step=colour_step)


def ansi16_lines(grid: np.ndarray, styles: _StyleCache | None = None) -> tuple[Strip, ...]:
    """A 16-colour picture already at the quadrant pixel grid (``ansi16_picture``) as lines of cells."""
    return quadrant_lines(grid, styles, palette=ansi16_palette())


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
        colors16: bool = False,
        lane: object = None,
    ) -> Picture | None:
        """The design on ``env`` as a picture ``width`` x ``height`` cells (None when drawing is off).

        ``colors16``: for a terminal of 16 colours (``ANSI16_COLORS``). ``lane``: the caller's (a view's) own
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
            view or View(), colors16,
        )

    def _draw_preview_if_newest(
        self, lane: object, number: int, design: Design, env: str, cells: tuple[int, int], view: View,
        colors16: bool,
    ) -> Picture | None:
        if self._latest.get(lane) != number:
            return None  # superseded while it waited: the newer one follows in the queue
        return self._draw_preview(design, env, cells, view, colors16)

    async def animation(
        self,
        result: Result,
        design: Design,
        env: str,
        *,
        width: int,
        height: int,
        view: View | None = None,
        colors16: bool = False,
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
            self._draw_walk, walk, (width, height), view or View(), colors16, first_frame_drawn, paced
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
        self, design: Design, env: str, cells: tuple[int, int], view: View | None = None, colors16: bool = False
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
        if colors16:
            grid_ids = scene.render_part_ids(*_glyph_grid_pixels(cells), ground=True)
            lines = ansi16_lines(ansi16_picture(grid_ids, morphology, highlight))
        else:
            lines = terminal_lines(scene.render())
        return Picture(cells, lines=lines, part_ids=ids)

    def _draw_walk(
        self,
        walk: TerminalWalk,
        cells: tuple[int, int],
        view: View,
        colors16: bool,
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
            for picture in self.walk_pictures(walk, cells, view, colors16):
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
        colors16: bool = False,
        *,
        supersample: int = WALK_SUPERSAMPLE,
        colour_step: int = WALK_COLOUR_STEP,
    ) -> Iterator[Picture]:
        """``walk``'s frames as pictures, one at a time (on the thread that holds the walk's drawing).

        ``supersample``, ``colour_step``: as ``WALK_SUPERSAMPLE`` and ``WALK_COLOUR_STEP`` (a benchmark draws the
        frames as they were drawn before: 3 and 1). The objects made are left out of the collector's full scans
        (``long_lived_objects``) a batch of frames at a time.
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
        styles = _WALK_STYLES if colour_step > 1 else _StyleCache()
        if colors16:
            from evorobogami.sim.morphology import build_morphology

            morphology = build_morphology(design)
            grid = _glyph_grid_pixels(cells)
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
        yield from _frozen_in_batches(pictures)


def _settle(future: asyncio.Future[None], exception: BaseException | None) -> None:
    if future.done():
        return
    if exception is None:
        future.set_result(None)
    else:
        future.set_exception(exception)


def _frozen_in_batches(pictures: Iterator[Picture], batch: int = 16) -> Iterator[Picture]:
    """``pictures``, each batch of them made inside ``long_lived_objects`` (the first alone: it is awaited)."""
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


def _warm_up() -> None:
    from evorobogami import render

    # A failure here is reported by the first real drawing, where the participant sees it.
    with contextlib.suppress(render.RenderError):
        render.warm_up()
