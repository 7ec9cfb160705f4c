"""The TLS reverse-proxy recipe of docs/study/online.md, run: Debian's Caddy on loopback in front of
`evorobogami serve`, with a self-signed certificate made here by openssl.

The page is fetched over HTTPS through Caddy, its WebSocket address is wss:// at the proxy, and the socket opened
through the proxy (with the page's Origin) reaches the app; a socket from another Origin is refused through the
proxy too. Skipped where caddy or openssl is missing (scripts/test.sh installs Debian's caddy when it runs as root).
"""

from __future__ import annotations

import asyncio
import re
import shutil
import ssl
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import pytest
from processes import ROOT, describe, end_within, free_port, kill_all

CADDY = shutil.which("caddy")
OPENSSL = shutil.which("openssl")
pytestmark = [
    pytest.mark.skipif(CADDY is None, reason="no caddy (apt-get install caddy)"),
    pytest.mark.skipif(OPENSSL is None, reason="no openssl (apt-get install openssl)"),
    pytest.mark.slow,
]

# The recipe's Caddyfile (docs/study/online.md), with the test's certificate in place of Caddy's automatic one.
CADDYFILE = """\
{{
    admin off
    auto_https disable_redirects
    storage file_system {storage}
}}

https://127.0.0.1:{proxy_port} {{
    tls {cert} {key}
    reverse_proxy 127.0.0.1:{app_port}
}}
"""


def wait_for(condition, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what()
        time.sleep(0.1)


def test_the_study_through_caddy_with_tls(tmp_path: Path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run([OPENSSL, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    app_port, proxy_port = free_port(), free_port()
    caddyfile = tmp_path / "Caddyfile"
    caddyfile.write_text(CADDYFILE.format(storage=tmp_path / "caddy", proxy_port=proxy_port, app_port=app_port,
                                          cert=cert, key=key))
    config = tmp_path / "study.toml"
    config.write_text('participant_id_from = "signed_link"\n')
    data = tmp_path / "data"
    public = f"https://127.0.0.1:{proxy_port}"
    env = {"HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "xdg"), "XDG_CONFIG_HOME": str(tmp_path / "xdg"),
           "PATH": "/usr/bin:/bin"}
    serve_log, caddy_log = tmp_path / "serve.log", tmp_path / "caddy.log"
    with serve_log.open("w") as out:
        serve = subprocess.Popen([sys.executable, "-m", "evorobogami.cli", "serve", "--port", str(app_port),
                                  "--public-url", public, "--config", str(config), "--data", str(data),
                                  "--no-preview"], stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    with caddy_log.open("w") as out:
        caddy = subprocess.Popen([CADDY, "run", "--config", str(caddyfile), "--adapter", "caddyfile"],
                                 stdout=out, stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    try:
        wait_for(lambda: "listening" in serve_log.read_text(), 60, serve_log.read_text)
        link = subprocess.run([sys.executable, "-m", "evorobogami.cli", "links", "--config", str(config), "--data",
                               str(data), "--url", f"{public}/", "P01"], check=True, capture_output=True, text=True,
                              cwd=ROOT).stdout.splitlines()[1].split(",", 1)[1]
        trust = ssl.create_default_context(cafile=str(cert))
        asyncio.run(_through_the_proxy(link, public, trust, caddy_log))
    finally:
        import psutil

        apps = psutil.Process(serve.pid).children(recursive=True) if serve.poll() is None else []
        caddy.terminate()
        serve.terminate()
        caddy.wait(timeout=30)
        serve.wait(timeout=90)
        survivors = end_within(apps, 20)
        seen = describe(survivors)
        kill_all(survivors)
        assert not survivors, f"left behind by the server's apps:\n{seen}"


async def _through_the_proxy(link: str, public: str, trust: ssl.SSLContext, caddy_log: Path) -> None:
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(ssl=trust)) as session:
        deadline = time.monotonic() + 30
        while True:  # Caddy takes a moment to listen
            try:
                async with session.get(link) as response:
                    page = await response.text()
                    break
            except aiohttp.ClientConnectorError:
                assert time.monotonic() < deadline, caddy_log.read_text()
                await asyncio.sleep(0.2)
        assert response.status == 200, page
        ws_url = re.search(r'data-session-websocket-url="([^"]+)"', page).group(1)  # type: ignore[union-attr]
        assert ws_url.startswith(f"wss://127.0.0.1:{public.rsplit(':', 1)[1]}/ws/")
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await session.ws_connect(f"{ws_url}?width=80&height=24", headers={"Origin": "https://evil.example"})
        assert refused.value.status == 403
        async with session.ws_connect(f"{ws_url}?width=80&height=24", headers={"Origin": public}) as ws:
            received = b""
            while b"Starting the study" not in received:
                message = await asyncio.wait_for(ws.receive(), 30)
                assert message.type in (aiohttp.WSMsgType.BINARY, aiohttp.WSMsgType.TEXT), message
                if message.type == aiohttp.WSMsgType.BINARY:
                    received += message.data
