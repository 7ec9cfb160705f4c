"""Screenshot a study page while its app starts: Debian's Chromium (headless) driven by Playwright.

    python scripts/browser_starting.py http://127.0.0.1:PORT/ out.png

Opens the page (1280x800), takes the screenshot once the terminal stream has drawn "Starting the study" and
before the app's first screen ("Participant ID"), then waits for that screen and prints both times from the
page's opening. Exit 1, with no picture, when the first screen came before the screenshot (a picture of the
wrong moment) or did not come within a minute. scripts/figures.sh makes docs/figures/browser-starting.png with it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from playwright.sync_api import ViewportSize, WebSocket, sync_playwright

from evorobogami.tui.serve import STARTING

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
VIEWPORT: ViewportSize = {"width": 1280, "height": 800}
FIRST_SCREEN = "Participant ID"
TIMEOUT_S = 60.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("out", type=Path)
    args = parser.parse_args(argv)
    received = bytearray()

    def watch(socket: WebSocket) -> None:
        socket.on("framereceived", lambda payload: received.extend(payload) if isinstance(payload, bytes) else None)

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.on("websocket", watch)
            opened = time.monotonic()
            page.goto(args.url)

            def wait_for(text: str) -> bool:  # frames arrive only inside Playwright calls, hence the page's timer
                while text.encode() not in received:
                    if time.monotonic() - opened > TIMEOUT_S:
                        return False
                    page.wait_for_timeout(50)
                return True

            if not wait_for(STARTING.removesuffix("…")):
                print(f"browser_starting: no '{STARTING}' within {TIMEOUT_S:.0f} s", file=sys.stderr)
                return 1
            page.wait_for_timeout(300)  # xterm.js draws on its next animation frame
            too_late = FIRST_SCREEN.encode() in received
            shot = page.screenshot()
            shot_at = time.monotonic() - opened
            if too_late or FIRST_SCREEN.encode() in received:
                print("browser_starting: the app's first screen came before the screenshot; run it again",
                      file=sys.stderr)
                return 1
            if not wait_for(FIRST_SCREEN):
                print(f"browser_starting: no first screen within {TIMEOUT_S:.0f} s", file=sys.stderr)
                return 1
            first_at = time.monotonic() - opened
        finally:
            browser.close()
    args.out.write_bytes(shot)
    print(f"{args.out}: screenshot {shot_at:.1f} s after opening the page, the first screen at {first_at:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
