"""How a picture becomes terminal cells: Unicode quadrant blocks in two colours, or a 16-colour palette.

A picture is drawn at exactly the terminal's pixel grid for its cells and
turned into Textual ``Strip`` lines once. The cells are Unicode quadrant
blocks, 2x2 pixels a cell in two colours (the best split of the four into two
groups, each drawn in its mean): against a picture drawn at the finer grid
they show 13-35% less mean colour error than half blocks ("▀", 1x2 pixels a
cell, kept in ``bench/bench_render.py --glyphs``, which measures the two), and
thin legs stay sharp. Styles are cached (``StyleCache``): a walk's colours are
rounded so that its cells repeat them and each style is made once.

A cell is about twice as tall as it is wide, so a quadrant pixel is half as
wide as it is tall: the picture is drawn with square pixels at twice its
height and averaged down in height, keeping the robot's proportions.

In a terminal of 16 colours (``TERM=screen``, ``xterm`` without 256color)
Rich would match every shaded colour to the nearest of the 16: the body came
out white on a light-grey floor. There the picture is drawn from which part
each pixel shows (``RobotScene.render_part_ids``), one of the 16 colours a part
(``ANSI16_COLOURS``: sky black, terrain grey (bright black), the marking of +x
green, body bright white, legs bright blue and bright cyan by link, the
front-left leg bright red and bright magenta, the highlight bright yellow),
in the very colours Rich matches against, so they reach the terminal as
those numbers.

Pure functions of arrays (numpy, Rich, Textual's Strip): no renderer, no thread.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PIL import Image
from rich.color import Color
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip

if TYPE_CHECKING:
    from evorobogami.sim.morphology import Morphology

# Styles kept for walks at most (about 200 bytes each); the cache starts afresh when full.
MAX_CACHED_STYLES = 50_000
# A quadrant cell's pixels (columns, rows), and the square pixels drawn for it, whose rows are averaged down to it.
GLYPH_PIXELS = (2, 2)
SQUARE_PIXELS = (2, 4)

# The 16-colour picture: ANSI colour numbers per role (links alternate between the pair, hip first).
ANSI16_COLOURS: dict[str, int | tuple[int, int]] = {
    "none": 0, "ground": 8, "marking": 2, "body": 15, "leg": (12, 14), "front_left": (9, 13), "highlight": 11,
}

# Quadrant blocks indexed by which of the cell's pixels take the foreground: bit 0 top-left, 1 top-right,
# 2 bottom-left, 3 bottom-right.
QUADRANT_GLYPHS = " ▘▝▀▖▌▞▛▗▚▐▜▄▙▟█"
_QUADRANT_MASKS = np.array([[(mask >> bit) & 1 for bit in range(4)] for mask in range(16)], dtype=bool)



def glyph_grid_pixels(cells: tuple[int, int]) -> tuple[int, int]:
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


class StyleCache(dict[int, Style]):
    """Rich styles by a cell's two colours packed in one int (``_colour_keys``): a picture repeats few colours."""

    def __missing__(self, key: int) -> Style:
        foreground = Color.from_rgb((key >> 40) & 255, (key >> 32) & 255, (key >> 24) & 255)
        background = Color.from_rgb((key >> 16) & 255, (key >> 8) & 255, key & 255)
        style = Style(color=foreground, bgcolor=background)
        if len(self) >= MAX_CACHED_STYLES:
            self.clear()
        self[key] = style
        return style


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
    glyphs: np.ndarray, foreground: np.ndarray, background: np.ndarray, styles: StyleCache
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
    styles: StyleCache | None = None,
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
    return _strips(glyphs, foreground, background, StyleCache() if styles is None else styles)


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
    """(H, W, 3) uint8: ``part_ids`` (H, W) painted in ``ANSI16_COLOURS`` (RGB from ``ansi16_palette``)."""
    numbers = []
    for index, (part, role) in enumerate(zip(morphology.parts, morphology.part_colours(), strict=True)):
        choice = ANSI16_COLOURS["highlight" if index in highlight else role]
        numbers.append(choice[part.link % 2] if isinstance(choice, tuple) else choice)
    # Indices -3, -2 and -1 (render.scene's MARKING_ID, GROUND_ID, none): the marking of +x, the terrain, the sky.
    for name in ("marking", "ground", "none"):
        choice = ANSI16_COLOURS[name]
        numbers.append(choice[0] if isinstance(choice, tuple) else choice)
    return ansi16_palette()[np.asarray(numbers)][part_ids]


def quadrant_reconstruction(image: np.ndarray) -> np.ndarray:
    """What the quadrant cells of ``image`` show, as a (2R, 2C, 3) picture (for measuring their error)."""
    best, foreground, background = quadrant_cells(image)
    masks = _QUADRANT_MASKS[best]  # (R, C, 4)
    shown = np.where(masks[..., None], foreground[:, :, None, :], background[:, :, None, :])
    rows, columns = best.shape
    return shown.reshape(rows, columns, 2, 2, 3).transpose(0, 2, 1, 3, 4).reshape(rows * 2, columns * 2, 3)


def terminal_lines(image: np.ndarray, styles: StyleCache | None = None, colour_step: int = 1) -> tuple[Strip, ...]:
    """A picture drawn at ``picture_pixels`` as lines of cells (colours rounded to ``colour_step``)."""
    return quadrant_lines(to_glyph_grid(image), StyleCache() if styles is None else styles, colour_step=colour_step)


def ansi16_lines(grid: np.ndarray, styles: StyleCache | None = None) -> tuple[Strip, ...]:
    """A 16-colour picture already at the quadrant pixel grid (``ansi16_picture``) as lines of cells."""
    return quadrant_lines(grid, styles, palette=ansi16_palette())
