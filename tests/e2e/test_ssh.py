"""docs/study/running.md's SSH recipe as a test: scripts/setup-ssh-study.sh, a real sshd on loopback, a login.

The test runs the setup script for a throw-away account and folders, starts
Debian's OpenSSH server on a free 127.0.0.1 port with a generated host key and
a config of its own (in a temp folder, never /etc/ssh) that holds the block the
script printed, and logs in with a generated key through a pty (ssh in tmux,
which is also what lets the test read the screen as a person sees it). It
types the participant ID, gives consent, pages through the tutorial,
simulates once in the practice, checks that the record is in the log and its
fitness on the screen, quits, and then removes everything with the script's
``--remove``. Needs root (an account, ACLs, sshd); scripts/test.sh installs
openssh-server, acl and tmux when it runs as root.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
from processes import ROOT, Tmux, describe, events, free_port, kinds, living, wait_until

SETUP = ROOT / "scripts" / "setup-ssh-study.sh"
SSHD = Path("/usr/sbin/sshd")
COLUMNS, ROWS = 100, 30
STUDY_CONFIG = """\
simulation_duration_s = 1.0
practice_time_limit_s = 0
min_seconds_between_simulations = 0
"""

pytestmark = [
    pytest.mark.skipif(os.geteuid() != 0, reason="needs root: creates an account, sets ACLs and runs sshd"),
    pytest.mark.skipif(not SSHD.exists(), reason="no /usr/sbin/sshd (apt-get install openssh-server)"),
    pytest.mark.skipif(shutil.which("tmux") is None, reason="no tmux to give ssh a pty (apt-get install tmux)"),
    pytest.mark.skipif(shutil.which("setfacl") is None, reason="no setfacl (apt-get install acl)"),
    # One worker runs them one after another (pytest-xdist's --dist loadgroup): each makes accounts and an sshd.
    pytest.mark.xdist_group("sshd"),
    pytest.mark.slow,
]


@dataclass
class Study:
    account: str
    data: Path
    config: Path
    key: Path
    port: int
    sshd_block: str
    work: Path


def unused_account() -> str:
    for number in range(os.getpid() % 1000, os.getpid() % 1000 + 100):
        name = f"evotest{number}"
        try:
            pwd.getpwnam(name)
        except KeyError:
            return name
    raise AssertionError("no free test account name")


def setup_script(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", str(SETUP), *args], capture_output=True, text=True, timeout=120,
                          env=None if env is None else {**os.environ, **env})


@pytest.fixture
def study() -> Iterator[Study]:
    # Not under pytest's tmp_path: /tmp/pytest-of-root is closed to other accounts.
    work = Path(tempfile.mkdtemp(prefix="evorobogami-ssh-"))
    work.chmod(0o755)
    account = unused_account()
    options = ["--account", account, "--install", str(ROOT / ".venv")]
    try:
        srv = work / "srv"
        srv.mkdir()
        config = srv / "study.toml"
        config.write_text(STUDY_CONFIG)  # kept as it is by the script, which only fixes its owner and mode
        key = work / "participant_key"
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", "participant", "-f", str(key)],
                       check=True)
        done = setup_script(*options, "--data", str(srv / "data"), "--config", str(config), "--key", f"{key}.pub")
        assert done.returncode == 0, done.stderr
        yield Study(account=account, data=srv / "data", config=config, key=key, port=free_port(),
                    sshd_block=done.stdout, work=work)
    finally:
        if subprocess.run(["id", account], capture_output=True).returncode == 0:
            removed = setup_script(*options, "--remove")
            assert removed.returncode == 0, removed.stderr
        shutil.rmtree(work, ignore_errors=True)


@pytest.fixture
def sshd(study: Study) -> Iterator[Path]:
    """sshd in the foreground on 127.0.0.1:port; yields its log file."""
    host_key = study.work / "host_key"
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(host_key)], check=True)
    config = study.work / "sshd_config"
    config.write_text(
        f"Port {study.port}\nListenAddress 127.0.0.1\nHostKey {host_key}\nPidFile {study.work / 'sshd.pid'}\n"
        f"AllowUsers {study.account}\nPermitRootLogin no\nPasswordAuthentication no\n"
        "KbdInteractiveAuthentication no\nUsePAM no\nStrictModes yes\nLogLevel VERBOSE\n"
        + study.sshd_block
    )
    Path("/run/sshd").mkdir(mode=0o755, exist_ok=True)  # sshd's privilege separation folder (Debian's packaging)
    checked = subprocess.run([str(SSHD), "-t", "-f", str(config)], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stderr
    log = study.work / "sshd.log"
    with log.open("w") as log_file:
        server = subprocess.Popen([str(SSHD), "-D", "-e", "-f", str(config)], stdout=log_file, stderr=log_file)
    try:
        def listening() -> bool:
            with socket.socket() as sock:
                return sock.connect_ex(("127.0.0.1", study.port)) == 0

        wait_until(listening, 10, "sshd to listen")
        yield log
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_remove_hands_the_kept_data_and_config_to_the_user_who_ran_sudo(study: Study) -> None:
    keeper = "daemon"  # any account other than root and the study's: as if `sudo` had been run by it
    log = study.data / "participants" / "P01" / "events.jsonl"
    subprocess.run(["runuser", "-u", study.account, "--", "mkdir", "-p", str(log.parent)], check=True)
    subprocess.run(["runuser", "-u", study.account, "--", "touch", str(log)], check=True)
    removed = setup_script("--account", study.account, "--install", str(ROOT / ".venv"), "--data", str(study.data),
                           "--config", str(study.config), "--remove", env={"SUDO_USER": keeper})
    assert removed.returncode == 0, removed.stderr
    assert f"kept {study.data} {study.config}, now owned by {keeper}" in removed.stderr
    uid = pwd.getpwnam(keeper).pw_uid
    for path in (study.data, log.parent, log, study.config):
        assert path.stat().st_uid == uid, path
    assert study.data.stat().st_mode & 0o777 == 0o700  # still private


def test_the_printed_set_up_says_tee_sshd_t_and_the_terminal(study: Study) -> None:
    assert "TERM=xterm-256color" in study.sshd_block and "80x24" in study.sshd_block
    assert all(line.startswith(("Match ", "    ", "#")) for line in study.sshd_block.splitlines())
    usage = setup_script("--help").stdout
    assert "python3 -m venv DIR" in usage and "editable install" in usage
    header = SETUP.read_text()
    assert "| sudo tee /etc/ssh/sshd_config.d/evorobogami.conf" in header and "sudo sshd -t &&" in header


def account_processes(account: str) -> list[psutil.Process]:
    """The account's living processes (a zombie has ended; it waits only for its parent to collect it)."""
    return living([p for p in psutil.process_iter(["username"]) if p.info["username"] == account])


