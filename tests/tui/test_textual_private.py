"""The three private parts of Textual the app relies on, each pinned: a Textual that renames or changes one fails here.

Textual (8.x) has no public way to do any of these:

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
"""

from __future__ import annotations

import contextlib
import inspect

from textual import _xterm_parser
from textual.app import App, ComposeResult
from textual.drivers import linux_driver, web_driver
from textual.widgets import Static
from textual.worker import WorkerFailed

from evorobogami.tui.screens.notices import ReplacingNotice
from evorobogami.tui.terminal import PasteGuardParser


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
    assert issubclass(PasteGuardParser, _xterm_parser.XTermParser)
    for module in (linux_driver, web_driver):
        assert module.XTermParser in (_xterm_parser.XTermParser, PasteGuardParser), module.__name__
    assert (_xterm_parser.BRACKETED_PASTE_START, _xterm_parser.BRACKETED_PASTE_END) == ("\x1b[200~", "\x1b[201~")
    assert "XTermParser(" in inspect.getsource(linux_driver) and "XTermParser(" in inspect.getsource(web_driver)
