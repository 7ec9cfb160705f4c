"""One task environment: the designer with this environment's simulation budget; n ends the environment."""

from __future__ import annotations

from typing import ClassVar

from textual.binding import Binding, BindingType

from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.designer import DesignerScreen


class TaskScreen(DesignerScreen):
    # One of the two is shown (check_action): the footer says what the button says.
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("n", "move_on", "Next environment"),
        Binding("n", "finish_study", "Finish the study"),
    ]

    @property
    def is_last_environment(self) -> bool:
        return self.session.environment_index == len(self.session.environment_order) - 1

    def next_label(self) -> str:
        return "Finish the study" if self.is_last_environment else "Next environment"

    def subtitle(self) -> str:
        index = self.session.environment_index + 1
        return f"Task: environment {index} of {len(self.session.environment_order)}"

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "move_on":
            return not self.is_last_environment
        if action == "finish_study":
            return self.is_last_environment
        return super().check_action(action, parameters)

    def budget_text(self) -> str:
        total = self.session.config.simulations_per_environment
        remaining = self.session.remaining_simulations
        text = f"Simulations\n{remaining} of {total} left"
        if remaining == 0:
            text += "\nBudget spent:\nmove on with n"
        return text

    def action_finish_study(self) -> None:
        self.action_move_on()

    def action_move_on(self) -> None:
        if self.running:
            self.key_notice.show(self.app, "Wait for the simulation to finish.")
            return
        remaining = self.session.remaining_simulations
        if remaining == 0:
            self.move_on()
            return
        where = "finish the study" if self.is_last_environment else "go to the next environment"
        self.app.push_screen(
            ConfirmScreen(
                f"You still have {remaining} simulation{'s' if remaining != 1 else ''} left here.\n"
                f"{where.capitalize()}? You cannot come back to this environment.",
                default_yes=False,
            ),
            self.move_on,
        )
