"""Emulated CANopen devices: canopen ``LocalNode``\\ s built from the shipped EDS files, driven by emulator time.

canopen supplies what it does well and without threads: the object dictionary (EDS parsing), the
SDO server and the EMCY frame. What canopen would run on threads with wall-clock timers (heartbeat,
PDO transmission) would make lock-step runs unrepeatable, so this module does it from explicit
``handle(msg, now)`` and ``tick(now)`` calls on the emulator's one thread: NMT states, boot-up,
heartbeats per 0x1017, SYNC (DLC 0, or counted per 0x1019), RPDOs and TPDOs packed from the
device's *current* mapping, the CiA 301 mapping rules with their real SDO abort codes, and
communication-loss supervision exactly as configured (0x1016 consumer heartbeat, 0x1400 sub 5
RPDO deadline, node guarding answered and life guarding per 0x100C/0x100D), reported to the owner with the 0x6007 reaction. Nothing is hard-wired: a device
whose master configured no supervision supervises nothing.

Object values live in the ``LocalNode``'s data store as the raw little-endian bytes CANopen puts
on the wire, so packing a TPDO is a ``join`` of byte strings and applying an RPDO is slicing.
Mapped objects must be byte-sized and mapped whole (every object in the shipped EDS files is).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can
import canopen
from canopen.objectdictionary import INTEGER_TYPES, NUMBER_TYPES, UNICODE_STRING, VISIBLE_STRING, ODVariable
from canopen.objectdictionary import SIGNED_TYPES as SIGNED
from canopen.sdo.exceptions import SdoAbortedError

from drivers.devices import EDS_DIR, DeviceConfig, EdsError, eds_path, object_dictionary
from drivers.transport import data_frame
from plant_emulator.lss import LSS_REQUEST, LSS_RESPONSE, UNCONFIGURED, LssSlave

#: a number object's sub-indices in the store, its struct pack, whether it is an integer, and its range:
#: resolved once per object dictionary, as the process data is set every period (see EmulatedDevice.put)
_Packer = tuple[dict[int, bytes], Callable[[float], bytes], bool, float, float]

# NMT states (heartbeat byte) and commands, CiA 301
INITIALISING: Final = 0
STOPPED: Final = 4
OPERATIONAL: Final = 5
PRE_OPERATIONAL: Final = 127
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 1, 2, 128, 129, 130

# SDO abort codes, CiA 301
ABORT_COMMAND: Final = 0x05040001  # client/server command specifier not valid or unknown
ABORT_NO_OBJECT: Final = 0x06020000
ABORT_NOT_MAPPABLE: Final = 0x06040041
ABORT_MAP_TOO_LONG: Final = 0x06040042
ABORT_INCOMPATIBLE: Final = 0x06040043
ABORT_INVALID_VALUE: Final = 0x06090030
ABORT_DEVICE_STATE: Final = 0x08000022

# EMCY error codes, CiA 301
EMCY_HEARTBEAT: Final = 0x8130
EMCY_PDO_TOO_SHORT: Final = 0x8210
EMCY_PDO_TOO_LONG: Final = 0x8220
EMCY_SYNC_LENGTH: Final = 0x8240
EMCY_RPDO_TIMEOUT: Final = 0x8250
#: 0x1001 error register: generic error (bit 0) + communication error (bit 4)
REGISTER_COMMUNICATION: Final = 0x11

#: What a device without 0x6007 does on a communication loss: faults (the default its manual documents)
DEFAULT_REACTION: Final = 1
#: Node guarding (CiA 301): the answer to a remote frame on 0x700 + node is its NMT state with this toggle bit
GUARD_TOGGLE: Final = 0x80
PDO_INVALID: Final = 0x80000000
_EPS: Final = 1e-9
#: CiA 301 restricted CAN-IDs: a PDO may not use them
_RESTRICTED: Final = (
    (0x000, 0x07F),
    (0x101, 0x180),
    (0x581, 0x5FF),
    (0x601, 0x67F),
    (0x6E0, 0x6FF),
    (0x701, 0x7FF),
)

CommLossHandler = Callable[
    [int, int], None
]  # (EMCY code, 0x6007 reaction: 0 none, 1 fault, 2 disable voltage, 3 quick stop)
NmtHandler = Callable[[int], None]  # NMT command the device obeyed (1, 2, 128, 129, 130)


#: Communication-area objects that belong to the application: the error register and its history survive
#: reset-communication and a new node ID.
_APPLICATION_COMMS: Final = (0x1001, 0x1003)


class _FrameNetwork(canopen.Network):
    """A canopen Network without a bus: every frame canopen sends (SDO answers, EMCY) goes to ``transmit``.

    ``send_message`` is canopen's documented hook for a custom backend; no Notifier, no threads.
    """

    def __init__(self, transmit: Callable[[can.Message], None], clock: Callable[[], float]) -> None:
        super().__init__()
        self._transmit = transmit
        self._clock = clock

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._transmit(
            can.Message(
                arbitration_id=can_id,
                data=bytes(data),
                is_extended_id=False,
                is_remote_frame=remote,
                timestamp=self._clock(),
            )
        )


@dataclass(slots=True)  # read and written every period
class _Rpdo:
    number: int
    config: tuple[
        int, ...
    ]  # (cob_id, transmission, event timer, *mapping entries): state survives an unchanged config
    sync: bool  # transmission 0..240: takes effect at the next SYNC
    deadline_s: float  # 0x1400 sub 5 event timer; 0 = not monitored
    length: int
    slices: list[tuple[dict[int, bytes], int, int, int]]  # (store of the index, sub, start, end)
    pending: bytes | None = None
    last_rx: float | None = None  # deadline monitoring starts with the first RPDO
    timed_out: bool = False


@dataclass(slots=True)
class _Tpdo:
    number: int
    config: tuple[int, ...]
    cob_id: int
    transmission: int
    inhibit_s: float
    event_timer_s: float
    sync_start: int
    sources: list[tuple[dict[int, bytes], int]]
    syncs: int = 0
    started: bool = False
    next_due: float = 0.0
    last_sent: bytes | None = None
    last_time: float = float("-inf")


@dataclass(slots=True)
class _Consumer:
    timeout_s: float
    last_rx: float | None = None  # monitoring starts with the first heartbeat (CiA 301)
    timed_out: bool = False


class EmulatedDevice:
    """One CANopen device of the emulator, as a canopen ``LocalNode`` from an EDS.

    The owner (the emulator) calls ``boot(now)`` once, then ``handle(msg, now)`` for every frame
    and ``tick(now)`` whenever its clock moves; it reads commands with ``get`` and publishes
    process values with ``set``. ``on_comm_loss(code, reaction)`` is called when a configured
    supervision fires (0x603F and 0x1001 are already set, the EMCY is already sent);
    ``on_nmt(command)`` after each NMT command the device obeyed (a reset node is the owner's
    cue to reset its application state). ``power_on`` values replace EDS defaults at every reset; ``fallback``
    values stand in where the EDS gives none (a vendor EDS leaves the identity to the device it describes).
    """

    def __init__(
        self,
        eds: Path,
        node_id: int,
        transmit: Callable[[can.Message], None],
        *,
        on_comm_loss: CommLossHandler | None = None,
        on_nmt: NmtHandler | None = None,
        power_on: Mapping[tuple[int, int], int | str] | None = None,
        fallback: Mapping[tuple[int, int], int] | None = None,
    ) -> None:
        self.eds = eds
        self.network = _FrameNetwork(transmit, lambda: self._now)
        self._attach(node_id)
        self.lss = LssSlave(self._lss_address, node_id)  # CiA 305: node ID and bit timing by an LSS master
        self.on_comm_loss = on_comm_loss
        self.on_nmt = on_nmt
        self._power_on = dict(power_on or {})
        self._fallback = dict(fallback or {})
        self._transmit = transmit
        self._now = 0.0
        self.state = INITIALISING
        self._pdo_comms = sorted(i for i in self._store if 0x1400 <= i < 0x1600 or 0x1800 <= i < 0x1A00)
        self._set_pdos([], [])
        self._consumers: dict[int, _Consumer] = {}
        self._routes: dict[int, Callable[[can.Message, float], None]] = {}
        self._sync_cob = 0x80
        self._sync_counted = False
        self._last_sync = float("-inf")
        self._sync_counter = 0
        self._heartbeat_s = 0.0
        self._next_heartbeat = 0.0
        self._sync_window_s = 0.0
        self._reported: set[int] = set()  # EMCY codes of persisting errors, sent once
        self._guard_toggle = 0
        self._guarded_at: float | None = None  # life guarding starts with the first guard request (CiA 301)
        self._life_lost = False
        self._dirty = True
        self._reset_values(0x0000, 0xFFFF)

    def _attach(self, node_id: int) -> None:
        """A canopen LocalNode at ``node_id`` (its EDS's ``$NODEID`` values for that ID) with an empty store."""
        self.node_id = node_id
        self.node = canopen.LocalNode(node_id, object_dictionary(self.eds, node_id))
        self.node.associate_network(self.network)
        # canopen's NmtSlave starts a threaded wall-clock heartbeat when 0x1017 is written; heartbeats come from tick().
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]  # canopen 2.4 leaves it unannotated
        self._store = self.node.data_store
        self._vars: dict[tuple[int, int], ODVariable] = {}
        self._packers: dict[tuple[int, int], _Packer] = {}
        # every object's sub-indices in the store and whether it is signed (get: several reads a period)
        self._ints: dict[tuple[int, int], tuple[dict[int, bytes], bool]] = {}
        for obj in self.node.object_dictionary.values():
            for var in (obj,) if isinstance(obj, ODVariable) else obj.values():
                self._vars[(var.index, var.subindex)] = var
                self._ints[(var.index, var.subindex)] = (
                    self._store.setdefault(var.index, {}),
                    var.data_type in SIGNED,
                )
                if var.data_type in NUMBER_TYPES and var.data_type in ODVariable.STRUCT_TYPES:
                    self._packers[(var.index, var.subindex)] = (
                        self._store[var.index],
                        ODVariable.STRUCT_TYPES[var.data_type].pack,
                        var.data_type in INTEGER_TYPES,
                        -math.inf if var.min is None else var.min,
                        math.inf if var.max is None else var.max,
                    )

    def _readdress(self, node_id: int) -> None:
        """The LSS-configured node ID takes effect: communication objects anew for it, application values kept."""
        kept = {
            index: dict(subs)
            for index, subs in self._store.items()
            if not 0x1000 <= index < 0x2000 or index in _APPLICATION_COMMS
        }
        self._attach(node_id)
        for index, subs in kept.items():
            self._store[index].update(subs)
        self._reset_values(0x1000, 0x1FFF, keep=_APPLICATION_COMMS)

    def _lss_address(self) -> tuple[int, int, int, int]:
        """The 128-bit LSS address: 0x1018 vendor, product, revision, serial as the device has them now."""
        vendor, product, revision, serial = (self._u(0x1018, sub) for sub in range(1, 5))
        return vendor, product, revision, serial

    # ---- the owner's interface ------------------------------------------------------------------
    def get(self, index: int, sub: int = 0) -> int:
        """The current value of an integer object."""
        subs, signed = self._ints[(index, sub)]
        return int.from_bytes(subs[sub], "little", signed=signed)

    def text(self, index: int, sub: int = 0) -> str:
        """The current value of a VISIBLE_STRING object."""
        return self._store[index][sub].decode("utf-8", "replace")

    def set(self, index: int, value: float | str, sub: int = 0) -> None:
        """Publish a value (process data, error code...): what the next TPDO or SDO upload carries.

        :raises KeyError: the device has no such object.
        """
        if (index, sub) not in self._vars:
            raise KeyError((index, sub))
        self.put(index, value, sub)

    def has(self, index: int, sub: int = 0) -> bool:
        return (index, sub) in self._vars

    def get_or(self, index: int, sub: int = 0, default: int = 0) -> int:
        """``get`` of an object a vendor's device may lack (then ``default``)."""
        held = self._ints.get((index, sub))
        return default if held is None else int.from_bytes(held[0][sub], "little", signed=held[1])

    def put(self, index: int, value: float | str, sub: int = 0) -> None:
        """``set`` of an object a vendor's device may lack (then nothing to publish).

        A number within its object's range is packed here (canopen's ``encode_raw`` makes the same bytes,
        several times slower: the process data is set every period); anything else goes through canopen.
        """
        packer = self._packers.get((index, sub))
        if packer is not None and isinstance(value, (int, float)):
            subs, pack, integer, low, high = packer
            number = int(value) if integer else value
            if low <= number <= high:
                try:
                    subs[sub] = pack(number)
                    return
                except struct.error:
                    pass  # canopen's own error below
        var = self._vars.get((index, sub))
        if var is not None:
            self._store[index][sub] = var.encode_raw(value)

    def emcy(self, code: int, register: int | None = None, vendor: bytes = b"") -> None:
        """Send an EMCY for a fault the owner raised; ``register`` defaults to 0x1001 | generic error."""
        register = (self.get(0x1001) | 0x01) if register is None else register
        self.set(0x1001, register)
        self._record_error(code)
        if self.state in (PRE_OPERATIONAL, OPERATIONAL):
            self.node.emcy.send(code, register, vendor[:5])

    def _record_error(self, code: int) -> None:
        """0x1003 pre-defined error field (where the EDS has one): the newest at sub 1, the count in sub 0; kept
        through a fault reset, cleared by writing 0 to sub 0 (or a reset to the EDS defaults)."""
        size = self._error_field_size()
        if not size or not code:
            return
        for sub in range(size, 1, -1):
            self.set(0x1003, self.get(0x1003, sub - 1), sub)
        self.set(0x1003, code, 1)
        self.set(0x1003, min(size, self.get(0x1003) + 1))

    def error_objects(self) -> list[tuple[int, int]]:
        """(index, sub) of what tells this device's errors: 0x1001, 0x603F and the 0x1003 field, those it has."""
        return [key for key in self._vars if key[0] in (0x1001, 0x1003, 0x603F)]

    def _error_field_size(self) -> int:
        return sum(1 for index, sub in self._vars if index == 0x1003 and sub > 0)

    def clear_errors(self) -> None:
        """The owner's fault reset: 0x1001 and 0x603F cleared, EMCY 0x0000 (error reset) sent."""
        self.set(0x1001, 0)
        if self.has(0x603F):
            self.set(0x603F, 0)
        self._reported.clear()
        if self.state in (PRE_OPERATIONAL, OPERATIONAL):
            self.node.emcy.reset()

    def boot(self, now: float) -> None:
        """Power-on: send the boot-up message and enter pre-operational."""
        self._now = now
        self._reboot(now)

    def power_cycle(self, now: float) -> None:
        """Power lost and back: every object to its EDS default (or power-on value), then the boot-up (at the
        node ID an LSS master stored, if one did)."""
        self.lss.power_on()
        if self.lss.node_id != self.node_id:
            self._attach(self.lss.node_id)
        self._reset_values(0x0000, 0xFFFF)
        self.boot(now)

    def handle(self, msg: can.Message, now: float) -> None:
        """Process one received frame; SDO requests, NMT commands and node-guarding requests are answered at once."""
        if msg.is_extended_id or msg.is_error_frame:
            return
        self._now = now
        if msg.is_remote_frame:
            if msg.arbitration_id == 0x700 + self.node_id:
                self._on_guard(now)
            return
        if self._dirty:
            self._compile(now)
        route = self._routes.get(msg.arbitration_id)
        if route is not None:
            route(msg, now)

    def tick(self, now: float) -> None:
        """Emulator time moved to ``now``: heartbeat, event-driven TPDOs, supervision deadlines."""
        self._now = now
        if self._dirty:
            self._compile(now)
        if self.state == INITIALISING:
            return
        if self._heartbeat_s and now >= self._next_heartbeat - _EPS:
            self.network.send_message(0x700 + self.node_id, bytes((self.state,)))
            self._next_heartbeat += self._heartbeat_s
            if self._next_heartbeat <= now:
                self._next_heartbeat = now + self._heartbeat_s
        if self.state in (PRE_OPERATIONAL, OPERATIONAL):
            if self._guarded_at is not None and not self._life_lost:  # life guarding started, not fired
                self._life_guard(now, self._guarded_at)
            for consumer in self._consumers.values():
                if (
                    consumer.last_rx is not None
                    and not consumer.timed_out
                    and now - consumer.last_rx > consumer.timeout_s + _EPS
                ):
                    consumer.timed_out = True
                    self._comm_loss(EMCY_HEARTBEAT)
        if self.state != OPERATIONAL:
            return
        for rpdo in self._watched_rpdos:
            if (
                rpdo.last_rx is not None
                and not rpdo.timed_out
                and now - rpdo.last_rx > rpdo.deadline_s + _EPS
            ):
                rpdo.timed_out = True
                self._comm_loss(EMCY_RPDO_TIMEOUT)
        for tpdo in self._event_tpdos:
            if tpdo.event_timer_s:
                if now >= tpdo.next_due - _EPS:
                    self._send_tpdo(tpdo, self._pack(tpdo), now)
                    tpdo.next_due += tpdo.event_timer_s
                    if tpdo.next_due <= now:
                        tpdo.next_due = now + tpdo.event_timer_s
            else:  # change of state, no faster than the inhibit time
                payload = self._pack(tpdo)
                if payload != tpdo.last_sent and now - tpdo.last_time >= tpdo.inhibit_s - _EPS:
                    self._send_tpdo(tpdo, payload, now)

    # ---- SYNC, in two phases (DeviceBus puts the plant step between them) ------------------------
    def is_sync(self, can_id: int) -> bool:
        return can_id == self._sync_cob

    def sync_receive(self, msg: can.Message, now: float) -> bool:
        """Phase 1 of a SYNC: check its length against 0x1019, let synchronous RPDOs take effect.

        A SYNC of the wrong length is an error, not a SYNC (EMCY 0x8240, no synchronous PDO), as in
        CANopenNode's ``CO_SYNC_receive``.
        """
        self._now = now
        if self._dirty:
            self._compile(now)
        if self.state not in (PRE_OPERATIONAL, OPERATIONAL):
            return False
        if msg.dlc != (1 if self._sync_counted else 0):
            self._emcy_once(EMCY_SYNC_LENGTH, REGISTER_COMMUNICATION)
            return False
        self._sync_counter = msg.data[0] if self._sync_counted else 0
        self._last_sync = now
        if self.state == OPERATIONAL:
            for rpdo in self._rpdos:
                if rpdo.pending is not None:
                    self._apply(rpdo, rpdo.pending)
                    rpdo.pending = None
        return True

    def sync_transmit(self, now: float) -> None:
        """Phase 2 of an accepted SYNC: the synchronous TPDOs that fall due, sampled now."""
        if self.state != OPERATIONAL:
            return
        for tpdo in self._tpdos:
            if tpdo.transmission == 0:  # acyclic synchronous: on SYNC, when the data changed
                payload = self._pack(tpdo)
                if payload != tpdo.last_sent:
                    self._send_tpdo(tpdo, payload, now)
            elif tpdo.transmission <= 240:
                if tpdo.sync_start and self._sync_counted and not tpdo.started:
                    if self._sync_counter != tpdo.sync_start:
                        continue
                    tpdo.started, tpdo.syncs = True, tpdo.transmission - 1
                tpdo.syncs += 1
                if tpdo.syncs >= tpdo.transmission:
                    tpdo.syncs = 0
                    self._send_tpdo(tpdo, self._pack(tpdo), now)

    # ---- frames in ------------------------------------------------------------------------------
    def _on_sync(self, msg: can.Message, now: float) -> None:
        if self.sync_receive(msg, now):
            self.sync_transmit(now)

    def _on_nmt(self, msg: can.Message, now: float) -> None:
        if msg.dlc < 2 or msg.data[1] not in (0, self.node_id):
            return
        command = msg.data[0]
        if command == NMT_START:
            if self.state != OPERATIONAL:
                self.state = OPERATIONAL
                self._set_pdos([], [])  # fresh PDO timing and deadlines from the start
                self._compile(now)
        elif command == NMT_STOP:
            self.state = STOPPED
        elif command == NMT_PRE_OPERATIONAL:
            self.state = PRE_OPERATIONAL
        elif command == NMT_RESET_NODE:
            if self.lss.reset_communication():
                self._attach(self.lss.node_id)
            self._reset_values(0x0000, 0xFFFF)
            self._reboot(now)
        elif command == NMT_RESET_COMMUNICATION:  # the error register and history are the application's: kept
            if self.lss.reset_communication():
                self._readdress(self.lss.node_id)
            self._reset_values(0x1000, 0x1FFF, keep=_APPLICATION_COMMS)
            self._reboot(now)
        else:
            return
        if self.on_nmt is not None:
            self.on_nmt(command)

    def _on_sdo(self, msg: can.Message, now: float) -> None:
        if self.state in (PRE_OPERATIONAL, OPERATIONAL) and msg.dlc == 8:
            try:
                self.node.sdo.on_request(msg.arbitration_id, bytes(msg.data), now)  # type: ignore[no-untyped-call]  # canopen 2.4: unannotated
            except struct.error:  # canopen fails to abort a segment of no open transfer (its index is None)
                index, sub = struct.unpack_from("<HB", msg.data, 1)
                self.network.send_message(
                    0x580 + self.node_id, struct.pack("<BHBL", 0x80, index, sub, ABORT_COMMAND)
                )
            if self._dirty:
                self._compile(now)

    def _on_guard(self, now: float) -> None:
        """A node-guarding request (remote frame on 0x700 + node): answer state | toggle, restart life guarding.

        Only a device whose EDS has 0x100C (guard time) guards; the toggle bit alternates from 0 after a reset.
        """
        if self.state == INITIALISING or not self.has(0x100C):
            return
        self.network.send_message(0x700 + self.node_id, bytes((self._guard_toggle | self.state,)))
        self._guard_toggle ^= GUARD_TOGGLE
        self._guarded_at, self._life_lost = now, False

    def _life_guard(self, now: float, guarded_at: float) -> None:
        """Life guarding: no guard request since ``guarded_at`` for 0x100C guard time x 0x100D life time
        factor -> EMCY 0x8130."""
        lifetime_s = self._u(0x100C) * self._u(0x100D) / 1000
        if lifetime_s and now - guarded_at > lifetime_s + _EPS:
            self._life_lost = True
            self._comm_loss(EMCY_HEARTBEAT)  # CiA 301: life guard or heartbeat error

    def _on_lss(self, msg: can.Message, now: float) -> None:
        answer = self.lss.handle(bytes(msg.data))
        if answer is not None:
            self.network.send_message(LSS_RESPONSE, answer)
        if self.lss.leaves_configuration_unconfigured():  # CiA 305: it starts with the node ID it was given
            self.lss.reset_communication()
            self._readdress(self.lss.node_id)
            self._reboot(now)
            if self.on_nmt is not None:
                self.on_nmt(NMT_RESET_COMMUNICATION)

    def _on_heartbeat(self, msg: can.Message, now: float) -> None:
        consumer = self._consumers[msg.arbitration_id - 0x700]
        consumer.last_rx, consumer.timed_out = now, False

    def _on_rpdo(self, rpdo: _Rpdo) -> Callable[[can.Message, float], None]:
        def receive(msg: can.Message, now: float) -> None:
            if self.state != OPERATIONAL:
                return
            data = bytes(msg.data)
            if len(data) < rpdo.length:
                self._emcy_once(EMCY_PDO_TOO_SHORT, REGISTER_COMMUNICATION)
                return
            if len(data) > rpdo.length:
                self._emcy_once(EMCY_PDO_TOO_LONG, REGISTER_COMMUNICATION)
            rpdo.last_rx, rpdo.timed_out = now, False
            if not rpdo.sync:
                self._apply(rpdo, data)
                return
            if not self._sync_window_s or now - self._last_sync <= self._sync_window_s + _EPS:
                rpdo.pending = data  # outside the synchronous window: discarded (CiA 301)

        return receive

    @staticmethod
    def _apply(rpdo: _Rpdo, data: bytes) -> None:
        for store, sub, start, end in rpdo.slices:
            store[sub] = data[start:end]

    # ---- frames out -----------------------------------------------------------------------------
    @staticmethod
    def _pack(tpdo: _Tpdo) -> bytes:
        return b"".join([store[sub] for store, sub in tpdo.sources])

    def _send_tpdo(self, tpdo: _Tpdo, payload: bytes, now: float) -> None:
        tpdo.last_sent, tpdo.last_time = payload, now
        self._transmit(data_frame(tpdo.cob_id, payload, now))

    def _emcy_once(self, code: int, register: int) -> None:
        if code not in self._reported:
            self._reported.add(code)
            self.emcy(code, self.get(0x1001) | register)

    def _comm_loss(self, code: int) -> None:
        if self.has(0x603F):
            self.set(0x603F, code)
        self.emcy(code, self.get(0x1001) | REGISTER_COMMUNICATION)
        reaction = self.get(0x6007) if self.has(0x6007) else DEFAULT_REACTION
        if self.on_comm_loss is not None:
            self.on_comm_loss(code, reaction)

    # ---- state ----------------------------------------------------------------------------------
    def _reboot(self, now: float) -> None:
        self.state = INITIALISING
        self._consumers = {}
        self._set_pdos([], [])
        self._reported.clear()
        self._guard_toggle, self._guarded_at, self._life_lost = 0, None, False
        self._compile(now)
        if self.node_id == UNCONFIGURED:  # no boot-up: it waits for an LSS master in NMT initialisation
            return
        self.network.send_message(0x700 + self.node_id, b"\x00")
        self.state = PRE_OPERATIONAL
        self._next_heartbeat = now + self._heartbeat_s

    def _reset_values(self, first: int, last: int, keep: Collection[int] = ()) -> None:
        """EDS defaults (or the power-on values) for every object in ``first..last`` but those in ``keep``."""
        for (index, sub), var in self._vars.items():
            if first <= index <= last and index not in keep:
                value = self._power_on.get((index, sub), var.value if var.value is not None else var.default)
                self._store[index][sub] = self._raw(
                    var, self._fallback.get((index, sub)) if value is None else value
                )
        self._dirty = True

    def _raw(self, var: ODVariable, value: object) -> bytes:
        """An EDS value as the device stores it: a string its UTF-8 bytes (CiA 306 allows UTF-8, canopen encodes
        ASCII only); :raises EdsError: a value it cannot hold, naming the file and the object."""
        if value is None:
            return bytes(len(var) // 8)
        try:
            if isinstance(value, str) and var.data_type in (VISIBLE_STRING, UNICODE_STRING):
                return value.encode("utf-8" if var.data_type == VISIBLE_STRING else "utf-16-le")
            return bytes(var.encode_raw(value))  # type: ignore[arg-type]
        except (ValueError, TypeError, struct.error, OverflowError) as error:
            raise EdsError(
                f"{self.eds}: object 0x{var.index:04X}.{var.subindex} ({var.name}): the emulator cannot hold "
                f"its value {value!r} ({' '.join(str(error).split())})"
            ) from None

    def _u(self, index: int, sub: int = 0) -> int:
        return self.get(index, sub) if (index, sub) in self._vars else 0

    def _compile(self, now: float) -> None:
        """Rebuild routes, PDOs and monitors from the object values now in the store."""
        self._dirty = False
        node_id = self.node_id
        heartbeat_s = self._u(0x1017) / 1000
        if heartbeat_s != self._heartbeat_s:
            self._heartbeat_s, self._next_heartbeat = heartbeat_s, now + heartbeat_s
        self._sync_cob = (self._u(0x1005) & 0x7FF) if self.has(0x1005) else 0x80
        self._sync_counted = self._u(0x1019) >= 2
        self._sync_window_s = self._u(0x1007) * 1e-6
        if self.has(0x1014):
            self.node.emcy.cob_id = self._u(0x1014) & 0x7FF
        routes: dict[int, Callable[[can.Message, float], None]] = {LSS_REQUEST: self._on_lss}
        if node_id == UNCONFIGURED:  # a device without a node ID answers LSS only (CiA 305)
            self._consumers, self._routes = {}, routes
            self._set_pdos([], [])
            return
        routes |= {0x000: self._on_nmt, 0x600 + node_id: self._on_sdo, self._sync_cob: self._on_sync}
        consumers: dict[int, _Consumer] = {}
        for sub in range(1, 128):
            if not self.has(0x1016, sub):
                break
            value = self._u(0x1016, sub)
            producer, time_ms = (value >> 16) & 0x7F, value & 0xFFFF
            if producer and time_ms:
                old = self._consumers.get(producer)
                consumers[producer] = (
                    old if old is not None and old.timeout_s == time_ms / 1000 else _Consumer(time_ms / 1000)
                )
                routes[0x700 + producer] = self._on_heartbeat
        self._consumers = consumers
        old_rpdos = {r.number: r for r in self._rpdos}
        old_tpdos = {t.number: t for t in self._tpdos}
        rpdos: list[_Rpdo] = []
        tpdos: list[_Tpdo] = []
        for comm in self._pdo_comms:
            if comm < 0x1800:
                rpdo = self._compile_rpdo(comm, old_rpdos.get(comm - 0x13FF))
                if rpdo is not None:
                    rpdos.append(rpdo)
                    routes[self._u(comm, 1) & 0x7FF] = self._on_rpdo(rpdo)
            else:
                tpdo = self._compile_tpdo(comm, old_tpdos.get(comm - 0x17FF), now)
                if tpdo is not None:
                    tpdos.append(tpdo)
        self._routes = routes
        self._set_pdos(rpdos, tpdos)

    def _set_pdos(self, rpdos: list[_Rpdo], tpdos: list[_Tpdo]) -> None:
        """The compiled PDOs, and those ``tick`` looks at (every period, for each device): the RPDOs with a
        deadline, the event-driven TPDOs (transmission 254/255)."""
        self._rpdos, self._tpdos = rpdos, tpdos
        self._watched_rpdos = [rpdo for rpdo in rpdos if rpdo.deadline_s]
        self._event_tpdos = [tpdo for tpdo in tpdos if tpdo.transmission >= 254]

    def _entries(self, mapping: int) -> list[tuple[int, int, int]]:
        return [
            ((e >> 16), (e >> 8) & 0xFF, e & 0xFF)
            for e in (self._u(mapping, s) for s in range(1, self._u(mapping, 0) + 1))
        ]

    def _compile_rpdo(self, comm: int, old: _Rpdo | None) -> _Rpdo | None:
        cob = self._u(comm, 1)
        if cob & PDO_INVALID:
            return None
        entries = self._entries(comm + 0x200)
        trans, timer = self._u(comm, 2), self._u(comm, 5)
        config = (cob, trans, timer, *(i << 16 | s << 8 | b for i, s, b in entries))
        if old is not None and old.config == config:
            return old
        slices, offset = [], 0
        for index, sub, bits in entries:
            slices.append((self._mapped_store(comm, index, sub, bits), sub, offset, offset + bits // 8))
            offset += bits // 8
        return _Rpdo(comm - 0x13FF, config, trans <= 240, timer / 1000, offset, slices)

    def _compile_tpdo(self, comm: int, old: _Tpdo | None, now: float) -> _Tpdo | None:
        cob = self._u(comm, 1)
        if cob & PDO_INVALID:
            return None
        entries = self._entries(comm + 0x200)
        trans, inhibit, timer, start = self._u(comm, 2), self._u(comm, 3), self._u(comm, 5), self._u(comm, 6)
        config = (cob, trans, inhibit, timer, start, *(i << 16 | s << 8 | b for i, s, b in entries))
        if old is not None and old.config == config:
            return old
        sources = [(self._mapped_store(comm, index, sub, bits), sub) for index, sub, bits in entries]
        return _Tpdo(
            comm - 0x17FF,
            config,
            cob & 0x7FF,
            trans,
            inhibit * 1e-4,
            timer / 1000,
            start,
            sources,
            next_due=now + timer / 1000,
        )

    def _mapped_store(self, comm: int, index: int, sub: int, bits: int) -> dict[int, bytes]:
        """Where a mapping entry's bytes live: the object's store; a dummy entry (a data type index, CiA 301) zeros
        of its own. :raises EdsError: an entry the device cannot serve, naming the file, the PDO and the object."""
        if index < 0x20 and bits % 8 == 0:
            return {sub: bytes(bits // 8)}
        var = self._vars.get((index, sub))
        if var is None or bits != len(var) or bits % 8:
            what = "no such object" if var is None else f"{bits} bits mapped of a {len(var)}-bit object"
            raise EdsError(
                f"{self.eds}: 0x{comm + 0x200:04X} maps 0x{index:04X}.{sub} ({what}): the emulator serves whole, "
                "byte-sized objects only"
            )
        return self._store[index]

    # ---- SDO write rules (CiA 301), called by canopen before a value is stored -------------------
    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes, **_: object) -> None:
        if 0x1400 <= index < 0x1C00:
            self._check_pdo_write(index, subindex, data)
        elif index == 0x1016:
            self._check_consumer(subindex, data)
        elif index == 0x1003:  # CiA 301: only 0 may be written to sub 0, and it clears the history
            if subindex != 0 or data[0] != 0:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            for sub in range(1, self._error_field_size() + 1):
                self.set(0x1003, 0, sub)
        elif index == 0x1019:
            if data[0] == 1 or data[0] > 240:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            if self._u(0x1006):  # CiA 301: 0x1019 may change only while the communication cycle period is 0
                raise SdoAbortedError(ABORT_DEVICE_STATE)
        if 0x1000 <= index < 0x2000:
            self._dirty = True

    def _check_pdo_write(self, index: int, sub: int, data: bytes) -> None:
        is_map = (index & 0x0200) != 0
        comm = index & ~0x0200
        receive = comm < 0x1800
        valid = not (self._u(comm, 1) & PDO_INVALID)
        value = int.from_bytes(data, "little")
        if not is_map:
            if sub == 1:
                new_valid = not (value & PDO_INVALID)
                can_id = value & 0x1FFFFFFF
                if new_valid and (value & 0x20000000 or any(lo <= can_id <= hi for lo, hi in _RESTRICTED)):
                    raise SdoAbortedError(ABORT_INVALID_VALUE)
                if new_valid and valid and can_id != self._u(comm, 1) & 0x1FFFFFFF:
                    raise SdoAbortedError(ABORT_INVALID_VALUE)  # CAN-ID changed while the PDO exists
                if new_valid and not self._u(comm + 0x200, 0):
                    raise SdoAbortedError(ABORT_INVALID_VALUE)  # no mapping to enable
            elif sub == 2 and 240 < value < (254 if receive else 252):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            return
        if valid:
            raise SdoAbortedError(
                ABORT_INVALID_VALUE
            )  # mapping changes only while the PDO is invalid (bit 31)
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            bits = 0
            for s in range(1, value + 1):
                bits += self._check_entry(self._u(index, s), receive)
            if bits > 64:
                raise SdoAbortedError(ABORT_MAP_TOO_LONG)
        else:
            if self._u(index, 0):
                raise SdoAbortedError(ABORT_INVALID_VALUE)  # entries change only while sub 0 is 0
            if value:
                self._check_entry(value, receive)

    def _check_entry(self, entry: int, receive: bool) -> int:
        """Bits of a valid mapping entry; aborts 0x06020000 / 0x06040041 otherwise."""
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        var = self._vars.get((index, sub))
        if var is None:
            raise SdoAbortedError(ABORT_NO_OBJECT)
        usable = var.writable if receive else var.readable
        if not (var.pdo_mappable and usable) or bits != len(var):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    def _check_consumer(self, sub: int, data: bytes) -> None:
        value = int.from_bytes(data, "little")
        producer = (value >> 16) & 0x7F
        if not producer or not value & 0xFFFF:
            return
        for other in range(1, 128):
            if not self.has(0x1016, other):
                break
            theirs = self._u(0x1016, other)
            if other != sub and (theirs >> 16) & 0x7F == producer and theirs & 0xFFFF:
                raise SdoAbortedError(ABORT_INCOMPATIBLE)  # one producer watched twice (CiA 301)


#: The simulator node's gear nameplate record (one REAL64 per key of a station's ``gear:``)
NAMEPLATE: Final = 0x2F10


class SimulatorNode(EmulatedDevice):
    """The emulator's service port as a CANopen node (default ID 126): SDO objects instead of private frames.

    0x2F00 command (1 reset, 2 select the preset named in 0x2F01), 0x2F01 preset name (only names in
    ``presets`` are accepted), 0x2F02 clock mode, 0x2F03 emulator version, 0x2F04 SYNC period in µs,
    0x2F05 the drive's statusword (read from ``drive_statusword`` on each upload), 0x2F10 the gear nameplate
    of the preset it plays (``nameplate()``, sub-indices named by its keys in the EDS). ``on_command(command,
    preset)`` runs after the SDO answer went out, so the bench sees its confirmation before the
    boot-ups of the nodes the command resets; the simulator node itself is not reset by it.
    """

    def __init__(
        self,
        transmit: Callable[[can.Message], None],
        *,
        presets: Collection[str],
        preset: str,
        clock: str,
        version: str,
        sync_period_us: int,
        on_command: Callable[[int, str], None],
        drive_statusword: Callable[[], int],
        nameplate: Callable[[], Mapping[str, float]],
        node_id: int = 126,
    ) -> None:
        self._presets = presets
        self._on_command = on_command
        self._pending: int | None = None
        super().__init__(
            EDS_DIR / "rudder_simulator.eds",
            node_id,
            transmit,
            power_on={
                (0x2F01, 0): preset,
                (0x2F02, 0): clock,
                (0x2F03, 0): version,
                (0x2F04, 0): sync_period_us,
            },
        )
        self.node.add_read_callback(  # type: ignore[no-untyped-call]  # canopen 2.4 leaves it unannotated
            lambda index, subindex, od: (
                drive_statusword()
                if index == 0x2F05
                else nameplate()[od.name]
                if index == NAMEPLATE and subindex
                else None
            )
        )

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes, **kwargs: object) -> None:
        if index == 0x2F01 and bytes(data).decode("ascii", "replace") not in self._presets:
            raise SdoAbortedError(ABORT_INVALID_VALUE)
        if index == 0x2F00:
            if data[0] not in (1, 2):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
            self._pending = data[0]
        super()._on_write(index, subindex, od, data, **kwargs)

    def _on_sdo(self, msg: can.Message, now: float) -> None:
        super()._on_sdo(msg, now)
        if self._pending is not None:
            command, self._pending = self._pending, None
            self._on_command(command, self.text(0x2F01))


def emulated_devices(
    configs: Mapping[str, DeviceConfig], transmit: Callable[[can.Message], None], base_dir: Path | None = None
) -> dict[str, EmulatedDevice]:
    """One emulated device per CANopen device of a station, from its EDS/DCF (``dbc`` nodes stay the emulator's own)."""
    return {
        name: EmulatedDevice(eds_path(config, base_dir), config.node_id, transmit)
        for name, config in configs.items()
        if config.profile != "dbc"
    }


class DeviceBus:
    """The emulated nodes on one bus: routes every frame, and runs a SYNC in two phases.

    On a SYNC every device first checks it and lets its synchronous RPDOs take effect, then
    ``on_sync(now)`` runs once (in ``sync`` clock mode the owner advances the plant there, also
    for a SYNC the devices reject) and returns the time to stamp the TPDOs with (None: ``now``),
    then every device sends the synchronous TPDOs that fall due, sampled after the plant step.
    Devices are served in the order given: repeatable frame order.
    """

    def __init__(
        self, devices: Iterable[EmulatedDevice], on_sync: Callable[[float], float | None] | None = None
    ) -> None:
        self.devices = list(devices)
        self.on_sync = on_sync
        ids = [d.node_id for d in self.devices]
        if len(set(ids)) != len(ids):
            raise ValueError(f"emulated devices: node IDs {sorted(ids)} are not unique")

    def __iter__(self) -> Iterator[EmulatedDevice]:
        return iter(self.devices)

    def boot(self, now: float) -> None:
        for device in self.devices:
            device.boot(now)

    def handle(self, msg: can.Message, now: float) -> None:
        can_id = msg.arbitration_id
        syncing = (
            # is_sync, inline: every frame asks each device
            [d for d in self.devices if d._sync_cob == can_id]
            if not (msg.is_extended_id or msg.is_remote_frame)  # a remote frame is no SYNC (node guarding)
            else []
        )
        if not syncing:
            for device in self.devices:
                device.handle(msg, now)
            return
        accepted = [d for d in syncing if d.sync_receive(msg, now)]
        if self.on_sync is not None:
            now = self.on_sync(now) or now
        for device in accepted:
            device.sync_transmit(now)

    def tick(self, now: float) -> None:
        for device in self.devices:
            device.tick(now)
