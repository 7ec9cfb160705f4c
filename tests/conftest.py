"""Test-wide settings: reproducible property-based examples, and no process left behind by the suite.

Hypothesis would otherwise pick new random examples each run; derandomised, a
CI result is reproducible (the examples depend only on the test's code).

Processes: many tests start real processes (worker pools, the app, replays
that are killed with SIGKILL, sshd, textual-serve). The pytest process makes
itself a child subreaper, so that anything those leave behind is re-parented
to it instead of to PID 1, and at the end of the session every descendant but
pytest's own fork server and resource tracker (which end when pytest exits)
must have ended: a leftover fails the session's last test teardown with its
command line, and is killed.
"""

from __future__ import annotations

import ctypes
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os

import psutil
import pytest
from hypothesis import settings
from processes import describe, end_within, kill_all

settings.register_profile("reproducible", derandomize=True, print_blob=True)
settings.load_profile("reproducible")

PR_SET_CHILD_SUBREAPER = 36
LEFTOVER_GRACE_S = 5.0


def _become_subreaper() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER) failed")


def _own_pool_services() -> set[int]:
    """pytest's own fork server and resource tracker: they serve every pool of this process until it exits.

    multiprocessing has no public way to ask for their pids; these private attributes have held them
    since Python 3.4 and are read only here.
    """
    pids = {
        getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None),
        getattr(multiprocessing.resource_tracker._resource_tracker, "_pid", None),
    }
    return {pid for pid in pids if pid is not None}


@pytest.fixture(scope="session", autouse=True)
def no_process_left_behind():
    _become_subreaper()
    yield
    own = _own_pool_services()
    me = psutil.Process(os.getpid())
    leftovers = [p for p in me.children(recursive=True) if p.pid not in own]
    survivors = end_within(leftovers, LEFTOVER_GRACE_S)
    seen = describe(survivors)
    kill_all(survivors)
    assert not survivors, f"the tests left these processes behind (now killed):\n{seen}"
