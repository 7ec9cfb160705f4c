"""The tutorial's guide: pages that explain each control and the fitness, with Back and Next.

Each page names the parts of the designer it is about; the tutorial screen
highlights them. A page's text is at most 5 lines at 80 columns: at 80x24 a
longer one squeezes the designer above it until its last leg is hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.reactive import reactive
from textual.widgets import Button, Static

GUIDE_TEXT_MAX_LINES = 5  # the most a page's text may wrap to at 80 columns (see the module docstring)


@dataclass(frozen=True)
class GuidePage:
    title: str
    text: str
    highlight: tuple[str, ...] = ()
    leg_numbers: bool = False  # the legs' numbers written on them in the picture


def guide_pages(
    *, simulations: int, duration_s: float, min_gap_s: float, practice_limit_s: float, environments: int
) -> tuple[GuidePage, ...]:
    """The tutorial's pages, with this study's budget and timings."""
    gap = (f" Two simulations are at least {min_gap_s:g} s apart: Simulate counts the wait down."
           if min_gap_s > 0 else "")
    practice = f" (up to {practice_limit_s / 60:g} minutes)" if practice_limit_s > 0 else ""
    return (
        GuidePage(
            "The robot designer",
            "You will design walking robots. This is a sample design. The middle shows it from behind, as you "
            "would watch it walk away, redrawn after each change: body grey, legs blue, the front-left leg red; "
            "the green chevrons on the ground point forward (+x). ',' and '.' turn it, 't' from above.",
            ("#robot-view",),
        ),
        GuidePage(
            "The body",
            "On the right, 'shape' picks one of 6 body boxes (sizes in cm, x×y×z). 'scale x/y/z' stretch "
            "the body from 0.5 to 1.5 times along each axis: ←/→ moves a slider by 0.01, shift+←/→ by 0.1, "
            "or click/drag it with the mouse.",
            ("#allele-body_shape", "#allele-body_scale-x", "#allele-body_scale-y", "#allele-body_scale-z"),
        ),
        GuidePage(
            "The legs",
            "'legs' sets the number of legs, 2 to 6 (their places around the body are fixed). 'mirrored' "
            "swaps the layout left-right; it only matters for 3 or 5 legs.",
            ("#allele-num_legs", "#allele-mirrored_layout"),
        ),
        GuidePage(
            "Each leg",
            "Open a leg (Enter or click on 'Leg N') to set its number of links (2 or 3) and, per link, its "
            "shape (7 boxes; the last number is its length in cm) and its length scale (0.5 to 1.5).",
            ("Collapsible",),
        ),
        GuidePage(
            "Which leg is which",
            "Each leg's row says where the leg sits: 'Leg 1 · front left', then down the left side and back up "
            "the right (4 legs: front left, rear left, rear right, front right); the picture shows each leg's "
            "number. The part you edit is yellow in the picture; a click on a leg opens its controls.",
            ("#robot-view", "Collapsible"),
            leg_numbers=True,
        ),
        GuidePage(
            "Simulate",
            "On the left: the environment, the simulations you have left, and Simulate (key s). A simulation "
            f"walks the robot for {duration_s:g} s; then you see its fitness and its walk (w plays it again).{gap} "
            "'Earlier designs…' (key l) brings back the design of any simulation you ran in this environment.",
            ("#environment-panel",),
        ),
        GuidePage(
            "Fitness",
            "Fitness (f) is how far the robot walks forward (dx, along +x, in metres) minus half of how far "
            "it drifts sideways (dy, to either side). Higher is better. A robot that falls off the edge keeps "
            "the fitness it had when it fell.",
            ("#last-result",),
        ),
        GuidePage(
            "The task",
            f"Next: a practice{practice} on its own terrain, with unlimited simulations. Then {environments} "
            "environments in an order chosen for you, each from the same neutral robot, with "
            f"{simulations} simulations each. Everything you simulate is saved. Tab moves between controls, "
            "n moves on, ctrl+q saves and quits (the same ID continues later).",
            ("#next",),
        ),
    )


class TutorialGuide(Vertical):
    page_index: reactive[int] = reactive(0, init=False)

    def __init__(self, pages: tuple[GuidePage, ...], *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.pages = pages

    class PageShown(Message):
        def __init__(self, page: GuidePage) -> None:
            super().__init__()
            self.page = page

    class Finished(Message):
        """The participant pressed Next on the last page."""

    def compose(self) -> ComposeResult:
        yield Static("", id="guide-title")
        yield Static("", id="guide-text")
        with Horizontal(id="guide-buttons"):
            yield Button("◀ Back", id="guide-back", compact=True)
            yield Static("", id="guide-count")
            yield Button("Next ▶", id="guide-next", variant="primary", compact=True)

    def on_mount(self) -> None:
        self.watch_page_index(self.page_index)

    def watch_page_index(self, index: int) -> None:
        page = self.pages[index]
        last = index == len(self.pages) - 1
        self.query_one("#guide-title", Static).update(page.title)
        self.query_one("#guide-text", Static).update(page.text)
        self.query_one("#guide-count", Static).update(f"{index + 1} / {len(self.pages)}")
        self.query_one("#guide-back", Button).disabled = index == 0
        self.query_one("#guide-next", Button).label = "Start practice ▶" if last else "Next ▶"
        self.post_message(self.PageShown(page))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "guide-back":
            event.stop()
            self.page_index = max(0, self.page_index - 1)
        elif event.button.id == "guide-next":
            event.stop()
            self.advance()

    def advance(self) -> None:
        if self.page_index == len(self.pages) - 1:
            self.post_message(self.Finished())
        else:
            self.page_index += 1
