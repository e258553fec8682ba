"""The codec: loads the DBC once and is the only module that imports cantools.

cantools parses and validates the DBC; from its signal definitions this module builds a flat
shift-and-mask codec (about 1-2 µs a frame instead of 5-10 µs through cantools on every call), with
the DBC's ranges enforced on encode (strict), the E2E counter and CRC filled in on encode and
checked on decode. ``tests/test_protocol.py`` checks it against cantools bit for bit.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can
import cantools

from dbc import DBC_PATH
from drivers.crc import e2e_crc
from drivers.errors import FrameRejected, ProtocolError

COUNTER: Final = "COUNTER"
CRC: Final = "CRC"
COUNTER_MODULO: Final = 16

#: Messages and signals that other tools rely on; a DBC without them is refused at start.
REQUIRED_SIGNALS: Final[Mapping[str, tuple[str, ...]]] = {
    "NMT": ("NmtCommand", "NmtNodeId"),
    "SYNC": ("SyncCounter",),
    "DRIVE_CMD": ("Controlword", "ModeOfOperation", "TargetVelocity", "TargetTorque", COUNTER, CRC),
    "DRIVE_STATUS": ("Statusword", "ModeDisplay", "VelocityActual", "TorqueActual", COUNTER, CRC),
    "DRIVE_STATUS2": ("ErrorCode", COUNTER, CRC),
    "ENCODER_ANGLE": ("Angle", COUNTER, CRC),
    "PMETER_POWER": ("Voltage", "Current", "Power", COUNTER, CRC),
    "PMETER_ENERGY": ("Energy", COUNTER, CRC),
    "PRESSURE": ("P1", "P2", COUNTER, CRC),
    "HEARTBEAT_1": ("NmtState",),
    "HEARTBEAT_2": ("NmtState",),
    "HEARTBEAT_3": ("NmtState",),
    "HEARTBEAT_4": ("NmtState",),
}

_SEND_TYPES: Final = ("Cyclic", "OnSync", "OnEvent")


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One signal's layout (little-endian bit numbering) and its physical range from the DBC."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    integer: bool  # scale 1, offset 0: decoded as int

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """Everything the bus layer needs to know about one message, taken from the DBC."""

    name: str
    frame_id: int
    dlc: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time_s: float | None
    send_type: str  # Cyclic | OnSync | OnEvent
    data_id: int | None  # set for E2E-protected messages
    signals: tuple[SignalSpec, ...]
    comment: str

    @property
    def protected(self) -> bool:
        return self.data_id is not None

    def signal(self, name: str) -> SignalSpec:
        for spec in self.signals:
            if spec.name == name:
                return spec
        raise ProtocolError(f"message {self.name} has no signal {name!r}")


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded frame: the message spec, its physical values, the counter (or None) and the time stamp."""

    spec: MessageSpec
    values: dict[str, float]
    counter: int | None
    timestamp: float


