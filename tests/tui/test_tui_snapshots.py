"""Snapshot tests of every screen of the study app at 80x24 and 100x30 (pytest-textual-snapshot).

Deterministic by construction: fixed terminal sizes, a fixed participant
(so a fixed environment order), no practice clock and no minimum gap (no
countdown text), pictures off (the robot view shows its text summary only;
the pictures are tested with the robot view), notifications cleared, and
real simulations whose results are the same on every run. Update with
``pytest tests/tui/test_tui_snapshots.py --snapshot-update`` after checking the
differences in the report.
"""

from __future__ import annotations

import json
import time

import pytest

from evorobogami.study.protocol import StudySession
from evorobogami.study.registry import SESSION_LOCK
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer

PARTICIPANT = "snap-01"
SIZES = [pytest.param((80, 24), id="80x24"), pytest.param((100, 30), id="100x30")]


def app_at(config, runner, *, stage: str | None) -> StudyApp:
    """An app for PARTICIPANT, with the session advanced to ``stage`` through study/ (None: ask for the ID)."""
    session = None
    if stage is not None:
        session = StudySession.open(config, PARTICIPANT)
        if stage != "consent":
            session.accept_consent()
        if stage in ("practice", "task", "last"):
            session.finish_tutorial()
        if stage in ("task", "last"):
            session.finish_practice()
        if stage == "last":
            session.next_environment()
            session.next_environment()
    return StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False), session=session)


async def settle(pilot) -> None:
    await pilot.pause(0.1)
    pilot.app.clear_notifications()
    await pilot.pause()


async def simulate_once(pilot) -> None:
    app = pilot.app
    before = app.simulations_recorded
    await pilot.press("s")
    while app.simulations_recorded == before or app.screen.running:
        await pilot.pause(0.05)
    await settle(pilot)


def press(*keys: str):
    async def run_before(pilot):
        await settle(pilot)
        for key in keys:
            await pilot.press(key)
            await pilot.pause()
        await settle(pilot)

    return run_before


# ---------------------------------------------------------------- welcome and consent


@pytest.mark.parametrize("size", SIZES)
def test_welcome_asks_for_the_id(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage=None), run_before=settle, terminal_size=size)


@pytest.mark.parametrize("size", SIZES)
def test_welcome_shows_a_bad_id(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage=None), run_before=press(*"Pé1", "enter"), terminal_size=size)


@pytest.mark.parametrize("size", SIZES)
def test_consent(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage="consent"), run_before=settle, terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_take_over_prompt(snap_compare, config, runner, size, monkeypatch):
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    holder = StudySession.open(config, PARTICIPANT)  # another connection, as far as the app can tell
    holder.accept_consent()
    # A fixed holder and start time (16:40 UTC), so the question is the same on every run.
    lock = {"pid": 999999, "host": "elsewhere", "since": "2026-12-14T16:40:00+00:00"}
    (holder.log_path.parent / SESSION_LOCK).write_text(json.dumps(lock) + "\n")
    try:
        assert snap_compare(
            app_at(config, runner, stage=None), run_before=press(*PARTICIPANT, "enter"), terminal_size=size
        )
    finally:
        holder.close()
        monkeypatch.delenv("TZ")
        time.tzset()


# ---------------------------------------------------------------- tutorial


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("page", [1, 2, 3, 5, 8])  # 5: which leg is which; 8, the last, the longest
def test_tutorial_page(snap_compare, config, runner, size, page):
    keys = ["right_square_bracket"] * (page - 1)
    assert snap_compare(app_at(config, runner, stage="tutorial"), run_before=press(*keys), terminal_size=size)


# ---------------------------------------------------------------- practice and task


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_practice_designer(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage="practice"), run_before=settle, terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_practice_load_list_opens_on_the_first_design(snap_compare, config, runner, size):
    async def simulate_and_open_the_list(pilot):
        await simulate_once(pilot)
        await simulate_once(pilot)
        await pilot.press("l")
        await settle(pilot)

    assert snap_compare(
        app_at(config, runner, stage="practice"), run_before=simulate_and_open_the_list, terminal_size=size
    )


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_task_designer_after_a_simulation(snap_compare, config, runner, size):
    async def simulate_and_open_a_leg(pilot):
        await simulate_once(pilot)
        await pilot.click("#leg-0 CollapsibleTitle")
        await pilot.press("tab", "tab")  # focus on the leg's first link length slider's row
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="task"), run_before=simulate_and_open_a_leg, terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_task_focused_slider_and_mirrored_on(snap_compare, config, runner, size):
    async def focus_a_slider(pilot):
        await settle(pilot)
        pilot.app.screen.query_one("#allele-mirrored_layout").value = True
        await pilot.pause(0.6)  # applied (and logged) before the focus moves
        pilot.app.screen.query_one("#allele-body_scale-y").focus()
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="task"), run_before=focus_a_slider, terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_next_environment_asks_first(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage="task"), run_before=press("n"), terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_last_environment_with_the_budget_spent(snap_compare, config, runner, size):
    async def spend_the_budget(pilot):
        for _ in range(3):
            await simulate_once(pilot)

    assert snap_compare(app_at(config, runner, stage="last"), run_before=spend_the_budget, terminal_size=size)


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_finish_says_what_was_saved(snap_compare, config, runner, size):
    async def finish(pilot):
        await simulate_once(pilot)
        await pilot.press("n")
        await pilot.pause()
        await pilot.press("y")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="last"), run_before=finish, terminal_size=size)


# ---------------------------------------------------------------- notices


@pytest.mark.slow
@pytest.mark.parametrize("size", [pytest.param((60, 20), id="60x20"), pytest.param((79, 30), id="79x30")])
def test_enlarge_the_window(snap_compare, config, runner, size):
    assert snap_compare(app_at(config, runner, stage="practice"), run_before=settle, terminal_size=size)


class BrokenRunner:
    async def simulate(self, design, env, *, duration_s):
        raise RuntimeError("an unexpected bug")


@pytest.mark.slow
@pytest.mark.parametrize("size", SIZES)
def test_something_went_wrong(snap_compare, config, runner, size):
    app = app_at(config, runner, stage="practice")
    app.runner = BrokenRunner()
    assert snap_compare(app, run_before=press("s"), terminal_size=size)
