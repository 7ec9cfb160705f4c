"""The monitor app: one row per participant, refreshed from the data folder once a second.

It reads only (``study.monitor.StudyMonitor``): no lock is taken, nothing is
written, so it can run beside a live study. The row under the cursor is shown
in full below the table (environment order, the session's pid, every warning).
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from typing import ClassVar

from rich.text import Text
from textual import work
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.widgets import DataTable, Footer, Static

from evorobogami.study.errors import StudyError
from evorobogami.study.monitor import (
    MonitorStage,
    ParticipantStatus,
    StudyMonitor,
    disk_warning,
)

COLUMNS = (("id", "ID"), ("number", "#"), ("order", "order"), ("stage", "stage"), ("sims", "sims"),
           ("last", "last"), ("best", "best"), ("time", "time"), ("conn", "conn"), ("warn", "warn"))
LEGEND = "*: synthetic · sims: used/budget · last, best: fitness (m) · time: in stage"


def format_seconds(seconds: float | None) -> str:
    """m:ss under an hour, h:mm:ss from then on; '-' for unknown."""
    if seconds is None:
        return "-"
    whole = int(seconds)
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def format_fitness(value: float | None) -> str:
    return "-" if value is None else f"{value:+.3f}"


def order_initials(order: tuple[str, ...]) -> str:
    return "".join(env[:1].upper() for env in order) or "-"


def row_cells(status: ParticipantStatus) -> dict[str, Text | str]:
    """The table's cells for one participant, keyed by column."""
    sims = str(status.simulations) if status.budget is None else f"{status.simulations}/{status.budget}"
    if status.stage in (MonitorStage.NOT_STARTED, MonitorStage.CONSENT, MonitorStage.TUTORIAL):
        sims = "-"
    name = status.participant + ("*" if status.synthetic else "")
    conn = Text("yes", style="bold green") if status.connected else Text("no", style="dim")
    warn = Text(f"{len(status.warnings)}", style="bold red") if status.warnings else Text("-", style="dim")
    return {
        "id": name, "number": "-" if status.number is None else str(status.number),
        "order": order_initials(status.environment_order), "stage": status.stage_label, "sims": sims,
        "last": format_fitness(status.last_fitness), "best": format_fitness(status.best_fitness),
        "time": format_seconds(status.stage_seconds), "conn": conn, "warn": warn,
    }


def details_text(status: ParticipantStatus) -> str:
    """Everything about one participant, for the pane under the table."""
    order = " -> ".join(status.environment_order) or "not yet drawn"
    kind = "SYNTHETIC participant" if status.synthetic else "participant"
    since = f" since {datetime.fromisoformat(status.connected_since):%H:%M}" if status.connected_since else ""
    session = (f"connected{since}, pid {status.pid}" if status.connected else "not connected") + \
        f" (checked by {status.connection_check})"
    lines = [f"{status.participant}: {kind} #{status.number or '-'}, order {order}; {session}"]
    if status.warnings:
        lines += [f"! {warning}" for warning in status.warnings]
    else:
        lines.append("no warnings")
    return "\n".join(lines)


class MonitorApp(App[None]):
    """A live, read-only table of a study's participants."""

    CSS_PATH = "monitor.tcss"
    TITLE = "EvoRobogami study monitor"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("q", "quit", "Quit"),
        Binding("r", "refresh_now", "Refresh"),
    ]

    def __init__(self, data_dir: str | Path, *, interval_s: float = 1.0) -> None:
        super().__init__()
        self.monitor = StudyMonitor(data_dir)
        self.interval_s = interval_s
        self.statuses: dict[str, ParticipantStatus] = {}
        self.polls = 0
        self._polling = False

    def compose(self) -> ComposeResult:
        yield Static(id="monitor-heading")
        yield DataTable(id="participants", cursor_type="row", zebra_stripes=True)
        yield Static(id="details")
        yield Static(LEGEND, id="legend")
        yield Footer()

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for key, label in COLUMNS:
            table.add_column(label, key=key)
        self.refresh_table()
        self.set_interval(self.interval_s, self.refresh_table)

    def action_refresh_now(self) -> None:
        self.refresh_table()

    def refresh_table(self) -> None:
        """Poll the data folder off the UI thread (reading many logs must not freeze the screen)."""
        if not self._polling:
            self._polling = True
            self._poll()

    @work(thread=True, group="poll")
    def _poll(self) -> None:
        try:
            statuses = self.monitor.poll()
        except StudyError as exc:  # the data folder itself is refused (a link in participants' place)
            self.call_from_thread(self.query_one("#monitor-heading", Static).update, f"cannot read: {exc}")
            return
        finally:
            self._polling = False
        self.call_from_thread(self.show_statuses, statuses)

    def show_statuses(self, statuses: list[ParticipantStatus]) -> None:
        self.polls += 1
        table = self.query_one(DataTable)
        for status in statuses:
            cells = row_cells(status)
            if status.participant in self.statuses:
                for key, value in cells.items():
                    table.update_cell(status.participant, key, value)
            else:
                table.add_row(*cells.values(), key=status.participant)
        self.statuses = {status.participant: status for status in statuses}
        connected = sum(status.connected for status in statuses)
        finished = sum(status.stage is MonitorStage.FINISHED for status in statuses)
        warned = sum(bool(status.warnings) for status in statuses)
        clock = datetime.now().strftime("%H:%M:%S")
        unattributed = self.monitor.unattributed_errors
        errors = f"{unattributed} errors before an ID · " if unattributed else ""
        disk = disk_warning(self.monitor.free_bytes, self.monitor.data_dir)
        self.query_one("#monitor-heading", Static).update(
            f"{clock}  {len(statuses)} participants · {connected} connected · {finished} finished · "
            f"{warned} warned · {errors}{self.monitor.data_dir}" + (f"\n! {disk}" if disk else "")
        )
        self._show_details()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_details()

    def _show_details(self) -> None:
        table = self.query_one(DataTable)
        pane = self.query_one("#details", Static)
        if table.row_count == 0:
            pane.update("No participant logs yet; waiting for the first session.")
            return
        key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key.value
        status = self.statuses.get(str(key))
        pane.update(details_text(status) if status else "")
