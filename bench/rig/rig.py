"""The bench's side of the bus: one bus handle, the drivers, SYNC production and frame collection.

``cycle(now)`` is the bus half of a control period: send the bench heartbeat when due and SYNC
(DLC 0, or counted per ``sync.counter_overflow``), then collect this period's frames. With an in-process emulator the peer is pumped synchronously (lock-step, no threads);
over a real or external bus it waits for the period's OnSync frames, bounded by a timeout.
When the kernel produces the SYNC (:class:`~bench.rig.echo_clock.EchoClock`), ``cycle`` sends none: the
clock's tick was the SYNC's echo, and the frames read while waiting for it are taken first.

Every received frame is judged before anything id-based: error frames (an error frame of class
0x080 has the SYNC's id), then EMCY; a bus-off, a tripping EMCY or too many failed sends in a row
becomes :attr:`Rig.trip`, which the loop turns into a safety trip. Every send goes through one
:class:`~drivers.bus_errors.SendGuard`, so a full transmit queue drops a frame, not the period.

Every frame seen or sent goes to the raw trace, all on one time base, bench time: sent frames carry
their period's time, received ones their own receive stamp converted with the clock's anchor
(``epoch_at_zero``) in real time, and the period's time in lock-step (bit-for-bit repeatable).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import can
from canopen.sdo.client import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from bench.config import StationConfig
from bench.rig.clock import Clock
from bench.rig.echo_clock import EchoClock
from bench.rig.load_simulator import LoadSimulator
from bench.rig.startup import (
    BenchHeartbeat,
    EmulatorInfo,
    bus_ordered,
    commission_station,
    emulator_service,
    first_problem,
    supervision_confirmed,
)
from drivers.bindings import Binding, station_bindings
from drivers.bus_errors import BusErrors, SendGuard
from drivers.canopen_link import SDO_RESPONSE_TIMEOUT_S, canopen_link
from drivers.channel import (
    NMT_PRE_OPERATIONAL,
    NMT_START,
    NMT_STATE_OPERATIONAL,
    NMT_STATE_PRE_OPERATIONAL,
    Inbox,
    Outbox,
)
from drivers.commissioning import Commissioned
from drivers.devices import eds_path, object_dictionary
from drivers.emcy import EMCY_BASE, EmcyLog, FaultRecord, read_fault_record
from drivers.errors import StaleDataError
from drivers.protocol import Codec, MessageSpec, find_heartbeat
from drivers.scaling import DriveScaling, Scaling, UnreadDriveScaling
from drivers.sensors import EncoderReading, PowerReading, PressureReading, Sensors
from drivers.servo_drive import DriveStatus, ServoDrive
from drivers.sync import FrameTime, SyncProducer, sync_frame
from drivers.transport import BusLoad

logger = logging.getLogger(__name__)

BENCH = "BENCH"
#: quantities of a power meter: a measurement, not a control input (``safety.power_meter_max_age_s``)
POWER_QUANTITIES = ("power_w", "voltage_v", "current_a", "energy_j")


class Readings(NamedTuple):
    """One period's newest values: the drive, then the bound quantities (p1 and p2 may come from two devices)."""

    status: DriveStatus
    encoder: EncoderReading
    pressure: PressureReading
    power: PowerReading


