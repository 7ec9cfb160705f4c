"""`evorobogami serve` under arrivals at once: N browser-like WebSocket clients open their signed links together.

Each client does what textual-serve's page does (GET the link's page, open its WebSocket with the page's
Origin and the terminal size, answer as xterm.js would), then, once admitted, agrees to the consent (Enter),
starts the practice (n), simulates once (s) and quits (ctrl+q), which frees its place for the next in the
queue. Printed per run:

- first screen: arrival to the first bytes drawn on the page (the queue, or "Starting the study");
- app screen: arrival to the app's first screen (the consent);
- admission: arrival to being let in (0 for those let in at once);
- simulate to fitness: the s key to the fitness drawn, for each admitted client;
- dropped: sessions the server ended before the client quit, or that never reached their simulation;
- memory: PSS of the server's app process trees, the most seen at once, per participant in the app.

    python bench/bench_serve.py --arrivals 1 4 8 20 --capacity 4

The study runs with 5-second simulations and no gap or practice limit (a real study's 30 s simulations only
make each session longer). Pause the background campaign while it runs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import aiohttp
import psutil

ROOT = Path(__file__).resolve().parents[1]
ESCAPE = re.compile(r"\x1b(\[[0-9;?<>=]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)|[PX^_][^\x1b]*\x1b\\|[ -/]*[0-~])")
FITNESS = re.compile(r"f = [+-]\d+\.\d{3} m")
STEP_TIMEOUT_S = 600.0


@dataclass
class Client:
    link: str
    arrived: float = 0.0
    first_screen: float | None = None
    admitted: float | None = None
    app_screen: float | None = None
    simulate_to_fitness: float | None = None
    end: str | None = None  # the server's end message kind, or "dropped"
    done: bool = False
    text: str = ""
    events: list[str] = field(default_factory=list)


async def run_client(session: aiohttp.ClientSession, client: Client, origin: str) -> None:
    client.arrived = time.monotonic()
    async with session.get(client.link) as response:
        page = await response.text()
    url = re.search(r'data-session-websocket-url="([^"]+)"', page)
    assert url is not None, page[:500]
    async with session.ws_connect(f"{url.group(1)}?width=120&height=36", headers={"Origin": origin},
                                  heartbeat=None, max_msg_size=0) as ws:
        await ws.send_json(["resize", {"width": 120, "height": 36}])
        step = "wait"
        pressed = 0.0
        async for message in ws:
            now = time.monotonic()
            if message.type == aiohttp.WSMsgType.TEXT:
                kind, data = json.loads(message.data)[:2]
                if kind == "evorobogami_end":
                    client.end = data["message"][:40]
                continue
            if message.type != aiohttp.WSMsgType.BINARY:
                break
            if client.first_screen is None:
                client.first_screen = now - client.arrived
            client.text = (client.text + ESCAPE.sub("", message.data.decode("utf-8", "replace")))[-20000:]
            if client.admitted is None and "Starting the study" in client.text:
                client.admitted = now - client.arrived
            if step == "wait" and "I agree" in client.text:
                client.app_screen = now - client.arrived
                step = "consent"
                await asyncio.sleep(0.5)
                await ws.send_json(["stdin", "\r"])
            elif step == "consent" and "Start practice" in client.text:
                step = "tutorial"
                await asyncio.sleep(0.5)
                await ws.send_json(["stdin", "n"])
            elif step == "tutorial" and "Start the task" in client.text:
                step = "practice"
                await asyncio.sleep(1.0)
                client.text = ""
                pressed = time.monotonic()
                await ws.send_json(["stdin", "s"])
            elif step == "practice" and FITNESS.search(client.text):
                client.simulate_to_fitness = now - pressed
                client.done = True
                step = "quit"
                await ws.send_json(["stdin", "\x11"])  # ctrl+q
    if not client.done and client.end is None:
        client.end = "dropped"


def pss_of_apps(server: psutil.Process) -> float:
    total = 0.0
    for child in server.children(recursive=True):
        with contextlib.suppress(psutil.NoSuchProcess, psutil.AccessDenied):
            total += child.memory_full_info().pss
    return total


async def arrivals(port: int, links: list[str]) -> tuple[list[Client], float]:
    clients = [Client(link) for link in links]
    origin = f"http://127.0.0.1:{port}"
    timeout = aiohttp.ClientTimeout(total=STEP_TIMEOUT_S * 2)
    async with aiohttp.ClientSession(timeout=timeout) as session:
        await asyncio.gather(*(run_client(session, c, origin) for c in clients), return_exceptions=False)
    return clients, 0.0


def describe(values: list[float]) -> str:
    if not values:
        return "-"
    return f"median {statistics.median(values):6.1f} s, max {max(values):6.1f} s"


def bench(count: int, capacity: int, no_preview: bool) -> None:
    with tempfile.TemporaryDirectory(prefix="bench-serve-") as folder:
        config = Path(folder) / "study.toml"
        config.write_text(f'participant_id_from = "signed_link"\nmax_participants_at_once = {capacity}\n'
                          "simulation_duration_s = 5.0\npractice_time_limit_s = 0\n"
                          "min_seconds_between_simulations = 0\n")
        data = Path(folder) / "data"
        evorobogami = [sys.executable, "-m", "evorobogami.cli"]
        import socket

        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        lines = subprocess.run([*evorobogami, "links", "--config", str(config), "--data", str(data), "--url",
                                f"http://127.0.0.1:{port}/", "--count", str(count)], check=True,
                               capture_output=True, text=True).stdout.splitlines()[1:]
        links = [line.split(",", 1)[1] for line in lines]
        command = [*evorobogami, "serve", "--port", str(port), "--config", str(config), "--data", str(data)]
        if no_preview:
            command.append("--no-preview")
        server = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        try:
            assert server.stdout is not None
            server.stdout.readline()  # "serve: listening on ..."
            time.sleep(0.5)
            process = psutil.Process(server.pid)
            peak = {"pss": 0.0, "in_app": 0}

            async def watch() -> None:
                while True:
                    pss = pss_of_apps(process)
                    apps = sum(1 for c in process.children() if c.is_running())
                    if pss > peak["pss"]:
                        peak["pss"], peak["in_app"] = pss, max(1, apps)
                    await asyncio.sleep(1.0)

            async def main() -> list[Client]:
                watcher = asyncio.create_task(watch())
                try:
                    clients, _ = await arrivals(port, links)
                finally:
                    watcher.cancel()
                return clients

            started = time.monotonic()
            clients = asyncio.run(main())
            elapsed = time.monotonic() - started
        finally:
            server.terminate()
            server.wait(timeout=60)
    first = [c.first_screen for c in clients if c.first_screen is not None]
    app = [c.app_screen for c in clients if c.app_screen is not None]
    admitted = [c.admitted for c in clients if c.admitted is not None]
    fitness = [c.simulate_to_fitness for c in clients if c.simulate_to_fitness is not None]
    dropped = sum(1 for c in clients if not c.done)
    per = peak["pss"] / peak["in_app"] / 2**20 if peak["in_app"] else 0.0
    print(f"{count:3d} arriving, at most {capacity} at once ({elapsed:.0f} s in all)")
    print(f"    first screen        {describe(first)}")
    print(f"    app's first screen  {describe(app)}")
    print(f"    admission           {describe(admitted)}")
    print(f"    simulate to fitness {describe(fitness)}  ({len(fitness)} of {count})")
    print(f"    dropped sessions    {dropped}" + (f"  ({', '.join(str(c.end) for c in clients if not c.done)})"
                                                if dropped else ""))
    print(f"    memory              {peak['pss'] / 2**20:.0f} MB PSS at most, {peak['in_app']} app trees: "
          f"{per:.0f} MB per participant", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--arrivals", type=int, nargs="+", default=[1, 4, 8, 20])
    parser.add_argument("--capacity", type=int, default=4, help="max_participants_at_once (default: 4)")
    parser.add_argument("--no-preview", action="store_true", help="serve with --no-preview")
    args = parser.parse_args()
    print(f"bench_serve: {psutil.cpu_count()} cores, {psutil.virtual_memory().total / 2**30:.0f} GiB; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", flush=True)
    for count in args.arrivals:
        bench(count, args.capacity, args.no_preview)


if __name__ == "__main__":
    main()
