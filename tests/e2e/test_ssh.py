"""docs/study/running.md's SSH recipe as a test: scripts/setup-ssh-study.sh against a real sshd on loopback.

One sshd for the whole module (Debian's OpenSSH server on a free 127.0.0.1
port, a generated host key, a main config of its own that Includes a folder of
its own, never the server's /etc/ssh) is started before any set-up; the script
writes its block into that folder, checks it against that main config and
reloads that sshd (SIGHUP through its PidFile). Throw-away accounts
(``evtest...``) log in with generated keys through a pty (ssh in tmux, which
also lets the test read the screen as a person sees it).

Covered: the set-up run from the checkout as the docs say, the block and the
keys it writes (keys in a root-owned folder outside the home), a login that
gets the app and never a shell, a participant's session through a practice
simulation, the account's attempts to change who logs in, a rerun (changes
nothing), failed reruns (a bad study config value, an earlier Match that
shadows the block, a main config that does not read the block, a broken sshd
setting elsewhere: each keeps the previous block and keys), bad keys and bad
arguments (nothing changes), participant keys, and ``--remove``.

The tests never reach the script's defaults: every run gets
EVOROBOGAMI_SETUP_ROOT, under which the script takes every default path (and it
then insists on --account), and a live study planted there at the default
layout is checked byte for byte and owner for owner at the end. Needs root (an
account, ACLs, sshd); scripts/test.sh installs openssh-server, acl and tmux
when it runs as root.
"""

from __future__ import annotations

import os
import pwd
import re
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
from processes import ROOT, Tmux, describe, events, free_port, kinds, living, wait_until

SETUP = ROOT / "scripts" / "setup-ssh-study.sh"
RUNNING_DOC = ROOT / "docs" / "study" / "running.md"
INSTALL = ROOT / ".venv"
SSHD = Path("/usr/sbin/sshd")
COLUMNS, ROWS = 100, 30
STUDY_CONFIG = """\
simulation_duration_s = 1.0
practice_time_limit_s = 0
min_seconds_between_simulations = 0
"""
# The work folder's parent: root's and closed to writes by others, as sshd's StrictModes (and the script) want every
# folder above a keys file to be; /tmp is world-writable.
WORK_PARENT = Path("/run")
KEEPER = "daemon"  # any account other than root and the study's: as if `sudo` had been run by it

pytestmark = [
    pytest.mark.skipif(os.geteuid() != 0, reason="needs root: creates an account, sets ACLs and runs sshd"),
    pytest.mark.skipif(not SSHD.exists(), reason="no /usr/sbin/sshd (apt-get install openssh-server)"),
    pytest.mark.skipif(shutil.which("tmux") is None, reason="no tmux to give ssh a pty (apt-get install tmux)"),
    pytest.mark.skipif(shutil.which("setfacl") is None, reason="no setfacl (apt-get install acl)"),
    # One worker runs them one after another (pytest-xdist's --dist loadgroup): they share one sshd and accounts.
    pytest.mark.xdist_group("sshd"),
    pytest.mark.slow,
]


@dataclass
class Server:
    work: Path
    live: Path  # EVOROBOGAMI_SETUP_ROOT: the script's defaults, with a planted live study
    port: int
    main: Path  # the main sshd config (Include blocks/*.conf)
    blocks: Path
    keys: Path
    log: Path
    prefix: str  # of every account name here
    made: list[str]  # accounts the tests set up (removed at the end)
    planted: dict[str, tuple[bytes | None, int, int, int]]  # snapshot(live) before any test

    def reloads(self) -> int:
        return self.log.read_text().count("Received SIGHUP")


@dataclass
class Study:
    account: str
    data: Path
    config: Path
    key: Path
    install: Path
    block: Path
    keys_file: Path
    options: list[str]  # the set-up's options, without the keys


def snapshot(folder: Path) -> dict[str, tuple[bytes | None, int, int, int]]:
    """Every path under ``folder`` (itself included): its bytes (None for a folder), owner, group and mode."""
    seen = {}
    for path in [folder, *sorted(folder.rglob("*"))]:
        info = path.lstat()
        seen[str(path.relative_to(folder))] = (None if path.is_dir() else path.read_bytes(), info.st_uid,
                                               info.st_gid, info.st_mode)
    return seen


def plant_live_study(live: Path) -> None:
    """A study as the docs' set-up leaves it, at the default layout (under ``live`` instead of /)."""
    srv, etc = live / "srv" / "evorobogami", live / "etc"
    log = srv / "study-data" / "participants" / "P01" / "events.jsonl"
    log.parent.mkdir(parents=True)
    log.write_text('{"event": "consent"}\n')
    (srv / "study.toml").write_text("seed = 7\n")
    keys = etc / "evorobogami" / "authorized_keys"
    keys.mkdir(parents=True)
    (keys / "study").write_text("restrict,pty ssh-ed25519 AAAAC3NzaC1lZDI1NTE5AAAAIPlanted planted\n")
    (keys / "study.setup").write_text("account made\ndata " + str(srv / "study-data") + "\n")
    (etc / "ssh" / "sshd_config.d").mkdir(parents=True)
    (etc / "ssh" / "sshd_config.d" / "evorobogami.conf").write_text("Match User study\n    ForceCommand true\n")
    (etc / "ssh" / "sshd_config").write_text("Include " + str(etc / "ssh" / "sshd_config.d") + "/*.conf\n")
    daemon = pwd.getpwnam(KEEPER)
    for path in [srv / "study-data", *(srv / "study-data").rglob("*")]:
        os.chown(path, daemon.pw_uid, daemon.pw_gid)
    (srv / "study-data").chmod(0o700)


