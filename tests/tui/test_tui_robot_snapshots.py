"""The robot as the study app shows it: legible previews, snapshots with the renderer on, the bounded walk, full view.

Real parts: the OSMesa renderer, the app headless through Pilot, the real
simulator in the app's worker process (0.5 s simulations). The legibility
test measures the picture exactly as the app draws it (square pixels at the
quadrant grid for a view's cells, then averaged to the glyphs' grid); the
robot's pixels are those that change when the robot is hidden.
Snapshots: update with ``pytest tests/tui/test_tui_robot_snapshots.py --snapshot-update``
after looking at the differences in the report.
"""

from __future__ import annotations

import asyncio
import gc
import threading
import time

import numpy as np
import pytest
from pilots import wait_for
from textual.widgets import Static

from evorobogami import data_file
from evorobogami.render.stills import preview_scene
from evorobogami.sim.design import Design, load_design, neutral_design, set_allele
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulation import simulate
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import StudyApp
from evorobogami.tui.cells import picture_pixels, to_glyph_grid
from evorobogami.tui.rendering import (
    TERMINAL_SUPERSAMPLE,
    WALK_BURST_FRAMES,
    WALK_COLOUR_STEP,
    WALK_DRAW_FPS,
    PreviewRenderer,
)
from evorobogami.tui.screens.robot_full_view import RobotFullView
from evorobogami.tui.widgets.robot_view import NOT_SIMULATED, WALK_PLAYS, WATCH_AGAIN_HINT, RobotView

PARTICIPANT = "robot-01"
# Picture cells of the robot view in the designer: at 80x24 and 100x30 (today's layout), and a wider centre
# at 80 columns. (In the full view's 80x21 cells the 6-leg robot, as tall as it is wide, spans the height but
# only 39% of the wider view's area: larger than in any of these, but not "half the view".)
VIEW_CELLS = [(25, 17), (32, 23), (40, 17)]
# WCAG's minimum contrast for graphics a person must make out.
MIN_CONTRAST = 3.0


def six_leg_mixed_design() -> Design:
    """The tutorial's 6-leg robot with 3, 2, 3, 2, 3, 2 links."""
    design = load_design(data_file("designs", "tutorial.json"))
    for leg in range(design.num_legs):
        design = set_allele(design, f"legs[{leg}].num_links", 2 if leg % 2 else 3)
    return design


DESIGNS = {"neutral": neutral_design(), "six-leg-mixed": six_leg_mixed_design()}


def relative_luminance(rgb: np.ndarray) -> np.ndarray:
    channel = rgb / 255.0
    linear = np.where(channel <= 0.04045, channel / 12.92, ((channel + 0.055) / 1.055) ** 2.4)
    return linear @ np.array([0.2126, 0.7152, 0.0722])


def contrast_ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    la, lb = relative_luminance(a), relative_luminance(b)
    return (np.maximum(la, lb) + 0.05) / (np.minimum(la, lb) + 0.05)


