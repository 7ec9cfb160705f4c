"""Draw a captured terminal screen into a PNG, one cell per character, as a terminal shows it.

    tmux capture-pane -e -p -N -t SESSION > screen.ans   # -e: with colours, -N: with trailing spaces
    python scripts/screen2png.py screen.ans screen.png 80 24

scripts/figures.sh draws the docs' screen captures with it. The ANSI codes are read by rich (true colour,
256 and 16 colours; reverse and dim as a terminal applies them); block and quadrant characters (U+2580-U+259F)
are drawn as filled shapes, as terminals draw them, so the robot pictures show as they do on screen, and every
other character in DejaVu Sans Mono (the copy matplotlib ships, so no system font is needed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib
from PIL import Image, ImageDraw, ImageFont
from rich.ansi import AnsiDecoder
from rich.cells import cell_len
from rich.color import Color
from rich.console import Console

CELL_WIDTH, CELL_HEIGHT = 10, 20  # pixels; a 16-pixel font fills a cell as in a usual terminal
FONT_SIZE = 16
DEFAULT_FOREGROUND, DEFAULT_BACKGROUND = (204, 204, 204), (12, 12, 12)
RGB = tuple[int, int, int]
# Quadrants lit by each block character: upper left 1, upper right 2, lower left 4, lower right 8.
QUADRANTS = {"▘": 1, "▝": 2, "▖": 4, "▗": 8, "▀": 3, "▄": 12, "▌": 5, "▐": 10, "▚": 9, "▞": 6,
             "▛": 7, "▜": 11, "▙": 13, "▟": 14, "█": 15}
LOWER_EIGHTHS = range(0x2581, 0x2588)  # ▁ to ▇: the lower n/8 of the cell


def _font(bold: bool) -> ImageFont.FreeTypeFont:
    name = "DejaVuSansMono-Bold.ttf" if bold else "DejaVuSansMono.ttf"
    return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), FONT_SIZE)


def _rgb(color: Color | None, default: RGB) -> RGB:
    if color is None or color.is_default:
        return default
    true = color.get_truecolor()
    return (true.red, true.green, true.blue)


def draw_screen(captured: str, columns: int, rows: int) -> Image.Image:
    """The screen ``captured`` (capture-pane -e output: a line per row) as an image of ``columns`` x ``rows`` cells."""
    lines = captured.split("\n")
    image = Image.new("RGB", (columns * CELL_WIDTH, rows * CELL_HEIGHT), DEFAULT_BACKGROUND)
    draw = ImageDraw.Draw(image)
    fonts = {False: _font(False), True: _font(True)}
    console = Console(width=columns, color_system="truecolor", force_terminal=True)
    # One decoder for the whole capture: tmux carries the colours and attributes over from one line to the next
    # (a line that goes on in the previous line's background repeats no code), so a decoder per line would draw
    # such cells in the default background (black strips beside filled buttons in 16 colours).
    decoder = AnsiDecoder()
    for row, line in enumerate(lines[:rows]):
        column = 0
        for segment in decoder.decode_line(line).render(console):
            style = segment.style
            foreground = _rgb(style.color if style else None, DEFAULT_FOREGROUND)
            background = _rgb(style.bgcolor if style else None, DEFAULT_BACKGROUND)
            if style and style.reverse:
                foreground, background = background, foreground
            if style and style.dim:  # a dim colour is drawn part way to the background, as terminals do
                foreground = (
                    int(foreground[0] * 0.6 + background[0] * 0.4),
                    int(foreground[1] * 0.6 + background[1] * 0.4),
                    int(foreground[2] * 0.6 + background[2] * 0.4),
                )
            for char in segment.text:
                width = max(cell_len(char), 1)
                x, y = column * CELL_WIDTH, row * CELL_HEIGHT
                draw.rectangle([x, y, x + width * CELL_WIDTH - 1, y + CELL_HEIGHT - 1], fill=background)
                if char in QUADRANTS:
                    lit = QUADRANTS[char]
                    half_w, half_h = CELL_WIDTH // 2, CELL_HEIGHT // 2
                    for bit, (dx, dy) in ((1, (0, 0)), (2, (half_w, 0)), (4, (0, half_h)), (8, (half_w, half_h))):
                        if lit & bit:
                            draw.rectangle([x + dx, y + dy, x + dx + half_w - 1, y + dy + half_h - 1], fill=foreground)
                elif ord(char) in LOWER_EIGHTHS:
                    eighths = ord(char) - 0x2580
                    draw.rectangle([x, y + CELL_HEIGHT - CELL_HEIGHT * eighths // 8, x + CELL_WIDTH - 1,
                                    y + CELL_HEIGHT - 1], fill=foreground)
                elif char.strip():
                    draw.text((x, y + 1), char, font=fonts[bool(style and style.bold)], fill=foreground)
                    if style and style.underline:
                        draw.line([x, y + CELL_HEIGHT - 2, x + width * CELL_WIDTH - 1, y + CELL_HEIGHT - 2],
                                  fill=foreground)
                column += width
    return image


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("captured", type=Path, help="capture-pane -e -p -N output")
    parser.add_argument("out", type=Path, help="the PNG to write")
    parser.add_argument("columns", type=int)
    parser.add_argument("rows", type=int)
    args = parser.parse_args(argv)
    try:
        captured = args.captured.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        print(f"screen2png: cannot read {args.captured}: {error.strerror}", file=sys.stderr)
        return 2
    draw_screen(captured, args.columns, args.rows).save(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
