"""A local pool's worker process (``bench run --jobs``, ``bench calibrate --jobs``) from its start: one thread per
run, deaf to the terminal's signals, and an end with the parent, however the parent ends.

The standard library only: the pool imports the initializer's module in each worker before the first task,
which then brings in the bench.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

#: Threads inside one run: one (numba and BLAS in a worker would otherwise compete with the other workers).
ONE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
#: How long a worker whose parent died lets its run stop and close its files before it exits anyway.
PARENT_GONE_GRACE_S = 3.0
#: The stop reason of the runs a worker stops because the bench process is gone.
PARENT_GONE = "stopped: the bench process ended"

_stop_event: Any = None  # the campaign's stop (a multiprocessing Event) and its reason, set once per worker
_stop_reason: Any = None
_parent_gone = threading.Event()
running_task = threading.Lock()  # held while a task runs: the parent's death waits for it (bounded)


def exit_with_parent(
    before_exit: Callable[[], None] | None = None, life: tuple[int, int] | None = None
) -> None:
    """Make this pool worker exit when the process that started it ends, however it ends (a SIGKILL, an OOM kill,
    a closed terminal): it ignores SIGTERM and would otherwise wait on its task queue for ever, with PPID 1.

    A worker started by multiprocessing (spawn or forkserver) holds the read end of a pipe whose write end only
    its parent holds (``multiprocessing.parent_process().sentinel``); the kernel closes that end when the parent
    dies, so a thread waiting on it wakes at once: no polling, no race (a parent already dead wakes it at once),
    on every OS. Not ``prctl(PR_SET_PDEATHSIG)``: that is Linux only, fires when the *thread* that started the
    worker ends (concurrent.futures starts workers from whichever thread calls ``submit``, or from its manager
    thread), and kills at once, mid-row. Not polling ``os.getppid()``: a poll, and under a subreaper the new
    parent is no fixed pid. ``before_exit`` runs first, in that thread (it must return in bounded time).

    A forked worker watches ``life`` instead, the (read, write) ends of a pipe its pool made for this: a forked
    process inherits every descriptor of its parent, so a worker forked later would hold the parent's end of an
    earlier worker's sentinel and keep that one from waking until it ended itself. Each worker closes its copy
    of ``life``'s write end first; then only the bench holds one.
    """
    if life is not None:
        read, write = life
        os.close(write)
        sentinel = read
    elif (parent := mp.parent_process()) is not None:
        sentinel = parent.sentinel
    else:  # not a multiprocessing child: nothing to watch
        return

    def watch() -> None:
        multiprocessing.connection.wait([sentinel])
        if before_exit is not None:
            before_exit()
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _stop_the_run_and_wait() -> None:
    """The parent is gone: the running run stops as on Ctrl-C (its files complete and readable), within a bound."""
    _parent_gone.set()
    if running_task.acquire(timeout=PARENT_GONE_GRACE_S):
        running_task.release()


def init_run_worker(event: Any, reason: Any, life: tuple[int, int] | None = None) -> None:
    """A ``--jobs`` worker: deaf to Ctrl-C and SIGTERM (a terminal signals the whole process group; the parent
    stops the runs), one thread per run, the campaign's stop at hand, and an end with the parent (whose death
    the running run takes as a stop; ``life``: see :func:`exit_with_parent`)."""
    global _stop_event, _stop_reason  # per worker process, set once by the pool
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.environ.update(ONE_THREAD)
    _stop_event, _stop_reason = event, reason
    exit_with_parent(_stop_the_run_and_wait, life)


def stopped(timeout_s: float) -> str | None:
    """Waits up to ``timeout_s`` for the campaign's stop, or the parent's death, and says its reason."""
    if not _parent_gone.is_set() and _stop_event.wait(timeout_s):
        return bytes(_stop_reason.value).decode() or "stopped"
    return PARENT_GONE if _parent_gone.is_set() else None
