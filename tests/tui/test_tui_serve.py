"""`evorobogami serve`: the browser tab is named after the study (textual-serve's page had no title).

A real server process on a loopback port; the page is fetched over HTTP.
"""

from __future__ import annotations

import subprocess
import sys
import time
import urllib.request

import pytest
from processes import free_port

from evorobogami.tui.app import STUDY_TITLE


@pytest.mark.slow
def test_the_served_page_has_the_study_title(tmp_path):
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "evorobogami.cli", "serve", "--port", str(port), "--data", str(tmp_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read().decode()
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise
                time.sleep(0.2)
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert f"<title>{STUDY_TITLE}</title>" in page
    assert "ws://" in page or "websocket" in page.lower()  # the app's page, not an error page