class Codec:
    """Encode and decode every message of the DBC, with strict ranges and E2E protection.

    :param dbc_path: the DBC to load (default: the project's own).
    :param required: messages and signals that must exist; a missing one raises :class:`ProtocolError`.
    :raises ProtocolError: when the DBC cannot be parsed or lacks a required message or signal.
    """

    def __init__(
        self, dbc_path: Path | str = DBC_PATH, required: Mapping[str, Iterable[str]] = REQUIRED_SIGNALS
    ) -> None:
        self.path = Path(dbc_path)
        try:
            db = cantools.database.load_file(str(self.path), strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError, cantools.database.Error) as error:
            raise ProtocolError(f"{self.path}: cannot load the DBC: {error}") from error
        self.database = db
        self._by_name: dict[str, MessageSpec] = {}
        self._by_id: dict[int, MessageSpec] = {}
        for message in db.messages:
            spec = _message_spec(message)
            self._by_name[spec.name] = spec
            self._by_id[spec.frame_id] = spec
        self._check_required(required)
        self.node_ids: dict[str, int] = {
            node.name: int(node.dbc.attributes["NodeId"].value)
            for node in db.nodes
            if node.dbc is not None and "NodeId" in node.dbc.attributes
        }

    def _check_required(self, required: Mapping[str, Iterable[str]]) -> None:
        for name, signals in required.items():
            spec = self._by_name.get(name)
            if spec is None:
                raise ProtocolError(f"{self.path}: required message {name} is missing")
            have = {s.name for s in spec.signals}
            for signal in signals:
                if signal not in have:
                    raise ProtocolError(f"{self.path}: message {name} lacks required signal {signal}")
            if COUNTER in signals and spec.data_id is None:
                raise ProtocolError(f"{self.path}: protected message {name} has no DataID attribute")
            if CRC in signals and spec.signal(CRC).start != 8 * (spec.dlc - 1):
                raise ProtocolError(f"{self.path}: {name}.CRC must fill the last byte")

    # -- lookups -------------------------------------------------------------------------------
    @property
    def messages(self) -> tuple[MessageSpec, ...]:
        return tuple(self._by_name.values())

    def spec(self, name: str) -> MessageSpec:
        try:
            return self._by_name[name]
        except KeyError:
            raise ProtocolError(f"no message {name!r} in {self.path.name}") from None

    def spec_by_id(self, frame_id: int) -> MessageSpec | None:
        return self._by_id.get(frame_id)

    def sent_by(self, node: str) -> tuple[MessageSpec, ...]:
        """Messages whose DBC senders include ``node`` (the cantools Tester's ``dut_name`` idea)."""
        return tuple(spec for spec in self._by_name.values() if node in spec.senders)

    def ids_sent_by(self, node: str) -> frozenset[int]:
        return frozenset(spec.frame_id for spec in self.sent_by(node))

    # -- encode --------------------------------------------------------------------------------
    def encode(
        self, name: str, values: Mapping[str, float], counter: int | None = None, timestamp: float = 0.0
    ) -> can.Message:
        """Build the frame for ``name``; protected messages get ``counter`` and a fresh CRC.

        Every signal except COUNTER and CRC must be given and lie inside its DBC range.

        :raises ProtocolError: unknown message, missing or unknown signal, value out of range.
        """
        spec = self.spec(name)
        return can.Message(
            arbitration_id=spec.frame_id,
            is_extended_id=False,
            dlc=spec.dlc,
            data=self.encode_payload(spec, values, counter),
            timestamp=timestamp,
            check=False,
        )

    def encode_payload(self, spec: MessageSpec, values: Mapping[str, float], counter: int | None) -> bytes:
        word = 0
        given = len(values)
        for sig in spec.signals:
            if sig.name == CRC:
                continue
            if sig.name == COUNTER:
                if counter is None:
                    raise ProtocolError(f"{spec.name}: protected message needs a counter")
                raw = counter % COUNTER_MODULO
                if COUNTER in values:
                    given -= 1
            else:
                try:
                    value = values[sig.name]
                except KeyError:
                    raise ProtocolError(f"{spec.name}: signal {sig.name} is required") from None
                raw = _to_raw(spec, sig, value)
            word |= (raw & sig.mask) << sig.start
        used = sum(1 for s in spec.signals if s.name not in (COUNTER, CRC))
        if given > used + (CRC in values):
            unknown = sorted(set(values) - {s.name for s in spec.signals})
            raise ProtocolError(f"{spec.name}: unknown signal(s) {unknown}")
        data = bytearray(word.to_bytes(spec.dlc, "little"))
        if spec.data_id is not None:
            data[-1] = e2e_crc(spec.data_id, data[:-1])
        return bytes(data)

    # -- decode --------------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Decoded:
        """Decode a received frame after checking its DLC and (for protected messages) its CRC.

        :raises ProtocolError: unknown frame id, or an extended/remote/error frame.
        :raises FrameRejected: wrong DLC or wrong CRC (``reason`` says which).
        """
        spec = self._by_id.get(msg.arbitration_id)
        if spec is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            raise ProtocolError(f"unknown frame 0x{msg.arbitration_id:X}")
        data = msg.data
        if len(data) != spec.dlc:
            raise FrameRejected(spec.name, "dlc", f"expected {spec.dlc} bytes, got {len(data)}")
        if spec.data_id is not None:
            expected = e2e_crc(spec.data_id, data[:-1])
            if data[-1] != expected:
                raise FrameRejected(spec.name, "crc", f"got 0x{data[-1]:02X}, expected 0x{expected:02X}")
        word = int.from_bytes(data, "little")
        values: dict[str, float] = {}
        counter = None
        for sig in spec.signals:
            raw = (word >> sig.start) & sig.mask
            if sig.signed and raw >> (sig.length - 1):
                raw -= 1 << sig.length
            if sig.integer:
                values[sig.name] = raw
            else:
                values[sig.name] = raw * sig.scale + sig.offset
            if sig.name == COUNTER:
                counter = raw
        return Decoded(spec, values, counter, msg.timestamp)