class NodeGuard:
    """The bench guarding one node (CiA 301 node guarding, for a drive without a heartbeat consumer or an RPDO
    deadline): a remote frame on 0x700 + node every guard time, each answer one byte, NMT state | toggle bit, the
    toggle alternating. A missing or repeated answer is judged like a stale heartbeat (a trip); if the bench
    stops guarding, the drive's life guarding (guard time x life time factor) reacts."""

    def __init__(self, node: str, node_id: int, period_s: float) -> None:
        self.node, self.node_id, self.period_s = node, node_id, period_s
        self.next_due = 0.0
        self.asked_at: float | None = None
        self.answered_at: float | None = None
        self.toggle: int | None = None
        self.state: int | None = None
        self.problem: str | None = None

    def request(self, now: float) -> can.Message:
        self.asked_at = now
        self.next_due = now + self.period_s
        return can.Message(
            arbitration_id=0x700 + self.node_id,
            is_remote_frame=True,
            dlc=1,
            is_extended_id=False,
            timestamp=now,
        )

    def answer(self, data: bytes, now: float) -> None:
        if len(data) != 1:
            self.problem = self.problem or f"node-guarding answer of {len(data)} bytes, not 1"
            return
        toggle = data[0] & 0x80
        if toggle == self.toggle:
            self.problem = self.problem or "node-guarding toggle bit did not alternate"
        self.toggle, self.state, self.answered_at = toggle, data[0] & 0x7F, now

    def judge(self, now: float, timeout_s: float, started_at: float) -> str | None:
        """What is wrong with the guarded node now, or None."""
        if self.problem is not None:
            return self.problem
        if self.asked_at is None:
            return None
        last = self.answered_at if self.answered_at is not None else self.asked_at
        if now - last > max(timeout_s, 2 * self.period_s):
            return f"no node-guarding answer for {(now - last) * 1e3:.0f} ms"
        if (
            self.answered_at is not None
            and self.answered_at > started_at
            and self.state != NMT_STATE_OPERATIONAL
        ):
            return f"node-guarding NMT state {self.state}"
        return None


