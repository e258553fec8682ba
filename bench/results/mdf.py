"""A run as one ASAM MDF4 file (``run.mf4``): the raw frames, the signals with their units, the DBC,
station and campaign attached.

Made when the run has ended, from the files already on disk (``signals.csv`` and the loop's binary trace
``can.rec``, or a ``can.log``), in the trace converter's process, so nothing of it sits on the control path
and a killed run keeps its files; the MF4 is written to ``run.mf4.part`` and renamed, so it is complete or
absent. The raw frames are ASAM bus-logging groups laid out as python-can's ``MF4Writer`` lays them out
(``CAN_DataFrame``, ``CAN_ErrorFrame``, ``CAN_RemoteFrame``, with ``Dir`` 0 received and 1 sent), so asammdf,
CANape and python-can's ``MF4Reader`` read them and ``MDF.extract_bus_logging`` decodes them with the attached
DBC.
Times are bench time (from the first SYNC, as in signals.csv), to the microsecond as can.log writes them; the
header holds the start.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from hashlib import md5
from pathlib import Path
from typing import Any

import can
import numpy as np

from bench.results.cantrace import (
    ERR_FLAG,
    FD,
    RTR_FLAG,
    RX,
    TRACE_NAME,
    Trace,
    candump_line,
    read_candump,
    read_trace,
    text_stamps,
)
from bench.results.recorder import read_signals, remember_mf4_signals
from bench.results.schema import column_unit

MF4_NAME = "run.mf4"
_ID_MASK = 0x1FFFFFFF
_GROUPS = ("CAN_DataFrame", "CAN_ErrorFrame", "CAN_RemoteFrame")


def _frame_dtype(group: str) -> np.dtype[Any]:
    """One bus-logging record, field for field as python-can's MF4Writer writes it."""
    fields: list[tuple[str, str] | tuple[str, str, tuple[int]]] = [
        (f"{group}.BusChannel", "<u1"),
        (f"{group}.ID", "<u4"),
        (f"{group}.IDE", "<u1"),
        (f"{group}.DLC", "<u1"),
        (f"{group}.DataLength", "<u1"),
    ]
    if group != "CAN_RemoteFrame":
        fields.append((f"{group}.DataBytes", "<u1", (64,)))
    fields.append((f"{group}.Dir", "<u1"))
    if group != "CAN_RemoteFrame":
        fields += [(f"{group}.EDL", "<u1"), (f"{group}.BRS", "<u1"), (f"{group}.ESI", "<u1")]
    return np.dtype(fields)


@dataclass
class _Frames:
    """The frames of one bus-logging group, collected as columns."""

    stamps: list[float] = field(default_factory=list)
    rows: list[tuple[int, int, int, int, bytes, int, int, int, int]] = field(default_factory=list)

    def add(self, stamp: float, row: tuple[int, int, int, int, bytes, int, int, int, int]) -> None:
        """One frame: (bus channel, id, IDE, DLC, data, Dir, EDL, BRS, ESI)."""
        self.stamps.append(stamp)
        self.rows.append(row)

    def records(self, group: str) -> np.ndarray:
        records = np.zeros(len(self.rows), dtype=_frame_dtype(group))
        if not self.rows:
            return records
        channel, ident, ide, dlc, data, direction, edl, brs, esi = zip(*self.rows, strict=True)
        records[f"{group}.BusChannel"] = channel
        records[f"{group}.ID"] = ident
        records[f"{group}.IDE"] = ide
        records[f"{group}.DLC"] = dlc
        records[f"{group}.Dir"] = direction
        records[f"{group}.DataLength"] = [len(octets) for octets in data]
        if group != "CAN_RemoteFrame":
            payload = records[f"{group}.DataBytes"]
            for index, octets in enumerate(data):
                if octets:
                    payload[index, : len(octets)] = np.frombuffer(octets, dtype=np.uint8)
            records[f"{group}.EDL"], records[f"{group}.BRS"], records[f"{group}.ESI"] = edl, brs, esi
        return records


def read_log_groups(log: Path) -> dict[str, _Frames]:
    """A candump ``can.log`` into the three bus-logging groups, every frame with its own stamp.

    Plain data frames (nearly all) are split here; error, remote and FD frames go through python-can's reader.
    """
    groups = {name: _Frames() for name in _GROUPS}
    data_frames = groups["CAN_DataFrame"]
    channels: dict[str, int] = {}
    with log.open(encoding="ascii") as lines:
        for line in lines:
            fields = line.split()
            if len(fields) == 4:
                stamp, channel, frame, direction = fields
                ident, _, data = frame.partition("#")
                if len(ident) == 3 and data[:1] not in ("#", "R", "r"):
                    octets = bytes.fromhex(data)
                    bus = channels.get(channel)
                    if bus is None:
                        bus = channels[channel] = can.util.channel2int(channel) or 0
                    received = direction in ("R", "r")
                    row = (bus, int(ident, 16), 0, len(octets), octets, 0 if received else 1, 0, 0, 0)
                    data_frames.add(float(stamp[1:-1]), row)
                    continue
            if fields:
                for msg in can.io.canutils.CanutilsLogReader(io.StringIO(line)):
                    _add_message(groups, msg)
    return groups


