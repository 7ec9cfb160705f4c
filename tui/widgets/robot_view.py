"""The centre of the designer: the robot preview, or its walk after a simulation.

The preview is redrawn after each change, debounced (a slider drag asks for
many), and drawn off the UI thread by ``tui.rendering.PreviewRenderer`` at
the picture's size in cells; a newer request supersedes an older one. A walk
starts playing with its first frame while the others are drawn (a frame not
drawn yet holds the one shown a tick longer), plays ``WALK_PLAYS`` times (its
frames prepared once, as terminal lines, so a replay costs only the swaps),
then rests on its last frame with the fitness
beside it as text and "w: watch the walk again"; nothing runs while it rests.
Captions are text under the picture, never drawn into it. Under them, a
one-line summary of the design (sizes, mass) that needs no renderer.

``toggle_full_view`` shows the same preview or walk at the whole terminal's
size (``tui.screens.robot_full_view``); ``watch_again`` replays the walk.
``set_view`` turns the robot, shows it from above or highlights the part
being edited (``tui.rendering.View``): the preview is redrawn, a walk drawn
again from the new side. A click on a leg in the preview posts
``RobotView.PartClicked``. Whenever the picture's cells change (the window
was resized, the caption took another line) the preview or the walk is
drawn again for the new size, so no picture is cut or left in a corner.
After an edit the status says the design shown is not simulated yet and
which version the last fitness belongs to.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.events import Click, Resize
from textual.message import Message
from textual.reactive import reactive
from textual.strip import Strip
from textual.timer import Timer
from textual.widget import Widget
from textual.widgets import Static

from evorobogami.render.errors import RenderError
from evorobogami.sim.design import Design
from evorobogami.sim.morphology import Morphology, build_morphology
from evorobogami.tui.rendering import ANIMATION_FPS, Picture, PreviewRenderer, TerminalWalk, View

if TYPE_CHECKING:
    from evorobogami.sim.simulation import Result

PREVIEW_DEBOUNCE_S = 0.25
# The walk is played this many times after a simulation, then rests on its last frame.
WALK_PLAYS = 2
# Between two plays the last frame (with the final fitness) stays up this long.
LOOP_PAUSE_S = 1.5
MIN_CELLS = (8, 4)
WATCH_AGAIN_HINT = "w: watch the walk again"
NOT_SIMULATED = "not simulated yet"
# Arrows belong to the sliders and lists: the view turns with , and . (the keys under < and >), t looks from above.
TURN_HINT = ",/. turn · t top"
TURN_BINDINGS: list[Binding] = [
    Binding("comma", "turn(-1)", "Turn", key_display=",/."),
    Binding("full_stop", "turn(1)", "Turn", show=False),
    Binding("t", "from_above", "Top view"),
]
FELL_OVER = "the robot fell over"
DRAWING_TEXT = "drawing the robot…"
# The legs' numbers written over the picture (the tutorial's "Which leg is which"): black on white, as the rows say.
LABEL_STYLE = Style(color="black", bgcolor="bright_white", bold=True)
# The app's attribute that keeps how the participant last turned the robot (a ``View`` without highlight).
REMEMBERED_VIEW = "remembered_view"
STATUS_LINES = 2


def design_summary(design: Design) -> str:
    morphology = build_morphology(design)
    x, y, z = (size * 100 for size in morphology.body_size_m)
    legs = ", ".join(str(leg.num_links) for leg in design.legs)
    mass = morphology.total_mass_kg
    return f"body {x:.1f}×{y:.1f}×{z:.1f} cm · {design.num_legs} legs (links {legs}) · {mass:.2f} kg"


def leg_label_cells(picture: Picture, morphology: Morphology) -> dict[int, list[tuple[int, str]]]:
    """Where to write each leg's number in ``picture``: on the cell of the leg's pixel nearest to its middle
    (so the number sits on the leg, not beside it); row -> [(column, "1"), ...]. Legs out of view get none."""
    labels: dict[int, list[tuple[int, str]]] = {}
    ids = picture.part_ids
    if ids is None:
        return labels
    columns, rows = picture.cells
    for leg in range(morphology.design.num_legs):
        ys, xs = np.nonzero(np.isin(ids, morphology.joint_parts(leg)))
        if not len(xs):
            continue
        nearest = int(np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2))
        row = int(ys[nearest] * rows // ids.shape[0])
        column = int(xs[nearest] * columns // ids.shape[1])
        labels.setdefault(row, []).append((column, str(leg + 1)))
    return labels


class PictureResized(Message):
    """The picture's widget changed size (a Resize event does not bubble: its view is told with this)."""


