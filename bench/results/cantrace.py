"""The raw CAN trace as the loop records it: ``can.rec``, fixed 24-byte records with no header.

A run's frames cost the loop a tuple each (see :class:`~bench.results.recorder.TraceRecorder`); a block of
them becomes records here with one ``struct`` call and a few numpy operations. The layout (docs/results.md,
"The binary trace"), little-endian, one frame a record, in the order the bench traced them::

    t        float64   bench time (s)
    id       uint32    the CAN id with SocketCAN's flags: 0x80000000 extended, 0x40000000 remote,
                       0x20000000 error
    len      uint8     data bytes (a remote frame: the length it asks for)
    flags    uint8     0x01 received (else sent), 0x02 CAN FD, 0x04 bit-rate switch, 0x08 error state
                       indicator, 0x80 continuation (below)
    reserved uint16    0
    data     8 x uint8 the first 8 data bytes, zero after ``len``

A CAN FD frame with more than 8 bytes is followed by continuation records (flag 0x80, its stamp and id, length
0) whose 8 bytes each carry the rest of its payload; ``numpy.fromfile(path, RECORD)`` reads a file, and its
frames are the records without flag 0x80. A killed run leaves whole records up to its last block, perhaps a
record cut short at the end: :func:`read_trace` leaves that out with a note.
"""

from __future__ import annotations

import functools
import io
import itertools
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from bench.errors import BenchError

TRACE_NAME = "can.rec"
RECORD = np.dtype(
    [
        ("t", "<f8"),
        ("id", "<u4"),
        ("len", "u1"),
        ("flags", "u1"),
        ("reserved", "<u2"),
        ("data", "u1", (8,)),
    ]
)
EFF_FLAG, RTR_FLAG, ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
ID_MASK = 0x1FFFFFFF
RX, FD, BRS, ESI, CONTINUED = 0x01, 0x02, 0x04, 0x08, 0x80
#: One traced frame as the recorder keeps it until its block is packed: its message's timestamp, arbitration_id,
#: is_extended_id, is_remote_frame, is_error_frame, is_rx, is_fd, bitrate_switch, error_state_indicator, dlc, data
Frame = tuple[float, int, bool, bool, bool, bool, bool, bool, bool, int, bytes | bytearray]
#: :data:`Frame` as :func:`pack`'s ``struct`` call lays it out: the 9 data bytes are a length and 8 bytes
_STAGED = np.dtype(
    [
        ("t", "<f8"),
        ("id", "<u4"),
        ("ext", "?"),
        ("rtr", "?"),
        ("err", "?"),
        ("rx", "?"),
        ("fd", "?"),
        ("brs", "?"),
        ("esi", "?"),
        ("dlc", "u1"),
        ("len", "u1"),
        ("data", "u1", (8,)),
    ]
)


@functools.lru_cache(maxsize=4)
def _staging(count: int) -> struct.Struct:
    return struct.Struct("<" + "dI7?B9p" * count)


def pack(frames: Sequence[Frame]) -> np.ndarray:
    """A block of traced frames as records (with the continuation records of a long CAN FD payload)."""
    staged = np.frombuffer(_staging(len(frames)).pack(*itertools.chain.from_iterable(frames)), _STAGED)
    records = np.zeros(len(frames), RECORD)
    records["t"] = staged["t"]
    records["id"] = (
        (staged["id"] & ID_MASK)
        | (staged["ext"].astype(np.uint32) << 31)
        | (staged["rtr"].astype(np.uint32) << 30)
        | (staged["err"].astype(np.uint32) << 29)
    )
    records["len"] = np.where(staged["rtr"], staged["dlc"], staged["len"])
    records["flags"] = (
        staged["rx"].astype(np.uint8)
        | (staged["fd"].astype(np.uint8) << 1)
        | (staged["brs"].astype(np.uint8) << 2)
        | (staged["esi"].astype(np.uint8) << 3)
    )
    records["data"] = staged["data"]
    long = [i for i in np.flatnonzero(staged["fd"]).tolist() if len(frames[i][10]) > 8]
    return _with_continuations(records, {i: bytes(frames[i][10]) for i in long}) if long else records