def test_participant_logs_in_over_ssh_and_simulates(study: Study, sshd: Path):
    started = time.monotonic()

    def mark(step: str) -> None:  # each step's time, shown with -s (the whole test: well under a minute)
        print(f"{time.monotonic() - started:6.1f} s  {step}")

    assert "ClientAliveInterval 5" in study.sshd_block and "ClientAliveCountMax 2" in study.sshd_block
    assert study.sshd_block.index("Match User") < study.sshd_block.index("ClientAliveInterval")  # inside the block
    assert (study.data.stat().st_mode & 0o777, study.data.owner()) == (0o700, study.account)
    assert (study.config.stat().st_mode & 0o777, study.config.owner()) == (0o640, "root")

    ssh = ["ssh", "-tt", "-i", str(study.key), "-p", str(study.port), "-o", "BatchMode=yes",
           "-o", "IdentitiesOnly=yes", "-o", "StrictHostKeyChecking=no", "-o", f"UserKnownHostsFile={os.devnull}",
           f"{study.account}@127.0.0.1"]
    tmux = Tmux(ssh, socket_name=f"evorobogami-test-{os.getpid()}", columns=COLUMNS, rows=ROWS)
    log = study.data / "participants" / "P01" / "events.jsonl"
    try:
        wait_until(lambda: "Participant ID" in tmux.screen(), 60,
                   f"the welcome screen over SSH; screen:\n{tmux.screen()}\nsshd log:\n{sshd.read_text()[-2000:]}")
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
        wait_until(lambda: not account_processes(study.account), 10,
                   lambda: f"no process of the account left; left:\n{describe(account_processes(study.account))}")
    finally:
        tmux.close()


def test_setup_refuses_without_root(study: Study):
    done = subprocess.run(["runuser", "-u", study.account, "--", "bash", str(SETUP), "--account", "other"],
                          capture_output=True, text=True, cwd="/")
    assert done.returncode == 2
    assert "must run as root" in done.stderr
