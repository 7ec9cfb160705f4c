"""The right-hand panel: one control for every allele of the design.

Body shape, body scale x/y/z, number of legs, layout flag, and per leg its
number of links and per link its shape and length scale. Choices are compact
``Select`` lists, the flag a ``Checkbox``, scales a ``Slider`` in steps of
0.01 (left/right; shift+left/right in steps of 0.1; mouse click or drag).
Every change is posted upward as ``AlleleControls.Changed(path, value)``
with the allele path of ``sim.design.set_allele``; the panel never edits the
design itself: the screen applies the change and calls ``show_design``.
Each leg's row is named by where the leg sits ("Leg 1 · front left").
Which part the participant is working on goes up as ``AlleleControls.Editing``
(the focused control's part, else the last leg row opened), so the picture
can highlight it; ``open_leg`` opens a leg's row (a click on the leg in the picture).
"""

from __future__ import annotations

import re
from typing import Any

from textual import events, on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.content import Content
from textual.dom import DOMNode
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Collapsible, Label, Select, Static
from textual_slider import Slider

from evorobogami.sim.design import BODY_SHAPE_IDS, LINK_SHAPE_IDS, Design, get_allele
from evorobogami.sim.morphology import build_morphology, part_path_of_allele
from evorobogami.sim.parts import BODY_SHAPES_CM, LEG_COUNTS, LINK_COUNTS, LINK_SHAPES_CM, SCALE_RANGE

# Scales are held by the slider as whole hundredths (textual-slider is integer-valued).
SCALE_STEPS_PER_UNIT = 100


def allele_widget_id(path: str) -> str:
    """DOM id of the control for an allele path: 'legs[0].links[1].shape' -> 'allele-legs-0-links-1-shape'."""
    return "allele-" + re.sub(r"[\[\].]+", "-", path).strip("-")


def scale_to_slider(value: float) -> int:
    return round(value * SCALE_STEPS_PER_UNIT)


def slider_to_scale(value: int) -> float:
    return value / SCALE_STEPS_PER_UNIT


def design_structure(design: Design) -> tuple[object, ...]:
    """What decides which controls exist and how the leg rows are named: the links of each leg, the layout flag."""
    return (design.mirrored_layout, *(leg.num_links for leg in design.legs))


def leg_title(design: Design, leg: int) -> str:
    """A leg row's title: 'Leg 1 · front left' (numbered from 1, named by where the leg sits)."""
    return f"Leg {leg + 1} · {build_morphology(design).leg_position(leg)}"


def _size_text(size_cm: tuple[float, float, float]) -> str:
    return "×".join(f"{v:g}" for v in size_cm)


def _leg_index(collapsible: Collapsible) -> int | None:
    """2 for the leg row with id 'leg-2'."""
    match = re.fullmatch(r"leg-(\d+)", collapsible.id or "")
    return int(match.group(1)) if match is not None else None


class AlleleSelect(Select[int]):
    """A compact choice list bound to one allele path."""

    def __init__(self, path: str, options: list[tuple[str, int]], value: int) -> None:
        super().__init__(options, value=value, allow_blank=False, compact=True, id=allele_widget_id(path))
        self.allele_path = path


class AlleleCheckbox(Checkbox):
    """A flag whose box is empty when off and has an x when on (Textual's shows an X in both states)."""

    def __init__(self, path: str, label: str, value: bool) -> None:
        super().__init__(label, value=value, compact=True, id=allele_widget_id(path))
        self.allele_path = path

    @property
    def _button(self) -> Content:  # Textual's private hook for the box (pinned: tests/tui/test_textual_private.py)
        inner = "x" if self.value else " "
        style = self.get_visual_style("toggle--button")
        return Content.assemble("[", (inner, style), "]")


class AlleleSlider(Slider):
    """A scale in [0.5, 1.5] as hundredths; shift+arrows move ten times faster."""

    BINDINGS = [  # noqa: RUF012 (Textual's convention: a class-level list)
        Binding("shift+right", "slide_by(10)", "+0.1", show=False),
        Binding("shift+left", "slide_by(-10)", "-0.1", show=False),
    ]

    def __init__(self, path: str, value: float) -> None:
        low, high = SCALE_RANGE
        super().__init__(
            scale_to_slider(low), scale_to_slider(high), step=1, value=scale_to_slider(value),
            id=allele_widget_id(path),
        )
        self.allele_path = path

    def action_slide_by(self, steps: int) -> None:
        self.value = self.value + steps * self.step


