"""The machine a run runs on and the real-time setup a station asks for: what meta.json's ``host`` and ``timing``
say, and the station's ``realtime:`` section applied around a real-time run's loop.

A 1 kHz loop in Python holds on Linux when the loop thread is scheduled SCHED_FIFO above the rest, kept off the
busy cores, never paged out and never stopped by a garbage collection (what ros2_control and the Linux
real-time guides set up). None of it is asked by default; what a station asks and the kernel refuses (no
privilege) is said in one warning line and recorded in ``host.realtime.refused``, never dropped.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import logging
import os
import platform
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from bench.config import RealtimeConfig
from bench.rig.clock import LatenessStats

logger = logging.getLogger(__name__)

#: os.sched_getscheduler's policies by the names a station file uses (batch, idle: what another tool set)
POLICIES = {"other": 0, "fifo": 1, "rr": 2, "batch": 3, "idle": 5}
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # sys/mman.h


# ---- the machine and this process -----------------------------------------------------------------------
def host_info(can_interface: str | None = None) -> dict[str, Any]:
    """meta.json's ``host``: the machine (name, kernel, PREEMPT_RT, CPU) and this thread's scheduling, CPUs,
    locked memory and collector as they are now, and the python-can interface of the station."""
    return {
        "name": platform.node(),
        "kernel": platform.release(),
        "kernel_version": platform.version(),
        "preempt_rt": preempt_rt(),
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        **process_state(),
        "can_interface": can_interface,
    }


def preempt_rt() -> bool:
    """The kernel is a PREEMPT_RT one (``/sys/kernel/realtime`` is 1, or its version says so)."""
    try:
        if Path("/sys/kernel/realtime").read_text(encoding="ascii").strip() == "1":
            return True
    except OSError:
        pass
    return "PREEMPT_RT" in platform.version()


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def process_state() -> dict[str, Any]:
    """The calling thread's scheduling policy and priority, its CPUs, the memory locked and the collector."""
    state: dict[str, Any] = {"sched": None, "priority": None, "cpus": None}
    if hasattr(os, "sched_getscheduler"):
        policy = os.sched_getscheduler(0)
        state["sched"] = next((name for name, value in POLICIES.items() if value == policy), str(policy))
        state["priority"] = os.sched_getparam(0).sched_priority
    if hasattr(os, "sched_getaffinity"):
        state["cpus"] = sorted(os.sched_getaffinity(0))
    state["memory_locked_kb"] = _memory_locked_kb()
    state["gc"] = {
        "enabled": gc.isenabled(),
        "frozen": gc.get_freeze_count(),
        "thresholds": list(gc.get_threshold()),
    }
    return state


def _memory_locked_kb() -> int | None:
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


# ---- the station's setup, applied and undone ---------------------------------------------------------------
@dataclass
class RealtimeReport:
    """``host.realtime``: what the station asked, what the thread had while the loop ran, what was refused."""

    asked: dict[str, Any]
    applied: bool  # False in lock-step: simulated time has no deadline to hold
    refused: list[str] = field(default_factory=list)
    obtained: dict[str, Any] = field(default_factory=dict)  # process_state() inside the block

    def as_dict(self) -> dict[str, Any]:
        """``host.realtime`` (what was obtained is host's own sched, priority, cpus, memory_locked_kb, gc)."""
        return {"asked": self.asked, "applied": self.applied, "refused": list(self.refused)}


class RealtimeSetup:
    """The station's ``realtime:`` for the length of a ``with`` block (a real-time run's loop, ``bench
    rt-check``), then the thread as it was: scheduling, CPUs, locked memory, the collector.

    :param apply: False for a lock-step run: nothing is changed and the report says so.
    """

    def __init__(self, config: RealtimeConfig, apply: bool = True) -> None:
        self.config = config
        self.report = RealtimeReport(asdict(config), applied=apply)
        self._undo: list[Any] = []

    def __enter__(self) -> RealtimeReport:
        config, refused = self.config, self.report.refused
        if self.report.applied:
            if config.sched != "other":
                self._try(self._scheduler, f"sched {config.sched} priority {config.priority}")
            if config.cpus:
                self._try(self._affinity, f"cpus {list(config.cpus)}")
            if config.lock_memory:
                self._try(self._lock_memory, "lock_memory")
            if config.gc == "frozen":
                gc.collect()
                gc.freeze()
                gc.disable()
                self._undo.append(_gc_back)
            if refused:
                logger.warning("realtime: refused %s; the run goes on without", "; ".join(refused))
        self.report.obtained = process_state()
        return self.report

    def __exit__(self, *exc: object) -> None:
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except OSError as error:  # never hides the run's own outcome
                logger.warning("realtime: could not undo %s: %s", getattr(undo, "__name__", undo), error)

    def _try(self, step: Any, what: str) -> None:
        try:
            step()
        except (OSError, ValueError) as error:
            reason = os.strerror(error.errno) if isinstance(error, OSError) and error.errno else str(error)
            self.report.refused.append(f"{what} ({reason})")

    def _scheduler(self) -> None:
        if not hasattr(os, "sched_setscheduler"):
            raise OSError(errno.ENOSYS, "no sched_setscheduler on this system")
        policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        os.sched_setscheduler(0, POLICIES[self.config.sched], os.sched_param(self.config.priority))
        self._undo.append(lambda: os.sched_setscheduler(0, policy, os.sched_param(priority)))

    def _affinity(self) -> None:
        if not hasattr(os, "sched_setaffinity"):
            raise OSError(errno.ENOSYS, "no sched_setaffinity on this system")
        before = os.sched_getaffinity(0)
        os.sched_setaffinity(0, self.config.cpus)
        self._undo.append(lambda: os.sched_setaffinity(0, before))

    def _lock_memory(self) -> None:
        if not sys.platform.startswith("linux"):
            raise OSError(errno.ENOSYS, "mlockall on Linux only")
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            raise OSError(ctypes.get_errno(), "mlockall")
        self._undo.append(libc.munlockall)


def _gc_back() -> None:
    """After a frozen run: the collector on again, and what was frozen collectable again."""
    gc.enable()
    gc.unfreeze()
    gc.collect()


# ---- meta.json's timing --------------------------------------------------------------------------------------
def histogram(stats: LatenessStats) -> dict[str, Any]:
    """A period-time histogram as meta.json keeps it: count, p50/p99/max and every non-empty bin with its edges
    ``[from_s, to_s, count]`` (the last bin, beyond 100 ms, has no upper edge: null)."""
    counts = stats.counts
    bins = [
        [
            round(index * stats.BIN_S, 9),
            round((index + 1) * stats.BIN_S, 9) if index < stats.BINS else None,
            int(counts[index]),
        ]
        for index in map(int, counts.nonzero()[0])
    ]
    return {
        "count": stats.count,
        "p50_s": _rounded(stats.percentile(50)),
        "p99_s": _rounded(stats.percentile(99)),
        "max_s": stats.max_s if stats.count else None,
        "bin_s": stats.BIN_S,
        "bins": bins,
    }


def _rounded(value: float | None) -> float | None:
    return round(value, 9) if value is not None else None


def timing(
    period_s: float, overruns: int, lateness: LatenessStats, execution: LatenessStats
) -> dict[str, Any]:
    """meta.json's ``timing``: each period's lateness (its start after its deadline; empty in lock-step) and its
    execution time (from its start to the end of its work, before the wait for the next one)."""
    return {
        "period_s": period_s,
        "overruns": overruns,
        "lateness": histogram(lateness),
        "execution": histogram(execution),
    }