def _with_continuations(records: np.ndarray, payloads: dict[int, bytes]) -> np.ndarray:
    """``records`` with each long CAN FD payload's continuation records after its frame."""
    pieces, start = [], 0
    for index, payload in sorted(payloads.items()):
        records["len"][index] = len(payload)
        rest = payload[8:]
        extra = np.zeros(-(-len(rest) // 8), RECORD)
        extra["t"], extra["id"], extra["flags"] = records["t"][index], records["id"][index], CONTINUED
        extra["data"] = np.frombuffer(rest.ljust(8 * len(extra), b"\0"), np.uint8).reshape(-1, 8)
        pieces += [records[start : index + 1], extra]
        start = index + 1
    return np.concatenate([*pieces, records[start:]])


def frame_count(records: np.ndarray) -> int:
    """The frames among ``records`` (continuation records are not frames)."""
    return int(np.count_nonzero(records["flags"] & CONTINUED == 0))


@dataclass(frozen=True)
class Trace:
    """A ``can.rec`` read back: its frames' records, the whole payload of each CAN FD frame longer than 8
    bytes (by its index in ``records``), and the note on a last record cut short (None: it ended cleanly)."""

    path: Path
    records: np.ndarray
    payloads: dict[int, bytes] = field(default_factory=dict)
    note: str | None = None

    def data(self, index: int) -> bytes:
        """The data bytes of frame ``index``."""
        if index in self.payloads:
            return self.payloads[index]
        record = self.records[index]
        return b"" if record["id"] & RTR_FLAG else record["data"][: record["len"]].tobytes()

    def message(self, index: int, channel: str, timestamp: float | None = None) -> can.Message:
        """Frame ``index`` as a python-can message on ``channel`` (stamped ``timestamp``, default its own)."""
        record = self.records[index]
        ident, flags = int(record["id"]), int(record["flags"])
        fd = bool(flags & FD)
        return can.Message(
            timestamp=float(record["t"]) if timestamp is None else timestamp,
            arbitration_id=ident & ID_MASK,
            is_extended_id=bool(ident & EFF_FLAG),
            is_remote_frame=bool(ident & RTR_FLAG),
            is_error_frame=bool(ident & ERR_FLAG),
            is_fd=fd,
            bitrate_switch=fd and bool(flags & BRS),
            error_state_indicator=fd and bool(flags & ESI),
            dlc=int(record["len"]),
            data=self.data(index),
            is_rx=bool(flags & RX),
            channel=channel,
            check=False,
        )

    def messages(self, channel: str) -> Iterator[can.Message]:
        """Every frame as python-can's reader gives it from the candump text: stamped to the microsecond."""
        for index, stamp in enumerate(text_stamps(self.records["t"]).tolist()):
            yield self.message(index, channel, stamp)


def read_trace(path: Path) -> Trace:
    """``path``'s frames; a last record (or a long CAN FD frame's continuation) cut short by a kill is left
    out with a note.

    :raises BenchError: one line naming the file and the first record that no recorder writes.
    """
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise BenchError(f"{path}: cannot read the trace ({error.strerror or error})") from None
    whole = len(raw) // RECORD.itemsize
    records = np.frombuffer(raw, RECORD, count=whole)
    cut = len(raw) - whole * RECORD.itemsize
    note = f"{path}: a last record cut short ({cut} of {RECORD.itemsize} bytes) left out" if cut else None
    _check(path, records)
    continued = records["flags"] & CONTINUED != 0
    if not continued.any() and not (records["len"] > 8).any():
        return Trace(path, records, {}, note)
    frames, payloads, index = [], {}, 0
    while index < len(records):
        record = records[index]
        if continued[index]:
            raise BenchError(f"{path}: record {index} continues no CAN FD frame (damaged trace)")
        frames.append(index)
        extra = -(-(int(record["len"]) - 8) // 8) if record["len"] > 8 else 0
        tail = records[index + 1 : index + 1 + extra]
        if len(tail) < extra:
            note = f"{path}: the last frame's payload cut short (record {index}) left out"
            frames.pop()
            break
        if extra and not (
            continued[index + 1 : index + 1 + extra].all() and (tail["t"] == record["t"]).all()
        ):
            raise BenchError(
                f"{path}: record {index}: its {extra} continuation records are missing (damaged trace)"
            )
        if extra:
            payload = record["data"].tobytes() + tail["data"].tobytes()
            payloads[len(frames) - 1] = payload[: record["len"]]
        index += 1 + extra
    return Trace(path, records[frames], payloads, note)


def _check(path: Path, records: np.ndarray) -> None:
    """A one-line BenchError at the first record no recorder writes."""
    flags, length = records["flags"], records["len"]
    used = np.where(records["id"] & RTR_FLAG != 0, 0, np.minimum(length, 8))
    past = (records["data"] != 0) & (np.arange(8) >= used[:, None])  # zero after the length
    bad = (
        (past.any(axis=1) & (flags & CONTINUED == 0))
        | (records["reserved"] != 0)
        | (flags & (0xFF & ~(RX | FD | BRS | ESI | CONTINUED)) != 0)
        | (length > 64)
        | ((flags & FD == 0) & (length > 8))
        | ~np.isfinite(records["t"])
    )
    if bad.any():
        index = int(np.argmax(bad))
        raise BenchError(
            f"{path}: record {index} is no trace record the bench writes "
            f"(bytes {index * RECORD.itemsize}..{(index + 1) * RECORD.itemsize - 1}; "
            f"not a {TRACE_NAME}, or damaged)"
        )


def text_stamps(stamps: np.ndarray) -> np.ndarray:
    """``float(f"{t:f}")`` for every stamp: the time a candump line gives back, to the microsecond.

    Rounding ``t * 1e6`` is exact but where it lies within rounding error of a half (or beyond 2**52); those
    few stamps take Python's own formatting, so every stamp is what the text would give, bit for bit.
    """
    scaled = stamps * 1e6
    whole = np.rint(scaled)
    near_half = (np.abs(np.abs(scaled - whole) - 0.5) <= np.abs(scaled) * 2.0**-50 + 1e-12) | (
        np.abs(scaled) >= 2.0**52
    )
    out: np.ndarray = whole / 1e6
    for index in np.flatnonzero(near_half):
        out[index] = float(f"{stamps[index]:f}")
    return out


def candump_lines(trace: Trace, channel: str) -> Iterator[str]:
    """The trace as candump -L lines, each :func:`candump_line` of the frame the recorder was given."""
    records = trace.records
    ident = records["id"].astype(np.uint64)
    kinds = (ident << np.uint64(2)) | (records["flags"] & (FD | RX)).astype(np.uint64)
    keys, which = np.unique(kinds, return_inverse=True)
    arounds = [_around_payload(int(key), channel) for key in keys.tolist()]
    octets = records["data"].tobytes().hex().upper()
    for index, (stamp, kind, length) in enumerate(
        zip(records["t"].tolist(), which.tolist(), records["len"].tolist(), strict=True)
    ):
        around = arounds[kind]
        if around is None:  # error, remote and FD frames: rare
            yield candump_line(trace.message(index, channel), channel)
        else:
            yield f"({stamp:f}){around[0]}{octets[16 * index : 16 * index + 2 * length]}{around[1]}"


def _around_payload(kind: int, channel: str) -> tuple[str, str] | None:
    """What :func:`candump_line` writes around a plain data frame's payload, for a record's id and flags
    (``id << 2 | fd | rx``); None for the other frames."""
    ident = kind >> 2
    if kind & FD or ident & (RTR_FLAG | ERR_FLAG):
        return None
    text = f"{ident & ID_MASK:08X}" if ident & EFF_FLAG else f"{ident & ID_MASK:03X}"
    return f" {channel} {text}#", f" {'R' if kind & RX else 'T'}\n"


def candump_line(msg: can.Message, channel: str) -> str:
    """One line as candump -L (and python-can's CanutilsLogWriter) writes it.

    An error frame keeps its classes and data as candump writes them (python-can's writer puts 0x080
    for every class; its reader still takes a bus error 0x080 back as an error frame).
    """
    if msg.is_error_frame:
        return f"({msg.timestamp:f}) {channel} {ERR_FLAG | msg.arbitration_id:08X}#{msg.data.hex().upper()}\n"
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    direction = "R" if msg.is_rx else "T"
    if msg.is_remote_frame:
        return f"({msg.timestamp:f}) {channel} {ident}#R {direction}\n"
    if msg.is_fd:
        flags = (1 if msg.bitrate_switch else 0) | (2 if msg.error_state_indicator else 0)
        return f"({msg.timestamp:f}) {channel} {ident}##{flags:X}{msg.data.hex().upper()} {direction}\n"
    return f"({msg.timestamp:f}) {channel} {ident}#{msg.data.hex().upper()} {direction}\n"


def read_candump(lines: Iterable[str]) -> Iterator[can.Message]:
    """candump lines as python-can's CanutilsLogReader reads them (its quirks too: error frame classes)."""
    yield from can.io.canutils.CanutilsLogReader(io.StringIO("".join(lines)))
