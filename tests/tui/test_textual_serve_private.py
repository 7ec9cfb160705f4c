"""What tui/serve.py relies on in textual-serve beyond its public API (pinned in requirements/constraints.txt):
a textual-serve upgrade that changes any of it fails here, by name, instead of in a participant's browser."""

from __future__ import annotations

import inspect
from pathlib import Path

import textual_serve
from textual_serve.app_service import AppService
from textual_serve.server import Server

from evorobogami.tui import serve


def test_the_page_template_has_what_the_study_page_changes():
    template = (Path(textual_serve.__file__).parent / "templates" / serve.TEMPLATE).read_text(encoding="utf-8")
    assert serve.FONT_LINK in template  # replaced by the local font
    assert "<script src=" in template and "</body>" in template
    assert 'class="dialog-container closed-dialog"' in template and 'class="message"' in template
    folder = serve.templates_with_title()
    page = (folder / serve.TEMPLATE).read_text(encoding="utf-8")
    assert "googleapis" not in page and "evorobogami_end" in page and "<title>" in page
    assert page.index("evorobogami_end") < page.index("js/textual.js")  # wraps WebSocket before textual.js uses it


def test_the_app_service_keeps_its_process_and_task_and_the_server_its_message_loop():
    source = inspect.getsource(AppService)
    assert "self._process" in source and "self._task" in source
    assert inspect.iscoroutinefunction(Server._process_messages)
    assert (Path(textual_serve.__file__).parent / "static" / "fonts" / "RobotoMono-VariableFont_wght.ttf").exists()
