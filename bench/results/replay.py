"""A recorded raw trace (can.rec, can.log, can.asc, can.blf, run.mf4) decoded back into signals.csv's wire
columns (``bench replay``).

One row per SYNC period: the newest value of each signal (in bench units, read through the station's bindings
and scaled as its devices' EDS say) when the next SYNC went out; ``sync_counter`` is the SYNC's counter, or its
number if uncounted. These are bench.results.schema.WIRE_COLUMNS, value for value; the rest of signals.csv
(reference, error, the controller's unquantised output, phase, flags, internals) never was on the bus.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
from can.io.blf import BLFParseError

from bench.errors import BenchError
from bench.results.cantrace import read_trace
from bench.results.mdf import mf4_frames
from bench.results.recorder import SignalRecorder
from bench.results.schema import WIRE_COLUMNS
from drivers.channel import Inbox
from drivers.protocol import Codec, sync_counter
from drivers.sensors import BenchUnits

#: The wire columns the drive's own frames carry (message, signal); the sensor quantities (the other wire
#: columns but t_s, the SYNC's time stamp) come from the station's bindings.
_DRIVE_SOURCES: dict[str, tuple[str, str]] = {
    "motor_speed_rpm": ("DRIVE_TPDO1", "VelocityActual"),
    "motor_torque_nm": ("DRIVE_TPDO1", "TorqueActual"),
    "statusword": ("DRIVE_TPDO1", "Statusword"),
    "wire_speed_rpm": ("DRIVE_RPDO1", "TargetVelocity"),
    "wire_torque_nm": ("DRIVE_RPDO1", "TargetTorque"),
    "controlword": ("DRIVE_RPDO1", "Controlword"),
}
#: What a trace gives per period besides t_s: every wire column, in signals.csv's order.
_SIGNAL_COLUMNS = tuple(column for column in WIRE_COLUMNS if column != "t_s")
REPLAY_COLUMNS = ("t_s", "sync_counter", *_SIGNAL_COLUMNS)
TRACE_SUFFIXES = (".rec", ".log", ".asc", ".blf", ".mf4")


@dataclass(frozen=True)
class Replayed:
    """What a replay wrote: its periods (rows), the receive counters of the trace's frames, and the note on a
    can.rec whose last record a kill cut short (else None)."""

    rows: int
    rx: dict[str, int]
    note: str | None = None


def check_trace(log: Path) -> None:
    """A file the bench could have written as a trace (its suffix), and there: else a one-line BenchError."""
    if log.suffix.lower() not in TRACE_SUFFIXES:
        raise BenchError(f"{log}: not a CAN trace the bench writes (expected {', '.join(TRACE_SUFFIXES)})")
    if not log.is_file():
        raise BenchError(f"{log}: no such log file")


def replay(log: Path, out: Path, codec: Codec, units: BenchUnits) -> Replayed:
    """Decode ``log`` through ``codec`` (the same E2E checks as a run) into the CSV ``out``; a trace that
    cannot be read, or holds no SYNC, is a one-line BenchError naming its line (or frame) and leaves no CSV."""
    check_trace(log)
    inbox = Inbox(codec, [spec.name for spec in codec.messages])
    syncs = 0
    sync_id = codec.spec("SYNC").frame_id
    rows = 0
    t0: float | None = None
    pending: list[float] | None = None
    partial = out.with_name(
        f".{out.name}.part"
    )  # renamed to ``out`` at the end: a failed replay leaves no CSV
    recorder = SignalRecorder(partial, REPLAY_COLUMNS)
    reader = _TraceReader(log)
    try:
        for msg in reader:
            if msg.is_error_frame:
                continue
            t0 = msg.timestamp if t0 is None else t0
            if msg.arbitration_id == sync_id and pending is not None:
                recorder.append(_row(inbox, pending, units))
                rows += 1
            decoded = inbox.feed(msg, msg.timestamp)
            if decoded is not None and decoded.spec.name == "SYNC":
                syncs += 1
                counter = sync_counter(msg)
                pending = [msg.timestamp - t0, float(counter if counter is not None else syncs)]
        if pending is not None:
            recorder.append(_row(inbox, pending, units))
            rows += 1
        recorder.close()
        if rows == 0:
            raise BenchError(f"{log}: no SYNC frame in the trace, nothing to replay (not a bench trace?)")
        partial.replace(out)
    except (
        ValueError,
        IndexError,
        KeyError,
        EOFError,
        OSError,
        struct.error,
        zlib.error,
        can.CanError,
        BLFParseError,
    ) as error:
        if isinstance(error, UnicodeDecodeError):
            reason = f"not UTF-8 text (byte 0x{error.object[error.start]:02x} at column {error.start + 1})"
        else:
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BenchError(f"{reader.where()}: not a readable {log.suffix} trace: {reason}") from None
    finally:
        recorder.close()
        partial.unlink(missing_ok=True)
    return Replayed(rows, inbox.stats.as_dict(), reader.note)


class _TraceReader:
    """The frames of a trace file, and where reading it stopped (``where``): a text trace's line, decoded line by
    line (so a bad byte is named by its line), a BLF's frame count."""

    def __init__(self, log: Path) -> None:
        self.log = log
        self.line = 0
        self.frames = 0
        self.note: str | None = None

    def __iter__(self) -> Iterator[can.Message]:
        suffix = self.log.suffix.lower()
        if suffix == ".blf":
            with can.BLFReader(str(self.log)) as blf:
                for self.frames, msg in enumerate(blf, 1):
                    yield msg
            return
        if suffix in (".mf4", ".rec"):  # a run's MF4 or binary trace: in bench time as can.log has them
            frames: Iterator[can.Message]
            if suffix == ".rec":
                trace = read_trace(self.log)
                self.note, frames = trace.note, trace.messages("can0")
            else:
                frames = mf4_frames(self.log)
            for msg in frames:
                self.frames += 1
                yield msg
            return
        with self.log.open("rb") as raw:
            lines = self._decoded(raw)
            reader = can.ASCReader(lines) if suffix == ".asc" else can.CanutilsLogReader(lines)  # type: ignore[arg-type]
            yield from reader

    def _decoded(self, raw: Any) -> Iterator[str]:
        for self.line, data in enumerate(raw, 1):
            yield data.decode("utf-8")

    def where(self) -> str:
        if self.log.suffix.lower() in (".blf", ".mf4", ".rec"):
            return f"{self.log}, after frame {self.frames}" if self.frames else str(self.log)
        return f"{self.log}, line {self.line}" if self.line else str(self.log)


def _row(inbox: Inbox, head: list[float], units: BenchUnits) -> list[float]:
    row = list(head)
    for column in _SIGNAL_COLUMNS:
        name, signal_name = _DRIVE_SOURCES.get(column) or units.sources.get(column, ("", ""))
        sample = inbox.latest(name) if name else None
        if sample is not None and signal_name in sample.values:  # a station DBC may leave TargetTorque out
            row.append(units.value(name, signal_name, sample.values[signal_name]))
        else:  # as signals.csv writes it: no statusword yet is -1
            row.append(-1.0 if column == "statusword" else float("nan"))
    return row