class CounterCheck:
    """Receiver-side alive-counter supervision, one state per frame id.

    A step of 1 is normal; a step of 2..``max_step`` is explained by lost frames (counted); a step
    of 0 (repeated) or beyond ``max_step`` is rejected, and the receiver re-synchronises on it so
    that one bad frame costs one frame.
    """

    def __init__(self, max_step: int = 3) -> None:
        self.max_step = max_step
        self._last: dict[int, int] = {}
        self.lost_frames = 0

    def reset(self) -> None:
        self._last.clear()

    def check(self, decoded: Decoded) -> None:
        """:raises FrameRejected: (reason ``counter``) for a repeated or implausibly skipped counter."""
        if decoded.counter is None:
            return
        frame_id = decoded.spec.frame_id
        last = self._last.get(frame_id)
        self._last[frame_id] = decoded.counter
        if last is None:
            return
        step = (decoded.counter - last) % COUNTER_MODULO
        if step == 0:
            raise FrameRejected(decoded.spec.name, "counter", f"repeated counter {decoded.counter}")
        if step > self.max_step:
            raise FrameRejected(decoded.spec.name, "counter", f"counter jumped {last} -> {decoded.counter}")
        self.lost_frames += step - 1


def _to_raw(spec: MessageSpec, sig: SignalSpec, value: float) -> int:
    if not (sig.minimum <= value <= sig.maximum):  # also rejects NaN
        raise ProtocolError(
            f"{spec.name}.{sig.name} = {value!r} {sig.unit} is outside [{sig.minimum}, {sig.maximum}]"
        )
    raw = round((value - sig.offset) / sig.scale)
    low = -(1 << (sig.length - 1)) if sig.signed else 0
    high = (1 << (sig.length - 1)) - 1 if sig.signed else (1 << sig.length) - 1
    return min(max(raw, low), high)


def _message_spec(message: cantools.database.can.Message) -> MessageSpec:
    attributes = message.dbc.attributes if message.dbc is not None else {}
    send_type = _SEND_TYPES[int(attributes["GenMsgSendType"].value)] if "GenMsgSendType" in attributes else "Cyclic"
    data_id = int(attributes["DataID"].value) if "DataID" in attributes else None
    signals = []
    for signal in message.signals:
        if signal.byte_order != "little_endian" or signal.multiplexer_ids:
            raise ProtocolError(f"{message.name}.{signal.name}: only plain little-endian signals are supported")
        scale, offset = float(signal.scale), float(signal.offset)
        raw_min = -(1 << (signal.length - 1)) if signal.is_signed else 0
        raw_max = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
        minimum = float(signal.minimum) if signal.minimum is not None else raw_min * scale + offset
        maximum = float(signal.maximum) if signal.maximum is not None else raw_max * scale + offset
        signals.append(
            SignalSpec(
                name=signal.name,
                start=signal.start,
                length=signal.length,
                signed=signal.is_signed,
                scale=scale,
                offset=offset,
                minimum=minimum,
                maximum=maximum,
                unit=signal.unit or "",
                integer=scale == 1.0 and offset == 0.0,
            )
        )
    return MessageSpec(
        name=message.name,
        frame_id=message.frame_id,
        dlc=message.length,
        senders=tuple(message.senders),
        receivers=tuple(sorted({r for s in message.signals for r in s.receivers})),
        cycle_time_s=message.cycle_time / 1000.0 if message.cycle_time else None,
        send_type=send_type,
        data_id=data_id if data_id else None,
        signals=tuple(signals),
        comment=message.comment or "",
    )
