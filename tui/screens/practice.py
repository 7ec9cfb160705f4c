"""The practice: the designer on the practice terrain, unlimited simulations, an optional time limit."""

from __future__ import annotations

from typing import ClassVar

from textual.binding import Binding, BindingType

from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.designer import DesignerScreen, clock_text


class PracticeScreen(DesignerScreen):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("n", "move_on", "Start the task")]
    NEXT_LABEL = "Start the task"

    def subtitle(self) -> str:
        return "Practice"

    def needs_clock(self) -> bool:
        return super().needs_clock() or self.session.config.practice_time_limit_s > 0

    def budget_text(self) -> str:
        left = self.session.practice_seconds_left()
        clock = "" if left is None else f"\ntime left {clock_text(left)}"
        return f"Simulations\nunlimited{clock}"

    def clock_pending(self) -> bool:
        return self.session.config.practice_time_limit_s > 0 or super().clock_pending()

    def tick(self) -> None:
        super().tick()
        left = self.session.practice_seconds_left()
        if left is not None and left <= 0 and not self.running:
            if self._status_timer is not None:
                self._status_timer.stop()
                self._status_timer = None
            self.notify("Practice time is over: the task starts now.", timeout=10)
            self.move_on()

    def action_move_on(self) -> None:
        if self.running:
            self.key_notice.show(self.app, "Wait for the simulation to finish.")
            return
        self.app.push_screen(ConfirmScreen("End the practice and start the task?"), self.move_on)
