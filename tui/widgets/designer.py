"""The designer (the paper's GUI in a terminal): the left panel, the robot view and the allele controls.

One widget shared by the tutorial, practice and task screens. It keeps the
design being edited: a control's ``AlleleControls.Changed`` is applied here
(``sim.design.set_allele``) and shown on every control and the preview. An
edit the participant makes is posted upward as ``Designer.EditSettled``
once they pause (``log_edits``; the tutorial logs nothing), so the app saves
it for resume; ``take_pending_edit`` hands over an edit not yet posted
(before a simulation, moving on or quitting). What the panel says (budget,
countdown, last result) is the screen's business: it calls ``panel``.
The part the controls are working on is highlighted in the picture; a click
on a leg in the picture opens that leg's controls. The keys that turn the
robot are the screen's (``tui.screens.designer.ViewKeys``), so they work
wherever the focus is, the tutorial's guide included.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from textual import on
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.message import Message
from textual.timer import Timer

from evorobogami.sim.design import Design, set_allele
from evorobogami.sim.errors import DesignError
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.widgets.allele_controls import AlleleControls, AlleleSelect
from evorobogami.tui.widgets.environment_panel import EnvironmentPanel
from evorobogami.tui.widgets.robot_view import RobotView

if TYPE_CHECKING:
    from evorobogami.sim.simulation import Result

# Edits are logged (for resume) once the participant pauses, not on every slider tick.
DESIGN_LOG_DEBOUNCE_S = 0.5


class Designer(Horizontal):
    """Edit ``design`` on ``env``; ``next_label`` names the panel's move-on button."""

    class DesignShown(Message):
        """Another design is on screen (an edit, a loaded design): what is said about it must be said again."""

    class EditSettled(Message):
        """The participant changed the design and paused; the app logs it so a resume restores it."""

        def __init__(self, design: Design) -> None:
            super().__init__()
            self.design = design

    def __init__(
        self,
        *,
        design: Design,
        env: str,
        renderer: PreviewRenderer,
        next_label: str,
        log_edits: bool = True,
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self.design = design
        self.env = env
        self.renderer = renderer
        self.next_label = next_label
        self.log_edits = log_edits
        self._log_timer: Timer | None = None

    def compose(self) -> ComposeResult:
        yield EnvironmentPanel(self.env, next_label=self.next_label, id="environment-panel")
        yield RobotView(self.renderer, self.env, id="robot-view")
        yield AlleleControls(self.design, id="allele-controls")

    def on_mount(self) -> None:
        self.robot_view.show_design(self.design)

    @property
    def panel(self) -> EnvironmentPanel:
        return self.query_one(EnvironmentPanel)

    @property
    def robot_view(self) -> RobotView:
        return self.query_one(RobotView)

    # ------------------------------------------------------------ editing

    @on(AlleleControls.Changed)
    async def _allele_changed(self, event: AlleleControls.Changed) -> None:
        event.stop()
        try:
            design = set_allele(self.design, event.path, event.value)
        except DesignError as exc:
            self.notify(str(exc), severity="error")
            await self.query_one(AlleleControls).show_design(self.design)
            return
        await self.show_design(design)
        if self.log_edits:
            self._cancel_log_timer()
            self._log_timer = self.set_timer(DESIGN_LOG_DEBOUNCE_S, self._post_settled)

    async def show_design(self, design: Design) -> None:
        """Make ``design`` the one being edited, on every control and the preview (nothing is logged)."""
        self.design = design
        await self.query_one(AlleleControls).show_design(design)
        self.robot_view.show_design(design)
        self.post_message(self.DesignShown())

    async def show_loaded_design(self, design: Design) -> None:
        """An earlier design the session made current (and logged): any pending edit is superseded."""
        self._cancel_log_timer()
        await self.show_design(design)

    def _post_settled(self) -> None:
        self._log_timer = None
        self.post_message(self.EditSettled(self.design))

    def _cancel_log_timer(self) -> None:
        if self._log_timer is not None:
            self._log_timer.stop()
            self._log_timer = None

    def take_pending_edit(self) -> Design | None:
        """The edited design if its edit was not posted yet (the caller saves it), else None."""
        if self._log_timer is None:
            return None
        self._cancel_log_timer()
        return self.design

    # ------------------------------------------------------------ the picture

    @on(AlleleControls.Editing)
    def _editing(self, event: AlleleControls.Editing) -> None:
        event.stop()
        self.robot_view.set_highlight(event.part)

    @on(RobotView.PartClicked)
    def _part_clicked(self, event: RobotView.PartClicked) -> None:
        event.stop()
        controls = self.query_one(AlleleControls)
        if event.part == "body":
            controls.query_one("#allele-body_shape", AlleleSelect).focus()
        else:
            controls.open_leg(int(event.part.removeprefix("legs[").removesuffix("]")))

    # ------------------------------------------------------------ the walk

    def show_walk(self, result: Result, design: Design, *, label: str = "") -> None:
        """Draw the walk of ``design`` (just simulated, ``label`` its version) and play it, unless the design was
        edited meanwhile."""
        if self.renderer.enabled:
            self.robot_view.stop_walk()
            self.robot_view.show_walk(result, design, label=label)
