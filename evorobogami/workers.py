"""Worker processes that end with the process that started them, however it ends.

One helper for the two process pools (the study app's simulation worker in
``tui/simulation.py`` and the evolution's ``ProcessPoolEvaluator``). Both use
the ``forkserver`` start method: a clean server process imports the simulator
once and forks each worker from there, never from a parent that holds threads
(and inside a running Textual app the spawn method fails: Textual issue 3593,
see ``tui/simulation.py``).

Why a watchdog. With forkserver, a pool worker is a child of the fork server,
not of this process, and it holds the write end of its own task queue and of
the fork server's "alive" pipe. So when this process is killed (kill -9, a
dropped SSH connection's SIGKILL) nothing ever reaches end-of-file: the worker
waits for tasks for ever, the fork server waits for the worker, the resource
tracker waits for both, and all three are left to PID 1.
``prctl(PR_SET_PDEATHSIG)`` cannot help the worker (its parent is the fork
server, which outlives us for as long as the worker lives). So each worker
watches this process directly: its initializer opens a pidfd on this process
and a daemon thread waits on it (no polling cost) and ends the worker when
this process is gone. Once the workers are gone the fork server's alive pipe
and then the resource tracker's pipe reach end-of-file and both exit on their
own (the tracker still cleans up what the workers leaked).
"""

from __future__ import annotations

import multiprocessing
import os
import select
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

# Exit status of a worker whose starting process died (128 + SIGKILL, as if it had been killed with it).
ORPHANED_EXIT_STATUS = 137
# Only where a pidfd cannot be opened (Linux before 5.3): how often the watchdog looks at the pid.
POLL_INTERVAL_S = 0.5


def start_worker_pool(
    max_workers: int,
    *,
    preload: Sequence[str] = (),
    initializer: Callable[[], object] | None = None,
) -> ProcessPoolExecutor:
    """A forkserver ``ProcessPoolExecutor`` whose workers end when this process ends.

    ``preload`` names modules the fork server imports once (so every worker,
    and every replacement of a worker that died, starts warm). ``initializer``
    runs in each worker after its watchdog is armed. As with spawn, a worker
    imports the ``__main__`` module: a script that uses this needs a main guard.
    """
    context = multiprocessing.get_context("forkserver")
    if preload:
        context.set_forkserver_preload(list(preload))
    return ProcessPoolExecutor(
        max_workers=max_workers,
        mp_context=context,
        initializer=_start_worker,
        initargs=(os.getpid(), initializer),
    )


def _start_worker(owner_pid: int, initializer: Callable[[], object] | None) -> None:
    watch_owner(owner_pid)
    if initializer is not None:
        initializer()


def watch_owner(owner_pid: int) -> None:
    """End this process as soon as process ``owner_pid`` has ended (a daemon thread waits for it)."""
    try:
        pidfd = os.pidfd_open(owner_pid)
    except ProcessLookupError:  # gone before this worker even started
        os._exit(ORPHANED_EXIT_STATUS)
    except (AttributeError, OSError):  # no pidfd on this kernel: look at the pid twice a second
        threading.Thread(target=_poll_owner, args=(owner_pid,), name="owner-watchdog", daemon=True).start()
        return
    threading.Thread(target=_wait_for_owner, args=(pidfd,), name="owner-watchdog", daemon=True).start()


def _wait_for_owner(pidfd: int) -> None:
    poller = select.poll()  # poll, not select: a pidfd may be numbered above select's limit of 1024
    poller.register(pidfd, select.POLLIN)
    poller.poll()  # a pidfd becomes readable when its process exits
    os._exit(ORPHANED_EXIT_STATUS)


def _poll_owner(owner_pid: int) -> None:
    while True:
        try:
            os.kill(owner_pid, 0)
        except ProcessLookupError:
            os._exit(ORPHANED_EXIT_STATUS)
        except PermissionError:  # the pid was reused by another user's process: ours is gone
            os._exit(ORPHANED_EXIT_STATUS)
        time.sleep(POLL_INTERVAL_S)
