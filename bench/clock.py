"""Loop timing: lock-step simulated time, or real time on accumulated deadlines.

Real time sleeps to just before each deadline, then spins the last stretch (python-can's
broadcast manager does the same without the spin). Deadlines accumulate, so one late period does
not shift the rest; a period that starts more than one period late counts as an overrun.
"""
from __future__ import annotations

import ctypes
import sys
import time


class SimClock:
    """Time is the tick count times the period: runs are repeatable and as fast as the peers answer."""

    realtime = False

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.overruns = 0
        self.lateness_s: list[float] = []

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
        self.lateness_s: list[float] = []
        _tighten_timer_slack()

    def start(self) -> None:
        self.ticks = 0
        self._t0 = time.perf_counter()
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
        self.lateness_s.append(late)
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
