"""Long-run recording for endurance tests (``recording: {mode: long, decimate: N, ring_s: S}``).

A 100 h run at 1 kHz is 360 M rows and 3 G frames: as text that is hundreds of GB. Here signals.csv keeps
every N-th row and every row where the phase, the drive state or the safety flags change (and the run's
last row), and the raw trace keeps only the frames within ``ring_s`` of an event: the run's first frame, an
EMCY, a safety intervention (the row's flags gain a bit), an operator mark (SIGUSR1, or
:meth:`RingTraceRecorder.mark`) and the last frame (a trip, an error or the stop end the run, so their frames
are the run's tail). Each frame waits ``ring_s`` in memory before it is kept or dropped, so a frame is on disk
once no event within ``ring_s`` of it can still come; a killed run loses that last ``ring_s`` of trace, never
a row flushed before.
"""

from __future__ import annotations

import bisect
import math
import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from bench.config import RecordingSpec
from bench.results.cantrace import RECORD, frame_count
from bench.results.recorder import SignalRecorder, TraceRecorder
from bench.results.schema import Phase

#: CiA 301 EMCY COB-IDs: 0x080 + node ID (0x080 itself is the SYNC)
EMCY_IDS = range(0x081, 0x100)
#: the columns whose change keeps a row however it falls in the decimation
_KEPT_ON_CHANGE = ("phase", "drive_state", "safety_flags")


