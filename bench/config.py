"""Station and campaign files: their schema; loading a station, with the checks made before anything moves.

A campaign is loaded and checked by :mod:`bench.campaign.load` (its checks need the controllers, the
references and the metrics, which build on this schema).

A *station* says what is plugged in (bus, devices with their node IDs, the bench as CANopen
master, SYNC, control period, safety limits, where the plant is). A *campaign* says what to do (tests, controllers, presets, repeats, limits). They are
separate files so that the same campaign runs on the emulator, on vcan0 and on the rig.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from datetime import date
from pathlib import Path
from typing import Any, Literal

from bench.montecarlo import MonteCarloSpec
from bench.ship_schema import AutopilotSpec, WaveSpec, ZigZagSpec
from dbc import dbc_path
from drivers.bindings import check_quantities, station_bindings
from drivers.busload import PlannedLoad, planned_load
from drivers.devices import (
    DeviceConfig,
    MasterConfig,
    PdoConfig,
    SyncConfig,
    default_devices,
    eds_path,
    loader_of,
    object_dictionary,
)
from drivers.errors import ProtocolError
from drivers.limits import BenchLimits, outside
from drivers.pdo import pdo_mappings, unmapped_hint
from drivers.protocol import Codec
from drivers.scaling import unread_scaling
from drivers.transport import BusConfig
from drivers.yamlconfig import (
    FOLDER_NAME,
    LOADER_SET,
    ConfigError,
    LocatedDict,
    build,
    config_path,
    load_yaml,
    ranged,
)
from plant_emulator.faults import Fault
from plant_emulator.loads import LoadSpec

PACKAGE_DIR = Path(__file__).parent
STATIONS_DIR = PACKAGE_DIR / "stations"
CAMPAIGNS_DIR = PACKAGE_DIR / "campaigns"
RUDDER_LIMIT_DEG = 35.0  # SOLAS hard-over; no reference may go beyond it


# ---- station ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BusSection:
    interface: str = "virtual"
    channel: str = "rudder-bench"
    bitrate: int = ranged(1_000_000, 10_000, 8_000_000, "bit/s")
    options: dict[str, Any] = field(default_factory=dict)

    def to_bus_config(self) -> BusConfig:
        return BusConfig(self.interface, self.channel, self.bitrate, dict(self.options))


@dataclass(frozen=True)
class SafetyConfig:
    """Limits enforced below every controller. Angles in degrees of rudder."""

    angle_command_limit_deg: float = ranged(35.0, 1.0, 35.0, "references are clamped to this")
    angle_trip_deg: float = ranged(36.0, 1.0, 40.0, "measured angle beyond this trips")
    # capped by the steering drive's own 0x6080/0x6072 (its motor's), checked at load and at commissioning
    speed_limit_rpm: float = ranged(3000.0, 1.0, 1e6, "motor speed command limit, inside the drive's 0x6080")
    torque_limit_nm: float = ranged(47.6, 0.1, 1e7, "motor torque command limit, inside the drive's 0x6072")
    speed_slew_rpm_per_s: float = ranged(1.0e6, 1.0, 1.0e7, "speed command slew limit")
    torque_slew_nm_per_s: float = ranged(1.0e5, 1.0, 1.0e7, "torque command slew limit")
    stale_periods: int = ranged(3, 1, 1000, "an OnSync sensor missing longer than this many periods trips")
    cyclic_stale_factor: float = ranged(
        3.0, 1.5, 100.0, "a cyclic message older than this many cycle times trips"
    )
    power_meter_max_age_s: float = ranged(
        0.02, 0.001, 10.0, "the power meter is a measurement, not a control input: 20 ms"
    )
    heartbeat_timeout_s: float = ranged(0.35, 0.05, 10.0, "a node heartbeat older than this trips")
    max_overruns: int = ranged(50, 0, 1_000_000, "more late periods than this within overrun_window_s trips")
    overrun_window_s: float = ranged(1.0, 0.01, 3600.0)
    enable_timeout_s: float = ranged(0.5, 0.01, 30.0, "CiA-402 enable sequence timeout")
    stop_timeout_s: float = ranged(1.0, 0.01, 30.0, "quick stop must reach standstill in this time")
    startup_timeout_s: float = ranged(
        2.0, 0.01, 60.0, "every node must answer SYNC within this after NMT start"
    )
    encoder_plausibility_deg: float = ranged(
        1.0, 0.0, 90.0, "angle change vs pump flow mismatch that trips (0 = off)"
    )
    plausibility_window_s: float = ranged(0.1, 0.005, 10.0)

    def __post_init__(self) -> None:
        if self.angle_trip_deg <= self.angle_command_limit_deg:
            raise ValueError("angle_trip_deg must be above angle_command_limit_deg")


@dataclass(frozen=True)
class GearSpec:
    """Nameplate data of the gear the controllers may use (never the emulator's friction truth)."""

    pump_displacement_m3_rev: float = ranged(1.0e-5, 1e-8, 1e-2)
    vane_displacement_m3_rad: float = ranged(2.5e-3, 1e-6, 1.0)
    rudder_inertia_kg_m2: float = ranged(50.0, 1e-3, 1e6)
    motor_inertia_kg_m2: float = ranged(1.6e-3, 1e-6, 1.0)
    oil_volume_m3: float = ranged(4.0e-3, 1e-6, 1.0, "both sides incl. lines")
    bulk_modulus_pa: float = ranged(7.0e8, 1e6, 1e10)
    leakage_m3_s_pa: float = ranged(3.0e-12, 0.0, 1e-9)
    pump_efficiency: float = ranged(0.9, 0.1, 1.0)
    relief_pressure_pa: float = ranged(
        12.5e6, 1e5, 1e8, "cross-port relief setting (metrics compare peak pressure with it)"
    )
    design_pressure_pa: float = ranged(0.0, 0.0, 1e9, "design pressure (SOLAS II-1/29.2.2; 0 = not given)")

    @property
    def ratio(self) -> float:
        """Rudder rad per motor rad."""
        return self.pump_displacement_m3_rev / (2 * math.pi * self.vane_displacement_m3_rad)

    @property
    def pump_m3_rad(self) -> float:
        """q_p: pump displacement per motor radian."""
        return self.pump_displacement_m3_rev / (2 * math.pi)

    @property
    def capacitance_m3_pa(self) -> float:
        """C_h = V_t / (4·βe): oil volume the load pressure stores per pascal."""
        return self.oil_volume_m3 / (4 * self.bulk_modulus_pa)

    def mismatches(self, nameplate: Mapping[str, float]) -> list[tuple[str, float, float]]:
        """(key, this value, ``nameplate``'s) for each key of ``nameplate`` this one does not match (to 1e-9)."""
        return [
            (key, getattr(self, key), value)
            for key, value in nameplate.items()
            if not math.isclose(getattr(self, key), value, rel_tol=1e-9)
        ]


#: A run's raw-trace files, made from its can.rec: candump can.log, Vector ASC, BLF, and the run's ASAM MDF4
TRACE_FORMATS = ("log", "asc", "blf", "mf4")


@dataclass(frozen=True)
class RealtimeConfig:
    """A station's ``realtime:`` section: what the loop of a real-time run asks of the kernel and the collector
    (applied by :class:`bench.rig.realtime.RealtimeSetup`)."""

    sched: Literal["other", "fifo", "rr"] = "other"
    priority: int = ranged(0, 0, 99, "SCHED_FIFO/RR priority 1..99 (0 with other)")
    cpus: tuple[int, ...] = ()  # the CPUs the loop thread may run on; () = as started
    lock_memory: bool = False  # mlockall(MCL_CURRENT | MCL_FUTURE): no page faults mid-run
    gc: Literal["normal", "frozen"] = "normal"  # frozen: gc.freeze() and gc.disable() during the periods

    def __post_init__(self) -> None:
        if self.sched == "other" and self.priority:
            raise ValueError("priority: only with sched fifo or rr (other has no priority)")
        if self.sched != "other" and not 1 <= self.priority <= 99:
            raise ValueError(f"priority: sched {self.sched} needs a priority 1..99")
        if any(cpu < 0 for cpu in self.cpus):
            raise ValueError(f"cpus: {list(self.cpus)}: CPU numbers start at 0")


@dataclass(frozen=True)
class Instrument:
    """A measuring instrument of the station, listed with its calibration on the certificate (bench certificate)."""

    name: str
    type: str
    serial: str
    calibration: str  # the calibration certificate's reference
    due: str  # calibration due date, YYYY-MM-DD

    def __post_init__(self) -> None:
        for key in ("name", "type", "serial", "calibration"):
            if not str(getattr(self, key)).strip():
                raise ValueError(f"instrument {self.name or '?'}: {key} is empty")
        if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", str(self.due)):
            raise ValueError(f"instrument {self.name}: due {self.due!r} is not a date YYYY-MM-DD")
        try:
            date.fromisoformat(self.due)
        except ValueError as error:
            raise ValueError(f"instrument {self.name}: due {self.due!r}: {error}") from None


@dataclass(frozen=True)
class StationConfig:
    name: str = field(default="station", metadata=FOLDER_NAME)
    description: str = ""
    bus: BusSection = field(default_factory=BusSection)
    # shipped names in dbc/ or paths relative to the station file (absolute once loaded); a list is merged into one
    dbc: str | tuple[str, ...] = "rudder_bench.dbc"
    devices: dict[str, DeviceConfig] = field(
        default_factory=default_devices
    )  # name -> device; absent: the shipped rig
    master: MasterConfig = field(default_factory=MasterConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    emulator_node_id: int = ranged(126, 1, 127, "the plant emulator's simulator node (service SDO server)")
    period_s: float = ranged(1e-3, 2e-4, 0.05, "control period = SYNC period")
    clock: Literal["sync", "realtime"] = "sync"
    emulator: Literal["in_process", "external", "none"] = "in_process"
    preset: str = "realistic"
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    gear: GearSpec = field(default_factory=GearSpec)
    gear_given: bool = field(
        default=False, metadata=LOADER_SET
    )  # the file has a gear: section: with an emulator, it must agree
    response_timeout_s: float = ranged(1.0, 1e-4, 60.0, "sync clock: wall time to wait for a period's frames")
    # asc, blf, mf4: that file beside can.log; none; or a list of TRACE_FORMATS, exactly those (trace_formats);
    # the default is run.mf4 alone (docs/results.md#storage: the smallest run folder that loses nothing)
    trace: str | tuple[str, ...] = ("mf4",)
    # mf4: signals.csv goes into run.mf4 at the run's end (when the trace makes one); csv: it stays as well
    signals: Literal["mf4", "csv"] = "mf4"
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)  # the loop thread of a real-time run
    instruments: tuple[Instrument, ...] = ()  # with their calibration references, for the certificate
    source: str = field(
        default="", metadata=LOADER_SET
    )  # the file it came from; EDS/DCF paths are relative to it

    @property
    def base_dir(self) -> Path | None:
        return Path(self.source).parent if self.source else None

    def __post_init__(self) -> None:
        named = (self.trace,) if isinstance(self.trace, str) else self.trace
        allowed = ("none", *TRACE_FORMATS) if isinstance(self.trace, str) else TRACE_FORMATS
        if wrong := [name for name in named if name not in allowed]:
            raise ValueError(f"trace: {wrong[0]!r} is not one of {', '.join(allowed)}")
        if self.emulator == "in_process" and self.bus.interface != "virtual":
            raise ValueError(
                "emulator: in_process needs bus.interface: virtual (use external for other buses)"
            )
        if self.clock == "sync" and self.emulator == "none":
            raise ValueError("clock: sync needs an emulator; a real rig runs with clock: realtime")
        owners: dict[int, str] = {self.master.node_id: "master"}
        if self.emulator != "none":
            if self.emulator_node_id in owners:
                raise ValueError(f"emulator_node_id {self.emulator_node_id} is taken by master")
            owners[self.emulator_node_id] = "emulator_node_id"
        for name, device in self.devices.items():
            if not device.node_id:
                continue  # a dbc device without a node ID (an IVT-S)
            if device.node_id in owners:
                raise ValueError(
                    f"devices.{name}: node ID {device.node_id} is taken by {owners[device.node_id]}"
                )
            owners[device.node_id] = f"devices.{name}"
        loader_of(
            self.devices
        )  # at most one load simulator, on its DBC node (before the general rule: it says more)
        nodes = [device.dbc_node for device in self.devices.values()]
        for name, device in self.devices.items():
            if nodes.count(device.dbc_node) > 1:
                raise ValueError(f"devices.{name}.dbc_node: {device.dbc_node} is served by two devices")
        check_quantities(self.devices)
        _named_once("instruments", [instrument.name for instrument in self.instruments])
        drives = [(n, d) for n, d in self.devices.items() if d.profile == "cia402" and d.role == "drive"]
        for name, drive in drives:
            for problem in outside(
                BenchLimits(self.safety.speed_limit_rpm, self.safety.torque_limit_nm),
                drive.limits.max_motor_speed_rpm,
                drive.limits.max_torque_nm,
            ):
                raise ValueError(f"devices.{name}.limits: {problem}")

    @property
    def trace_formats(self) -> tuple[str, ...]:
        """The raw trace's files after a run: a single name is that format beside can.log (``log``), as
        before lists were taken; ``none`` is no trace."""
        if isinstance(self.trace, str):
            return () if self.trace == "none" else tuple(dict.fromkeys(("log", self.trace)))
        return tuple(dict.fromkeys(self.trace))

    @property
    def dbc_files(self) -> tuple[str, ...]:
        return (self.dbc,) if isinstance(self.dbc, str) else self.dbc

    @property
    def drive(self) -> tuple[str, DeviceConfig]:
        """The steering drive (the one cia402 device with role drive, checked above): its name and description."""
        return next((n, d) for n, d in self.devices.items() if d.profile == "cia402" and d.role == "drive")

    @property
    def loader(self) -> DeviceConfig | None:
        """The load simulator on the rudder stock (a cia402 device with ``role: loader``), if the station has one."""
        return loader_of(self.devices)

    def node_ids(self) -> dict[str, int]:
        """DBC node -> CANopen node ID, for the codec (COB-IDs move with node IDs)."""
        return {
            "BENCH": self.master.node_id,
            **{device.dbc_node: device.node_id for device in self.devices.values() if device.node_id},
        }


def _named_once(key: str, names: list[str]) -> None:
    if twice := sorted({name for name in names if names.count(name) > 1}):
        raise ValueError(f"{key}: {twice[0]!r} is named twice")


def load_station(name_or_path: str | None) -> StationConfig:
    """Load a shipped station by name or a station file; None gives the embedded default.

    Every file it names (DBC, EDS/DCF, the emulator's preset) is found and read here, before any bus opens.
    """
    if name_or_path is None:
        return StationConfig(name="emulated", description="embedded default: emulator on an in-process bus")
    path = config_path(name_or_path, STATIONS_DIR, "station")
    raw = load_yaml(path)
    source = str(path)
    station = build(StationConfig, raw, source)
    line = raw.key_lines.get("dbc", "?") if isinstance(raw, LocatedDict) else "?"
    files = []
    for name in station.dbc_files:
        dbc = dbc_path(name, path.parent)
        if not dbc.is_file():
            raise ConfigError(
                f"{path}, line {line}, key dbc",
                f"no such DBC file {dbc} (and no shipped DBC {name!r} in dbc/)",
            )
        files.append(str(dbc))
    station = replace(
        station,
        preset=resolve_preset(station.preset, path.parent),
        dbc=files[0] if isinstance(station.dbc, str) else tuple(files),
        source=source,
        gear_given=isinstance(raw, dict) and "gear" in raw,
    )
    for name, device in station.devices.items():
        if device.profile != "dbc":
            _check_eds(device, station.base_dir, _key_at(source, raw, "devices", name, "eds"))
    _check_bindings(station, raw, source, line)
    if (
        station.emulator != "none"
    ):  # the preset an emulator plays unless a campaign names one (bench check, identify)
        from plant_emulator.params import load_preset  # late: it imports the schema above

        try:
            load_preset(station.preset)
        except ConfigError as error:
            raise ConfigError(_key_at(source, raw, "preset"), str(error)) from None
    return station


def _check_eds(device: DeviceConfig, base_dir: Path | None, where: str) -> None:
    """The device's EDS/DCF exists and is one (parsed as the emulator and commissioning will parse it, then cached).

    Its unit objects are not required here: commissioning reads them from the device by SDO (drivers.scaling)."""
    path = eds_path(device, base_dir)
    if not path.is_file() and not path.is_dir():
        raise ConfigError(
            where, f"no such EDS/DCF file {path} (and no shipped EDS {device.eds!r} in drivers/eds/)"
        )
    try:
        object_dictionary(path, device.node_id)
    except ValueError as error:  # EdsError: not an EDS, or not one canopen reads
        raise ConfigError(where, str(error)) from None


def _key_at(source: str, raw: Any, *keys: str) -> str:
    """``source, line N, key a.b.c`` for a key of the raw YAML (its line if the file gives the key, else its parent's)."""
    line, node = None, raw
    for key in keys:
        if not isinstance(node, LocatedDict) or key not in node:
            break
        line, node = node.key_lines.get(key, line), node[key]
    return f"{source}{f', line {line}' if line else ''}, key {'.'.join(keys)}"


def _check_mapped_objects(
    station: StationConfig, codec: Codec, raw: Any, source: str, dbc_line: int | str
) -> None:
    """Each device's EDS/DCF has every object the DBC maps into the PDOs it uses: commissioning writes those
    mappings and the emulator serves them, so a partial EDS is refused here, not on the bus."""
    for name, device in station.devices.items():
        if device.profile == "dbc":
            continue
        path = eds_path(device, station.base_dir)
        od = object_dictionary(path, device.node_id)  # parsed by _check_eds already: from the cache
        try:
            derived = {mapping.message: mapping for mapping in pdo_mappings(codec, device.dbc_node)}
        except ProtocolError as error:
            raise ConfigError(f"{source}, line {dbc_line}, key dbc", str(error)) from None
        for chosen in device.pdos or [PdoConfig(message) for message in derived]:
            if chosen.message not in derived:
                raise ConfigError(
                    _key_at(source, raw, "devices", name, "pdos"),
                    f"{chosen.message} is not a CANopenPdo "
                    f"message of {device.dbc_node} in the DBC (has: {', '.join(derived) or 'none'})",
                )
            for obj in derived[chosen.message].objects:
                if not _has_object(od, obj.index, obj.subindex):
                    raise ConfigError(
                        _key_at(source, raw, "devices", name, "eds"),
                        f"{path}: has no object "
                        f"0x{obj.index:04X}.{obj.subindex}, which the DBC maps into {chosen.message}: "
                        + unmapped_hint(obj.index, obj.subindex, chosen.message),
                    )


def _has_object(od: Any, index: int, sub: int) -> bool:
    """``index.sub`` is in canopen's object dictionary ``od`` (a record's or array's sub-index, or a variable's 0)."""
    entry = od.get(index)
    if entry is None:
        return False
    return sub in entry if hasattr(entry, "subindices") else sub == 0


def _check_bindings(station: StationConfig, raw: Any, source: str, dbc_line: int | str) -> None:
    """The station's DBC files merge and carry every message and signal its devices bind (errors name file, line, key)
    and the objects its devices' PDOs map."""
    try:
        codec = Codec(station.dbc_files, node_ids=station.node_ids())
    except ProtocolError as error:
        raise ConfigError(f"{source}, line {dbc_line}, key dbc", str(error)) from None
    try:
        # the signals are bound here; the units are what commissioning reads from the devices, never EDS defaults
        unread = {name: unread_scaling(name, device) for name, device in station.devices.items()}
        station_bindings(station.devices, codec, {n: s for n, s in unread.items() if s is not None})
    except (ProtocolError, ValueError) as error:
        device = str(error).split(" ", 1)[0].removeprefix("devices.")
        devices = raw.get("devices") if isinstance(raw, LocatedDict) else None
        if (
            not isinstance(devices, LocatedDict) or device not in devices.key_lines
        ):  # the shipped devices: the DBC lacks it
            raise ConfigError(f"{source}, line {dbc_line}, key dbc", str(error)) from None
        entry = devices[device]
        key, line = f"devices.{device}", devices.key_lines[device]
        for sub in ("signals", "channels"):
            if isinstance(entry, LocatedDict) and sub in entry.key_lines:
                key, line = f"devices.{device}.{sub}", entry.key_lines[sub]
        raise ConfigError(f"{source}, line {line}, key {key}", str(error).split(": ", 1)[-1]) from None
    _check_mapped_objects(station, codec, raw, source, dbc_line)
    _check_bus_load(station, codec, raw, source)


def _check_bus_load(station: StationConfig, codec: Codec, raw: Any, source: str) -> None:
    """A rig station (``emulator: none``) whose planned bus load is above 90 % of its bitrate is refused: frames
    would queue behind each other every period (drivers.busload; with an emulator ``bench check`` only says so)."""
    if station.emulator != "none":
        return
    plan = station_bus_load(station, codec)
    if plan.verdict == "refuse":
        raise ConfigError(_key_at(source, raw, "bus", "bitrate"), plan.line())


def station_bus_load(station: StationConfig, codec: Codec) -> PlannedLoad:
    """The station's planned bus load (``bench check`` prints it)."""
    return planned_load(
        codec, station.devices, station.master, station.sync, station.period_s, station.bus.bitrate
    )


# ---- campaign -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReferenceSpec:
    """A reference profile; which keys apply depends on ``type`` (checked in :mod:`bench.references`)."""

    type: Literal[
        "step",
        "sine",
        "ramp",
        "chirp",
        "table",
        "hold",
        "zigzag",
        "autopilot",
        "stepped_sine",
        "slow_triangle",
        "micro_steps",
    ]
    amplitude_deg: float = ranged(0.0, -90.0, 90.0)
    at_s: float = ranged(0.0, 0.0, 3600.0, "step time / start of a sine, ramp or chirp")
    initial_deg: float = ranged(0.0, -90.0, 90.0)
    offset_deg: float = ranged(0.0, -90.0, 90.0)
    frequency_hz: float = ranged(0.0, 0.0, 50.0)
    phase_deg: float = ranged(0.0, -360.0, 360.0)
    rate_deg_s: float = ranged(0.0, -100.0, 100.0)
    final_deg: float | None = None
    f0_hz: float = ranged(0.05, 0.0, 50.0)
    f1_hz: float = ranged(2.0, 0.0, 50.0)
    sweep_s: float = ranged(10.0, 0.01, 3600.0)
    # characterisation (docs/characterisation.md): stepped sine f0_hz..f1_hz, slow triangle, micro-steps
    steps: int = ranged(8, 1, 1000, "stepped_sine: frequencies; micro_steps: step sizes")
    cycles: int = ranged(3, 1, 10000, "measured periods per frequency, triangle periods, steps per size")
    min_step_deg: float = ranged(0.005, 0.0, 10.0)
    max_step_deg: float = ranged(0.5, 0.0, 10.0)
    hold_s: float = ranged(1.0, 0.01, 3600.0, "micro_steps: time each step is held")
    file: str = ""
    time_column: str = "time_s"
    angle_column: str = "angle_deg"
    ship: str = ""  # zigzag, autopilot: a shipped ship (bench/ships/) or a ship file relative to the campaign
    zigzag: ZigZagSpec | None = None
    autopilot: AutopilotSpec | None = None
    waves: WaveSpec | None = None


@dataclass(frozen=True)
class FaultExpectation:
    """What the bench must do about a test's faults: trip (for a reason, within a latency) or ride through."""

    behaviour: Literal[
        "trip", "ride_through", "alarm"
    ]  # alarm: raise the named alarm (bench/results/alarms.py)
    reason: str = ""  # the trip reason, or the alarm's name
    within_periods: int = ranged(1, 0, 1_000_000)
    clause: str = ""  # the rule it checks (IACS UR E25 ...): the verdict is named by it


@dataclass(frozen=True)
class RecordingSpec:
    """How much of a run goes to disk. ``full``: every period and every frame. ``long`` (endurance runs):
    every ``decimate``-th row of signals.csv (and each row where phase, drive state or safety flags change),
    and of the raw trace only the frames within ``ring_s`` of an event (start, EMCY, a safety
    intervention, an operator mark, the end: a trip ends the run)."""

    mode: Literal["full", "long"] = "full"
    decimate: int = ranged(10, 1, 1_000_000)
    ring_s: float = ranged(30.0, 0.0, 3600.0)


#: An inspection and test plan's point types: hold (work stops until the surveyor signs), witness (the surveyor is
#: asked to attend), review (the records are reviewed afterwards).
Inspection = Literal["hold", "witness", "review"]


@dataclass(frozen=True)
class WitnessStep:
    """A question asked of the operator around a test ("relief valve lifted?"), its answer, name and time kept in
    the run's record; the campaign holds until it is answered (bench.campaign.witness)."""

    id: str = field(metadata=FOLDER_NAME)  # the key of its answer in ``bench run --answers FILE``
    question: str
    answer: Literal["yes_no", "text"] = "yes_no"
    expect: Literal["", "yes", "no"] = ""  # a yes/no answer other than this fails the run
    when: Literal["before", "after"] = "after"  # before: a hold point, the test does not start until answered

    def __post_init__(self) -> None:
        if self.expect and self.answer != "yes_no":
            raise ValueError(f"witness {self.id}: expect goes with answer: yes_no")


@dataclass(frozen=True)
class CampaignTest:
    name: str = field(metadata=FOLDER_NAME)
    reference: ReferenceSpec
    duration_s: float = ranged(1.0, 0.01, 7200.0)
    faults: tuple[Fault, ...] = ()  # injected by an in-process emulator, times from the test start
    expect: FaultExpectation | None = None
    load: LoadSpec | None = (
        None  # external load on the stock (plant_emulator/loads.py); none: the preset's own
    )
    recording: RecordingSpec | None = None  # none: the campaign's
    witness: tuple[WitnessStep, ...] = ()  # questions the operator answers before or after the test
    inspection: Inspection = "review"  # H/W/R of its rows on the certificate (a limit's own wins)


@dataclass(frozen=True)
class ControllerSpec:
    name: str = field(metadata=FOLDER_NAME)
    type: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class LimitSpec:
    """A pass/fail limit on one metric, optionally for some tests, controllers or presets only."""

    metric: str
    min: float | None = None
    max: float | None = None
    tests: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ()
    presets: tuple[str, ...] = ()
    clause: str = (
        ""  # the rule it checks ("SOLAS II-1/29.3.2 35°→30°"): bench run prints its verdict by this name
    )
    title: str = ""  # a rules file's rule (bench/rulebook.py): what it asks, and its document/edition/clause
    source: str = ""
    inspection: Literal["", "hold", "witness", "review"] = ""  # H/W/R on the certificate; "": the test's

    def __post_init__(self) -> None:
        if self.min is None and self.max is None:
            raise ValueError(f"limit on {self.metric} needs min or max")

    def applies(self, test: str, controller: str, preset: str) -> bool:
        return (
            (not self.tests or test in self.tests)
            and (not self.controllers or controller in self.controllers)
            and (not self.presets or preset in self.presets)
        )

    def passes(self, value: float | None) -> bool:
        if value is None or math.isnan(value):
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)


