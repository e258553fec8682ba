"""The emulated rig on a CAN bus: plant + CANopen devices + the lab-built power meter, in three ways to keep time.

- ``sync``: each SYNC (DLC 0 or 1) advances the plant by exactly one control period, then the
  synchronous PDOs answer it; a run is repeatable bit for bit and as fast as the bench can go, over
  any transport.
- ``realtime``: the plant follows the wall clock in ticks (1 ms unless told); SYNC only triggers the
  synchronous PDOs, as on the rig.
- lock-step (tests, in process): call :meth:`Emulator.handle` / :meth:`Emulator.pump` directly, or
  :meth:`Emulator.advance` to move the plant without any SYNC.

Every device of the station is served by its profile: the steering drive (cia402, role drive),
encoders (cia406) and pressure transmitters (cia404, their bound channels) are
:class:`~plant_emulator.canopen_devices.EmulatedDevice`\\ s built from their station's EDS (shipped
defaults: a real drive's power-up state, RPDO1/TPDO1 per CiA-402's predefined set, 0x1016 empty,
0x1017 = 0): SDO and NMT are answered at once in every clock mode, TPDOs are packed from each
device's current mapping, and communication loss is supervised exactly as the master configured it
(nothing is hard-wired). A ``dbc`` device (the lab-built power meter, an IVT-S) sends the DBC
messages its station binds (:class:`~plant_emulator.device_models.DbcDevice`), with counters/E2E as its DBC
says, and NMT and a heartbeat only if its DBC has them. Devices of the DBC the station does not list
are not served. The service port (reset, preset, clock mode, version, SYNC period) is the SDO
server of a simulator node (default node ID 126).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Final, Literal

import can

from drivers.bindings import Binding, check_quantities, station_bindings
from drivers.channel import Inbox, Outbox
from drivers.cia402 import State
from drivers.devices import DeviceConfig, Identity, default_devices, eds_path
from drivers.protocol import Codec, MessageSpec, find_heartbeat, has_nmt
from plant_emulator import model as m
from plant_emulator.canopen_devices import DeviceBus, EmulatedDevice, SimulatorNode
from plant_emulator.device_models import (
    DbcDevice,
    DriveModel,
    EncoderModel,
    LoaderModel,
    PressureModel,
    seeded_noise,
)
from plant_emulator.faults import Fault, FaultInjector
from plant_emulator.loads import LoadModel
from plant_emulator.lss import LSS_REQUEST
from plant_emulator.params import Preset, load_preset, shipped_presets
from plant_emulator.plant import Plant

DeviceModel = (
    DriveModel | EncoderModel | PressureModel | LoaderModel
)  # the plant side of each emulated CANopen device

log = logging.getLogger(__name__)

ClockMode = Literal["sync", "realtime"]
REALTIME_TICK_S = 1e-3  # default realtime tick: plant step, cyclic frames and supervision deadlines
SIMULATOR_NODE_ID: Final = 126
SYNC_ID: Final = 0x080
SERVICE_RESET: Final = 1  # 0x2F00 commands of the simulator node
SERVICE_SELECT_PRESET: Final = 2


def gear_nameplate(preset: Preset) -> dict[str, float]:
    """The nameplate of the gear ``preset`` emulates, keyed as a station's ``gear:``: its pump, vane, inertias, oil
    column (2·V0, βe), leakage, efficiency and relief, never its friction (the controllers must identify that).
    The simulator node shows it (0x2F10, one REAL64 per key, named so in its EDS), so a bench on another process
    runs the nameplate of the gear it drives, as in process."""
    plant = preset.plant
    return {
        "pump_displacement_m3_rev": plant.d_p,
        "vane_displacement_m3_rad": plant.d_m,
        "rudder_inertia_kg_m2": plant.j_m,
        "motor_inertia_kg_m2": plant.j_t,
        "oil_volume_m3": 2 * plant.v0,
        "bulk_modulus_pa": plant.beta_e,
        "leakage_m3_s_pa": plant.c_ip + plant.c_im,
        "pump_efficiency": plant.eta_hm,
        "relief_pressure_pa": plant.p_relief,
    }


def identity_objects(expect: Identity) -> dict[tuple[int, int], int]:
    """The identity a station expects, as objects: what the emulator serves where a vendor EDS gives no default."""
    objects = {
        (0x1000, 0): expect.device_type,
        (0x1018, 1): expect.vendor_id,
        (0x1018, 2): expect.product_code,
        (0x1018, 3): expect.revision,
        (0x1018, 4): expect.serial,
    }
    return {key: value for key, value in objects.items() if value is not None}


def emulator_version() -> str:
    try:
        return metadata.version("rudder-bench")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(slots=True)
class _Cyclic:
    device: DbcDevice
    spec: MessageSpec
    bindings: tuple[Binding, ...]
    next_due: float


#: Frames handled at most after a late tick before the step (a bound: a flooded bus still steps).
MAX_DRAIN_FRAMES: Final = 256


class Emulator:
    """The steering gear rig as seen from the CAN bus.

    :param bus: the bus to serve on (the emulator never opens one itself).
    :param sync_period_s: plant time one SYNC is worth in ``sync`` mode (the bench's control period).
    :param devices: the station's devices (default: the shipped rig); CANopen ones are served from their EDS.
    :param quirks: drive variants (see :data:`plant_emulator.device_models.QUIRKS`).
    :param keep_state: selecting the preset it already plays (each run of a bench with ``emulator: external``)
        starts a fresh plant and powers the devices up again (the same numbers as in process), but a CiA-402
        device keeps its fault, as a rig's drive does from one run to the next: FAULT, 0x603F, 0x1001 and the 0x1003
        history, until a fault reset. 0x2F00 = 1 and another preset start over with nothing kept; so does every
        selection when False (``plant-emulator --reset-each-run``).
    """

    def __init__(
        self,
        bus: can.BusABC,
        preset: Preset,
        clock: ClockMode = "sync",
        sync_period_s: float = 1e-3,
        codec: Codec | None = None,
        extra_presets: Iterable[Preset] = (),
        realtime_tick_s: float = REALTIME_TICK_S,
        devices: Mapping[str, DeviceConfig] | None = None,
        base_dir: Path | None = None,
        simulator_node_id: int = SIMULATOR_NODE_ID,
        quirks: Iterable[str] = (),
        keep_state: bool = False,
    ) -> None:
        self.bus = bus
        self.keep_state = keep_state
        self.configs = dict(devices or default_devices())
        check_quantities(self.configs)
        self.base_dir = base_dir
        self.quirks = frozenset(quirks)
        self.devices = {config.dbc_node: config for config in self.configs.values()}
        self.realtime_tick_s = realtime_tick_s
        self.codec = codec or Codec()
        self.bindings = station_bindings(self.configs, self.codec, base_dir=base_dir)
        self.clock = clock
        self.sync_period_s = sync_period_s
        self._presets = {p.name: p for p in (preset, *extra_presets)}
        self.transmit: Callable[[can.Message], None] = self.bus.send
        self.injector: FaultInjector | None = None
        self.load: LoadModel | None = None
        self._load_t0 = 0.0
        self.load_torque_nm = 0.0  # the load model's torque over the last plant step
        self.load_peak_nm = 0.0  # its largest magnitude since set_load
        self._t0_wall: float | None = None
        self._sync_ok = True
        self.simulator = SimulatorNode(
            self._emit,
            presets=sorted({*shipped_presets(), *self._presets}),
            preset=preset.name,
            clock=clock,
            version=emulator_version(),
            sync_period_us=round(sync_period_s * 1e6),
            on_command=self._service,
            drive_statusword=lambda: self.drive.statusword(self.plant),
            nameplate=lambda: gear_nameplate(self.preset),
            node_id=simulator_node_id,
        )
        self.inbox = Inbox(self.codec, ("NMT",))  # the dbc devices' NMT (they have no object dictionary)
        self.outboxes = {
            c.dbc_node: Outbox(self.codec, bus, c.dbc_node)
            for c in self.configs.values()
            if c.profile == "dbc"
        }
        self._build(preset)
        self.syncs = 0

    def _emit(self, msg: can.Message) -> None:
        self.transmit(msg)  # through the fault injector once one is armed

    def arm_faults(self, faults: Iterable[Fault], offset_s: float = 0.0) -> FaultInjector:
        """Inject ``faults`` with their times counted from ``offset_s`` of emulator time."""
        shifted = tuple(dataclasses.replace(f, at_s=f.at_s + offset_s) for f in faults)
        self.injector = FaultInjector(shifted, self)
        self.transmit = self.injector.transmit
        return self.injector

    def set_load(self, load: LoadModel | None) -> None:
        """Drive the plant's external load input with ``load`` from now on (its time counts from now).

        For a station without a load simulator: the model's torque is added to the preset's (and any
        fault's) load for each plant step, the state held from the step's start, as every other input.
        With one, the bench commands the loader with the model's torque instead (no double load).
        """
        if load is not None and self.loader is not None:
            raise ValueError(
                "the station has a load simulator: the bench commands it with the load model; set_load refused"
            )
        self.load = load
        self._load_t0 = self.plant.time
        self.load_torque_nm = self.load_peak_nm = 0.0

    def _advance_plant(self, dt: float) -> None:
        if self.load is None and self.loader is None:
            self.plant.advance(dt)
            return
        plant = self.plant
        extra = 0.0
        if self.load is not None:
            self.load_torque_nm = self.load.torque(
                plant.time - self._load_t0, plant.angle_deg, plant.rudder_speed_deg_s
            )
            self.load_peak_nm = max(self.load_peak_nm, abs(self.load_torque_nm))
            extra = self.load_torque_nm
        if self.loader is not None:
            extra += self.loader.step(dt, plant)  # the load simulator's torque on the stock
        held = plant.u[m.U_TLOAD]
        plant.u[m.U_TLOAD] = held + extra
        plant.advance(dt)
        plant.u[m.U_TLOAD] = held  # exactly what the preset and the faults set

    def _device(self, dbc_node: str) -> EmulatedDevice:
        config = self.devices[dbc_node]
        return EmulatedDevice(
            eds_path(config, self.base_dir),
            config.node_id,
            self._emit,
            on_comm_loss=lambda code, reaction: self._comm_loss(dbc_node, code, reaction),
            on_nmt=lambda command: self._nmt_obeyed(dbc_node, command),
            fallback=identity_objects(config.expect),
        )

    def _build(self, preset: Preset) -> None:
        """Every device of the station by its profile, on a fresh plant (noise generators seeded per kind)."""
        self.preset = preset
        self.plant = Plant(preset)
        sensors, seed = preset.sensors, preset.sensors.seed
        pressure_noise = seeded_noise(
            seed + 2
        )  # one stream: p1 then p2 each SYNC, whichever device reads them
        self.encoder: EncoderModel | None = None
        self.pressure: PressureModel | None = None  # the transmitter of p1 (the fault injector's)
        self.encoders: list[EncoderModel] = []
        self.pressures: list[PressureModel] = []
        self.dbc_devices: list[DbcDevice] = []
        self.models: dict[str, DeviceModel] = {}
        self.loader: LoaderModel | None = None  # only when the station lists a load simulator
        by_device: dict[str, list[Binding]] = {}
        for binding in self.bindings.values():
            by_device.setdefault(binding.device, []).append(binding)
        for name, config in self.configs.items():
            node, bound = config.dbc_node, by_device.get(name, [])
            if config.profile == "cia402" and config.role == "drive":
                self.drive: DriveModel = DriveModel(node, self._device(node), config, self.quirks)
                self.models[node] = self.drive
            elif config.profile == "cia402":  # the load simulator (role loader, on dbc_node LOADER)
                self.loader = LoaderModel(node, self._device(node), config, preset.loader)
                self.models[node] = self.loader
            elif config.profile == "cia406":
                encoder = EncoderModel(
                    node,
                    self._device(node),
                    config,
                    noise_deg=sensors.angle_noise_deg,
                    noise=seeded_noise(seed),
                    message=bound[0].message,
                    signal=bound[0].signal,
                )
                self.encoders.append(encoder)
                self.models[node] = encoder
                self.encoder = self.encoder or encoder
            elif config.profile == "cia404":
                pressure = PressureModel(
                    node,
                    self._device(node),
                    config,
                    signals={b.quantity.removesuffix("_bar"): b.signal for b in bound},
                    message=bound[0].message,
                    noise_bar=sensors.pressure_noise_bar,
                    noise=pressure_noise,
                )
                self.pressures.append(pressure)
                self.models[node] = pressure
                if "p1" in pressure.signals or self.pressure is None:
                    self.pressure = pressure
            elif config.profile == "dbc":
                sends = []
                for spec in self.codec.sent_by(node):
                    carried = tuple(b for b in bound if b.message == spec.name)
                    if carried:
                        sends.append((spec, carried))
                self.dbc_devices.append(
                    DbcDevice(
                        node,
                        config.node_id,
                        sends=sends,
                        heartbeat=find_heartbeat(self.codec, node),
                        obeys_nmt=has_nmt(self.codec, node),
                        noise_w=sensors.power_noise_w,
                        noise=seeded_noise(seed + 1),
                    )
                )
        self.device_bus = DeviceBus([model.device for model in self.models.values()], self._on_sync)
        self._index_models()
        self._simulator_ids = frozenset({0x600 + self.simulator.node_id, 0x000})
        self._own_ids = frozenset().union(*(self.codec.ids_sent_by(d.name) for d in self.dbc_devices)) | {
            0x580 + self.simulator.node_id,
            0x700 + self.simulator.node_id,
        }
        self._dbc_on_sync = [
            (device, spec, bindings)
            for device in self.dbc_devices
            for spec, bindings in device.sends
            if spec.send_type == "OnSync"
        ]
        self._cyclic = [
            _Cyclic(device, spec, bindings, 0.0)
            for device in self.dbc_devices
            for spec, bindings in self._dbc_messages(device)
            if spec.cycle_time_s and spec.send_type == "Cyclic"
        ]
        self.plant_defaults = self.plant.u.copy()  # what plant faults restore when they end

    def _index_models(self) -> None:
        """Which model an SDO request is for, by the node IDs the devices have now (LSS can change them)."""
        for model in self.models.values():
            model.node_id = model.device.node_id
        self._sdo_targets = {0x600 + model.node_id: model for model in self.models.values()}

    def _dbc_messages(self, device: DbcDevice) -> list[tuple[MessageSpec, tuple[Binding, ...]]]:
        """What a dbc device sends, in the DBC's order: its bound messages and its heartbeat."""
        carried = {spec.name: tuple(bindings) for spec, bindings in device.sends}
        return [
            (spec, carried.get(spec.name, ()))
            for spec in self.codec.sent_by(device.name)
            if spec.name in carried or spec.name == device.heartbeat
        ]

    def reset(self, preset: Preset | None = None) -> None:
        """Start over: fresh plant (optionally another preset), every device powers up again (boot-ups follow)."""
        self._build(preset or self.preset)
        self._load_t0 = 0.0  # a fresh plant's clock starts again
        for outbox in self.outboxes.values():
            outbox.reset_counters()
        self.inbox.forget()
        self.syncs = 0
        self.start(simulator=False)

    def _service(self, command: int, preset_name: str) -> None:
        """The simulator node's 0x2F00 command, after its SDO answer went out."""
        if command == SERVICE_SELECT_PRESET:
            kept = self._faults() if self.keep_state and preset_name == self.preset.name else {}
            preset = self._presets.get(preset_name) or load_preset(preset_name)
            self._presets[preset.name] = preset
            self.reset(preset)
            for node, (objects, state) in kept.items():  # a drive's fault outlives the run, as on a rig
                model = self.models[node]
                assert isinstance(model, DriveModel | LoaderModel)
                for (index, sub), value in objects.items():
                    model.device.set(index, value, sub)
                model.state = state
                model.refresh()
                log.info(
                    "%s: kept %s, 0x603F 0x%04X, 0x1003 %d errors",
                    node,
                    state.name,
                    objects[(0x603F, 0)],
                    objects.get((0x1003, 0), 0),
                )
        else:
            self.reset()
            self.simulator.set(0x2F01, self.preset.name)

    def _faults(self) -> dict[str, tuple[dict[tuple[int, int], int], State]]:
        """Each CiA-402 device's fault and error history (if it has either): the objects that tell them (0x603F,
        0x1001, 0x1003) and its state after the next power-up (a fault reaction under way ends in FAULT)."""
        kept = {}
        for node, model in self.models.items():
            if not isinstance(model, DriveModel | LoaderModel):
                continue
            device = model.device
            objects = {(index, sub): device.get(index, sub) for index, sub in device.error_objects()}
            if model.state.faulted or objects.get((0x1003, 0)):
                kept[node] = (objects, State.FAULT if model.state.faulted else State.SWITCH_ON_DISABLED)
        return kept

    def power_cycle(self, dbc_node: str, now: float) -> None:
        """The device loses power and boots again (fault ``drive_reboot``): EDS defaults, boot-up, pre-operational."""
        model = self.models[dbc_node]
        model.device.power_cycle(now)
        model.reboot()

    # ---- time ----------------------------------------------------------------------------------
    def now(self) -> float:
        if self.clock == "sync" or self._t0_wall is None:
            return self.plant.time
        return time.monotonic() - self._t0_wall

    def advance(self, dt: float) -> None:
        """Lock-step: move the plant by ``dt``, run the drive, let the devices' clocks move, send what falls due."""
        self._advance_plant(dt)
        self._after_step(self.plant.time, dt)

    def _after_step(self, now: float, dt: float) -> None:
        if self.injector is not None:
            self.injector.apply(now)
            self.injector.bus_events(now, dt)
        self.drive.supervise(self.plant, now)
        self.drive.publish(self.plant)
        if self.loader is not None:
            self.loader.supervise(now)
            self.loader.publish(self.plant)
        self.device_bus.tick(now)
        self._send_due(now)

    # ---- frames in -----------------------------------------------------------------------------
    def handle(self, msg: can.Message) -> None:
        """Process one received frame (ignores the emulator's own echoes)."""
        can_id = msg.arbitration_id
        if msg.is_remote_frame and not msg.is_extended_id:  # node guarding: the guarded device answers
            self.device_bus.handle(msg, self.now())
            return
        if msg.is_extended_id or msg.is_error_frame or can_id in self._own_ids:
            return
        if self.injector is not None and self.injector.received_lost(msg):
            return
        now = self.now()
        if can_id in self._simulator_ids:
            self.simulator.handle(msg, now)
            if can_id != 0x000:
                return
            decoded = self.inbox.feed(msg, now)
            if decoded is not None:
                self._dbc_nmt(int(decoded.values["NmtCommand"]), int(decoded.values["NmtNodeId"]), now)
        if can_id == SYNC_ID:
            self._sync_ok = (
                msg.dlc <= 1
            )  # a longer frame is no SYNC: the devices raise EMCY 0x8240, the plant waits
        self.device_bus.handle(msg, now)
        if can_id == LSS_REQUEST:
            self._index_models()
        model = self._sdo_targets.get(can_id)
        if model is self.drive or (model is not None and model is self.loader):
            model.on_sdo(now)  # a controlword written by SDO (pre-operational: a fault reset)
            model.refresh()  # 0x6061 follows 0x6060 at once
        elif isinstance(model, EncoderModel):
            model.preset_check(self.plant.angle_deg)

    def pump(self) -> int:
        """Handle every frame already waiting on the bus, without blocking; return how many."""
        count = 0
        while (msg := self.bus.recv(0.0)) is not None:
            self.handle(msg)
            count += 1
        return count

    def _on_sync(self, now: float) -> float | None:
        """Between the devices' SYNC phases: in ``sync`` mode the plant advances one period first, and
        what fell due (heartbeats, event-timer PDOs, the power meter's cyclic frames) goes out before
        the synchronous PDOs, so a bench that has every synchronous frame of this period has it all."""
        if not self._sync_ok:
            return None
        self.syncs += 1
        self.drive.on_command(now)  # the controlword the synchronous RPDO just applied
        if self.loader is not None:
            self.loader.on_command(now)
        if self.clock == "sync":
            self.advance(self.sync_period_s)
        else:
            self.drive.publish(self.plant)
        now = self.now()
        self._publish_sensors()
        for device, spec, bindings in self._dbc_on_sync:
            if device.operational:
                self._send_dbc(device, spec, bindings, now)
        return now

    def _publish_sensors(self) -> None:
        """Sensor values sampled for this SYNC's PDOs (noise drawn only while the device is operational)."""
        angle = self.plant.angle_deg
        for encoder in self.encoders:
            if encoder.operational:
                position = encoder.position(angle)
                if self.injector is not None:  # its seam takes and gives the TPDO's signal values
                    values = self.injector.values(encoder.message, {encoder.signal: float(position)})
                    position = int(values[encoder.signal])
                encoder.publish(position)
        for pressure in self.pressures:
            if pressure.operational:
                values = pressure.values(self.plant)
                if self.injector is not None:
                    values = self.injector.values(pressure.message, values)
                pressure.publish(values)

    def _comm_loss(self, dbc_node: str, code: int, reaction: int) -> None:
        log.info("%s: communication loss 0x%04X, reaction %d", dbc_node, code, reaction)
        if self.models.get(dbc_node) is self.drive:
            self.drive.on_comm_loss(code, reaction, self.now())
        elif self.loader is not None and self.models.get(dbc_node) is self.loader:
            self.loader.on_comm_loss(code, reaction, self.now())

    def _nmt_obeyed(self, dbc_node: str, command: int) -> None:
        self._index_models()
        self.models[dbc_node].on_nmt(command)

    def _dbc_nmt(self, command: int, node_id: int, now: float) -> None:
        for device in self.dbc_devices:
            if node_id in (0, device.node_id) and device.on_nmt(command):
                self.outboxes[device.name].reset_counters()
                device.energy_offset_j = self.plant.energy_j
        self.announce_boot_ups(now)

    # ---- frames out ----------------------------------------------------------------------------
    def start(self, simulator: bool = True) -> None:
        """Power on: every device sends its boot-up and waits in pre-operational for NMT start."""
        if self._t0_wall is None or simulator:
            self._t0_wall = time.monotonic()
        now = self.now()
        for cyclic in self._cyclic:
            cyclic.next_due = now
        if simulator:
            self.simulator.boot(now)
        self.device_bus.boot(now)
        self.announce_boot_ups(now)

    def announce_boot_ups(self, now: float) -> None:
        """Send the boot-up heartbeat of each dbc device that (re)booted (one without a heartbeat just boots)."""
        for device in self.dbc_devices:
            if device.boot_pending:
                if device.heartbeat is not None:
                    self.transmit(self.codec.encode(device.heartbeat, {"NmtState": 0}, timestamp=now))
                device.booted()

    def _send_due(self, now: float) -> None:
        for cyclic in self._cyclic:
            if cyclic.next_due > now + 1e-9:
                continue
            period = cyclic.spec.cycle_time_s or 1.0
            while cyclic.next_due <= now + 1e-9:
                cyclic.next_due += period
            device = cyclic.device
            if cyclic.spec.name == device.heartbeat:
                self.transmit(
                    self.codec.encode(cyclic.spec.name, {"NmtState": device.nmt_state}, timestamp=now)
                )
            elif device.operational:
                self._send_dbc(device, cyclic.spec, cyclic.bindings, now)

    def emergency(self, model: DeviceModel | None, code: int, register: int = 0x01) -> None:
        """A device's EMCY for a fault of its application (code 0 = error reset).

        :raises ValueError: the station has no such CANopen device (its quantity comes from a dbc device).
        """
        if model is None:
            raise ValueError("an EMCY fault needs a CANopen device of that kind in the station")
        if code:
            model.device.emcy(code, register)
        else:
            model.device.clear_errors()

    def _send_dbc(
        self, device: DbcDevice, spec: MessageSpec, bindings: tuple[Binding, ...], now: float
    ) -> None:
        values = device.values(spec, bindings, self.plant)
        if self.injector is not None:
            values = self.injector.values(spec.name, values)
        self.transmit(self.outboxes[device.name].frame(spec.name, values, timestamp=now))

    # ---- serving ---------------------------------------------------------------------------------
    def serve(self, stop: Callable[[], bool], poll: bool = False) -> None:
        """Serve until ``stop()`` is true: blocking receive in ``sync`` mode, ticks of ``realtime_tick_s`` in ``realtime``.

        ``poll`` (realtime only) busy-polls the bus instead of sleeping in it: one core for a
        SYNC-to-answer latency that no longer includes waking an idle CPU (≈0.5 ms on VMs).
        """
        self.start()
        if self.clock == "sync":
            while not stop():
                msg = self.bus.recv(0.05)
                if msg is not None:
                    self.handle(msg)
            return
        assert self._t0_wall is not None
        tick = self.realtime_tick_s
        deadline = self._t0_wall + tick
        while not stop():
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.bus.recv(0.0 if poll else remaining)
                if msg is not None:
                    self.handle(msg)
            # what arrived while this process was not running is handled before the step: a starved host must
            # not look to the devices' supervision (RPDO deadline, heartbeat consumer) like a silent bench
            for _ in range(MAX_DRAIN_FRAMES):
                if (msg := self.bus.recv(0.0)) is None:
                    break
                self.handle(msg)
            self._advance_plant(deadline - self._t0_wall - self.plant.time)
            self.drive.on_command(self.now())  # an event-driven RPDO takes effect without a SYNC
            if self.loader is not None:
                self.loader.on_command(self.now())
            self._after_step(self.now(), tick)
            deadline += tick
            if time.monotonic() - deadline > 0.1:  # stalled (machine suspended): resynchronise
                deadline = time.monotonic() + tick

    def can_filters(self) -> list[can.typechecking.CanFilter]:
        """python-can receive filters for what the emulator may listen to (NMT, SYNC, RPDOs, SDO requests,
        heartbeats and node-guarding requests, LSS requests): on SocketCAN the kernel drops the rest, so a flood
        of other ids costs nothing."""
        wanted = [
            (0x000, 0x7FF),
            (SYNC_ID, 0x7FF),
            (0x200, 0x780),
            (0x300, 0x780),
            (0x400, 0x780),
            (0x500, 0x780),
            (0x600, 0x780),
            (0x700, 0x780),
            (LSS_REQUEST, 0x7FF),
        ]
        return [{"can_id": can_id, "can_mask": mask, "extended": False} for can_id, mask in wanted]

    def describe(self) -> str:
        lines = [
            f"plant emulator: preset {self.preset.name}, clock {self.clock}, SYNC period {self.sync_period_s * 1e3:g} ms"
        ]
        dbc_devices = {device.name: device for device in self.dbc_devices}
        for config in self.configs.values():
            node = config.dbc_node
            if node in self.models:
                what, sent = f"{config.profile} {config.eds}", self.codec.sent_by(node)
            elif node in dbc_devices:
                device = dbc_devices[node]
                what = f"dbc, no SDO{'' if device.obeys_nmt else ', no NMT'}"
                sent = tuple(spec for spec, _ in self._dbc_messages(device))
            else:
                lines.append(
                    f"  node {config.node_id} {node} ({config.profile}, role {config.role}): not served"
                )
                continue
            where = f"node {config.node_id}" if config.node_id else "no node ID"
            lines.append(
                f"  {where} {node} ({what}): " + ", ".join(f"{s.name} 0x{s.frame_id:03X}" for s in sent)
            )
        lines.append(
            f"  node {self.simulator.node_id} simulator (service SDO: 0x2F00 command, 0x2F01 preset, "
            f"0x2F02 clock, 0x2F03 version, 0x2F04 SYNC period, 0x2F10 gear nameplate)"
        )
        return "\n".join(lines)