class Rig:
    """The drive and the station's sensors (read through their bindings, :mod:`drivers.bindings`) on one bus.

    :param peer_pump: for an in-process emulator: handles everything the bench sent (lock-step).
    :param trace: called with every frame sent or received (the raw CAN trace), off the decisions.
    """

    def __init__(
        self,
        station: StationConfig,
        codec: Codec,
        bus: can.BusABC,
        peer_pump: Callable[[], object] | None = None,
        trace: Callable[[can.Message], None] | None = None,
    ) -> None:
        self.station = station
        self.codec = codec
        self.bus = bus
        self.peer_pump = peer_pump
        self.trace = trace or (lambda msg: None)
        period = station.period_s
        safety = station.safety
        listen = [spec.name for spec in codec.messages if BENCH in spec.receivers]
        self.inbox = Inbox(codec, listen)
        self.outbox = Outbox(codec, bus, BENCH, SendGuard())
        on_sync_age = safety.stale_periods * period + 1e-9

        def cyclic_age(name: str) -> float:
            cycle = codec.spec(name).cycle_time_s or period
            return max(safety.cyclic_stale_factor * cycle, on_sync_age)

        def max_age(quantity: str, spec: MessageSpec) -> float:
            age = on_sync_age if spec.send_type == "OnSync" else cyclic_age(spec.name)
            return max(safety.power_meter_max_age_s, age) if quantity in POWER_QUANTITIES else age

        self._max_age = max_age
        self._drive_name, drive = station.drive
        # unscaled until commission() puts in what the devices report by SDO (no EDS default stands in)
        unread = UnreadDriveScaling.of(f"{self._drive_name} (node {drive.node_id})")
        self.drive = ServoDrive(self.inbox, self.outbox, on_sync_age, unread, drive.node_id, self._drive_name)
        self.bindings: dict[str, Binding] = {}
        self.sensors: Sensors  # by commission(), from the devices' unit objects
        loader = (
            station.loader
        )  # the load simulator: supervised only on a station that lists it (its codec has its frames)
        loader_label = f"{loader.dbc_node} (node {loader.node_id})" if loader else ""
        self.loader = (
            LoadSimulator(
                self.inbox, self.outbox, on_sync_age, UnreadDriveScaling.of(loader_label), loader_label
            )
            if loader
            else None
        )
        self._own_ids = codec.ids_sent_by(BENCH)
        self._on_sync_ids = frozenset(
            spec.frame_id for spec in codec.messages if spec.send_type == "OnSync" and BENCH in spec.receivers
        )
        # every device with a heartbeat (0x1017 > 0) that its DBC describes; one without (an IVT-S): staleness only
        self._heartbeats = {
            device.dbc_node: name
            for device in station.devices.values()
            if device.heartbeat_ms > 0 and (name := find_heartbeat(codec, device.dbc_node)) is not None
        }
        self._heartbeat_s = station.master.heartbeat_ms / 1000.0
        self._next_heartbeat = 0.0
        self._started_at = -1.0  # bench time of the last NMT start
        self.commissioned: dict[str, Commissioned] = {}
        self.guards = {}  # by guard answer id (0x700 + node): the nodes the bench guards
        self.supervision_confirmed = False  # every drive's comm-loss supervision written and read back
        self.sync_response_timeouts = 0
        self.bus_load = BusLoad()  # everything sent and heard, unknown ids included
        self.send_guard = self.outbox.guard
        self.bus_errors = BusErrors()
        self.emcy_log = EmcyLog(
            names={device.node_id: name for name, device in station.devices.items() if device.node_id}
        )
        self.trip: tuple[str, str] | None = None  # (reason, detail): the first bus-level trip of the run
        self.sync = SyncProducer(bus, period, station.sync.counter_overflow)  # the python clock's SYNC
        self.echo_clock: EchoClock | None = None  # set by use_clock when the kernel produces the SYNC
        realtime = station.clock == "realtime"
        self.frame_time = FrameTime.for_interface(station.bus.interface, realtime)  # ages received frames
        # the raw trace's stamps: every real-time interface stamps on the host's real-time clock
        self.trace_time = FrameTime(kernel_stamps=realtime and peer_pump is None)
        self._anchor_from: Callable[[], float | None] = lambda: None
        self._startup_frames: list[can.Message] = []  # traced at the first period (see _held)
        self._startup_released = False
        # end_run sent pre-operational (the teardown switches supervision off), and its host time
        self._ended, self._ended_host = False, 0.0
        self._period_now = 0.0  # bench time of the last period (what the owner's beats carry)
        # over an external bus one thread beats whenever the loop does not (none in lock-step in process)
        self.heartbeat = BenchHeartbeat(
            lambda: self.send_heartbeat(self._after_loop_time() if self._ended else self._period_now),
            lambda ts: self.outbox.send(
                "HEARTBEAT_BENCH", {"NmtState": NMT_STATE_PRE_OPERATIONAL}, timestamp=ts
            ),
            self._heartbeat_s,
            threaded=peer_pump is None,
        )

    # ---- one period ------------------------------------------------------------------------------
    def use_clock(self, clock: Clock) -> None:
        """The loop's clock: an :class:`EchoClock` means the kernel sends the SYNC; its anchor maps stamps to bench time."""
        self.echo_clock = clock if isinstance(clock, EchoClock) else None
        self._anchor_from = lambda: clock.epoch_at_zero
        if self.echo_clock is not None:
            self.frame_time = self.echo_clock.frame_time  # anchored by the clock at its first echo

    def send(self, name: str, values: dict[str, float], now: float) -> can.Message | None:
        """Send and trace one message; None when the transmit queue refused it (counted, see :meth:`check_sends`)."""
        msg = self.outbox.send(name, values, timestamp=now)
        if msg is not None:
            self.record_sent(msg)
        self.check_sends()
        return msg

    def record_sent(self, msg: can.Message) -> None:
        """Trace a frame the bench sent: at its period's time in lock-step, at the moment it went out in real time."""
        host_time = time.time()
        if self._held(msg, host_time):
            return
        msg.timestamp = self.trace_time.bench_time(host_time, msg.timestamp)
        self.trace(msg)
        self.bus_load.add(msg)

    def _held(self, msg: can.Message, host_time: float) -> bool:
        """Frames of the start-up (before the first period) over a real bus wait, with their host-clock time,
        until the first period says where bench time 0 is on that clock (see :meth:`_release_startup_trace`)."""
        if self.peer_pump is not None or self._startup_released:
            return False
        msg.timestamp = host_time
        self._startup_frames.append(msg)
        self.bus_load.add(msg)
        return True

    def _release_startup_trace(self, echo: can.Message | None = None) -> None:
        """At the first period: tie the host clock to bench time and trace the start-up at its (negative) times.

        The real-time clocks know the host time of bench time 0; a lock-step run over a real bus takes this
        moment as bench time 0 (its start-up frames then read as seconds before the first SYNC). ``echo`` (the
        kernel's first SYNC, in bench time) is traced among them in time order.
        """
        epoch = self._anchor_from()
        if epoch is not None and not self.trace_time.anchored:
            self.trace_time.anchor(epoch, 0.0)
        zero = epoch if epoch is not None else time.time()
        # in stamp order (the bus order: commissioning's frames come sorted at its end, the owner's beats as
        # they go); the echo before the first one after it
        for msg in sorted(self._startup_frames, key=lambda m: m.timestamp):
            msg.timestamp -= zero
            if echo is not None and msg.timestamp > echo.timestamp:
                self.trace(echo)
                echo = None
            self.trace(msg)
        if echo is not None:
            self.trace(echo)
        self._startup_frames.clear()
        self._startup_released = True

    def check_sends(self) -> None:
        if self.trip is None and (detail := self.send_guard.trip) is not None:
            self.trip = ("tx_queue_full", detail)

    def cycle(self, now: float, wait_s: float) -> int:
        """Send SYNC (unless the kernel does) and collect this period's frames; return how many frames arrived.

        ``wait_s`` bounds the wall time spent waiting for the OnSync frames (0 for in-process).
        """
        count = 0
        self._period_now = now
        if self.echo_clock is None and self.peer_pump is None:
            count += self._drain(now)  # what arrived after the last period's collection came before this SYNC
        if self.echo_clock is not None:
            for msg, rx in self.echo_clock.take_pending():  # read before the echo, so traced before it
                count += self._take(msg, rx)
            tick = self.echo_clock.last_tick
            if tick is not None:  # the kernel sent this period's SYNC: traced as its echo, at its echo's time
                echo = sync_frame(tick.counter)
                echo.timestamp, echo.is_rx = now, False
                self.bus_load.add(echo)
                if self._startup_released:
                    self.trace(echo)
                else:  # the kernel's first SYNC may precede the loop's NMT start: traced in time order with it
                    self._release_startup_trace(echo)
        if not self._startup_released and self.peer_pump is None:
            # the loop's first beat before the owner's thread ends (no gap), held and traced with the start-up
            self._send_heartbeat_when_due(now)
            self._release_startup_trace()  # before this period's own frames
        self._send_supervision(now)
        if self.echo_clock is None:
            msg = self.sync.next_frame()
            msg.timestamp, msg.is_rx = now, False
            if self.outbox.transmit(msg):
                self.record_sent(msg)
            self.check_sends()
        if self.peer_pump is not None:
            self.peer_pump()
            return count + self._drain(now)
        return count + self._collect(now, wait_s)

    def _send_heartbeat_when_due(self, now: float) -> None:
        if now >= self._next_heartbeat - 1e-9:
            self.send_heartbeat(now)
            self._next_heartbeat = now + self._heartbeat_s
            self.heartbeat.hand_over()  # the loop has sent its own beat: it sends every later one

    def _send_supervision(self, now: float) -> None:
        """The bench heartbeat, and each node-guarding request, when due."""
        self._send_heartbeat_when_due(now)
        for guard in self.guards.values():
            if now >= guard.next_due - 1e-9:
                request = guard.request(now)
                if self.outbox.transmit(request):
                    self.record_sent(request)
                self.check_sends()

    def _drain(self, now: float) -> int:
        count = 0
        while (msg := self.bus.recv(0.0)) is not None:
            count += self._take(msg, now)
        return count

    def _collect(self, now: float, wait_s: float) -> int:
        waiting = set(self._on_sync_ids)
        count = 0
        deadline = time.perf_counter() + wait_s
        while waiting:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                self.sync_response_timeouts += 1
                break
            msg = self.bus.recv(remaining)
            if msg is None:
                continue
            count += self._take(msg, now)
            if (
                msg.arbitration_id in waiting
                and not msg.is_error_frame
                and (spec := self.codec.spec_by_id(msg.arbitration_id)) is not None
                and self.inbox.latest(spec.name) is not None
            ):
                waiting.discard(msg.arbitration_id)
        return count + self._drain(now)

    @property
    def guards(self) -> dict[int, NodeGuard]:
        """The nodes the bench guards, by guard answer id (0x700 + node)."""
        return self._guards

    @guards.setter
    def guards(self, guards: dict[int, NodeGuard]) -> None:
        self._guards = guards
        self._plain_ids = self._ids_for_the_inbox_alone()  # a guard answer takes the long path

    def _ids_for_the_inbox_alone(self) -> frozenset[int]:
        """The ids whose data frames only the inbox takes (no EMCY, no echo of ours, no guard answer): nearly
        every frame of a period, on :meth:`_take`'s short path."""
        listened = (spec.frame_id for spec in self.codec.messages if BENCH in spec.receivers)
        return frozenset(
            ident
            for ident in listened
            if not EMCY_BASE < ident <= EMCY_BASE + 0x7F
            and ident not in self._own_ids
            and ident not in self._guards
        )

    def _take(self, msg: can.Message, now: float) -> int:
        """One received frame: error frame, then EMCY (each may trip), then own echoes, SDO answers, the inbox.

        A data frame of a message only the inbox takes (nearly every frame) goes to it without those checks."""
        if (
            msg.arbitration_id not in self._plain_ids
            or msg.is_error_frame
            or msg.is_remote_frame
            or msg.is_extended_id
        ):
            taken = self._judge(msg, now)
            if taken is not None:
                return taken
        rx_time = self.frame_time.rx_time(msg, now)  # from the kernel stamp, before the trace re-stamps it
        self._traced(msg, now)
        self.inbox.feed(msg, rx_time)
        return 1

    def _judge(self, msg: can.Message, now: float) -> int | None:
        """The checks before the inbox: the frames counted when the frame ends here (an error frame, an echo of
        ours), None when it goes on to the inbox."""
        if msg.is_error_frame:
            self._traced(msg, now)
            if (detail := self.bus_errors.take(msg, now)) is not None and self.trip is None:
                self.trip = ("bus_off", detail)
            return 1
        if msg.is_remote_frame:
            return 0  # our own guard request echoed; already traced when sent
        if (guard := self.guards.get(msg.arbitration_id)) is not None and not msg.is_extended_id:
            guard.answer(bytes(msg.data), now)
        if (detail := self.emcy_log.take(msg, now)) is not None and self.trip is None:
            self.trip = ("emcy", detail)
        if msg.arbitration_id in self._own_ids and not msg.is_extended_id:
            return 0  # our own frame echoed (udp_multicast); already traced when sent
        return None

    def _traced(self, msg: can.Message, now: float) -> None:
        """Trace a received frame at its receive time in bench time (its own stamp converted, or ``now``)."""
        if self._held(msg, msg.timestamp or time.time()):
            return
        msg.timestamp = self.trace_time.stamp(msg, now)  # the receiver's own copy: re-stamped in place
        msg.is_rx = (
            True  # own echoes never get here; socketcan marks every frame sent on this host (vcan) as Tx
        )
        self.trace(msg)
        self.bus_load.add(msg)

    # ---- NMT and heartbeats ------------------------------------------------------------------------
    def start_nodes(self, now: float) -> None:
        self.send("NMT", {"NmtCommand": NMT_START, "NmtNodeId": 0}, now)
        logger.info("NMT start (all nodes) sent at %.3f s", now)
        self._started_at = now

    def heartbeat_problem(self, now: float, timeout_s: float) -> tuple[str, str] | None:
        """(node, detail) of the first node whose heartbeat is missing, old, or not operational.

        Only heartbeats sent after our NMT start are judged on their state (an older one truly
        says pre-operational).
        """
        for guard in self.guards.values():
            if (problem := guard.judge(now, timeout_s, self._started_at)) is not None:
                return guard.node, problem
        for node, name in self._heartbeats.items():
            sample = self.inbox.latest(name)
            if sample is None:
                return node, "no heartbeat received"
            age = now - sample.rx_time
            if age > timeout_s:
                return node, f"no heartbeat for {age * 1e3:.0f} ms"
            if sample.rx_time > self._started_at and int(sample.values["NmtState"]) != NMT_STATE_OPERATIONAL:
                return node, f"NMT state {int(sample.values['NmtState'])}"
        return None

    def ready(self, now: float) -> bool:
        """Every node heard operational since the NMT start, and every sensor fresh."""
        for name in self._heartbeats.values():
            sample = self.inbox.latest(name)
            if (
                sample is None
                or sample.rx_time <= self._started_at
                or int(sample.values["NmtState"]) != NMT_STATE_OPERATIONAL
            ):
                return False
        try:
            self.read(now)
            if self.loader is not None:
                self.loader.status(now)
        except StaleDataError:
            return False
        return True

    def read(self, now: float) -> Readings:
        """The newest values, the drive first, then angle, pressures and power.

        :raises StaleDataError: the first quantity whose data is too old. :raises ProtocolError: bad statusword.
        """
        sensors = self.sensors
        return Readings(
            self.drive.status(now), sensors.encoder(now), sensors.pressure(now), sensors.power(now)
        )

    def _sensors(self, scalings: dict[str, Scaling]) -> Sensors:
        """The station's bindings with these device scalings (every CANopen device's, from commissioning)."""
        self.bindings = station_bindings(
            self.station.devices, self.codec, scalings, self._max_age, self.station.base_dir
        )
        return Sensors(self.inbox, self.bindings)

    # ---- start-up (bench/rig/startup.py): the emulator's service port, commissioning ----------------
    def _trace_startup(self, msg: can.Message) -> None:
        """Trace a start-up frame (SDO, NMT, boot-up: before bench time 0) on the trace's time base.

        In real time it keeps its host-clock stamp (a sent frame without one: now) until the clock's anchor
        turns it into (negative) bench time; in lock-step every start-up frame is at bench time 0.
        """
        if self._held(msg, msg.timestamp or time.time()):
            return
        msg.timestamp = 0.0
        self.trace(msg)
        self.bus_load.add(msg)

    def emulator_info(self, select_preset: str | None = None) -> EmulatorInfo:
        """The emulator's simulator node by SDO: select a preset, read preset/clock/version (refuses a clock mismatch)."""
        info = emulator_service(
            self.station,
            self.bus,
            self.peer_pump,
            self._trace_startup,
            self.heartbeat,
            select_preset,
            self._own_ids,
        )
        self.reset_link()
        return info

    def commission(self, controller_mode: int) -> dict[str, Commissioned]:
        """Commission every device (before NMT start), then scale the drivers by what the devices reported.

        :raises CommissioningError: one line naming device, node and object (SDO abort, missing node, ...).
        """
        self.supervision_confirmed = False
        self.commissioned = commission_station(
            self.station,
            self.codec,
            self.bus,
            controller_mode,
            self.peer_pump,
            self._trace_startup,
            self.heartbeat,
        )
        self.reset_link()
        # the heartbeat's owner beats on through the scaling and binding, to the loop's first beat
        first_problem(self.commissioned)
        scalings = {name: rec.scaling for name, rec in self.commissioned.items() if rec.scaling is not None}
        drive = scalings[self._drive_name]
        assert isinstance(drive, DriveScaling)
        self.drive.scaling = drive
        self.sensors = self._sensors(scalings)
        if self.loader is not None:
            loader = scalings[
                next(name for name, device in self.station.devices.items() if device.role == "loader")
            ]
            assert isinstance(loader, DriveScaling)  # a cia402 device, as the drive
            self.loader.scaling = loader
        self.supervision_confirmed = supervision_confirmed(self.commissioned)
        self.guards = {
            0x700 + rec.node_id: NodeGuard(
                self.station.devices[name].dbc_node, rec.node_id, rec.plan.node_guarding_ms / 1000.0
            )
            for name, rec in self.commissioned.items()
            if rec.plan is not None and rec.plan.node_guarding_ms
        }
        return self.commissioned

    # ---- the end of a run: safe between runs (the devices outlive it unless in process) -------------
    def end_run(self, now: float) -> None:
        """The run's last period, right after its last RPDO (drive disabled): NMT pre-operational to every CiA-402
        device, so no RPDO deadline fires once the commands stop, and the heartbeat's owner beats again.

        In process (lock-step) nothing: that emulator ends with the run (and its trace stays bit for bit).
        """
        if not self.heartbeat.threaded:
            return
        for name, device in self.station.devices.items():
            if device.profile == "cia402" and device.node_id:
                self.send("NMT", {"NmtCommand": NMT_PRE_OPERATIONAL, "NmtNodeId": device.node_id}, now)
                logger.info("%s (node %d): NMT pre-operational at the end of the run", name, device.node_id)
        self._ended, self._ended_host = True, time.time()
        self.heartbeat.start(self._next_heartbeat - now)  # the loop sends no more beats: on its cadence

    def teardown(self, read_faults: bool = False) -> dict[str, FaultRecord]:
        """After the loop, the heartbeat's owner still beating: each CiA-402 device's heartbeat consumer
        (0x1016.1), or a node-guarded one's guard time (0x100C), switched off by SDO in pre-operational (a
        consumer also watches there, and the bench now goes quiet until the next run's commissioning writes it
        again), and with ``read_faults`` its 0x603F and
        0x1003 read. Then the heartbeat stops. Never raises (a device that cannot be reached is logged)."""
        faults: dict[str, FaultRecord] = {}
        try:
            if self._ended:
                self._ended = False  # once: the caller's ``finally`` calls again
                faults = self._switch_off_supervision(read_faults)
        except Exception as error:  # noqa: BLE001 - the end of a run must finish; the next start-up checks again
            logger.warning("teardown: %s", " ".join(str(error).split()))
        finally:
            self.heartbeat.stop()
        return faults

    def _switch_off_supervision(self, read_faults: bool) -> dict[str, FaultRecord]:
        """Beats, requests and answers are traced in bus order (:func:`bus_ordered`): traced as each thread got
        to them, a beat sent while an answer waited for the Notifier came before it in the trace."""

        def beat_frame() -> can.Message | None:
            msg = self.outbox.send("HEARTBEAT_BENCH", {"NmtState": self._heartbeat_state()}, timestamp=0.0)
            self.check_sends()
            return msg

        faults: dict[str, FaultRecord] = {}
        with (
            bus_ordered(self.bus, self.heartbeat, self._trace_after, beat_frame) as (
                collect,
                lock,
                bus_order,
            ),
            canopen_link(self.bus, None, collect, self._own_ids, lock, bus_order) as link,
        ):
            for name, device in self.station.devices.items():
                record = self.commissioned.get(name)
                if device.profile != "cia402" or record is None:
                    continue
                node = link.network.add_node(
                    device.node_id, object_dictionary(eds_path(device, self.station.base_dir), device.node_id)
                )
                node.sdo.RESPONSE_TIMEOUT = SDO_RESPONSE_TIMEOUT_S
                if record.supervision.get("consumer_0x1016.1"):
                    node.sdo.download(0x1016, 1, bytes(4))
                    logger.info("%s (node %d): heartbeat consumer 0x1016.1 off", name, device.node_id)
                if record.supervision.get(
                    "guard_time_0x100C_ms"
                ):  # the bench stops guarding: life guarding off
                    node.sdo.download(0x100C, 0, bytes(2))
                    logger.info("%s (node %d): guard time 0x100C off", name, device.node_id)
                if read_faults:
                    faults[name] = read_fault_record(partial(_upload_uint, node.sdo))
        return faults

    def _trace_after(self, msg: can.Message) -> None:
        """A frame of the teardown, on the trace's time base (received stamps converted; else
        :meth:`_after_loop_time`)."""
        msg.timestamp = self.trace_time.bench_time(msg.timestamp or time.time(), self._after_loop_time())
        self.trace(msg)
        self.bus_load.add(msg)

    def _after_loop_time(self) -> float:
        """Bench time after the loop's last period (:meth:`end_run`): that period's, plus the host time since.
        The teardown's frames then keep their order and each its own time, also in a lock-step run over a real
        bus, whose bench time stopped with the loop (two beats once read as one frame, traced twice)."""
        return self._period_now + max(0.0, time.time() - self._ended_host)

    def send_heartbeat(self, now: float) -> None:
        self.send("HEARTBEAT_BENCH", {"NmtState": self._heartbeat_state()}, now)

    def _heartbeat_state(self) -> int:
        return NMT_STATE_OPERATIONAL if self._started_at >= 0 else NMT_STATE_PRE_OPERATIONAL

    def reset_link(self) -> None:
        """Forget received values and counters (the peer rebooted)."""
        self.inbox.forget()
        self.outbox.reset_counters()
        self.sync.start()  # the python clock's counted SYNC starts again at 1


def _upload_uint(sdo: SdoClient, index: int, sub: int) -> int | None:
    """An unsigned object by SDO (little endian), None when the device lacks or refuses it, or does not answer."""
    try:
        return int.from_bytes(sdo.upload(index, sub), "little")
    except (SdoAbortedError, SdoCommunicationError):
        return None