@dataclass(frozen=True)
class CampaignConfig:
    name: str = field(metadata=FOLDER_NAME)
    tests: tuple[CampaignTest, ...]
    controllers: tuple[ControllerSpec, ...]
    description: str = ""
    presets: tuple[str, ...] = ("realistic",)
    repeats: int = ranged(1, 1, 1000)
    limits: tuple[LimitSpec, ...] = ()
    rules: tuple[str, ...] = ()  # rules files applied to every run (NAME_OR_FILE[:VARIANT], docs/rules.md)
    montecarlo: MonteCarloSpec | None = None  # presets drawn from distributions (bench/montecarlo.py)
    recording: RecordingSpec = field(default_factory=RecordingSpec)  # a test's own recording: wins
    source: str = ""  # the file it came from (set by the loader)

    def __post_init__(self) -> None:
        _named_once("witness ids", [step.id for test in self.tests for step in test.witness])

    def recording_of(self, test: CampaignTest) -> RecordingSpec:
        return test.recording or self.recording

    @property
    def base_dir(self) -> Path:
        """Relative paths in the campaign (tables, presets, friction files) are relative to its file."""
        return Path(self.source).parent if self.source else Path(".")


def resolve_preset(preset: str, base_dir: Path) -> str:
    """A preset named by a relative file path in a file is relative to that file (a name stays a name)."""
    if preset.endswith((".yaml", ".yml")) and not Path(preset).is_absolute():
        return str(base_dir / preset)
    return preset


def command_line_preset(preset: str) -> str:
    """A preset file given on the command line is relative to the current folder, whatever campaign it joins."""
    return resolve_preset(preset, Path.cwd())
