"""The right-hand panel: one control for every allele of the design.

Body shape, body scale x/y/z, number of legs, layout flag, and per leg its
number of links and per link its shape and length scale. Choices are compact
``Select`` lists, the flag a ``Checkbox``, scales a ``Slider`` in steps of
0.01 (left/right; shift+left/right in steps of 0.1; mouse click or drag).
Every change is posted upward as ``AlleleControls.Changed(path, value)``
with the allele path of ``sim.design.set_allele``; the panel never edits the
design itself: the screen applies the change and calls ``show_design``.
"""

from __future__ import annotations

import re
from typing import Any

from textual import events, on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.content import Content
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Collapsible, Label, Select, Static
from textual_slider import Slider

from evorobogami.sim.design import BODY_SHAPE_IDS, LINK_SHAPE_IDS, Design, get_allele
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


def design_structure(design: Design) -> tuple[int, ...]:
    """What decides which controls exist: the number of links of each leg."""
    return tuple(leg.num_links for leg in design.legs)


def _size_text(size_cm: tuple[float, float, float]) -> str:
    return "×".join(f"{v:g}" for v in size_cm)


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
    def _button(self) -> Content:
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

    class Changed(Message):
        """A control moved: set the allele at ``path`` to ``value``."""

        def __init__(self, path: str, value: Any) -> None:
            super().__init__()
            self.path = path
            self.value = value

    def __init__(self, design: Design, *, id: str | None = None, disabled: bool = False) -> None:
        super().__init__(id=id, disabled=disabled)
        self.design = design
        self._structure = design_structure(design)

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
            with Collapsible(title=f"Leg {i + 1}: {leg.num_links} links", collapsed=True, id=f"leg-{i}"):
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
        for control in self.query("AlleleSelect, AlleleCheckbox, AlleleSlider"):
            value = get_allele(design, control.allele_path)  # type: ignore[attr-defined]
            if isinstance(control, AlleleSlider):
                control.value = scale_to_slider(value)
                self._show_scale_value(control.allele_path, value)
            else:
                control.value = value  # type: ignore[attr-defined]

    async def _rebuild_keeping_focus(self) -> None:
        focused = self.screen.focused
        focused_id = focused.id if focused is not None and focused in self.query("*") else None
        open_legs = {c.id for c in self.query(Collapsible) if not c.collapsed}
        await self.recompose()
        for collapsible in self.query(Collapsible):
            if collapsible.id in open_legs:
                collapsible.collapsed = False
        if focused_id is not None:
            matches = self.query(f"#{focused_id}")
            if matches:
                matches.first().focus()

    def _show_scale_value(self, path: str, value: float) -> None:
        for label in self.query(f"#{allele_widget_id(path)}-value").results(Label):
            label.update(f"{value:.2f}")

    # ------------------------------------------------------------ showing focus

    def on_descendant_focus(self, event: events.DescendantFocus) -> None:
        # The focused control's row lights up its label: a one-row slider has no border to show focus with.
        self._mark_focused_row(event.widget)

    def on_descendant_blur(self, _event: events.DescendantBlur) -> None:
        self._mark_focused_row(None)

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
