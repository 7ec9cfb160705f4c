"""Snapshot tests of the study app's main screens (pytest-textual-snapshot).

Deterministic by construction: fixed terminal sizes, a fixed participant
(so a fixed environment order), no practice clock and no minimum gap (no
countdown text), pictures off (the robot view shows its text summary only),
notifications cleared, a relative data folder (the finish screen shows the
log's path), and real simulations whose results are the same on every run.
Update with ``pytest tests/test_tui_snapshots.py --snapshot-update`` after
checking the differences in the report.
"""

from __future__ import annotations

import pytest
from evorobogami.study.config import load_config
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.simulation import SimulationRunner

PARTICIPANT = "snap-01"


@pytest.fixture(scope="module")
def runner():
    with SimulationRunner() as pool:
        yield pool


@pytest.fixture
def config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return load_config(overrides={
        "data_dir": "study-data", "simulation_duration_s": 0.5, "min_seconds_between_simulations": 0,
        "simulations_per_environment": 3, "practice_time_limit_s": 0,
    })


def app_at(config, runner, *, stage: str | None) -> StudyApp:
    """An app for PARTICIPANT, with the session advanced to ``stage`` through study/ (None: ask for the ID)."""
    session = None
    if stage is not None:
        session = StudySession.open(config, PARTICIPANT)
        if stage != "welcome":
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
    await pilot.press("s")
    while app.simulations_recorded == 0 or app.screen.running:
        await pilot.pause(0.05)
    await settle(pilot)


def test_welcome_asks_for_the_id(snap_compare, config, runner):
    assert snap_compare(app_at(config, runner, stage=None), run_before=settle)


def test_welcome_shows_a_bad_id(snap_compare, config, runner):
    async def type_bad_id(pilot):
        await pilot.press(*"P/1", "enter")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage=None), run_before=type_bad_id)


def test_tutorial_body_page(snap_compare, config, runner):
    async def next_page(pilot):
        await pilot.press("right_square_bracket")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="tutorial"), run_before=next_page)


def test_task_designer_after_a_simulation(snap_compare, config, runner):
    async def simulate_and_open_a_leg(pilot):
        await simulate_once(pilot)
        await pilot.click("#leg-0 CollapsibleTitle")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="task"), run_before=simulate_and_open_a_leg)


def test_task_designer_wide(snap_compare, config, runner):
    async def simulate_and_open_a_leg(pilot):
        await simulate_once(pilot)
        await pilot.click("#leg-1 CollapsibleTitle")
        await settle(pilot)

    assert snap_compare(
        app_at(config, runner, stage="task"), run_before=simulate_and_open_a_leg, terminal_size=(120, 40)
    )


def test_practice_designer(snap_compare, config, runner):
    assert snap_compare(app_at(config, runner, stage="practice"), run_before=settle)


def test_next_environment_asks_first(snap_compare, config, runner):
    async def press_next(pilot):
        await pilot.press("n")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="task"), run_before=press_next)


def test_finish_says_what_was_saved(snap_compare, config, runner):
    async def finish(pilot):
        await simulate_once(pilot)
        await pilot.press("n")
        await pilot.pause()
        await pilot.press("y")
        await settle(pilot)

    assert snap_compare(app_at(config, runner, stage="last"), run_before=finish)