def trace_groups(trace: Trace, channel: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """A ``can.rec`` as the three bus-logging groups (stamps, records), exactly as :func:`read_log_groups`
    reads the can.log made from it, the plain data frames without Python per frame.

    The stamps are the candump text's, to the microsecond; error, remote and FD frames (rare) go through
    their candump line and python-can's reader, as a can.log's do.
    """
    records = trace.records
    ident, flags = records["id"], records["flags"]
    stamps = text_stamps(records["t"])
    rare = np.flatnonzero((ident & (RTR_FLAG | ERR_FLAG) != 0) | (flags & FD != 0))
    others = {name: _Frames() for name in _GROUPS}
    placed: dict[str, list[int]] = {name: [] for name in _GROUPS}
    for index in rare.tolist():
        line = candump_line(trace.message(index, channel), channel)
        for msg in read_candump([line]):
            placed[_add_message(others, msg)].append(index)
    plain = np.ones(len(records), dtype=bool)
    plain[rare] = False
    groups = {}
    for name in _GROUPS:
        rows = np.flatnonzero(plain) if name == "CAN_DataFrame" else np.zeros(0, dtype=np.int64)
        extra = np.asarray(placed[name], dtype=np.int64)
        order = np.concatenate([rows, extra])
        group = np.zeros(len(order), dtype=_frame_dtype(name))
        group_stamps = stamps[order]
        if len(rows):
            chosen, head = records[rows], group[: len(rows)]
            head[f"{name}.BusChannel"] = can.util.channel2int(channel) or 0
            head[f"{name}.ID"] = chosen["id"] & _ID_MASK
            head[f"{name}.IDE"] = chosen["id"] >> 31
            head[f"{name}.DLC"] = head[f"{name}.DataLength"] = chosen["len"]
            payload = chosen["data"] * (np.arange(8) < chosen["len"][:, None])  # zero after the length
            head[f"{name}.DataBytes"][:, :8] = payload
            head[f"{name}.Dir"] = 1 - (chosen["flags"] & RX)
        if len(extra):
            group[len(rows) :] = others[name].records(name)
            group_stamps[len(rows) :] = others[name].stamps
            sort = np.argsort(order, kind="stable")  # the file's order, as a can.log read keeps it
            group, group_stamps = group[sort], group_stamps[sort]
        groups[name] = (group_stamps, group)
    return groups


def _add_message(groups: dict[str, _Frames], msg: can.Message) -> str:
    """A frame python-can read (error, remote, FD) into its group as MF4Writer would put it; the group."""
    channel = can.util.channel2int(msg.channel) or 0
    direction = 0 if msg.is_rx else 1
    ide = int(msg.is_extended_id)
    if msg.is_error_frame:
        row = (channel, msg.arbitration_id & _ID_MASK, ide, msg.dlc, bytes(msg.data), direction, 0, 0, 0)
        groups["CAN_ErrorFrame"].add(msg.timestamp, row)
        return "CAN_ErrorFrame"
    if msg.is_remote_frame:
        groups["CAN_RemoteFrame"].add(
            msg.timestamp, (channel, msg.arbitration_id, ide, msg.dlc, b"", direction, 0, 0, 0)
        )
        return "CAN_RemoteFrame"
    fd = (1, int(msg.bitrate_switch), int(msg.error_state_indicator)) if msg.is_fd else (0, 0, 0)
    dlc = can.util.len2dlc(msg.dlc) if msg.is_fd else msg.dlc
    row = (channel, msg.arbitration_id, ide, dlc, bytes(msg.data), direction, *fd)
    groups["CAN_DataFrame"].add(msg.timestamp, row)
    return "CAN_DataFrame"


@dataclass(frozen=True)
class Attachment:
    """A file embedded in the MF4: its name there and its bytes."""

    name: str
    data: bytes


def run_meta(run_dir: Path) -> dict[str, Any]:
    """The run's meta.json, or nothing for a trace recorded outside a campaign."""
    path = run_dir / "meta.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def run_channel(run_dir: Path) -> str:
    """The candump channel name the run's bus had (``can0`` when meta.json does not say)."""
    channel = run_meta(run_dir).get("station", {}).get("bus", {}).get("channel")
    return str(channel) if channel else "can0"


def run_attachments(run_dir: Path) -> list[Attachment]:
    """What a run's MF4 carries besides data, from its meta.json: the DBC files, the station as the run
    used it (``station.json``) and its file, the campaign file. A file that is gone is left out."""
    meta = run_meta(run_dir)
    files = [Path(entry["path"]) for entry in meta.get("dbc", {}).get("files", [])]
    station = meta.get("station", {})
    if station.get("source"):
        files.append(Path(station["source"]))
    if meta.get("campaign_file"):
        files.append(Path(meta["campaign_file"]))
    attached = [Attachment(path.name, path.read_bytes()) for path in files if path.is_file()]
    attached.append(Attachment("station.json", json.dumps(station, indent=1).encode()))
    return attached


def write_run_mf4(
    run_dir: Path, trace: Path | None = None, target: Path | None = None, channel: str | None = None
) -> Path:
    """``run_dir``'s ``run.mf4`` (or ``target``) from its signals.csv, raw trace and meta.json: the trace is
    ``trace`` (a can.rec on ``channel``, default the run's, or a can.log), else the run's can.rec or can.log.

    Written to ``<target>.part`` and renamed: an interrupted write leaves no MF4, never half of one.
    """
    from asammdf import MDF, Signal
    from asammdf.blocks.v4_blocks import SourceInformation
    from asammdf.blocks.v4_constants import BUS_TYPE_CAN, SOURCE_BUS

    target = target or run_dir / MF4_NAME
    if trace is None:
        trace = run_dir / TRACE_NAME if (run_dir / TRACE_NAME).is_file() else run_dir / "can.log"
    attachments = run_attachments(run_dir)
    dbc = next((item for item in attachments if item.name.lower().endswith(".dbc")), None)
    mdf = MDF(version="4.10")
    meta = run_meta(run_dir)
    if meta.get("start_time"):
        mdf.header.start_time = datetime.fromisoformat(meta["start_time"])
    mdf.header.comment = (
        f"rudder-bench run: campaign {meta.get('campaign', '')}, test {meta.get('test', {}).get('name', '')}"
    )
    for item in attachments:
        mdf.attach(item.data, item.name, hash_sum=md5(item.data).digest(), compression=True)
    source = SourceInformation(source_type=SOURCE_BUS, bus_type=BUS_TYPE_CAN)
    if trace.is_file():
        if trace.suffix == ".rec":
            groups = trace_groups(read_trace(trace), channel or run_channel(run_dir))
        else:
            groups = {
                name: (np.asarray(frames.stamps, dtype="<f8"), frames.records(name))
                for name, frames in read_log_groups(trace).items()
            }
        for group, (stamps, records) in groups.items():
            mdf.append(
                Signal(
                    name=group,
                    samples=records,
                    timestamps=stamps,
                    attachment=(dbc.data, Path(dbc.name), md5(dbc.data).digest()) if dbc else None,
                    source=source,
                )
            )
    csv = run_dir / "signals.csv"
    signals = read_signals(csv) if csv.is_file() else {}
    has_rows = "t_s" in signals and len(signals["t_s"]) > 0  # else no signals group
    if has_rows:
        stamps = signals["t_s"]
        mdf.append(
            [Signal(column, stamps, unit=column_unit(name), name=name) for name, column in signals.items()],
            acq_name="signals",
            comment="signals.csv: one row per control period, bench time",
        )
    partial = target.with_name(target.name + ".part")
    try:
        with partial.open("wb") as file:
            mdf.save(file, compression=2)  # transposition + deflate: the smallest
        os.replace(partial, target)
    finally:
        mdf.close()
        partial.unlink(missing_ok=True)
    if has_rows:
        remember_mf4_signals(target, signals)
    return target


def mf4_frames(path: Path, channel: str = "can0") -> Iterator[can.Message]:
    """The frames of an MF4's bus-logging groups in time order, stamped in the file's own time (bench
    time for a run's ``run.mf4``: python-can's MF4Reader adds the header's start date instead); bus
    channel 0 is named ``channel`` (the station's), others ``canN``."""
    from asammdf import MDF

    with MDF(str(path)) as mdf:
        frames: list[can.Message] = []
        for kind in _GROUPS:
            for group, _ in mdf.channels_db.get(kind, ()):
                record = mdf.get(kind, group, raw=True)
                frames.extend(_messages(kind, record.samples, record.timestamps, channel))
    frames.sort(key=lambda msg: msg.timestamp)  # stable: frames of one stamp keep their group's order
    yield from frames


def _messages(kind: str, samples: np.ndarray, stamps: np.ndarray, name: str) -> Iterator[can.Message]:
    def column(name: str) -> np.ndarray:
        return samples[f"{kind}.{name}"]

    ident, ide, dlc, direction = column("ID"), column("IDE"), column("DLC"), column("Dir")
    length, channel = column("DataLength"), column("BusChannel")
    payload = column("DataBytes") if kind != "CAN_RemoteFrame" else None
    edl = column("EDL") if kind != "CAN_RemoteFrame" else None
    for i in range(len(samples)):
        fd = bool(edl[i]) if edl is not None else False
        data = bytes(payload[i, : length[i]]) if payload is not None else b""
        yield can.Message(
            timestamp=float(stamps[i]),
            arbitration_id=int(ident[i]),
            is_extended_id=bool(ide[i]),
            is_remote_frame=kind == "CAN_RemoteFrame",
            is_error_frame=kind == "CAN_ErrorFrame",
            is_fd=fd,
            bitrate_switch=fd and bool(column("BRS")[i]),
            error_state_indicator=fd and bool(column("ESI")[i]),
            dlc=int(dlc[i]) if kind == "CAN_RemoteFrame" else len(data),
            data=data,
            is_rx=not direction[i],
            channel=name if not channel[i] else f"can{int(channel[i])}",
            check=False,
        )
