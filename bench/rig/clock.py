"""Loop timing: lock-step simulated time, or real time on accumulated deadlines.

Real time sleeps to just before each deadline, then spins the last stretch (python-can's
broadcast manager does the same without the spin). Deadlines accumulate, so one late period does
not shift the rest; a period that starts more than one period late counts as an overrun.
"""

from __future__ import annotations

import ctypes
import sys
import time
from typing import Protocol

import numpy as np


class LatenessStats:
    """A time per period (lateness; the loop's execution time) in fixed memory: 10 µs bins up to 100 ms, an
    overflow bin, the maximum.

    A list of every period's lateness grew by ≈1 MiB a minute at 500 Hz (found by the soak).
    """

    BIN_S = 1e-5
    BINS = 10_000

    def __init__(self) -> None:
        self._counts = [0] * (self.BINS + 1)  # a list: one element added to per period (numpy's is 5x dearer)
        self.count = 0
        self.max_s = 0.0

    @property
    def counts(self) -> np.ndarray:
        """Periods per bin, the overflow bin last."""
        return np.asarray(self._counts, dtype=np.int64)

    def add(self, late_s: float) -> None:
        self._counts[min(int(max(late_s, 0.0) / self.BIN_S), self.BINS)] += 1
        self.count += 1
        self.max_s = max(self.max_s, late_s)

    def percentile(self, q: float) -> float | None:
        """The q-th percentile, to the bin (10 µs); None before the first period."""
        if not self.count:
            return None
        rank = int(np.ceil(q / 100 * self.count))
        index = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1)))
        return index * self.BIN_S if index < self.BINS else self.max_s


class Clock(Protocol):
    """What the control loop needs of its period clock (SimClock, RealtimeClock, bench.rig.echo_clock.EchoClock)."""

    period_s: float
    overruns: int
    lateness: LatenessStats

    @property
    def realtime(self) -> bool:
        """True when periods follow the wall clock (the loop then freezes the garbage collector)."""
        ...

    @property
    def epoch_at_zero(self) -> float | None:
        """The host's real-time clock (``time.time()``) at bench time 0, mapping received frames' stamps to bench
        time; None while unknown, and always in lock-step, where bench time is simulated."""
        ...

    def start(self) -> None: ...

    def tick(self) -> tuple[float, bool]:
        """Wait for the next period; return (bench time, overrun)."""
        ...

    def deadline_remaining(self) -> float:
        """Wall time left in this period for collecting its frames (infinite in lock-step)."""
        ...


class SimClock:
    """Time is the tick count times the period: runs are repeatable and as fast as the peers answer."""

    realtime = False
    epoch_at_zero = None  # bench time is simulated: no wall clock maps onto it

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.overruns = 0
        self.lateness = LatenessStats()  # stays empty: simulated time is never late

    def start(self) -> None:
        self.ticks = 0

    def tick(self) -> tuple[float, bool]:
        """Advance to the next period; return (time, overrun)."""
        self.ticks += 1
        return self.ticks * self.period_s, False

    def deadline_remaining(self) -> float:
        return float("inf")


class RealtimeClock:
    realtime = True

    def __init__(self, period_s: float, spin_s: float = 2e-4) -> None:
        self.period_s = period_s
        self.spin_s = min(spin_s, period_s / 2)
        self.ticks = 0
        self.overruns = 0
        self._t0 = 0.0
        self._deadline = 0.0
        self.epoch_at_zero: float | None = (
            None  # time.time() at bench time 0: received frames' stamps -> bench time
        )
        self.lateness = LatenessStats()
        _tighten_timer_slack()

    def start(self) -> None:
        self.ticks = 0
        self._t0 = time.perf_counter()
        self.epoch_at_zero = time.time() - (time.perf_counter() - self._t0) / 2  # read between the two
        self._deadline = self._t0

    def tick(self) -> tuple[float, bool]:
        self.ticks += 1
        self._deadline += self.period_s
        remaining = self._deadline - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < self._deadline:
            pass
        now = time.perf_counter()
        late = now - self._deadline
        self.lateness.add(late)
        overrun = late > self.period_s
        if overrun:
            self.overruns += 1
            if late > 20 * self.period_s:  # a stall (host steal, suspend): start afresh, count it once
                self._deadline = now
        return self._deadline - self._t0, overrun

    def deadline_remaining(self) -> float:
        """Wall time left in this period (for collecting the period's frames)."""
        return self._deadline + self.period_s - time.perf_counter()


def _tighten_timer_slack() -> None:
    """Ask Linux for 1 ns timer slack (no privilege needed): sleep lateness p50 80 µs → 25 µs."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass
