"""Crash-safe recording: signals as CSV flushed in blocks, the raw CAN trace as binary records (``can.rec``).

A killed process leaves every block flushed so far readable (append-only, no header to patch at the end).
After the run a worker process makes the files the station asks for from ``can.rec``: candump's ``can.log``
(can-utils), python-can's ASC (CANalyzer/SavvyCAN) or BLF, and the run's MF4, so neither text formatting nor
conversion sits on the control path.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import math
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.io.canutils import CanutilsLogReader
from can.util import channel2int

from bench.results.cantrace import (
    ERR_FLAG,
    TRACE_NAME,
    Frame,
    candump_lines,
    frame_count,
    pack,
    read_candump,
    read_trace,
)

#: the files a run's trace is made into after the run, by format name (from can.rec)
CONVERTED = {"log": "can.log", "asc": "can.asc", "blf": "can.blf", "mf4": "run.mf4"}
SIGNALS_NAME = "signals.csv"


class SignalRecorder:
    """Appends one row per tick to ``signals.csv``; flushes every ``block_rows`` rows."""

    def __init__(self, path: Path, columns: Sequence[str], block_rows: int = 100) -> None:
        self.path = path
        self.columns = tuple(columns)
        self.block_rows = block_rows
        self._file = path.open("w", encoding="utf-8", newline="")
        self._file.write(",".join(self.columns) + "\n")
        self._file.flush()
        self._rows: list[str] = []
        self.rows_written = 0
        self._format = ",".join(["%.10g"] * len(self.columns))  # one format for the row: ≈3 µs instead of ≈10

    def append(self, row: Sequence[float | int]) -> None:
        self._rows.append(self._format % tuple(row))
        if len(self._rows) >= self.block_rows:
            self.flush()

    def flush(self) -> None:
        if self._rows and not self._file.closed:
            self._file.write("\n".join(self._rows) + "\n")
            self._file.flush()
            self.rows_written += len(self._rows)
            self._rows.clear()

    def close(self) -> None:
        if not self._file.closed:
            self.flush()
            self._file.close()


def has_signals(run_dir: Path) -> bool:
    """Whether a run folder holds its signals: ``signals.csv``, or ``run.mf4`` once the CSV went into it."""
    return (run_dir / SIGNALS_NAME).is_file() or (run_dir / CONVERTED["mf4"]).is_file()


def read_signals(path: Path) -> dict[str, np.ndarray]:
    """Read a run's signals into column arrays: ``path`` is its signals.csv (also a truncated one from a killed
    run), or, once the run's end moved the CSV into ``run.mf4`` beside it (the default), that MF4's signals.

    The one reader of a run's signals, so every command reads a default run folder and a text one alike; a
    CSV removed while this looked for it was complete in the MF4 first.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        mf4 = path.with_name(CONVERTED["mf4"])
        if path.name != SIGNALS_NAME or not mf4.is_file():
            raise
        return read_mf4_signals(mf4)
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # a partial last line from a kill mid-write
    header, _, body = text.partition("\n")
    names = header.split(",")
    if not body.strip():
        return {name: np.zeros(0) for name in names}
    data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


def read_mf4_signals(path: Path) -> dict[str, np.ndarray]:
    """The ``signals`` group of a run's MF4 as :func:`read_signals` gives signals.csv:
    its columns in order, the same samples (nothing for an MF4 without that group)."""
    from asammdf import MDF  # here, not at the top: the recorder is on the control path

    if (written := _written_here.get(path)) is not None and written[0] == _identity(path):
        return {name: column.copy() for name, column in written[1].items()}
    with MDF(str(path)) as mdf:
        groups: list[Any] = list(mdf.groups)
        for index, group in enumerate(groups):
            if group.channel_group.acq_name == "signals":
                names = [channel.name for channel in group.channels[1:]]  # the first is the time master
                # in one select: the group's (compressed) data read once, not once per channel (3x faster)
                columns = mdf.select([(name, index) for name in names], raw=True)
                return {name: np.asarray(column.samples) for name, column in zip(names, columns, strict=True)}
    return {}


#: the signals of the MF4 this process wrote last, by its path: (the file's identity, its columns). A worker
#: judges the run whose trace it has just converted: reading them back costs 0.06 s for a 10 s run.
_written_here: dict[Path, tuple[tuple[int, int], dict[str, np.ndarray]]] = {}


def remember_mf4_signals(path: Path, signals: dict[str, np.ndarray]) -> None:
    """``path`` (just written) holds ``signals`` as its signals group: :func:`read_mf4_signals` gives them back
    without reading the file while it is unchanged (each column contiguous, as read from the file)."""
    _written_here.clear()
    _written_here[path] = (_identity(path), {name: np.ascontiguousarray(c) for name, c in signals.items()})


def _identity(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_mtime_ns, stat.st_size


class TraceRecorder:
    """The raw CAN trace: :mod:`bench.results.cantrace` records appended to ``can.rec`` in blocks; the files
    the station asks for (can.log, ASC, BLF, run.mf4) are made from it after the run.

    A frame costs the loop a tuple of its fields and its share of packing its block (≈0.7 µs, where a candump
    line cost ≈1.2): one ``struct`` call and numpy, and one system call, from the loop without a thread (a
    writer thread would compete for the GIL on every frame). When the run ends a :class:`TraceConverter`
    makes the station's files from ``can.rec`` and removes it; a killed run leaves ``can.rec`` readable up to
    its last block, and ``bench export`` (or ``python -m bench.results.recorder can.rec can.log``) makes
    them later.
    """

    def __init__(
        self,
        directory: Path,
        fmt: str | Sequence[str] = "asc",
        channel: str = "can0",
        block_frames: int = 600,
        reorder_window_s: float = 0.0,
        keep_signals: bool = True,
    ) -> None:
        self.channel = channel
        self.path = directory / TRACE_NAME
        # a name (asc, blf, mf4) is that file beside can.log; a list is exactly those files (log: can.log)
        formats = (("log", fmt) if fmt in CONVERTED else ("log",)) if isinstance(fmt, str) else tuple(fmt)
        self.converted_paths = tuple(directory / CONVERTED[name] for name in formats if name in CONVERTED)
        # what goes once every converted file is there: can.rec, and signals.csv when run.mf4 holds it too and
        # the station did not ask to keep it (a killed run keeps both)
        self.removed_paths = (self.path,) + (
            (directory / SIGNALS_NAME,) if "mf4" in formats and not keep_signals else ()
        )
        self._file = self.path.open("wb")
        self._frames: list[Frame] = []
        self._block = block_frames
        self.frames = 0
        self.started_epoch = time.time()  # the ASC header's date (frame times are bench time, from 0)
        self.reorder_window_s = reorder_window_s
        self.reordered = (
            0  # frames written ahead of frames traced before them (their own stamps were earlier)
        )
        self.inversions = 0  # frames stamped before a frame already written: kept as stamped, out of order
        self._window: list[tuple[float, int, Frame]] = []  # (stamp, trace order, frame): a heap
        self._traced = 0
        self._newest = -math.inf
        self._written = -math.inf

    def __call__(self, msg: can.Message) -> None:
        # One time base (bench time), but not always traced in time order: in real time the bench hears of
        # the SYNC after it sent the last period's late RPDO, and a frame received before a SYNC may be read
        # after it. Frames wait up to reorder_window_s (a period or two) and are written in stamp order, so
        # the trace is the bus order and every frame keeps its own stamp.
        stamp = msg.timestamp
        fields = (  # a cantrace.Frame: this runs for every frame of a run, so a tuple and no call
            stamp,
            msg.arbitration_id,
            msg.is_extended_id,
            msg.is_remote_frame,
            msg.is_error_frame,
            msg.is_rx,
            msg.is_fd,
            msg.bitrate_switch,
            msg.error_state_indicator,
            msg.dlc,
            msg.data,
        )
        if (
            not self.reorder_window_s
        ):  # lock-step: bench time, in order by construction; straight to the block
            self._frames.append(fields)
        else:
            if stamp < self._newest:
                self.reordered += 1
            self._newest = max(self._newest, stamp)
            heapq.heappush(self._window, (stamp, self._traced, fields))
            self._traced += 1
            self._release(self._newest - self.reorder_window_s)
        if len(self._frames) >= self._block:
            self.flush()

    def _release(self, upto: float) -> None:
        """Move every frame stamped at or before ``upto`` from the window to the block, in stamp order."""
        window = self._window
        while window and window[0][0] <= upto:
            self._frames.append(heapq.heappop(window)[2])

    def _keep(self, records: np.ndarray) -> np.ndarray:
        """The block's records, in stamp order, that go to the file (a ring trace keeps only those near an
        event)."""
        return records

    def summary(self) -> dict[str, Any]:
        """meta.json's ``trace``: the frames written, those written out of the order they were traced, and the
        start its ASC is dated by (``bench export`` dates an ASC made from run.mf4 by it, as the run's own)."""
        return {
            "frames": self.frames,
            "reordered": self.reordered,
            "inversions": self.inversions,
            "started_epoch": self.started_epoch,
        }

    def flush(self) -> None:
        """Pack the block, count the frames stamped before one already written (inversions, kept as stamped),
        and append what :meth:`_keep` keeps to ``can.rec``."""
        if not self._frames or self._file.closed:
            return
        records = pack(self._frames)
        self._frames.clear()
        stamps = records["t"]
        before = np.maximum.accumulate(np.concatenate(([self._written], stamps[:-1])))
        self.inversions += int(np.count_nonzero(stamps < before))
        self._written = max(float(before[-1]), float(stamps[-1]))
        self._append(self._keep(records))

    def _append(self, records: np.ndarray) -> None:
        if len(records):
            self._file.write(records.tobytes())
            self._file.flush()
            self.frames += frame_count(records)

    def close(self) -> None:
        """Write the window, flush and close ``can.rec`` (its files are made by a :class:`TraceConverter`)."""
        if self._file.closed:
            return
        self._release(math.inf)
        self.flush()
        self._file.close()


class TraceConverter:
    """Turns finished ``can.rec`` files into the station's trace files in one worker process, off the loop.

    The worker (``python -m bench.results.finish``, at low priority, started on the first job)
    reads one line per trace (:func:`_job`), converts it (:func:`convert_log`, :mod:`bench.results.mdf`); one
    process for the whole campaign, so the start-up (≈0.4 s with python-can) is paid once. In
    lock-step campaigns it converts while the next runs go on; with a real-time clock every
    conversion waits for the end of the campaign (``defer``): a busy second core makes the loop and a
    real-time emulator miss periods (found by the soak).

    The worker runs in its own session and ignores SIGINT and SIGTERM: a Ctrl-C in a terminal
    signals the whole foreground process group, and it is the bench that decides to stop; the worker
    ends when its stdin closes. A job that
    fails leaves ``can.rec`` and no half-written file; :meth:`wait` says which, it never raises.
    """

    def __init__(self, defer: bool = False) -> None:
        self.defer = defer
        self._pending: list[TraceRecorder] = []
        self._worker: subprocess.Popen[str] | None = None
        self._jobs: list[TraceRecorder] = []

    def submit(self, trace: TraceRecorder) -> None:
        if not trace.converted_paths:
            return
        if self.defer:
            self._pending.append(trace)
        else:
            self._send(trace)

    def _send(self, trace: TraceRecorder) -> None:
        if self._worker is None:
            self._worker = subprocess.Popen(
                [sys.executable, "-m", "bench.results.finish"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
            )  # not in the terminal's process group
        assert self._worker.stdin is not None
        self._worker.stdin.write(f"{_job(trace)}\n")
        self._worker.stdin.flush()
        self._jobs.append(trace)

    def wait(self) -> list[str]:
        """Convert what was deferred and wait for the worker; return one line per log left unconverted."""
        for trace in self._pending:
            self._send(trace)
        self._pending = []
        if self._worker is None:
            return []
        stdout, stderr = self._worker.communicate()
        answers = stdout.splitlines()
        failures = []
        for index, trace in enumerate(self._jobs):
            answer = answers[index] if index < len(answers) else ""
            if answer == "ok":
                continue
            if trace.path.exists():  # gone: the worker removed it after its files were complete
                for path in trace.converted_paths:
                    path.unlink(missing_ok=True)  # half a file is worse than none: can.rec stays
                    path.with_name(path.name + ".part").unlink(missing_ok=True)  # an MF4 cut short
            reason = (
                answer.removeprefix("failed\t")
                or (stderr.strip().splitlines() or ["the worker ended early"])[-1]
            )
            names = ", ".join(path.name for path in trace.converted_paths)
            failures.append(f"{trace.path}: not converted to {names} ({reason})")
        self._worker, self._jobs = None, []
        return failures


def _job(trace: TraceRecorder) -> str:
    """The worker's line for one trace: ``SRC<TAB>STARTED<TAB>CHANNEL<TAB>REMOVED<TAB>DST...``, REMOVED the
    names of the run folder's files to remove after the conversion, comma-separated (empty: none)."""
    removed = ",".join(path.name for path in trace.removed_paths)
    fields = [str(trace.path), repr(trace.started_epoch), trace.channel, removed]
    return "\t".join([*fields, *map(str, trace.converted_paths)])


def convert_log(source: Path, target: Path, started_epoch: float | None = None, channel: str = "can0") -> int:
    """A raw trace (the loop's ``can.rec`` on ``channel``, or a candump ``can.log``) as candump text, ASC or
    BLF; return the frame count.

    The can.log made from can.rec is the text the bench wrote before it recorded binary, byte for byte; ASC
    and BLF are what python-can's reader and writers make of that text. Bench traces count time from 0; an
    ASC file dates its trigger block from its first frame, so its frames are shifted to ``started_epoch``
    (default: the source's modification time) for the header to say when the run was. The ASC lines stay
    relative to that start, so they read back unchanged; BLF keeps the bench's times. ASC takes
    :func:`_write_asc`'s fast path.
    """
    with contextlib.ExitStack() as stack:
        if source.suffix == ".rec":
            lines: Iterable[str] = candump_lines(read_trace(source), channel)
        else:
            lines = stack.enter_context(source.open(encoding="ascii"))
        suffix = target.suffix.lower()
        if suffix == ".asc":
            return _write_asc(
                lines, target, source.stat().st_mtime if started_epoch is None else started_epoch
            )
        count = 0
        if suffix == ".log":
            with target.open("w", encoding="ascii") as file:
                for line in lines:
                    file.write(line)
                    count += 1
            return count
        with can.Logger(str(target)) as writer:
            for msg in read_candump(lines):
                writer.on_message_received(msg)
                count += 1
        return count


def _write_asc(lines: Iterable[str], target: Path, shift: float) -> int:
    """candump lines -> ASC exactly as python-can's LogReader and ASCWriter make it, ≈10x faster.

    The conversion is a large share of a lock-step run's CPU (python-can builds a Message and formats
    it field by field, ≈25 µs a frame), and in a parallel campaign it competes with the runs. Plain
    data frames, nearly every frame of a trace, are translated line by line here; anything else
    (error, remote and FD frames) and the first frame, which writes the header, go through python-can.
    """
    count = 0
    channels: dict[str, int] = {}
    # (channel, id, direction) -> the line's middle, or None for an error frame: a trace has a dozen ids
    middles: dict[tuple[str, str, str], str | None] = {}
    payloads: dict[str, str] = {}  # candump data -> the ASC's DLC and bytes
    with _RunASCWriter(str(target), shift) as writer:
        write = writer.file.write
        for line in lines:
            fields = line.split()
            if not fields:
                continue
            count += 1
            if writer.header_written and len(fields) == 4:
                stamp, channel, frame, direction = fields
                ident, _, data = frame.partition("#")
                key = (channel, ident, direction)
                middle = (
                    middles[key]
                    if key in middles
                    else middles.setdefault(key, _asc_middle(key, channels, writer.channel))
                )
                if middle is not None and data[:1] not in ("#", "R", "r"):
                    when = float(stamp[1:-1])
                    if when < 1e9:
                        when += shift
                    if when >= writer.started:
                        when -= writer.started
                    octets = payloads.get(data)
                    if octets is None:
                        octets = f"{len(data) >> 1:x} {bytes.fromhex(data).hex(' ').upper()}"
                        if len(payloads) < 65536:  # commands and states repeat; measurements mostly do not
                            payloads[data] = octets
                    write(f"{when: 9.6f} {middle}{octets}\n")
                    continue
            # the header's frame, and error, remote and FD frames: python-can itself
            for msg in CanutilsLogReader(io.StringIO(line)):
                if msg.timestamp < 1e9:  # bench time, not already a date
                    msg.timestamp += shift
                writer.on_message_received(msg)
    return count


class _RunASCWriter(can.ASCWriter):
    """python-can's ASCWriter with its ``date`` line at the run's start, not at the moment of the conversion:
    the ASC ``bench export`` makes again from run.mf4 is then the run's own, byte for byte."""

    def __init__(self, file: str, started_epoch: float) -> None:
        self._date: datetime | None = datetime.fromtimestamp(started_epoch)
        super().__init__(file)

    def _format_header_datetime(self, dt: datetime) -> str:
        date, self._date = self._date, None  # the first call dates the file (python-can: now)
        return str(super()._format_header_datetime(date or dt))


def _asc_middle(key: tuple[str, str, str], channels: dict[str, int], default: int) -> str | None:
    """What python-can's ASCWriter puts between the time and the DLC of a data frame; None for an error frame."""
    channel, ident, direction = key
    value = int(ident, 16)
    if len(ident) > 3 and value & ERR_FLAG:
        return None
    number = channels.get(channel)
    if number is None:
        number = channels[channel] = _asc_channel(channel, default)
    arb = f"{value & 0x1FFFFFFF:X}x" if len(ident) > 3 else f"{value:X}"
    return f"{number}  {arb:<15} {'Rx' if direction in ('R', 'r') else 'Tx':<4} d "


def _asc_channel(channel: str, default: int) -> int:
    """The ASC channel number python-can writes for a candump channel name (``vcan0`` -> 1)."""
    number = channel2int(int(channel) if channel.isdigit() else channel)
    return default if number is None else number + 1


if __name__ == "__main__":  # one conversion by hand
    if len(sys.argv) in (3, 4):
        convert_log(
            Path(sys.argv[1]), Path(sys.argv[2]), channel=sys.argv[3] if len(sys.argv) == 4 else "can0"
        )
    else:
        raise SystemExit(
            "usage: python -m bench.results.recorder SRC.rec|SRC.log DST.log|DST.asc|DST.blf [CHANNEL]"
        )