# pyproject.toml's package-dir: where each installed package's files are in the checkout.
PACKAGES = {"evorobogami": "evorobogami", "evorobogami/sim": "sim", "evorobogami/render": "render",
            "evorobogami/study": "study", "evorobogami/tui": "tui", "evorobogami/evolution": "evolution",
            "evorobogami/data": "data"}


def plain_install(venv: Path) -> Path:
    """A plain (not editable) install, as the docs' first step makes, without pip or the network: a venv whose
    site-packages holds a copy of the project and reads the dependencies from .venv's. Run from the checkout,
    its Python finds the checkout's own evorobogami/ folder first unless it runs isolated."""
    subprocess.run([str(INSTALL / "bin" / "python"), "-m", "venv", "--without-pip", str(venv)], check=True)
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = venv / "lib" / version / "site-packages"
    for target, source in PACKAGES.items():
        shutil.copytree(ROOT / source, site / target, ignore=shutil.ignore_patterns("__pycache__"),
                        dirs_exist_ok=True)
    (site / "evorobogami-dependencies.pth").write_text(f"{INSTALL / 'lib' / version / 'site-packages'}\n")
    app = venv / "bin" / "evorobogami"
    app.write_text(f"#!{venv}/bin/python\nimport sys\nfrom evorobogami.cli import main\n"  # as pip writes it
                   "if __name__ == '__main__':\n    sys.exit(main())\n")
    app.chmod(0o755)
    return venv


def account_exists(name: str) -> bool:
    return subprocess.run(["id", name], capture_output=True).returncode == 0