class CellPicture(Widget):
    """Shows a ``Picture``'s prepared lines as they are (no scaling: they were drawn for these cells)."""

    DEFAULT_CSS = """
    CellPicture {
        width: 1fr;
        height: 1fr;
    }
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.picture: Picture | None = None
        self.labels: dict[int, list[tuple[int, str]]] = {}  # row -> (column, text) written over the picture
        self.placeholder = ""  # said in the middle until the first picture arrives

    def show(self, picture: Picture) -> None:
        self.picture = picture
        self.refresh()

    def set_labels(self, labels: dict[int, list[tuple[int, str]]]) -> None:
        if labels != self.labels:
            self.labels = labels
            self.refresh()

    def on_resize(self, _event: Resize) -> None:
        self.post_message(PictureResized())

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        lines = self.picture.lines if self.picture is not None else ()
        if y >= len(lines):
            if self.picture is None and self.placeholder and y == self.size.height // 2:  # still being drawn
                return Strip([Segment(self.placeholder.center(width)[:width], self.rich_style)], width)
            return Strip.blank(width, self.rich_style)
        line = lines[y]
        if line.cell_length != width:
            line = line.crop_extend(0, width, self.rich_style)
        for column, text in self.labels.get(y, ()):
            if 0 <= column <= width - len(text):
                label = Strip([Segment(text, LABEL_STYLE)], len(text))
                line = Strip.join([line.crop(0, column), label, line.crop(column + len(text), width)])
        return line


class _ProtocolPicture(Widget):
    """textual-image's widget for terminals with Sixel or the Kitty protocol, behind ``CellPicture``'s API."""

    DEFAULT_CSS = CellPicture.DEFAULT_CSS.replace("CellPicture", "_ProtocolPicture")

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.picture: Picture | None = None
        self.placeholder = ""

    def compose(self) -> ComposeResult:
        from textual_image.widget import Image as TerminalImage

        self._image = TerminalImage()
        self._image.styles.width = "100%"
        self._image.styles.height = "100%"
        yield self._image

    def show(self, picture: Picture) -> None:
        self.picture = picture
        self._image.image = picture.image

    def on_resize(self, _event: Resize) -> None:
        self.post_message(PictureResized())


class RobotView(Vertical):
    """Shows ``design`` on ``env``; ``play`` shows a walk until the next design."""

    class WalkPlaying(Message):
        """A walk started or stopped playing (``RobotView.playing``): one fitness is shown while it plays."""

    class PartClicked(Message):
        """The participant clicked ``part`` (a ``Morphology.parts_at`` path: 'legs[2]' or 'body') in the picture."""

        def __init__(self, part: str) -> None:
            super().__init__()
            self.part = part

    # Whether ``watch_again`` has a walk of the design shown to play (shown now, or put aside): the screen's
    # footer offers w while it holds (bindings=True refreshes the footer as it changes).
    can_watch_again: reactive[bool] = reactive(False, bindings=True, init=False)
    # How the robot is shown (turned, from above, a part lit): watch_view redraws the preview or the walk.
    view: reactive[View] = reactive(View, init=False)

    def __init__(
        self, renderer: PreviewRenderer, env: str, *, view: View | None = None, id: str | None = None
    ) -> None:
        super().__init__(id=id)
        self.renderer = renderer
        self.env = env
        self._view_given = view is not None
        self.set_reactive(RobotView.view, view or View())  # not watched: nothing is drawn before the mount
        self._design: Design | None = None
        self._debounce: Timer | None = None
        self._shown_walk: TerminalWalk | None = None
        self._walk_aside: TerminalWalk | None = None
        self._frame_index = 0
        self._plays_left = 0
        self._held_ticks = 0
        self._player: Timer | None = None
        self._preview_cells: tuple[int, int] | None = None
        self._walk_cells: tuple[int, int] | None = None
        self._walk_redraw: Timer | None = None
        self._walk_label = ""
        self._last_walk_text = ""  # what the last walk's fitness was, and of which version, once edited away
        self._drawing: TerminalWalk | None = None  # the walk whose frames are being drawn now
        self._leg_numbers = False

    def on_mount(self) -> None:
        # The participant's turn of the view outlasts the screen: the next page, environment or stage shows the
        # robot from the same side (the app keeps it, ``REMEMBERED_VIEW``).
        remembered = getattr(self.app, REMEMBERED_VIEW, None)
        if not self._view_given and isinstance(remembered, View):
            # Before the first picture is asked for: set, not watched.
            self.set_reactive(
                RobotView.view,
                dataclasses.replace(self.view, turns=remembered.turns, from_above=remembered.from_above),
            )

    def compose(self) -> ComposeResult:
        picture_class = _ProtocolPicture if self.renderer.graphics_protocol else CellPicture
        self._picture = picture_class(id="robot-image")
        if self.renderer.enabled:
            # Not an empty panel while the renderer starts (seconds on a busy server): it says what is coming.
            self._picture.placeholder = DRAWING_TEXT
        yield self._picture
        status = Static(self._preview_status(), id="robot-placeholder")
        if self.renderer.enabled:
            # Two lines always (walk captions, the fitness and the replay key): the picture's size never changes
            # under frames drawn for it. Inline, so it holds whatever the stylesheet says.
            status.styles.height = STATUS_LINES
        yield status
        yield Static("", id="robot-caption")

    @property
    def design(self) -> Design | None:
        return self._design

    @property
    def walk(self) -> TerminalWalk | None:
        """The walk shown (playing or resting on its last frame), or None while the preview is shown."""
        return self._walk

    @property
    def _walk(self) -> TerminalWalk | None:
        """The walk shown, playing or resting on its last frame (None: the preview is shown)."""
        return self._shown_walk

    @_walk.setter
    def _walk(self, walk: TerminalWalk | None) -> None:
        self._shown_walk = walk
        self.can_watch_again = (walk or self._walk_aside) is not None

    @property
    def _set_aside(self) -> TerminalWalk | None:
        """The design's walk, put aside for its preview while a part is lit (w plays it again)."""
        return self._walk_aside

    @_set_aside.setter
    def _set_aside(self, walk: TerminalWalk | None) -> None:
        self._walk_aside = walk
        self.can_watch_again = (self._shown_walk or walk) is not None

    # ------------------------------------------------------------ preview

    def show_design(self, design: Design) -> None:
        """Show ``design``: the summary now, the picture after a short quiet spell."""
        last = self._walk or self._set_aside
        if last is not None and design != last.design:
            self._last_walk_text = self._walk_fitness_line(last)
            self._set_aside = None
            self._stop_drawing()  # its frames are not wanted any more: the walk thread is free for the next
        self._design = design
        self.stop_walk()
        self._walk = None
        self.query_one("#robot-caption", Static).update(design_summary(design))
        self._show_status(self._preview_status())
        self._request_preview_soon()

    def _preview_status(self) -> str:
        """Under a preview: after a walk, that this design is not simulated yet and whose the last fitness was;
        else the keys that turn the view (the footer has no room for them at 80 columns)."""
        if not self.renderer.enabled:
            return "(preview drawing is off)"
        if self._last_walk_text:
            return f"{NOT_SIMULATED}\n({self._last_walk_text})"
        return TURN_HINT

    def set_view(self, view: View) -> None:
        """Show the robot as ``view`` says (turned, from above, a part highlighted): redrawn soon."""
        self.view = view  # watch_view redraws (a reactive: an equal view changes nothing)

    def watch_view(self, old: View, view: View) -> None:
        turned = (view.turns, view.from_above) != (old.turns, old.from_above)
        lit = view.highlight is not None and view.highlight != old.highlight
        if turned and hasattr(self.app, REMEMBERED_VIEW):
            setattr(self.app, REMEMBERED_VIEW, View(turns=view.turns, from_above=view.from_above))
        if self._walk is not None:
            if lit and not self.playing:
                # The participant went to a part's controls: show the design with that part lit (w plays the
                # walk again). A walk's frames have no highlight: nothing is edited while one plays.
                self._set_walk_aside()
            else:
                if turned:
                    self._redraw_walk_soon()
                return
        self._request_preview_soon()

    def _set_walk_aside(self) -> None:
        walk = self._walk
        assert walk is not None
        self._set_aside, self._walk = walk, None
        self._show_status(self._resting_status(walk))

    def turn(self, steps: int) -> None:
        self.set_view(dataclasses.replace(self.view, turns=self.view.turns + steps))

    def toggle_from_above(self) -> None:
        self.set_view(dataclasses.replace(self.view, from_above=not self.view.from_above))

    def show_leg_numbers(self, shown: bool) -> None:
        """Write each leg's number (as its row names it: 'Leg 1 · front left') on the leg in the preview."""
        self._leg_numbers = shown
        self._show_leg_numbers()

    def _show_leg_numbers(self) -> None:
        picture = self._picture.picture if isinstance(self._picture, CellPicture) else None
        if not self._leg_numbers or picture is None or self._design is None or self._walk is not None:
            if isinstance(self._picture, CellPicture):
                self._picture.set_labels({})
            return
        assert isinstance(self._picture, CellPicture)  # a cell picture is drawn (`picture` above is its picture)
        self._picture.set_labels(leg_label_cells(picture, build_morphology(self._design)))

    def set_highlight(self, part: str | None) -> None:
        self.set_view(dataclasses.replace(self.view, highlight=part))

    def _request_preview_soon(self) -> None:
        if not self.renderer.enabled:
            return
        if self._debounce is not None:
            self._debounce.stop()
        self._debounce = self.set_timer(PREVIEW_DEBOUNCE_S, self._request_preview)

    @property
    def colours16(self) -> bool:
        """Whether the terminal shows 16 colours only (Rich's 'standard' system): pictures get a palette for it."""
        return self.app.console.color_system == "standard"

    def picture_cells(self) -> tuple[int, int]:
        """(columns, rows) of the picture area: the size pictures are drawn at."""
        size = self._picture.content_size
        return max(size.width, MIN_CELLS[0]), max(size.height, MIN_CELLS[1])

    def _request_preview(self) -> None:
        self._debounce = None
        if self._design is not None:
            self._draw_preview(self._design)

    # exit_on_error left True: a failure goes to the app's _handle_exception, its one error path (a widget's
    # Worker.StateChanged does not bubble to StudyApp.on_worker_state_changed).
    @work(group="preview", exclusive=True, description="draw the design's preview")
    async def _draw_preview(self, design: Design) -> None:
        width, height = self.picture_cells()
        view = self.view
        try:
            picture = await self.renderer.preview(
                design, self.env, width=width, height=height, view=view, colours16=self.colours16, lane=id(self)
            )
        except RenderError as exc:
            self.show_render_problem(f"(no picture: {exc})")
            return
        # A newer design, view or walk may have arrived while this one was drawn.
        if picture is not None and design is self._design and view == self.view and self._walk is None:
            self._preview_cells = (width, height)
            self._picture.show(picture)
            self._show_leg_numbers()
            if self.picture_cells() != (width, height):  # the layout settled to another size meanwhile
                self._request_preview_soon()

    def on_picture_resized(self, _event: PictureResized) -> None:
        # The pictures were drawn for their cells: draw them again for the new ones.
        self._refit()

    def on_resize(self, _event: Resize) -> None:
        self._refit()

    def _refit(self) -> None:
        cells = self.picture_cells()
        if self._walk is not None:
            if self._walk_cells not in (None, cells):
                self._redraw_walk_soon()
        elif self._design is not None and self._preview_cells != cells:
            self._request_preview_soon()

    def on_click(self, event: Click) -> None:
        # Only a preview knows which part each pixel shows (a walk's frames do not: nothing is edited then).
        offset = event.get_content_offset(self._picture)
        picture = self._picture.picture
        if offset is None or picture is None or self._walk is not None or self._design is None:
            return
        part = picture.part_at(offset.x, offset.y)
        if part is None:
            return
        leg = build_morphology(self._design).parts[part].leg
        self.post_message(self.PartClicked("body" if leg < 0 else f"legs[{leg}]"))

    # ------------------------------------------------------------ walk

    def show_walk(self, result: Result, design: Design, *, label: str = "") -> None:
        """Draw ``result``'s walk at this view's size (off the UI thread), then play it.

        ``label`` names the design simulated ("Sim 4", counted from 1): the fitness shown is said to be that one's.
        """
        self._walk_label = label
        self._stop_drawing()
        self._draw_walk(result, design)

    def _stop_drawing(self) -> None:
        if self._drawing is not None:
            self._drawing.cancel()
            self._drawing = None

    def _redraw_walk_soon(self) -> None:
        """Draw the walk shown again (another size, another side) after a short quiet spell, then rest on its
        last frame: a resize sends several sizes, and each drawing of a walk takes a few tenths of a second."""
        if self._walk_redraw is not None:
            self._walk_redraw.stop()
        self._walk_redraw = self.set_timer(PREVIEW_DEBOUNCE_S, self._redraw_walk)

    def _redraw_walk(self) -> None:
        self._walk_redraw = None
        if self._walk is not None:
            walk = self._walk
            self._stop_drawing()
            self._draw_walk(walk.result, walk.design, play=False)

    @work(group="walk", exclusive=True, description="draw the walk and play it")  # errors: as the preview's
    async def _draw_walk(self, result: Result, design: Design, *, play: bool = True) -> None:
        """Draw the walk; play it from its first frame while the others are drawn (``play``), or show its last."""
        width, height = self.animation_size()
        view = self.view
        self.show_render_problem("drawing the walk…")
        try:
            walk = await self.renderer.animation(
                result, design, self.env, width=width, height=height, view=view, colours16=self.colours16,
                paced=play,  # a walk that plays is drawn ahead of it; one to rest on is wanted whole now
            )
        except RenderError as exc:
            self.show_render_problem(f"(no animation: {exc})")
            return
        self._drawing = walk
        if design != self._design:  # edited while the first frame was drawn
            self._stop_drawing()
            self._show_status(self._preview_status())
            return
        self._walk_cells = (width, height)
        if play:
            self.play(walk)
            return
        await walk.finished()  # the last frame, to rest on
        if walk is not self._drawing:  # another walk, design or size meanwhile
            return
        self.stop_walk()
        self._walk = walk
        if self._frames_failed(walk, len(walk) - 1):
            return
        self._rest()
        self._show_frame_picture(len(walk) - 1)

    def animation_size(self) -> tuple[int, int]:
        """The size to draw a walk at for this view, in cells (what ``PreviewRenderer.animation`` takes)."""
        return self.picture_cells()

    def play(self, walk: TerminalWalk) -> None:
        """Play ``walk`` ``WALK_PLAYS`` times, then rest on its last frame (until the next design)."""
        self.stop_walk()
        if not walk:
            return
        self._walk = walk
        self._plays_left = WALK_PLAYS
        self._start_play()

    def watch_again(self) -> bool:
        """Replay the walk from its start (its frames are ready); False when there is no walk to replay."""
        walk = self._walk or self._set_aside
        if walk is None:
            return False
        self.stop_walk()
        self._walk, self._set_aside = walk, None
        self._plays_left = 1
        self._start_play()
        return True

    def _start_play(self) -> None:
        assert self._walk is not None
        self._frame_index = 0
        self._held_ticks = 0
        self._show_frame(0)
        was_playing = self.playing
        self._player = self.set_interval(1.0 / ANIMATION_FPS, self._next_frame)
        if not was_playing:
            self.post_message(self.WalkPlaying())

    def _show_frame_picture(self, index: int) -> None:
        assert self._walk is not None
        if self._walk:
            self._picture.show(self._walk.frames[index])

    def _show_frame(self, index: int) -> None:
        assert self._walk is not None
        self._show_frame_picture(index)
        self._show_status(self._walk.captions[index].replace(" · ", "\n") if self._walk.captions else "")

    def _next_frame(self) -> None:
        assert self._walk is not None
        if self._frame_index < len(self._walk) - 1:
            if not self._walk.has_frame(self._frame_index + 1):  # still being drawn: hold this frame a tick
                self._frames_failed(self._walk, self._frame_index + 1)
                return
            self._frame_index += 1
            self._show_frame(self._frame_index)
            return
        if self._plays_left <= 1:
            self._plays_left = 0
            self._rest()
            return
        self._held_ticks += 1  # hold the last frame (the final fitness) a while before the next play
        if self._held_ticks >= round(LOOP_PAUSE_S * ANIMATION_FPS):
            self._plays_left -= 1
            self._frame_index = 0
            self._held_ticks = 0
            self._show_frame(0)

    def _frames_failed(self, walk: TerminalWalk, index: int) -> bool:
        """Whether frame ``index`` will never come (drawing failed or stopped): then say so and stop playing."""
        if walk.has_frame(index) or (walk.failure is None and not walk.cancelled):
            return False
        self.stop_walk()  # a cancelled walk is being replaced: its successor says what it shows
        if walk.failure is not None:
            self.show_render_problem(f"(no animation: {walk.failure})")
        return True

    def _walk_fitness_line(self, walk: TerminalWalk) -> str:
        """'Sim 4: fitness +0.017 m': the recorded fitness, and of which version."""
        return f"{self._walk_label}: {walk.fitness_text}" if self._walk_label else walk.fitness_text

    def _resting_status(self, walk: TerminalWalk) -> str:
        """Under a walk that ended: its recorded fitness, then that the robot fell over or how to replay it."""
        return f"{self._walk_fitness_line(walk)}\n{FELL_OVER if walk.fell_over else WATCH_AGAIN_HINT}"

    def _rest(self) -> None:
        self.stop_walk()
        if self._walk is not None:
            self._show_status(self._resting_status(self._walk))

    @property
    def playing(self) -> bool:
        return self._player is not None

    def stop_walk(self) -> None:
        if self._player is not None:
            self._player.stop()
            self._player = None
            self.post_message(self.WalkPlaying())

    # ------------------------------------------------------------ full view

    def toggle_full_view(self) -> None:
        """Show this preview or walk at the whole terminal's size; from the full view, go back."""
        from evorobogami.tui.screens.robot_full_view import RobotFullView

        if isinstance(self.screen, RobotFullView):
            self.screen.action_close()
            return
        if self._design is None:
            return
        full_view = RobotFullView(
            self.renderer, self.env, design=self._design, walk=self._walk, view=self.view,
            walk_label=self._walk_label,
        )
        # Back from the full view the robot is shown as it was turned there.
        self.app.push_screen(full_view, lambda view: self.set_view(view) if view is not None else None)

    # ------------------------------------------------------------ text

    def _show_status(self, text: str) -> None:
        # A fixed height (see compose): no relayout per frame, which would cost the UI tens of ms.
        self.query_one("#robot-placeholder", Static).update(text, layout=not self.renderer.enabled)

    def show_render_problem(self, text: str) -> None:
        self._show_status(text)

