"""Finish: thanks, what was saved (how many simulations, the best fitness per environment), and the hand-back
to the recruitment panel: the study config's completion code, and its completion address, which a browser
goes to by itself after a short countdown (shown as text over SSH, where no browser is ours to open).

The screen is shown only once the last environment is saved (the session's stage is FINISHED), so neither the
code nor the address is ever given before the data is on disk.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, Static

from evorobogami.sim.environments import load_environment

if TYPE_CHECKING:
    from textual.timer import Timer

    from evorobogami.study.protocol import StudySession

REDIRECT_AFTER_S = 10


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
    DEFAULT_CSS = """
    #finish-code {
        height: auto;
        width: auto;
        margin-bottom: 1;
        padding: 0 2;
        border: round $accent;
        text-style: bold;
    }
    """

    def __init__(self, *, summary: str, completion_code: str = "", completion_url: str = "") -> None:
        super().__init__()
        self.summary = summary
        self.completion_code = completion_code
        self.completion_url = completion_url
        self._countdown = REDIRECT_AFTER_S
        self._timer: Timer | None = None

    def compose(self) -> ComposeResult:
        # The app's config holds the hand-back when the screen is made without one (StudyApp.stage_screen).
        config = getattr(self.app, "config", None)
        self.completion_code = self.completion_code or getattr(config, "completion_code", "")
        self.completion_url = self.completion_url or getattr(config, "completion_url", "")
        yield Header(icon="")
        with Vertical(id="finish-body"):
            yield Static("Thank you for taking part!", id="finish-title")
            yield Static(self.summary, id="finish-summary")
            if self.completion_code:
                yield Static("Your completion code (enter it on the recruitment site to confirm you took part):",
                             id="finish-code-label")
                yield Static(self.completion_code, id="finish-code")
            yield Static(self._note(), id="finish-note")
            if self.completion_url and self.app.is_web:
                yield Button("Return to the recruitment site now", id="finish-return", variant="primary",
                             compact=True)
            else:
                yield Button("Quit", id="finish-quit", variant="primary", compact=True)
        yield Footer(compact=True)

    def _note(self) -> str:
        if not self.completion_url:
            return "The study is complete. You can close this window."
        if self.app.is_web:
            return f"The study is complete. Taking you back to the recruitment site in {self._countdown} s…"
        return f"The study is complete. To confirm it, open this address in your browser:\n{self.completion_url}"

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = "Finished"
        self.query_one(Button).focus()
        if self.completion_url and self.app.is_web:
            self._timer = self.set_interval(1, self._tick)

    def _tick(self) -> None:
        self._countdown -= 1
        if self._countdown <= 0:
            self._return()
        else:
            self.query_one("#finish-note", Static).update(self._note())

    def _return(self) -> None:
        if self._timer is not None:
            self._timer.stop()
        self.query_one("#finish-note", Static).update("The study is complete. Taking you back to the recruitment "
                                                      "site…")
        self.app.open_url(self.completion_url, new_tab=False)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "finish-return":
            self._return()
        else:
            self.app.exit()