def new_key(path: Path, comment: str) -> Path:
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", comment, "-f", str(path)], check=True)
    return path


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    work = Path(tempfile.mkdtemp(prefix="evorobogami-ssh-", dir=WORK_PARENT))
    work.chmod(0o755)
    prefix = f"evtest{os.getpid() % 100000}"
    assert not any(p.pw_name.startswith(prefix) for p in pwd.getpwall()), f"accounts named {prefix}* exist"
    live = work / "live"
    plant_live_study(live)
    blocks = work / "sshd_config.d"
    blocks.mkdir()
    port = free_port()
    host_key = new_key(work / "host_key", "host")
    main = work / "sshd_config"
    main.write_text(
        f"Include {blocks}/*.conf\n"
        f"Port {port}\nListenAddress 127.0.0.1\nHostKey {host_key}\nPidFile {work / 'sshd.pid'}\n"
        f"AllowUsers {prefix}*\nPermitRootLogin no\nPasswordAuthentication no\n"
        "KbdInteractiveAuthentication no\nUsePAM no\nStrictModes yes\nLogLevel VERBOSE\n"
    )
    Path("/run/sshd").mkdir(mode=0o755, exist_ok=True)  # sshd's privilege separation folder (Debian's packaging)
    checked = subprocess.run([str(SSHD), "-t", "-f", str(main)], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stderr
    log = work / "sshd.log"
    made: list[str] = []
    with log.open("w") as log_file:
        sshd = subprocess.Popen([str(SSHD), "-D", "-e", "-f", str(main)], stdout=log_file, stderr=log_file)
    state = Server(work=work, live=live, port=port, main=main, blocks=blocks, keys=work / "keys", log=log,
                   prefix=prefix, made=made, planted=snapshot(live))
    try:
        wait_for_sshd(state)
        yield state
    finally:
        try:  # every account of the prefix, also one a faulty script made where it should have refused
            failed = []
            for account in dict.fromkeys([*made, *(p.pw_name for p in pwd.getpwall() if p.pw_name.startswith(prefix))]):
                if account_exists(account):
                    removed = setup_script(state, "--account", account, *server_options(state), "--remove",
                                           "--sshd-config", str(blocks / f"{account}.conf"))
                    if account_exists(account):  # the script failed: the account must not outlive the test
                        subprocess.run(["pkill", "-KILL", "-u", account])
                        subprocess.run(["userdel", "--remove", account], capture_output=True)
                    if removed.returncode != 0:
                        failed.append(f"{account}: {removed.stderr}")
            assert not failed, failed
        finally:
            sshd.terminate()
            sshd.wait(timeout=10)
            shutil.rmtree(work, ignore_errors=True)


def wait_for_sshd(server: Server) -> None:
    def listening() -> bool:
        with socket.socket() as sock:
            return sock.connect_ex(("127.0.0.1", server.port)) == 0

    wait_until(listening, 10, lambda: f"sshd to listen; log:\n{server.log.read_text()[-2000:]}")


def server_options(server: Server) -> list[str]:
    return ["--keys", str(server.keys), "--sshd-main", str(server.main)]


def script_env(server: Server, sudo_user: str | None = None) -> dict[str, str]:
    env = {**os.environ, "EVOROBOGAMI_SETUP_ROOT": str(server.live)}
    env.pop("SUDO_USER", None)
    if sudo_user is not None:
        env["SUDO_USER"] = sudo_user
    return env


def setup_script(server: Server, *args: str, sudo_user: str | None = None) -> subprocess.CompletedProcess[str]:
    """The script as the docs run it: from the checkout (cwd), as root, never with a default reaching a live path."""
    done = subprocess.run(["bash", str(SETUP), *args], capture_output=True, text=True, timeout=180, cwd=ROOT,
                          env=script_env(server, sudo_user))
    if any(line.startswith("Match ") for line in done.stdout.splitlines()):
        raise AssertionError(f"the block was printed, not written:\n{done.stdout}")
    return done


def set_up(server: Server, name: str, *keys: str, data: Path | None = None, install: Path = INSTALL) -> Study:
    account = server.prefix + name
    study_dir = server.work / name
    study_dir.mkdir(exist_ok=True)
    config = study_dir / "study.toml"
    config.write_text(STUDY_CONFIG)  # kept as it is by the script, which only fixes its owner and mode
    data = data or study_dir / "data"
    block = server.blocks / f"{account}.conf"
    options = ["--account", account, "--install", str(install), "--data", str(data), "--config", str(config),
               "--sshd-config", str(block), *server_options(server)]
    reloads = server.reloads()
    server.made.append(account)
    done = setup_script(server, *options, *keys)
    assert done.returncode == 0, done.stderr
    assert "reloaded sshd" in done.stderr
    wait_until(lambda: server.reloads() > reloads, 10, "sshd to get the SIGHUP")
    wait_for_sshd(server)
    return Study(account=account, data=data, config=config, key=Path(keys[-1].split("=")[-1]).with_suffix(""),
                 install=install, block=block, keys_file=server.keys / account, options=options)


@pytest.fixture(scope="module")
def shared(server: Server) -> Study:
    """An account with one shared key (the app asks for the ID) and a plain install, set up once for the module."""
    key = new_key(server.work / "shared_key", "lab-laptop")
    return set_up(server, "s", "--key", f"{key}.pub", install=plain_install(server.work / "install"))


def ssh(server: Server, account: str, key: Path, *command: str, tty: bool = False,
        options: tuple[str, ...] = ()) -> list[str]:
    return ["ssh", *(["-tt"] if tty else []), *options, "-i", str(key), "-p", str(server.port), "-o", "BatchMode=yes",
            "-o", "IdentitiesOnly=yes", "-o", "StrictHostKeyChecking=no", "-o", f"UserKnownHostsFile={os.devnull}",
            "-o", "ConnectTimeout=10", f"{account}@127.0.0.1", *command]


def login_gets_only_the_app(server: Server, study: Study, key: Path | None = None) -> None:
    """``ssh ACCOUNT@127.0.0.1 id`` runs the app (which wants a terminal), never the shell's ``id``."""
    done = subprocess.run(ssh(server, study.account, key or study.key, "id"), capture_output=True, text=True,
                          timeout=60)
    assert "uid=" not in done.stdout + done.stderr, done
    assert "the study app needs a terminal" in done.stderr, done
    assert done.returncode == 2, done


def state_of(*paths: Path) -> list[tuple[bytes, int, int]]:
    """Bytes, inode and mtime of each file: a rename or rewrite shows."""
    return [(path.read_bytes(), path.stat().st_ino, path.stat().st_mtime_ns) for path in paths]


# ------------------------------------------------------------------ the set-up


def test_set_up_writes_a_checked_block_and_keys_only_root_can_change(server: Server, shared: Study) -> None:
    block = shared.block.read_text()
    command = f"{shared.install}/bin/evorobogami study --config {shared.config} --data {shared.data}"
    assert block.splitlines()[2:] == [
        f"Match User {shared.account}",
        f"    ForceCommand {command}",
        f"    AuthorizedKeysFile {shared.keys_file}",
        "    AuthenticationMethods publickey", "    AuthorizedKeysCommand none", "    TrustedUserCAKeys none",
        "    PermitTTY yes", "    DisableForwarding yes",
        "    PermitTunnel no", "    PermitUserRC no", "    AcceptEnv COLORTERM",
        "    ClientAliveInterval 5", "    ClientAliveCountMax 2",
    ]
    effective = subprocess.run([str(SSHD), "-T", "-f", str(server.main), "-C",
                                f"user={shared.account},host=localhost,addr=127.0.0.1"],
                               capture_output=True, text=True, check=True).stdout.splitlines()
    assert f"forcecommand {command}" in effective and f"authorizedkeysfile {shared.keys_file}" in effective
    key_line = (shared.key.with_suffix(".pub")).read_text().strip()
    assert shared.keys_file.read_text() == f"restrict,pty {key_line}\n"
    home = Path(pwd.getpwnam(shared.account).pw_dir)
    assert not shared.keys_file.is_relative_to(home)
    record = server.keys / f"{shared.account}.setup"
    for path, mode in ((shared.keys_file, 0o644), (server.keys, 0o755), (record, 0o600), (shared.block, 0o644)):
        assert (path.owner(), path.stat().st_mode & 0o777) == ("root", mode), path
    assert (shared.data.stat().st_mode & 0o777, shared.data.owner()) == (0o700, shared.account)
    assert (shared.config.stat().st_mode & 0o777, shared.config.owner()) == (0o640, "root")
    assert not list(server.blocks.glob(".*")) and not list(server.keys.glob(".*"))  # no half-placed file left


def test_the_docs_set_up_is_the_tested_one(server: Server, shared: Study) -> None:
    """The documented command uses only options the tests run, and its block is what the script writes for it."""
    command = shlex.split(doc_block("Run the script", "bash").replace("\\\n", " "))
    run = command[command.index("scripts/setup-ssh-study.sh"):]
    options = dict(zip(run[1::2], run[2::2], strict=False))
    assert set(options) <= {"--install", "--data", "--config", "--key"}, options
    help_text = setup_script(server, "--help").stdout
    default_keys = re.search(r"DIR/ACCOUNT\.setup \(default: (\S+)\)", help_text)[1]
    keys = default_keys.removeprefix(str(server.live))  # the defaults are under EVOROBOGAMI_SETUP_ROOT here
    documented = doc_block("The sshd block", "text")
    app = f"{options['--install']}/bin/evorobogami"
    assert documented.splitlines()[:4] == [
        "Match User study",
        f"    ForceCommand {app} study --config {options['--config']} --data {options['--data']}",
        f"    AuthorizedKeysFile {keys}/study",
        "    AuthenticationMethods publickey",
    ]
    assert documented.splitlines()[4:] == shared.block.read_text().splitlines()[6:]  # the rest, line for line


def test_a_login_gets_the_app_and_never_a_shell(server: Server, shared: Study) -> None:
    login_gets_only_the_app(server, shared)
    forwarded = subprocess.run(ssh(server, shared.account, shared.key, options=("-W", f"127.0.0.1:{server.port}")),
                               capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert forwarded.returncode != 0 and "SSH-2.0" not in forwarded.stdout  # no forwarding of any kind
    remote = subprocess.run(ssh(server, shared.account, shared.key, options=(
        "-N", "-o", "ExitOnForwardFailure=yes", "-R", f"{free_port()}:127.0.0.1:{server.port}")),
        capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert remote.returncode == 255 and "remote port forwarding failed" in remote.stderr, remote
    local = free_port()
    tunnel = subprocess.Popen(ssh(server, shared.account, shared.key, options=(
        "-N", "-L", f"{local}:127.0.0.1:{server.port}")), stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        answers: list[bytes] = []

        def through_the_tunnel() -> bool:  # False until ssh listens on the local port
            with socket.socket() as sock:
                if sock.connect_ex(("127.0.0.1", local)) != 0:
                    return False
                sock.settimeout(20)
                try:
                    answers.append(sock.recv(64))
                except ConnectionResetError:
                    answers.append(b"")
                return True

        wait_until(through_the_tunnel, 30, "ssh -L to listen")
        assert answers == [b""], answers  # the forward was refused: closed before sshd's banner came through
    finally:
        tunnel.kill()
        tunnel.wait(timeout=10)
        tunnel.stderr.close()
    # File transfer: sftp's subsystem and scp's remote command are both replaced by the ForceCommand.
    fetched = server.work / "fetched"
    target = f"{shared.account}@127.0.0.1:{shared.config}"
    options = ["-i", str(shared.key), "-P", str(server.port), "-o", "BatchMode=yes", "-o", "IdentitiesOnly=yes",
               "-o", "StrictHostKeyChecking=no", "-o", f"UserKnownHostsFile={os.devnull}"]
    for command in (["sftp", "-b", "-", *options, target, str(fetched)], ["scp", *options, target, str(fetched)],
                    ["scp", "-O", *options, target, str(fetched)]):
        done = subprocess.run(command, capture_output=True, text=True, timeout=60, input="")
        assert done.returncode != 0 and not fetched.exists(), (command, done)


def test_the_account_cannot_change_who_logs_in(server: Server, shared: Study) -> None:
    as_account = ["runuser", "-u", shared.account, "--"]
    # The root-owned keys: it can neither write them nor move their folder away.
    for attempt in (["sh", "-c", f"echo x >> {shared.keys_file}"], ["mv", str(server.keys), f"{server.keys}.old"],
                    ["rm", "-f", str(shared.keys_file)], ["sh", "-c", f"echo x > {server.keys}/planted"]):
        done = subprocess.run([*as_account, *attempt], capture_output=True, text=True, cwd="/")
        assert done.returncode != 0, attempt
    # A ~/.ssh of its own, with a key that has no restrictions: sshd does not read it.
    intruder = new_key(server.work / "intruder_key", "intruder")
    home = Path(pwd.getpwnam(shared.account).pw_dir)
    planted = subprocess.run([*as_account, "sh", "-c", f"mkdir -p {home}/.ssh && chmod 700 {home}/.ssh && "
                              f"cp {intruder}.pub {home}/.ssh/authorized_keys && "
                              f"cp {intruder}.pub {home}/.ssh/authorized_keys2"], cwd="/")
    assert planted.returncode == 0
    try:
        done = subprocess.run(ssh(server, shared.account, intruder, "id"), capture_output=True, text=True, timeout=60)
        assert done.returncode == 255 and "Permission denied (publickey)" in done.stderr, done
        assert "uid=" not in done.stdout
        login_gets_only_the_app(server, shared)
    finally:
        shutil.rmtree(home / ".ssh")


def account_processes(account: str) -> list[psutil.Process]:
    """The account's living processes (a zombie has ended; it waits only for its parent to collect it)."""
    return living([p for p in psutil.process_iter(["username"]) if p.info["username"] == account])


def test_participant_logs_in_over_ssh_and_simulates(server: Server, shared: Study) -> None:
    started = time.monotonic()

    def mark(step: str) -> None:  # each step's time, shown with -s (the whole test: well under a minute)
        print(f"{time.monotonic() - started:6.1f} s  {step}")

    tmux = Tmux(ssh(server, shared.account, shared.key, tty=True), socket_name=f"evorobogami-test-{os.getpid()}",
                columns=COLUMNS, rows=ROWS)
    log = shared.data / "participants" / "P01" / "events.jsonl"
    try:
        wait_until(lambda: "Participant ID" in tmux.screen(), 60,
                   lambda: f"the welcome screen over SSH; screen:\n{tmux.screen()}\nsshd log:\n"
                   f"{server.log.read_text()[-2000:]}")
        mark("welcome screen")
        tmux.keys("P01", literal=True)

        def consented() -> bool:  # focus moves ID field -> consent text -> "I agree": Tab and Enter until it takes
            if "consent" not in kinds(log):
                tmux.keys("Tab")
                tmux.keys("Enter")
                time.sleep(0.5)
            return "consent" in kinds(log)

        wait_until(consented, 30, lambda: f"consent in the log; screen:\n{tmux.screen()}")

        def practising() -> bool:  # "]" pages the tutorial; on its last page it starts the practice
            if "practice_start" not in kinds(log):
                if "Dismiss menu" in tmux.screen():  # a Tab or Enter of the consent loop that landed late
                    tmux.keys("Escape")
                tmux.keys("]", literal=True)
                time.sleep(0.3)
            return "practice_start" in kinds(log)

        mark("consent")
        wait_until(practising, 60, lambda: f"the practice; screen:\n{tmux.screen()}")
        wait_until(lambda: "Practice" in tmux.screen().splitlines()[0], 30,  # the header names the screen
                   lambda: f"the practice designer; screen:\n{tmux.screen()}")
        mark("practice designer")
        tmux.keys("s", literal=True)
        wait_until(lambda: "simulation" in kinds(log), 60, lambda: f"a simulation record; screen:\n{tmux.screen()}")
        mark("simulation recorded")
        record = next(event for event in events(log) if event["event"] == "simulation")
        assert record["environment"] == "practice"
        shown = f"f = {record['result']['fitness']:+.3f} m"
        wait_until(lambda: shown in tmux.screen(), 30, lambda: f"'{shown}' on the screen; screen:\n{tmux.screen()}")

        mark("fitness on screen")
        tmux.keys("C-q")
        wait_until(tmux.exited, 30, lambda: f"ssh to end after ctrl+q; screen:\n{tmux.screen()}")
        mark("ssh ended")
        assert "session_close" in kinds(log)
        # The session's processes (the app, its fork server, worker and resource tracker) are gone with it.
        wait_until(lambda: not account_processes(shared.account), 10,
                   lambda: f"no process of the account left; left:\n{describe(account_processes(shared.account))}")
    finally:
        tmux.close()


def test_a_rerun_changes_nothing_and_adds_keys(server: Server, shared: Study) -> None:
    before, reloads = [shared.block.read_bytes(), shared.keys_file.read_bytes()], server.reloads()
    again = setup_script(server, *shared.options, "--key", f"{shared.key}.pub", "--no-reload")
    assert again.returncode == 0 and "not reloaded (--no-reload)" in again.stderr, again.stderr
    assert [shared.block.read_bytes(), shared.keys_file.read_bytes()] == before
    second = new_key(server.work / "second_key", "second-laptop")
    added = setup_script(server, "--key", f"{second}.pub", *shared.options)
    assert added.returncode == 0, added.stderr
    assert server.reloads() == reloads + 1  # the second run's reload only
    second_line = f"restrict,pty {second.with_suffix('.pub').read_text().strip()}"
    assert shared.keys_file.read_text().splitlines() == [before[1].decode().strip(), second_line]  # kept, added
    assert shared.block.read_bytes() == before[0]
    wait_for_sshd(server)
    login_gets_only_the_app(server, shared, second)


def test_a_rerun_killed_between_its_renames_keeps_the_block_and_the_next_run_finishes(server: Server,
                                                                                     shared: Study) -> None:
    """SIGKILL after the keys' rename, before the block's (an ``mv`` on PATH that kills its caller the second
    time): the old block with the new keys, still only the app; a rerun then finishes and clears the leftover."""
    shim = server.work / "shim"
    shim.mkdir()
    (shim / "mv").write_text(f'#!/bin/sh\nif [ -e {shim}/once ]; then kill -KILL $PPID; exit 1; fi\n'
                             f'touch {shim}/once\nexec /bin/mv "$@"\n')
    (shim / "mv").chmod(0o755)
    block = shared.block.read_bytes()
    late = new_key(server.work / "late_key", "late")
    env = {**script_env(server), "PATH": f"{shim}:{os.environ['PATH']}"}
    killed = subprocess.run(["bash", str(SETUP), *shared.options, "--key", f"{late}.pub", "--no-reload"], cwd=ROOT,
                            env=env, capture_output=True, text=True, timeout=180)
    assert killed.returncode == -9, killed.stderr
    assert shared.block.read_bytes() == block and late.with_suffix(".pub").read_text().strip() in \
        shared.keys_file.read_text()
    assert [path.name.split(".new.")[0] for path in server.blocks.glob(".*")] == [f".{shared.block.name}"]
    login_gets_only_the_app(server, shared)
    again = setup_script(server, *shared.options, "--no-reload")
    assert again.returncode == 0 and shared.block.read_bytes() == block, again.stderr
    assert not list(server.blocks.glob(".*")) and not list(server.keys.glob(".*"))


def failing_rerun(server: Server, study: Study, *extra: str) -> str:
    """A rerun that must fail: exit 2, one line, the block and keys as they were, sshd not reloaded."""
    files = (study.block, study.keys_file, server.keys / f"{study.account}.setup")
    before, reloads = state_of(*files), server.reloads()
    done = setup_script(server, *study.options, "--key", f"{study.key}.pub", *extra)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith("setup-ssh-study: "), done.stderr
    assert state_of(*files) == before
    assert server.reloads() == reloads
    assert not list(server.blocks.glob(".*")) and not list(server.keys.glob(".*"))
    return done.stderr


def test_a_failed_rerun_keeps_the_block_and_keys_and_never_opens_a_shell(server: Server, shared: Study) -> None:
    good = shared.config.read_bytes()
    shared.config.write_text('simulation_duration_s = "fast"\n')  # what made the piped set-up empty the block
    try:
        assert "must be a number" in failing_rerun(server, shared)
    finally:
        shared.config.write_bytes(good)
    shadow = server.blocks / "00-shadow.conf"  # read before the block: its Match comes first
    for earlier, refused in (("Match all\n    ForceCommand /bin/sh\n", "forcecommand"),
                             (f"Match User {server.prefix}*\n    PermitTTY no\n", "permittty yes"),
                             ("Match all\n    AuthorizedKeysFile .ssh/authorized_keys\n", "authorizedkeysfile"),
                             # a client sshd -T does not try: found in the text, wherever it is read from
                             ("Match Address 10.0.0.0/8\n    DisableForwarding no\n", "may select the account"),
                             (f"Match LocalPort {server.port}\n    ForceCommand none\n", "lport"),
                             ("NoSuchOption yes\n", "sshd -t refuses")):
        shadow.write_text(earlier)
        try:
            assert refused in failing_rerun(server, shared)
        finally:
            shadow.unlink()
    shadow.write_text(f"Match User {server.prefix}-other\n    ForceCommand /bin/sh\n")  # another account's only
    try:
        before = shared.block.read_bytes()
        other = setup_script(server, *shared.options, "--no-reload")
        assert other.returncode == 0 and shared.block.read_bytes() == before, other.stderr
    finally:
        shadow.unlink()
    # A file of the account's in the install: root runs that install's Python during the set-up.
    planted = shared.install / "bin" / "evorobogami"
    os.chown(planted, pwd.getpwnam(shared.account).pw_uid, -1)
    try:
        assert "belongs to" in failing_rerun(server, shared)
    finally:
        os.chown(planted, 0, -1)
    include, rest = server.main.read_text().split("\n", 1)
    elsewhere = server.work / "sshd_config_without_include"
    elsewhere.write_text(rest)
    assert "has no Include that reads" in failing_rerun(server, shared, "--sshd-main", str(elsewhere))
    not_for_the_account = server.work / "sshd_config_include_for_another"  # the block read for another user only
    not_for_the_account.write_text(f"{rest}Match User {server.prefix}-nobody\n    {include}\n")
    assert "forcecommand" in failing_rerun(server, shared, "--sshd-main", str(not_for_the_account))
    login_gets_only_the_app(server, shared)


BAD_KEYS = {
    "missing.pub": None,
    "empty.pub": b"",
    "not-a-key.pub": b"hello\n",
    "broken.pub": b"ssh-ed25519 AAAAnot-base64 someone\n",
}


def test_a_bad_key_or_argument_stops_before_anything_changes(server: Server, shared: Study) -> None:
    bad = server.work / "bad_keys"
    bad.mkdir()
    for name, content in BAD_KEYS.items():
        if content is not None:
            (bad / name).write_bytes(content)
    private = shared.key  # the private half, given by mistake
    public = shared.key.with_suffix(".pub").read_bytes()
    other = new_key(bad / "other", "other").with_suffix(".pub").read_bytes()
    for name, content in (("options.pub", b'command="/bin/sh" ' + public), ("from.pub", b'from="*" ' + public),
                          ("two.pub", public + other)):
        (bad / name).write_bytes(content)
    (bad / "folder").mkdir()
    (bad / "folder-link").symlink_to(bad / "folder")  # a link planted where the data folder or config goes
    (bad / "config-link").symlink_to(shared.config)
    (bad / "someones-folder").mkdir()
    shutil.chown(bad / "someones-folder", KEEPER)
    newcomer = server.prefix + "n"
    new_data = server.work / "n" / "data"
    options = ["--account", newcomer, "--install", str(INSTALL), "--data", str(new_data), "--config",
               str(server.work / "n" / "study.toml"), "--sshd-config", str(server.blocks / f"{newcomer}.conf"),
               *server_options(server)]
    before = snapshot(server.blocks), snapshot(server.keys)
    attempts = [["--key", str(bad / name)] for name in BAD_KEYS] + [
        ["--key", str(private)], ["--key"], ["--participant-key", f"P 1={shared.key}.pub"],
        ["--participant-key", f"{shared.key}.pub"], ["--key", f"{shared.key}.pub", "--participant-key",
                                                     f"P01={shared.key}.pub"],
        ["--no-such-option"], ["--install", str(server.work), "--key", f"{shared.key}.pub"],
        ["--keys", str(server.work.parent.parent / "tmp" / "keys"), "--key", f"{shared.key}.pub"],
        *(["--key", str(bad / name)] for name in ("options.pub", "from.pub", "two.pub")),
        ["--data", str(bad / "folder-link")], ["--config", str(bad / "config-link")],
        ["--keys", str(bad / "folder-link")], ["--data", str(bad / "folder"), "--config", str(bad / "folder" / "x")],
        ["--data", str(server.work)], ["--data", str(bad / "someones-folder")],  # above the keys; another user's
    ]
    for attempt in attempts:
        done = setup_script(server, *options, *attempt)
        assert done.returncode == 2, (attempt, done.stderr)
        assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith("setup-ssh-study: "), done.stderr
        assert not account_exists(newcomer) and not new_data.parent.exists(), attempt
        assert (snapshot(server.blocks), snapshot(server.keys)) == before, attempt
    # A mistyped --data of the system's: refused by name (the missing key stops the run anyway, before any change,
    # should that refusal ever go: this test must never touch /etc).
    for system_folder, refused in (("/etc", "near /"), ("/usr/local/lib", "a folder of the system's")):
        done = setup_script(server, *options, "--data", system_folder, "--key", str(bad / "missing.pub"))
        assert done.returncode == 2 and refused in done.stderr, done.stderr
    # An existing system account is never taken over (its password and shell stay).
    system = server.prefix + "y"
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", system], check=True)
    try:
        entries = [subprocess.run(["getent", db, system], capture_output=True, text=True).stdout
                   for db in ("passwd", "shadow")]
        done = setup_script(server, *options, "--account", system, "--sshd-config",
                            str(server.blocks / f"{system}.conf"), "--key", f"{shared.key}.pub")
        assert done.returncode == 2 and "is a system account" in done.stderr, done.stderr
        assert [subprocess.run(["getent", db, system], capture_output=True, text=True).stdout
                for db in ("passwd", "shadow")] == entries
        assert (snapshot(server.blocks), snapshot(server.keys)) == before
    finally:
        subprocess.run(["userdel", system], check=True)
    # A mistyped key on a rerun keeps every key there.
    assert "cannot read the public key file" in failing_rerun(server, shared, "--key", str(bad / "missing.pub"))


def test_participant_keys_fix_the_id_and_remove_keeps_a_data_folder_it_did_not_make(server: Server) -> None:
    data = server.work / "p" / "existing-data"
    data.mkdir(parents=True)
    (data / "notes.txt").write_text("made before the set-up\n")
    key = new_key(server.work / "p07_key", "p07")
    # The block as the script's earlier versions printed it (piped into the file): replaced, not refused.
    (server.blocks / f"{server.prefix}p.conf").write_text(f"Match User {server.prefix}p\n    ForceCommand true\n")
    study = set_up(server, "p", "--participant-key", f"P07={key}.pub", data=data)
    header = study.block.read_text().splitlines()[0]
    assert header == f"# Written by scripts/setup-ssh-study.sh for the account {study.account}"
    assert "ForceCommand" not in study.block.read_text()
    command = f"{INSTALL}/bin/evorobogami study --config {study.config} --data {data}"
    assert study.keys_file.read_text() == \
        f'command="{command} --participant P07",restrict,pty {key.with_suffix(".pub").read_text().strip()}\n'
    login_gets_only_the_app(server, study)
    mixed = setup_script(server, *study.options, "--key", f"{key}.pub")
    assert mixed.returncode == 2 and "holds participant keys" in mixed.stderr
    removed = setup_script(server, "--account", study.account, "--sshd-config", str(study.block),
                           *server_options(server), "--remove", sudo_user=KEEPER)
    assert removed.returncode == 0, removed.stderr
    assert f"kept {data} (there before the set-up" in removed.stderr
    assert data.stat().st_uid != pwd.getpwnam(KEEPER).pw_uid  # not handed over
    assert (data / "notes.txt").read_text() == "made before the set-up\n"
    assert f"kept {study.config} (there before the set-up" in removed.stderr and study.config.owner() == "root"
    assert not account_exists(study.account) and not study.block.exists() and not study.keys_file.exists()


def test_set_ups_at_once_keep_every_key_and_remove_never_follows_a_link(server: Server) -> None:
    """Two set-ups of one account at once (one waits for the other); then its data folder and home are replaced by
    links to folders of root's, and --remove changes neither."""
    account = server.prefix + "r"
    keys = [new_key(server.work / f"r{n}_key", f"r{n}") for n in (1, 2)]
    (server.work / "r").mkdir()
    config = server.work / "r" / "study.toml"
    config.write_text(STUDY_CONFIG)
    data, block = server.work / "r" / "data", server.blocks / f"{account}.conf"
    options = ["--account", account, "--install", str(INSTALL), "--data", str(data), "--config", str(config),
               "--sshd-config", str(block), *server_options(server), "--no-reload"]
    server.made.append(account)
    runs = [subprocess.Popen(["bash", str(SETUP), *options, "--key", f"{key}.pub"], cwd=ROOT,
                             env=script_env(server), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for key in keys]
    results = [(run.wait(timeout=300), run.stderr.read()) for run in runs]
    for run in runs:
        run.stdout.close()
        run.stderr.close()
    assert [code for code, _ in results] == [0, 0], results
    lines = sorted((server.keys / account).read_text().splitlines())
    assert lines == sorted(f"restrict,pty {key.with_suffix('.pub').read_text().strip()}" for key in keys)
    elsewhere = server.work / "r" / "roots"  # root's, with a file: what a link-following chown would hand over
    elsewhere.mkdir()
    (elsewhere / "file").write_text("root's\n")
    home = Path(pwd.getpwnam(account).pw_dir)
    data.rename(data.with_name("data.moved"))
    data.symlink_to(elsewhere)
    moved_home = home.with_name(f"{home.name}.moved")  # beside it: /home may be another file system
    home.rename(moved_home)
    home.symlink_to(elsewhere)
    try:
        removed = setup_script(server, "--account", account, "--sshd-config", str(block), *server_options(server),
                               "--remove", "--no-reload", sudo_user=KEEPER)
        assert removed.returncode == 0, removed.stderr
        assert f"kept {data} (now a symbolic link" in removed.stderr
        assert not account_exists(account) and not block.exists()
        assert [(path.stat().st_uid, path.read_bytes() if path.is_file() else None)
                for path in (elsewhere, elsewhere / "file")] == [(0, None), (0, b"root's\n")]
    finally:
        home.unlink()
        shutil.rmtree(moved_home)


def test_setup_refuses_without_root(server: Server, shared: Study) -> None:
    done = subprocess.run(["runuser", "-u", shared.account, "--", "bash", str(SETUP), "--account", "other"],
                          capture_output=True, text=True, cwd="/")
    assert done.returncode == 2
    assert "must run as root" in done.stderr


def test_remove_hands_over_only_what_the_set_up_made(server: Server, shared: Study) -> None:
    """Runs after the other tests of the shared account: it removes it."""
    log = shared.data / "participants" / "P01" / "events.jsonl"
    assert log.exists()
    refused = setup_script(server, "--account", shared.account, "--sshd-config", str(shared.block),
                           *server_options(server), "--remove", "--data", str(server.work))
    assert refused.returncode == 2 and "--remove takes" in refused.stderr and account_exists(shared.account)
    reloads = server.reloads()
    removed = setup_script(server, "--account", shared.account, "--sshd-config", str(shared.block),
                           *server_options(server), "--remove", sudo_user=KEEPER)
    assert removed.returncode == 0, removed.stderr
    assert f"kept {shared.data}, now owned by {KEEPER}" in removed.stderr
    assert f"kept {shared.config} (there before the set-up" in removed.stderr
    uid = pwd.getpwnam(KEEPER).pw_uid
    for path in (shared.data, log.parent, log):
        assert path.stat().st_uid == uid, path
    assert shared.data.stat().st_mode & 0o777 == 0o700  # still private
    assert not account_exists(shared.account)
    assert not shared.block.exists() and not shared.keys_file.exists()
    assert not (server.keys / f"{shared.account}.setup").exists()
    wait_until(lambda: server.reloads() > reloads, 10, "sshd to get the SIGHUP")
    wait_for_sshd(server)
    gone = subprocess.run(ssh(server, shared.account, shared.key, "id"), capture_output=True, text=True, timeout=60)
    assert gone.returncode == 255 and "uid=" not in gone.stdout


# ------------------------------------------------------------------ the docs and the defaults


def doc_block(after: str, lang: str) -> str:
    """The first ```lang block of running.md after the line that contains ``after`` (indent removed)."""
    text = RUNNING_DOC.read_text()
    start = text.index(after)
    match = re.compile(rf"^( *)```{lang}\n(.*?)^\1```$", re.M | re.S).search(text, start)
    assert match, f"no {lang} block after {after!r} in {RUNNING_DOC}"
    return "\n".join(line[len(match[1]):] for line in match[2].splitlines())


def test_the_defaults_are_out_of_the_tests_reach(server: Server) -> None:
    """Last: every run above had EVOROBOGAMI_SETUP_ROOT; the live study planted at its defaults is as it was."""
    done = setup_script(server, "--key", str(server.work / "shared_key.pub"))
    assert done.returncode == 2 and "give --account" in done.stderr
    assert snapshot(server.live) == server.planted