class DecimatedSignalRecorder(SignalRecorder):
    """signals.csv with every ``decimate``-th row, each row where a state column changes, and the last row.

    ``on_event(t, reason)`` hears of each safety intervention (a row whose safety flags gain a bit), so the
    ring trace keeps its frames. ``skipped_run_rows`` counts the test's rows left out on purpose (the fault
    report's samples_lost counts only rows that should be there and are not).
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        decimate: int,
        on_event: Callable[[float, str], None] | None = None,
        block_rows: int = 100,
    ) -> None:
        super().__init__(path, columns, block_rows)
        self.decimate = decimate
        self.on_event = on_event
        self._watched = [self.columns.index(name) for name in _KEPT_ON_CHANGE if name in self.columns]
        self._flags = self.columns.index("safety_flags") if "safety_flags" in self.columns else None
        self._phase = self.columns.index("phase") if "phase" in self.columns else None
        self._last: tuple[float | int, ...] | None = None
        self._held: Sequence[float | int] | None = None  # the newest row left out: written if it is the last
        self._index = 0
        self.skipped_run_rows = 0

    def append(self, row: Sequence[float | int]) -> None:
        state = tuple(row[i] for i in self._watched)
        changed = self._last is None or state != self._last
        if self._flags is not None and self._last is not None and self.on_event is not None:
            gained = int(row[self._flags]) & ~int(self._last[self._watched.index(self._flags)])
            if gained:
                self.on_event(float(row[0]), f"safety flags 0x{gained:x}")
        self._last = state
        keep = changed or self._index % self.decimate == 0
        self._index += 1
        if keep:
            self._held = None
            super().append(row)
        else:
            self._held = row
            if self._phase is not None and int(row[self._phase]) == int(Phase.RUN):
                self.skipped_run_rows += 1

    def close(self) -> None:
        if self._held is not None and not self._file.closed:
            if self._phase is not None and int(self._held[self._phase]) == int(Phase.RUN):
                self.skipped_run_rows -= 1
            super().append(self._held)
            self._held = None
        super().close()


class RingTraceRecorder(TraceRecorder):
    """The raw trace of a long run: only the frames within ``ring_s`` of an event reach can.rec.

    An operator marks a moment with ``kill -USR1 <bench pid>`` (serial runs: the recorder of the bench's main
    thread takes SIGUSR1 while it records, and gives it back at close): the mark is taken at the next frame.
    Each block of records waits in the ring until ``ring_s`` past it, then is kept or dropped by numpy.
    """

    def __init__(self, directory: Path, fmt: str | Sequence[str], channel: str, ring_s: float, **kwargs: Any):
        super().__init__(directory, fmt, channel, **kwargs)
        self.ring_s = ring_s
        self._ring = np.zeros(0, RECORD)  # records not decided yet, in write order
        self._event_times: list[float] = []
        self.events: list[dict[str, Any]] = []
        self.dropped = 0
        self._requested: list[str] = []  # marks asked for by a signal, taken at the next frame
        self._previous_handler: Any = None
        if threading.current_thread() is threading.main_thread():
            self._previous_handler = signal.signal(signal.SIGUSR1, self._on_usr1)

    def _on_usr1(self, signum: int, frame: Any) -> None:
        self._requested.append("operator mark (SIGUSR1)")

    def mark(self, t: float, reason: str) -> None:
        """An event at bench time ``t`` (an operator's mark, a safety intervention): its frames are kept."""
        bisect.insort(self._event_times, t)
        self.events.append({"t_s": round(t, 6), "reason": reason})

    def __call__(self, msg: can.Message) -> None:
        if not self.events:
            self.mark(msg.timestamp, "start")
        while self._requested:
            self.mark(msg.timestamp, self._requested.pop(0))
        if (
            msg.arbitration_id in EMCY_IDS
            and not msg.is_extended_id
            and not msg.is_error_frame
            and not msg.is_remote_frame
            and msg.dlc
        ):
            self.mark(msg.timestamp, f"EMCY 0x{msg.arbitration_id:03X} {bytes(msg.data[:2])[::-1].hex()}")
        super().__call__(msg)

    def _keep(self, records: np.ndarray) -> np.ndarray:
        self._ring = np.concatenate([self._ring, records])
        return self._settle(float(records["t"][-1]) - self.ring_s)

    def _settle(self, upto: float) -> np.ndarray:
        """Decide the ring's records up to the first stamped at or after ``upto``: those with an event within
        ring_s of them are returned to be written, the others dropped."""
        ring, span = self._ring, self.ring_s
        later = ring["t"] >= upto
        count = int(np.argmax(later)) if later.any() else len(ring)
        decided, self._ring = ring[:count], ring[count:]
        events = np.asarray(self._event_times, dtype=np.float64)
        stamps = decided["t"]
        near = np.searchsorted(events, stamps - span, side="left")
        kept = near < len(events)
        kept[kept] = events[near[kept]] <= stamps[kept] + span
        self.dropped += frame_count(decided[~kept])
        written: np.ndarray = decided[kept]
        return written

    def close(self) -> None:
        if self._previous_handler is not None:
            signal.signal(signal.SIGUSR1, self._previous_handler)
            self._previous_handler = None
        if self._file.closed:
            return
        self._release(math.inf)
        self.flush()
        if len(self._ring):
            self.mark(float(self._ring["t"][-1]), "end")
        self._append(self._settle(math.inf))
        self._file.close()

    def summary(self) -> dict[str, Any]:
        return {**super().summary(), "dropped": self.dropped, "ring_s": self.ring_s, "events": self.events}


def make_recorders(
    recording: RecordingSpec,
    run_dir: Path,
    columns: Sequence[str],
    formats: Sequence[str],
    channel: str,
    reorder_window_s: float = 0.0,
    keep_signals: bool = True,
) -> tuple[SignalRecorder, TraceRecorder | None]:
    """A run's signals.csv recorder and its raw trace (None without trace formats), full or long;
    ``keep_signals`` False: signals.csv goes once run.mf4 holds it."""
    signals = run_dir / "signals.csv"
    options: dict[str, Any] = {"reorder_window_s": reorder_window_s, "keep_signals": keep_signals}
    if recording.mode != "long":
        trace = TraceRecorder(run_dir, formats, channel, **options) if formats else None
        return SignalRecorder(signals, columns), trace
    ring = RingTraceRecorder(run_dir, formats, channel, recording.ring_s, **options) if formats else None
    return DecimatedSignalRecorder(signals, columns, recording.decimate, ring.mark if ring else None), ring
