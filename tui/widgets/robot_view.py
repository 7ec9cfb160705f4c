"""The centre of the designer: the robot preview, or its walking animation after a simulation.

The preview is redrawn after each change, debounced (a slider drag asks for
many), and drawn off the UI thread by ``tui.rendering.PreviewRenderer``; a
newer request supersedes an older one. The animation is played by swapping
frames on a timer (textual-image shows still images only). Under the
picture, a one-line summary of the design (sizes, mass) that needs no
renderer.
"""

from __future__ import annotations

import sys

from evorobogami.render.errors import RenderError
from evorobogami.sim.design import Design
from evorobogami.sim.morphology import build_morphology
from evorobogami.tui.rendering import ANIMATION_FPS, PreviewRenderer
from PIL import Image as PILImage
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.timer import Timer
from textual.widgets import Static
from textual_image.widget import HalfcellImage
from textual_image.widget import Image as TerminalImage

PREVIEW_DEBOUNCE_S = 0.25
# The last frame (with the final fitness) stays up this long before the walk starts again.
LOOP_PAUSE_S = 1.5
# Pixels per terminal cell assumed when choosing a render size; textual-image scales to the cells.
CELL_PIXELS = (10, 20)
MAX_RENDER_WIDTH = 640


def image_widget_class() -> type[TerminalImage | HalfcellImage]:
    """The best image protocol of a real terminal, else coloured half blocks (textual-serve's browser terminal)."""
    stdout = sys.__stdout__
    return TerminalImage if stdout is not None and stdout.isatty() else HalfcellImage


def design_summary(design: Design) -> str:
    morphology = build_morphology(design)
    x, y, z = (size * 100 for size in morphology.body_size_m)
    legs = ", ".join(str(leg.num_links) for leg in design.legs)
    mass = morphology.total_mass_kg
    return f"body {x:.1f}×{y:.1f}×{z:.1f} cm · {design.num_legs} legs (links {legs}) · {mass:.2f} kg"


class RobotView(Vertical):
    """Shows ``design`` on ``env_name``; ``play`` swaps in an animation until the next design."""

    def __init__(self, renderer: PreviewRenderer, env_name: str, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.renderer = renderer
        self.env_name = env_name
        self._design: Design | None = None
        self._debounce: Timer | None = None
        self._frames: list[PILImage.Image] = []
        self._frame_index = 0
        self._player: Timer | None = None

    def compose(self) -> ComposeResult:
        self._image = image_widget_class()(id="robot-image")
        yield self._image
        yield Static(
            "" if self.renderer.enabled else "(preview drawing is off)", id="robot-placeholder"
        )
        yield Static("", id="robot-caption")

    # ------------------------------------------------------------ preview

    def show_design(self, design: Design) -> None:
        """Show ``design``: the summary now, the picture after a short quiet spell."""
        self._design = design
        self.stop_animation()
        self.query_one("#robot-caption", Static).update(design_summary(design))
        if not self.renderer.enabled:
            return
        if self._debounce is not None:
            self._debounce.stop()
        self._debounce = self.set_timer(PREVIEW_DEBOUNCE_S, self._request_preview)

    def _render_size(self) -> tuple[int, int]:
        image = self._image
        width = max(image.content_size.width, 8) * CELL_PIXELS[0]
        height = max(image.content_size.height, 4) * CELL_PIXELS[1]
        if width > MAX_RENDER_WIDTH:
            height, width = round(height * MAX_RENDER_WIDTH / width), MAX_RENDER_WIDTH
        return width, height

    def _request_preview(self) -> None:
        self._debounce = None
        if self._design is not None:
            self.run_worker(self._draw_preview(self._design), group="preview", exclusive=True)

    async def _draw_preview(self, design: Design) -> None:
        width, height = self._render_size()
        try:
            picture = await self.renderer.preview(design, self.env_name, width=width, height=height)
        except RenderError as exc:
            self.show_render_problem(f"(no picture: {exc})")
            return
        # A newer design or an animation may have arrived while this one was drawn.
        if picture is not None and design is self._design and self._player is None:
            self._image.image = picture

    # ------------------------------------------------------------ animation

    def play(self, frames: list[PILImage.Image]) -> None:
        """Play ``frames`` (looping) until ``stop_animation`` or the next design."""
        self.stop_animation()
        if not frames:
            return
        self._frames = frames
        self._frame_index = 0
        self._image.image = frames[0]
        self._player = self.set_interval(1.0 / ANIMATION_FPS, self._next_frame)

    def _next_frame(self) -> None:
        held = round(LOOP_PAUSE_S * ANIMATION_FPS)
        self._frame_index = (self._frame_index + 1) % (len(self._frames) + held)
        if self._frame_index < len(self._frames):
            self._image.image = self._frames[self._frame_index]

    @property
    def playing(self) -> bool:
        return self._player is not None

    def stop_animation(self) -> None:
        if self._player is not None:
            self._player.stop()
            self._player = None

    def animation_size(self) -> tuple[int, int]:
        return self._render_size()

    def show_render_problem(self, text: str) -> None:
        self.query_one("#robot-placeholder", Static).update(text)