class AlleleControls(VerticalScroll):
    """Every allele of ``design`` as a control; structure changes rebuild the leg groups."""

    # A scrolling container takes a Tab stop of its own (Textual's default), which showed nothing: an invisible
    # stop between the left panel's last button and 'shape'. Focusing a control scrolls it into view anyway.
    can_focus = False

    class Changed(Message):
        """A control moved: set the allele at ``path`` to ``value``."""

        def __init__(self, path: str, value: Any) -> None:
            super().__init__()
            self.path = path
            self.value = value

    class Editing(Message):
        """The part being worked on changed: ``part`` is a ``Morphology.parts_at`` path, or None."""

        def __init__(self, part: str | None) -> None:
            super().__init__()
            self.part = part

    def __init__(self, design: Design, *, id: str | None = None, disabled: bool = False) -> None:
        super().__init__(id=id, disabled=disabled)
        self.design = design
        self._structure = design_structure(design)
        self._open_legs: list[int] = []  # leg rows in the order they were opened, last last
        self._editing: str | None = None

    # ------------------------------------------------------------ layout

    def compose(self) -> ComposeResult:
        design = self.design
        yield Static("Body", classes="allele-heading")
        yield self._row(
            "shape",
            AlleleSelect(
                "body_shape",
                [(f"{sid}: {_size_text(BODY_SHAPES_CM[sid])} cm", sid) for sid in BODY_SHAPE_IDS],
                design.body_shape,
            ),
        )
        for axis, value in zip("xyz", design.body_scale, strict=True):
            yield self._slider_row(f"scale {axis}", f"body_scale.{axis}", value)
        yield Static("Legs", classes="allele-heading")
        yield self._row(
            "legs", AlleleSelect("num_legs", [(str(n), n) for n in LEG_COUNTS], design.num_legs)
        )
        yield AlleleCheckbox("mirrored_layout", "mirrored (3/5 legs)", design.mirrored_layout)
        for i, leg in enumerate(design.legs):
            with Collapsible(title=leg_title(design, i), collapsed=True, id=f"leg-{i}"):
                yield self._row(
                    "links",
                    AlleleSelect(f"legs[{i}].num_links", [(str(n), n) for n in LINK_COUNTS], leg.num_links),
                )
                for j, link in enumerate(leg.links):
                    yield self._row(
                        f"{j + 1} shape",
                        AlleleSelect(
                            f"legs[{i}].links[{j}].shape",
                            [(f"{sid}: {_size_text(LINK_SHAPES_CM[sid])}", sid) for sid in LINK_SHAPE_IDS],
                            link.shape,
                        ),
                    )
                    yield self._slider_row(f"{j + 1} length", f"legs[{i}].links[{j}].length_scale", link.length_scale)

    @staticmethod
    def _row(label: str, control: Select[int]) -> Horizontal:
        return Horizontal(Label(label, classes="allele-label"), control, classes="allele-row")

    @staticmethod
    def _slider_row(label: str, path: str, value: float) -> Horizontal:
        return Horizontal(
            Label(label, classes="allele-label"),
            AlleleSlider(path, value),
            Label(f"{value:.2f}", id=allele_widget_id(path) + "-value", classes="allele-value"),
            classes="allele-row",
        )

    # ------------------------------------------------------------ showing a design

    async def show_design(self, design: Design) -> None:
        """Make every control show ``design`` (rebuilding the leg groups when legs or links changed)."""
        old_structure = self._structure
        self.design = design
        self._structure = design_structure(design)
        if self._structure != old_structure:
            await self._rebuild_keeping_focus()
            return
        # Every edit comes here: only the controls whose value differs are touched (each change restyles and
        # lays out its row, and a design has 15-40 controls).
        for slider in self.query(AlleleSlider):
            scale = get_allele(design, slider.allele_path)
            position = scale_to_slider(scale)
            if slider.value != position:
                slider.value = position
            self._show_scale_value(slider.allele_path, scale)
        for select in self.query(AlleleSelect):
            choice = get_allele(design, select.allele_path)
            if select.value != choice:
                select.value = choice
        for checkbox in self.query(AlleleCheckbox):
            checked = get_allele(design, checkbox.allele_path)
            if checkbox.value != checked:
                checkbox.value = checked

    async def _rebuild_keeping_focus(self) -> None:
        focused = self.screen.focused
        focused_id = focused.id if focused is not None and focused in self.query("*") else None
        open_legs = {c.id for c in self.query(Collapsible) if not c.collapsed}
        await self.recompose()
        # Rows of legs that are gone are no longer open.
        self._open_legs = [leg for leg in self._open_legs if leg < self.design.num_legs]
        for collapsible in self.query(Collapsible):
            if collapsible.id in open_legs:
                collapsible.collapsed = False
        if focused_id is not None:
            matches = self.query(f"#{focused_id}")
            if matches:
                matches.first().focus()

    def _show_scale_value(self, path: str, value: float) -> None:
        text = f"{value:.2f}"
        for label in self.query(f"#{allele_widget_id(path)}-value").results(Label):
            if label.content != text:  # an update lays the screen out again, even with the same text
                label.update(text)

    # ------------------------------------------------------------ showing focus

    def on_descendant_focus(self, event: events.DescendantFocus) -> None:
        # The focused control's row lights up its label: a one-row slider has no border to show focus with.
        self._mark_focused_row(event.widget)
        self._post_editing(self.screen.focused)

    def on_descendant_blur(self, _event: events.DescendantBlur) -> None:
        self._mark_focused_row(None)
        # The blur of the control left may arrive after the focus of the next: ask what has focus now.
        self._post_editing(self.screen.focused)

    @on(Collapsible.Expanded)
    def _leg_opened(self, event: Collapsible.Expanded) -> None:
        leg = _leg_index(event.collapsible)
        if leg is not None:
            # One leg row open at a time: rows opened by clicks on the picture made the panel grow without end.
            for other in self.query(Collapsible):
                if other is not event.collapsible and _leg_index(other) is not None and not other.collapsed:
                    other.collapsed = True
            self._open_legs = [*(other for other in self._open_legs if other != leg), leg]
            self._post_editing(self.screen.focused)

    @on(Collapsible.Collapsed)
    def _leg_closed(self, event: Collapsible.Collapsed) -> None:
        leg = _leg_index(event.collapsible)
        self._open_legs = [other for other in self._open_legs if other != leg]
        self._post_editing(self.screen.focused)

    def editing(self, focused: Widget | None) -> str | None:
        """The part worked on with ``focused`` the focused widget: its control's part, else the last leg opened."""
        node: DOMNode | None = focused
        while isinstance(node, Widget) and node is not self:
            path = getattr(node, "allele_path", None)
            if path is not None:
                part = part_path_of_allele(path)
                if part is not None:
                    return part
                break
            if isinstance(node, Collapsible) and _leg_index(node) is not None:
                return f"legs[{_leg_index(node)}]"
            node = node.parent
        return f"legs[{self._open_legs[-1]}]" if self._open_legs else None

    def _post_editing(self, focused: Widget | None) -> None:
        inside = focused is not None and focused in self.query("*")
        part = self.editing(focused if inside else None)
        if part != self._editing:
            self._editing = part
            self.post_message(self.Editing(part))

    def open_leg(self, leg: int) -> None:
        """Open leg ``leg``'s row (0-based), scroll to it and focus its title."""
        for collapsible in self.query(f"#leg-{leg}").results(Collapsible):
            collapsible.collapsed = False
            title = collapsible.query_one("CollapsibleTitle")
            title.focus()
            self.call_after_refresh(self.scroll_to_widget, collapsible, top=True)

    def _mark_focused_row(self, widget: Widget | None) -> None:
        for row in self.query(".allele-row.-focused"):
            row.remove_class("-focused")
        parent = widget.parent if widget is not None else None
        if isinstance(parent, Widget) and parent.has_class("allele-row"):
            parent.add_class("-focused")

    # ------------------------------------------------------------ posting changes upward

    def _post_if_changed(self, path: str, value: Any) -> None:
        # Programmatic updates (show_design) also fire Changed events: only real edits go up.
        if get_allele(self.design, path) != value:
            self.post_message(self.Changed(path, value))

    @on(Select.Changed)
    def _select_changed(self, event: Select.Changed) -> None:
        event.stop()
        if isinstance(event.select, AlleleSelect) and isinstance(event.value, int):
            self._post_if_changed(event.select.allele_path, event.value)

    @on(Checkbox.Changed)
    def _checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        if isinstance(event.checkbox, AlleleCheckbox):
            self._post_if_changed(event.checkbox.allele_path, event.value)

    @on(Slider.Changed)
    def _slider_changed(self, event: Slider.Changed) -> None:
        event.stop()
        if isinstance(event.slider, AlleleSlider):
            value = slider_to_scale(event.value)
            self._show_scale_value(event.slider.allele_path, value)
            self._post_if_changed(event.slider.allele_path, value)