def app_picture_with_and_without_robot(design: Design, cells: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    width, height = picture_pixels(cells)
    scene = preview_scene(design, env="practice", width=width, height=height, supersample=TERMINAL_SUPERSAMPLE)
    with_robot = to_glyph_grid(scene.render()).astype(float)
    scene.show_robot(False)
    terrain = to_glyph_grid(scene.render()).astype(float)
    return with_robot, terrain


@pytest.mark.parametrize("cells", VIEW_CELLS, ids=lambda c: f"{c[0]}x{c[1]}")
@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_preview_robot_fills_half_the_view_and_stands_out_from_the_floor(name, cells):
    with_robot, terrain = app_picture_with_and_without_robot(DESIGNS[name], cells)
    robot = np.linalg.norm(with_robot - terrain, axis=2) > 40
    rows, columns = np.nonzero(robot)
    height, width = robot.shape
    box_share = (np.ptp(rows) + 1) * (np.ptp(columns) + 1) / robot.size
    # The robot's own pixels (legs leave floor between them) and the box they span.
    assert box_share >= 0.5, f"the robot spans {box_share:.0%} of the view"
    assert robot.mean() >= 0.25, f"the robot's pixels are {robot.mean():.0%} of the view"
    assert max((np.ptp(rows) + 1) / height, (np.ptp(columns) + 1) / width) >= 0.9, "not framed on the robot"
    contrast = contrast_ratio(with_robot[robot], terrain[robot])
    assert np.median(contrast) >= MIN_CONTRAST, f"median contrast with the floor {np.median(contrast):.2f}"
    assert np.percentile(contrast, 25) >= 2.0


# ---------------------------------------------------------------- the app


@pytest.fixture(scope="module")
def renderer():
    pictures = PreviewRenderer(graphics_protocol=False)
    yield pictures
    pictures.close()


def practice_app(config, runner, renderer, design: Design) -> StudyApp:
    session = StudySession.open(config, PARTICIPANT)
    session.accept_consent()
    session.finish_tutorial()
    session.set_design(design)
    return StudyApp(config, runner=runner, renderer=renderer, session=session)


async def preview_shown(pilot) -> None:
    view = pilot.app.screen.query_one(RobotView)
    await wait_for(pilot, lambda: view.query_one("#robot-image").picture is not None)
    pilot.app.clear_notifications()
    await pilot.pause()


@pytest.mark.slow
@pytest.mark.parametrize("size", [(80, 24), (100, 30)], ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_preview_snapshot(snap_compare, config, runner, renderer, name, size):
    app = practice_app(config, runner, renderer, DESIGNS[name])
    assert snap_compare(app, run_before=preview_shown, terminal_size=size)


@pytest.mark.slow
def test_full_view_snapshot(snap_compare, config, runner, renderer):
    async def open_full_view(pilot):
        await preview_shown(pilot)
        pilot.app.screen.query_one(RobotView).toggle_full_view()
        screen_ready = lambda: isinstance(pilot.app.screen, RobotFullView) and pilot.app.screen.query(RobotView)  # noqa: E731
        await wait_for(pilot, screen_ready)
        await preview_shown(pilot)

    app = practice_app(config, runner, renderer, DESIGNS["six-leg-mixed"])
    assert snap_compare(app, run_before=open_full_view, terminal_size=(80, 24))


@pytest.mark.slow
async def test_walk_plays_twice_then_rests_and_plays_again_on_request(config, runner, renderer):
    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(80, 24)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        picture = view.query_one("#robot-image")
        shown = []
        original_show = picture.show
        picture.show = lambda frame: (shown.append(frame), original_show(frame))
        await pilot.press("s")
        await wait_for(pilot, lambda: view.walk is not None and view.walk.complete)
        walk = view.walk
        # Its ~100,000 segments are frozen out of the collector's full scans (they were its longest pauses).
        line = walk.frames[0].lines[0]
        assert gc.isenabled() and gc.is_tracked(line)
        assert not any(obj is line for obj in gc.get_objects()), "a walk's frames are left to reference counting"
        await wait_for(pilot, lambda: not view.playing)
        assert len(shown) == WALK_PLAYS * len(walk), "the walk is played a bounded number of times"
        assert shown[-1] is walk.frames[-1]  # resting on the last frame
        status = str(view.query_one("#robot-placeholder", Static).render())
        assert WATCH_AGAIN_HINT in status and walk.fitness_text in status and "fitness" in status
        await pilot.pause(0.5)
        assert len(shown) == WALK_PLAYS * len(walk) and not view.playing  # nothing runs while it rests
        assert view.watch_again()
        assert view.playing
        await wait_for(pilot, lambda: not view.playing)
        assert len(shown) == (WALK_PLAYS + 1) * len(walk)
        # The full view shows the same walk at the terminal's size, and Esc brings the designer back.
        view.toggle_full_view()
        await wait_for(pilot, lambda: isinstance(app.screen, RobotFullView) and app.screen.query(RobotView))
        full = app.screen.query_one(RobotView)
        await wait_for(pilot, lambda: full.walk is not None)
        assert full.walk.frames[0].cells[0] > walk.frames[0].cells[0]
        await pilot.press("escape")
        await wait_for(pilot, lambda: not isinstance(app.screen, RobotFullView))
        assert app.screen.query_one(RobotView) is view


class GatedRenderer(PreviewRenderer):
    """The real renderer, whose walk thread waits at ``gate`` after each walk's first frame (to see streaming)."""

    def __init__(self) -> None:
        super().__init__(graphics_protocol=False)
        self.gate = threading.Event()

    def walk_pictures(self, *args, **kwargs):
        for index, picture in enumerate(super().walk_pictures(*args, **kwargs)):
            yield picture
            if index == 0:
                assert self.gate.wait(30)


async def test_the_walk_plays_from_its_first_frame_while_the_others_are_drawn(config, runner):
    renderer = GatedRenderer()
    try:
        app = practice_app(config, runner, renderer, neutral_design())
        async with app.run_test(size=(80, 24)) as pilot:
            await preview_shown(pilot)
            view = app.screen.query_one(RobotView)
            picture = view.query_one("#robot-image")
            await pilot.press("s")
            await wait_for(pilot, lambda: view.walk is not None)
            walk = view.walk
            assert view.playing and walk.drawn == 1 < len(walk) and not walk.complete
            assert picture.picture is walk.frames[0]
            await pilot.pause(0.5)  # five ticks: the view holds the first frame until the next is drawn
            assert view.playing and picture.picture is walk.frames[0]
            renderer.gate.set()
            await wait_for(pilot, lambda: not view.playing)
            assert walk.complete and walk.drawn == len(walk) and picture.picture is walk.frames[-1]
            status = str(view.query_one("#robot-placeholder", Static).render())
            assert walk.fitness_text in status and WATCH_AGAIN_HINT in status
            assert sum(yellow_cells(frame) for frame in walk.frames) == 0  # (this terminal: 16 colours)
            # In a terminal of millions of colours: rounded (so styles repeat), and none the highlight's yellow.
            renderer.gate.set()
            frames = list(renderer.walk_pictures(walk, view.picture_cells()))
            colours = {c.get_truecolor() for frame in frames for line in frame.lines for segment in line
                       for c in (segment.style.color, segment.style.bgcolor)}
            assert len(colours) > 10
            assert all(v % WALK_COLOUR_STEP == 0 or v == 255 for colour in colours for v in colour)
            assert sum(yellow_cells(frame) for frame in frames) == 0
    finally:
        renderer.gate.set()
        renderer.close()


def test_after_its_first_second_a_walk_is_drawn_at_a_few_times_the_speed_it_plays(renderer):
    # Paced, so a simulation started meanwhile finds the CPU free; unpaced (to rest on its last frame) at full speed.
    design = neutral_design()
    result = simulate(design, "ground", duration_s=6.0)

    async def drawn_in(paced: bool) -> tuple[float, int]:
        started = time.monotonic()
        walk = await renderer.animation(result, design, "ground", width=25, height=17, paced=paced)
        await walk.finished()
        return time.monotonic() - started, walk.drawn

    paced_s, frames = asyncio.run(drawn_in(True))
    assert frames == 21
    assert paced_s >= (frames - WALK_BURST_FRAMES) / WALK_DRAW_FPS
    full_s, _ = asyncio.run(drawn_in(False))
    assert full_s < paced_s


# ---------------------------------------------------------------- the part being edited, clicks, turns, refits


def yellow_cells(picture) -> int:
    """Cells of a terminal picture drawn partly in the highlight's yellow (lit or in shade)."""
    count = 0
    for line in picture.lines:
        for segment in line:
            colours = [c for c in (segment.style.color, segment.style.bgcolor) if c is not None]
            if any(r > 100 and g > 0.7 * r and b < 0.45 * g for r, g, b in (c.get_truecolor() for c in colours)):
                count += len(segment.text)
    return count


async def picture_for(pilot, view: RobotView, condition) -> None:
    """Wait until the view shows a preview drawn for its current view and cells that meets ``condition``."""
    image = view.query_one("#robot-image")
    await wait_for(pilot, lambda: image.picture is not None and view._preview_cells == view.picture_cells()
                   and condition(image.picture))


@pytest.mark.slow
async def test_the_part_being_edited_is_highlighted_and_leg_rows_say_where_the_leg_is(config, runner, renderer):
    from textual.widgets import Collapsible

    from evorobogami.tui.widgets.allele_controls import AlleleControls

    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(80, 24)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        titles = [c.title for c in app.screen.query(Collapsible)]
        assert titles == ["Leg 1 · front left", "Leg 2 · rear left", "Leg 3 · rear right", "Leg 4 · front right"]
        assert view.view.highlight is None and yellow_cells(view.query_one("#robot-image").picture) == 0
        controls = app.screen.query_one(AlleleControls)
        controls.open_leg(2)
        await wait_for(pilot, lambda: view.view.highlight == "legs[2]")
        await picture_for(pilot, view, lambda picture: yellow_cells(picture) > 10)
        app.screen.query_one("#allele-legs-2-links-1-length_scale").focus()
        await wait_for(pilot, lambda: view.view.highlight == "legs[2].links[1]")
        app.screen.query_one("#allele-body_scale-x").focus()
        await wait_for(pilot, lambda: view.view.highlight == "body")
        await picture_for(pilot, view, lambda picture: yellow_cells(picture) > 100)
        app.screen.query_one("#simulate").focus()  # off the controls: the open leg row is still the part in hand
        await wait_for(pilot, lambda: view.view.highlight == "legs[2]")


@pytest.mark.slow
async def test_going_to_a_legs_controls_after_a_walk_shows_that_leg_lit_and_w_still_plays_the_walk(
    config, runner, renderer
):
    """The walk's resting frame has no highlight: a participant who moves to a leg's controls after a
    simulation saw the walk, not the leg they were about to edit."""
    from evorobogami.tui.widgets.allele_controls import AlleleControls

    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(80, 24)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        await pilot.press("s")
        await wait_for(pilot, lambda: view.walk is not None and not view.playing)
        walk = view.walk
        app.screen.query_one(AlleleControls).open_leg(2)
        await wait_for(pilot, lambda: view.view.highlight == "legs[2]")
        await picture_for(pilot, view, lambda picture: yellow_cells(picture) > 10)
        assert view.walk is None and view.can_watch_again  # the same design: its walk is kept for w
        status = str(view.query_one("#robot-placeholder", Static).render())
        assert walk.fitness_text in status and NOT_SIMULATED not in status
        await pilot.press("w")
        await wait_for(pilot, lambda: view.walk is walk and view.playing)


@pytest.mark.slow
async def test_a_click_on_a_leg_in_the_picture_opens_that_legs_controls(config, runner, renderer):
    from textual.widgets import Collapsible

    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(80, 24)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        picture = view.query_one("#robot-image").picture
        leg_parts = set(build_morphology(view.design).joint_parts(1))
        columns, rows = picture.cells
        cell = next((x, y) for y in range(rows) for x in range(columns) if picture.part_at(x, y) in leg_parts)
        assert app.screen.query_one("#leg-1", Collapsible).collapsed
        await pilot.click("#robot-image", offset=cell)
        await wait_for(pilot, lambda: not app.screen.query_one("#leg-1", Collapsible).collapsed)
        assert app.screen.focused in app.screen.query_one("#leg-1", Collapsible).query("*")
        await wait_for(pilot, lambda: view.view.highlight == "legs[1]")


@pytest.mark.slow
async def test_the_view_turns_in_steps_and_looks_from_above_in_the_designer_and_the_full_view(
    config, runner, renderer
):
    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(120, 40)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        first = view.query_one("#robot-image").picture
        await pilot.press("full_stop")
        assert view.view.turns == 1
        await picture_for(pilot, view, lambda picture: picture is not first)
        await pilot.press("t")
        assert view.view.from_above
        await pilot.press("f")
        await wait_for(pilot, lambda: isinstance(app.screen, RobotFullView) and app.screen.query(RobotView))
        full = app.screen.query_one(RobotView)
        assert full.view == view.view  # the full view starts as the designer's was turned
        await pilot.press("comma", "comma", "t")
        assert (full.view.turns, full.view.from_above) == (-1, False)
        await pilot.press("escape")
        await wait_for(pilot, lambda: not isinstance(app.screen, RobotFullView))
        assert (view.view.turns, view.view.from_above) == (-1, False)  # and the designer's follows it back


@pytest.mark.slow
async def test_pictures_are_drawn_again_for_a_resized_terminal_and_the_status_says_whose_fitness_it_is(
    config, runner, renderer
):

    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=(100, 30)) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        small = view.picture_cells()
        await pilot.resize_terminal(120, 40)
        await picture_for(pilot, view, lambda picture: picture.cells == view.picture_cells() != small)
        await pilot.press("s")
        await wait_for(pilot, lambda: view.walk is not None and not view.playing)
        status = lambda: str(view.query_one("#robot-placeholder", Static).render())  # noqa: E731
        record = app.session.history("practice")[-1]
        fitness = f"Sim {record.version + 1}: fitness {record.result.fitness:+.3f} m"  # the recorded fitness, and whose
        assert fitness in status()
        await pilot.resize_terminal(100, 30)
        image = view.query_one("#robot-image")
        await wait_for(pilot, lambda: view.walk is not None and image.picture.cells == view.picture_cells() == small)
        assert image.picture is view.walk.frames[-1] and fitness in status()  # resting on the redrawn last frame
        app.screen.query_one("#allele-body_scale-x").focus()
        await pilot.press("right")
        await wait_for(pilot, lambda: NOT_SIMULATED in status())
        assert f"({fitness})" in status()


def ansi16_numbers(picture) -> set[int]:
    """The 16-colour numbers Rich sends for a picture in a 16-colour terminal (foreground and background)."""
    from rich.color import ColorSystem

    return {
        colour.downgrade(ColorSystem.STANDARD).number
        for line in picture.lines
        for segment in line
        for colour in (segment.style.color, segment.style.bgcolor)
        if colour is not None
    }


def test_a_16_colour_terminal_gets_a_palette_chosen_for_the_robot(renderer):
    from evorobogami.tui.cells import ANSI16_COLOURS
    from evorobogami.tui.rendering import View

    async def draw(colours16: bool):
        view = View(highlight="legs[2]")
        return await renderer.preview(neutral_design(), "practice", width=29, height=18, view=view, colours16=colours16)

    # Rich's own matching of the shaded picture: grey shades everywhere, no yellow (the body white on grey).
    assert {7, 8} <= ansi16_numbers(asyncio.run(draw(False)))
    numbers = ansi16_numbers(asyncio.run(draw(True)))
    black, body, highlight = ANSI16_COLOURS["none"], ANSI16_COLOURS["body"], ANSI16_COLOURS["highlight"]
    legs, front_left = set(ANSI16_COLOURS["leg"]), set(ANSI16_COLOURS["front_left"])
    ground, marking = ANSI16_COLOURS["ground"], ANSI16_COLOURS["marking"]
    assert numbers <= {black, ground, marking, body, highlight} | legs | front_left
    assert {ground, marking} <= numbers  # the terrain shows, and the chevrons that point forward
    assert {body, highlight} <= numbers and numbers & legs and numbers & front_left  # (the sky: out of the frame)


@pytest.mark.slow
@pytest.mark.parametrize("size", [(100, 30), (120, 40)], ids=lambda s: f"{s[0]}x{s[1]}")
async def test_the_first_preview_is_drawn_for_the_cells_it_ends_up_in(config, runner, renderer, size):
    # The caption above the picture settles its height after the first layout; the preview follows it.
    app = practice_app(config, runner, renderer, neutral_design())
    async with app.run_test(size=size) as pilot:
        await preview_shown(pilot)
        view = app.screen.query_one(RobotView)
        await picture_for(pilot, view, lambda picture: picture.cells == view.picture_cells())
        await pilot.pause(1.0)
        assert view.query_one("#robot-image").picture.cells == view.picture_cells()


def test_a_preview_superseded_while_it_waits_is_not_drawn(renderer):
    """A run of focus changes on a busy machine: only the newest preview of a view is drawn, not each in turn."""
    import time

    async def two_previews():
        renderer._executor.submit(time.sleep, 0.5)  # the render thread is busy meanwhile
        older = renderer.preview(neutral_design(), "practice", width=20, height=10, lane="view")
        newer = renderer.preview(neutral_design(), "practice", width=20, height=10, lane="view",
                                 view=View(highlight="legs[1]"))
        return await asyncio.gather(older, newer)

    from evorobogami.tui.rendering import View

    older, newer = asyncio.run(two_previews())
    assert older is None and newer is not None and newer.cells == (20, 10)
