"""The private parts of Textual the app relies on, each pinned: a Textual that renames or changes one fails here.

Textual (8.2.8, as requirements/constraints.txt pins it) has no public way to do any of these:

- ``App._handle_exception(error)``: the one place every unhandled error of a
  handler, timer or worker goes (Harlequin overrides it too; Textual issues
  #2818 and #5931 ask for a public hook). ``StudyApp`` overrides it to log the
  traceback and show its error screen instead of exiting, and sets
  ``App._return_code`` (what the public ``return_code`` reads) without
  ``exit()``, which would end the app before the participant reads the screen.
- ``App._unnotify(notification, refresh=...)``: withdraws one toast
  (``clear_notifications`` withdraws all), for ``ReplacingNotice``.
- ``textual._xterm_parser``: the input parser the drivers build by the name
  ``XTermParser``, which ``install_paste_guard`` replaces with its subclass.
- ``Pilot._wait_for_screen(timeout=...)``: waits until the screen and its
  widgets have handled every message pending now, within a timeout
  (``Pilot.pause`` waits without one); the study replay (tui/replay.py) waits on
  it under its own ``--step-timeout``.
- ``ToggleButton._button``: the property ``render`` and ``get_content_width``
  draw the box from; ``AlleleCheckbox`` overrides it to draw ``[x]``/``[ ]``
  (Textual's public ``BUTTON_INNER`` is one character whatever the value).
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect

import pytest
from pins import checked_against
from textual import _xterm_parser
from textual.app import App, ComposeResult
from textual.drivers import linux_driver, web_driver
from textual.message import Message
from textual.pilot import Pilot, WaitForScreenTimeout
from textual.widgets import Static
from textual.widgets._toggle_button import ToggleButton
from textual.worker import WorkerFailed

from evorobogami.tui.screens.notices import ReplacingNotice
from evorobogami.tui.terminal import PasteGuardParser
from evorobogami.tui.widgets.allele_controls import AlleleCheckbox

TEXTUAL = "8.2.8"  # the version these private parts were read at


class _Recording(App[None]):
    """Overrides ``_handle_exception`` as StudyApp does: records the error and keeps running."""

    def __init__(self) -> None:
        super().__init__()
        self.handled: list[Exception] = []

    def compose(self) -> ComposeResult:
        yield Static("x")

    def _handle_exception(self, error: Exception) -> None:
        self.handled.append(error)
        self._return_code = 1


async def test_an_unhandled_error_reaches_the_apps_handle_exception_and_the_app_goes_on() -> None:
    checked_against("textual", TEXTUAL)
    parameters = list(inspect.signature(App._handle_exception).parameters)
    assert parameters == ["self", "error"]

    async def broken_worker() -> None:
        raise ValueError("a worker broke")

    app = _Recording()
    async with app.run_test() as pilot:
        app.run_worker(broken_worker())  # exit_on_error: Textual hands the error to _handle_exception
        with contextlib.suppress(WorkerFailed):  # waiting re-raises it here too
            await app.workers.wait_for_complete()
        await pilot.pause()
        (failed,) = app.handled
        assert isinstance(failed, WorkerFailed) and str(failed.error) == "a worker broke"  # StudyApp unwraps it
        assert app.is_running and app.return_code == 1  # _return_code is what the public property reads
        await pilot.press("x")  # still answering
    assert app.return_code == 1


async def test_replacing_notice_withdraws_its_previous_toast_only() -> None:
    checked_against("textual", TEXTUAL)
    parameters = list(inspect.signature(App._unnotify).parameters)
    assert parameters == ["self", "notification", "refresh"]

    app = _Recording()
    async with app.run_test() as pilot:
        app.notify("a warning still being read", severity="warning")
        notice = ReplacingNotice()
        for seconds in (3, 2, 1):
            notice.show(app, f"Please wait {seconds} s")
            await pilot.pause()
        messages = [notification.message for notification in app._notifications]
    assert messages == ["a warning still being read", "Please wait 1 s"]


def test_the_drivers_build_textuals_xterm_parser_by_name() -> None:
    checked_against("textual", TEXTUAL)
    assert issubclass(PasteGuardParser, _xterm_parser.XTermParser)
    for module in (linux_driver, web_driver):
        assert module.XTermParser in (_xterm_parser.XTermParser, PasteGuardParser), module.__name__
    assert (_xterm_parser.BRACKETED_PASTE_START, _xterm_parser.BRACKETED_PASTE_END) == ("\x1b[200~", "\x1b[201~")
    assert "XTermParser(" in inspect.getsource(linux_driver) and "XTermParser(" in inspect.getsource(web_driver)


class _Slow(Static):
    """Takes ``seconds`` to handle a ``Busy`` message: its queue (and the screen's wait) is held meanwhile."""

    class Busy(Message):
        def __init__(self, seconds: float) -> None:
            super().__init__()
            self.seconds = seconds

    async def on__slow_busy(self, message: Busy) -> None:
        await asyncio.sleep(message.seconds)


class _SlowApp(App[None]):
    def compose(self) -> ComposeResult:
        yield _Slow("x")


async def test_pilot_waits_for_the_screens_pending_messages_within_a_timeout() -> None:
    checked_against("textual", TEXTUAL)
    signature = inspect.signature(Pilot._wait_for_screen)
    assert list(signature.parameters) == ["self", "timeout"] and signature.parameters["timeout"].default == 30.0
    assert inspect.iscoroutinefunction(Pilot._wait_for_screen)
    app = _SlowApp()
    async with app.run_test() as pilot:
        slow = app.query_one(_Slow)
        slow.post_message(_Slow.Busy(0.05))
        assert await pilot._wait_for_screen(timeout=5.0) is True  # every pending message handled
        slow.post_message(_Slow.Busy(2.0))
        with pytest.raises(WaitForScreenTimeout):
            await pilot._wait_for_screen(timeout=0.2)


class _CheckboxApp(App[None]):
    def compose(self) -> ComposeResult:
        yield AlleleCheckbox("body.flag", "A flag", value=False)


async def test_toggle_buttons_draw_their_box_from_the_button_property_the_checkbox_overrides() -> None:
    checked_against("textual", TEXTUAL)
    assert isinstance(inspect.getattr_static(ToggleButton, "_button"), property)
    assert "self._button" in inspect.getsource(ToggleButton.render)
    assert "self._button" in inspect.getsource(ToggleButton.get_content_width)
    app = _CheckboxApp()
    async with app.run_test() as pilot:
        checkbox = app.query_one(AlleleCheckbox)
        assert str(checkbox.render()).startswith("[ ]")
        checkbox.value = True
        await pilot.pause()
        assert str(checkbox.render()).startswith("[x]")
