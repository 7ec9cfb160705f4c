"""Finish: thanks, and what was saved (where, how many simulations, the best fitness per environment)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, Static

from evorobogami.sim.environments import load_environment

if TYPE_CHECKING:
    from evorobogami.study.protocol import StudySession


def saved_summary(session: StudySession) -> str:
    lines = ["Your designs and results are saved."]
    for env in session.environment_order:
        records = session.history(env)
        finite = [r.fitness for r in records if r.fitness is not None]
        best = f", best fitness {max(finite):+.3f} m" if finite else ""
        count = len(records)
        lines.append(f"  {load_environment(env).title}: {count} simulation{'s' if count != 1 else ''}{best}")
    return "\n".join(lines)


class FinishScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("q", "app.quit", "Quit")]

    def __init__(self, *, summary: str) -> None:
        super().__init__()
        self.summary = summary

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Vertical(id="finish-body"):
            yield Static("Thank you for taking part!", id="finish-title")
            yield Static(self.summary, id="finish-summary")
            yield Static("The study is complete. You can close this window.", id="finish-note")
            yield Button("Quit", id="finish-quit", variant="primary", compact=True)
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = "Finished"
        self.query_one("#finish-quit", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.app.exit()
