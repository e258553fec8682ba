"""The application side of the emulated devices: what each device of the rig does with its objects.

The CANopen side (object dictionary, SDO, NMT, heartbeat, PDOs from the current mapping,
communication-loss supervision) is :class:`~plant_emulator.canopen_devices.EmulatedDevice`. The models
here only read and write objects, in the device's raw units (read from its own objects: 0x60A9,
0x6076, 0x6075, 0x6001/0x6002, 0x6132), as the device's application would: the drive reads
0x6040/0x60FF/0x6071/0x6060 and writes 0x6041/0x606C/0x6077/0x6061/0x603F/0x6078/0x6079; the
load simulator, a second CiA-402 drive beside it (same state machine and comm-loss reactions), reads
0x6040/0x6071/0x6060 and writes 0x6041/0x6077/0x606C/0x6061; the encoder writes 0x6004 (0x6003
presets it); a pressure transmitter writes 0x9130, 0x7130 or 0x6130 for its bound channels. A ``dbc`` device (the lab-built power meter, an IVT-S) has no object dictionary: it sends
the DBC messages its station binds, each bound signal encoded through the inverse of its binding,
with NMT and a boot-up only if the DBC says it obeys NMT.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence, Set
from dataclasses import dataclass, field
from typing import Final

import numpy as np

from drivers import cia402
from drivers.bindings import Binding
from drivers.channel import (
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STATE_BOOTUP,
    NMT_STATE_OPERATIONAL,
    NMT_STATE_PRE_OPERATIONAL,
    NMT_STATE_STOPPED,
    NMT_STOP,
)
from drivers.cia402 import Command, State
from drivers.devices import DeviceConfig
from drivers.protocol import COUNTER, CRC, MessageSpec
from drivers.scaling import (
    AI_PROCESS_VALUES,
    AI_PV_INTEGER16,
    AI_PV_INTEGER32,
    AI_PV_REAL32,
    DriveScaling,
    EncoderScaling,
    ObjectReader,
    PressureScaling,
    drive_scaling,
    encoder_scaling,
    pressure_scaling,
)
from drivers.units import DEG_S_PER_RPM
from plant_emulator.canopen_devices import OPERATIONAL, EmulatedDevice
from plant_emulator.params import LoaderParams
from plant_emulator.plant import Plant

STANDSTILL_RPM = 10.0  # quick stop / fault reaction end when the motor is this slow
INT16_MAX = 32767
#: 0x6007 abort connection option codes (CiA 402)
REACTION_FAULT: Final = 1
REACTION_DISABLE_VOLTAGE: Final = 2
REACTION_QUICK_STOP: Final = 3
#: Emulated drive variants that behave unlike the standard (for the bench's refusals)
QUIRKS: Final = ("mode_display_stuck", "ignores_heartbeat_consumer")
POLARITY_VELOCITY: Final = 0x40  # 0x607E bit 6 (bit 7 is position polarity: no position mode here)
#: the load simulator's quick stop and fault reaction end when its torque is below this share of its torque limit
SETTLED_SHARE: Final = 1e-3
#: the quantities a power meter measures together (one sample, one noise draw), and the pressures it reports
_ELECTRICAL: Final = frozenset({"power_w", "voltage_v", "current_a"})
_PRESSURES: Final = frozenset({"p1_bar", "p2_bar"})


def _reader(device: EmulatedDevice) -> ObjectReader:
    """The device's own objects as the scaling reads them (:data:`~drivers.scaling.ObjectReader`)."""

    def read(index: int, sub: int) -> int:
        if not device.has(index, sub):
            raise KeyError((index, sub))
        return device.get(index, sub)

    return read


#: A CiA-402 unit object -> the process objects it scales; a drive with none of them needs no factor for it
_UNIT_USERS: Final = {0x60A9: (0x606C, 0x60FF), 0x6076: (0x6071, 0x6077), 0x6075: (0x6078,)}
#: what such an unused unit object reads as: rpm, 1 N·m, 1 A (no value published is ever scaled by it)
_UNUSED_UNIT: Final = {0x60A9: 0x00B44700, 0x6076: 1000, 0x6075: 1000}


def _unit_reader(device: EmulatedDevice) -> ObjectReader:
    """:func:`_reader` for a drive's scaling: a unit object that scales none of the drive's objects (a vendor drive
    without torque objects needs no 0x6076) reads as a neutral factor; one that does is read, and the scaling
    refuses a missing or zero one by name."""
    read = _reader(device)

    def unit(index: int, sub: int) -> int:
        users = _UNIT_USERS.get(index)
        if users is not None and not any(device.has(u) for u in users):
            return _UNUSED_UNIT[index]
        return read(index, sub)

    return unit


class Noise:
    """Gaussian sensor noise from one seeded generator, drawn ahead in blocks: the same numbers, in the same
    order, as ``rng.normal(0.0, scale)`` call by call (loc + scale · a standard normal, each from the same
    bits), without numpy's per-call cost (0.85 µs; a period draws three or four)."""

    BLOCK: Final = 4096

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._ahead: list[float] = []

    def normal(self, scale: float) -> float:
        if not self._ahead:
            self._ahead = self.rng.standard_normal(self.BLOCK).tolist()[::-1]
        return 0.0 + scale * self._ahead.pop()


def seeded_noise(seed: int) -> Noise:
    return Noise(np.random.default_rng(seed))


@dataclass
class NmtSlave:
    """CANopen NMT state of the lab-built node (no object dictionary); PDOs flow only while operational."""

    name: str
    node_id: int
    nmt_state: int = NMT_STATE_BOOTUP
    boot_pending: bool = True  # the boot-up heartbeat is still to be sent

    @property
    def operational(self) -> bool:
        return self.nmt_state == NMT_STATE_OPERATIONAL

    def on_nmt(self, command: int) -> bool:
        """Apply an NMT command; return True when the node resets (boot-up follows)."""
        if command == NMT_START:
            self.nmt_state = NMT_STATE_OPERATIONAL
        elif command == NMT_STOP:
            self.nmt_state = NMT_STATE_STOPPED
        elif command == NMT_PRE_OPERATIONAL:
            self.nmt_state = NMT_STATE_PRE_OPERATIONAL
        elif command in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
            self.reboot()
            return True
        return False

    def reboot(self) -> None:
        self.nmt_state = NMT_STATE_BOOTUP
        self.boot_pending = True

    def booted(self) -> None:
        """Called once the boot-up heartbeat went out."""
        self.boot_pending = False
        self.nmt_state = NMT_STATE_PRE_OPERATIONAL


@dataclass
class _DeviceModel:
    """The plant side of one emulated CANopen device: its node ID, NMT state and application reset.

    Subclasses say what a reset (power-on, NMT reset node) puts back in :meth:`reboot`.
    """

    name: str
    device: EmulatedDevice
    config: DeviceConfig

    def __post_init__(self) -> None:
        self.node_id = self.device.node_id
        self.reboot()

    @property
    def operational(self) -> bool:
        return self.device.state == OPERATIONAL

    def reboot(self) -> None:
        raise NotImplementedError

    def on_nmt(self, command: int) -> None:
        if command == NMT_RESET_NODE:
            self.reboot()


@dataclass
class _Cia402Model(_DeviceModel):
    """What every emulated CiA-402 drive shares (the servo drive, the load simulator): its state, the transitions
    it went through, and the reaction 0x6007 names when its communication-loss supervision fires."""

    state: State = field(init=False)
    transitions: list[tuple[float, str]] = field(default_factory=list, init=False)
    _previous_controlword: int = field(default=0, init=False)  # the last RPDO's, for the edge-triggered bits
    #: (controlword, state) that, the controlword held, leads nowhere: the bench holds one for most periods
    _steady: tuple[int, State] | None = field(default=None, init=False)

    def on_comm_loss(self, code: int, reaction: int, now: float) -> None:
        """The device's supervision fired (EMCY and 0x603F already done): react as 0x6007 says."""
        if reaction == REACTION_FAULT:
            self._enter_fault(now)
        elif reaction == REACTION_DISABLE_VOLTAGE:
            self._set(State.SWITCH_ON_DISABLED, now)
        elif reaction == REACTION_QUICK_STOP and self.state is State.OPERATION_ENABLED:
            self._set(State.QUICK_STOP_ACTIVE, now)

    def on_command(self, now: float) -> None:
        """Apply the controlword in 0x6040 (as the last RPDO left it), only while operational; a fault reset
        clears 0x603F and 0x1001 when either holds an error."""
        if self.operational:
            self._apply_controlword(now)

    def on_sdo(self, now: float) -> None:
        """After an SDO request: a controlword written by SDO outside operational (no RPDO then) takes effect at
        once, as a drive's does; its fault reset (bit 7 rising) is what ``bench fault-reset`` sends."""
        if not self.operational and self.device.get_or(0x6040) != self._previous_controlword:
            self._apply_controlword(now)

    def _apply_controlword(self, now: float) -> None:
        controlword = self.device.get_or(0x6040)
        held = controlword == self._previous_controlword
        if held and (controlword, self.state) == self._steady:
            return  # decoding and the transition table would give this state again
        command = cia402.decode_controlword(controlword, self._previous_controlword)
        self._previous_controlword = controlword
        if command is Command.FAULT_RESET and (self.device.get_or(0x603F) or self.device.get_or(0x1001)):
            self.device.clear_errors()
        state = cia402.transition(self.state, command)
        if held and state is self.state:  # a held controlword has no rising edge: no fault reset
            self._steady = (controlword, state)
        self._set(state, now)

    def _enter_fault(self, now: float) -> None:
        if not self.state.faulted:
            self._set(State.FAULT_REACTION_ACTIVE if self.state.power_enabled else State.FAULT, now)

    def _set(self, state: State, now: float | None) -> None:
        if state is not self.state:
            self.transitions.append((now if now is not None else float("nan"), state.name))
            self.state = state


@dataclass
class DriveModel(_Cia402Model):
    """The servo drive's application: CiA-402 state machine, CSV/PV/CST, fault and comm-loss reactions.

    PV (profile velocity) follows 0x60FF through the drive's own ramp: 0x6083 profile acceleration and 0x6084
    profile deceleration (velocity units per second) limit how fast the speed command moves. 0x6061 shows a
    mode of 0x6060 only if 0x6502 (supported drive modes, from the EDS) has it.

    It supervises nothing by itself: communication loss is what the device's 0x1016 / 0x1400 sub 5
    say (``on_comm_loss`` with the 0x6007 reaction). ``quirks``: ``mode_display_stuck`` (0x6061
    never follows 0x6060), ``ignores_heartbeat_consumer`` (0x1016 writes are acknowledged, not kept).
    """

    quirks: frozenset[str] = frozenset()

    @property
    def error_code(self) -> int:
        return self.device.get_or(0x603F)

    def reboot(self) -> None:
        """Application reset (power-on, NMT reset node): disabled, no error, scaling from the objects."""
        self.state = State.SWITCH_ON_DISABLED
        self._ramped: tuple[float, float] | None = None  # PV: (time, speed command) of the ramp
        self._previous_controlword = 0
        self.scaling: DriveScaling = drive_scaling(self.config, read=_unit_reader(self.device))
        self._consumer = [self.device.get(0x1016, s) for s in range(1, 5) if self.device.has(0x1016, s)]
        self._modes_listed = self.device.has(0x6502)  # its EDS's: the objects a device has never change
        self.refresh()

    def refresh(self) -> None:
        """After SDO traffic: 0x6061 follows 0x6060 at once (unless stuck); a quirk drops 0x1016 writes."""
        self.refresh_mode()
        if "ignores_heartbeat_consumer" in self.quirks:
            for sub, value in enumerate(self._consumer, start=1):
                self.device.put(0x1016, value, sub)
        self.device.put(0x6041, self.statusword(None))

    def fault(self, code: int, now: float) -> None:
        """A drive fault with CiA-301 ``code``: 0x603F set, EMCY with the code, fault reaction (brake, then FAULT)."""
        if not self.state.faulted:
            self.device.put(0x603F, code)
            self.device.emcy(code)
            self._enter_fault(now)

    def supervise(self, plant: Plant, now: float) -> None:
        """The self-timed transitions; then set the plant's drive inputs from state, mode and set-points."""
        slow = abs(plant.motor_speed_rpm) < STANDSTILL_RPM
        if self.state is State.QUICK_STOP_ACTIVE and slow:
            self._set(State.SWITCH_ON_DISABLED, now)
        elif self.state is State.FAULT_REACTION_ACTIVE and slow:
            self._set(State.FAULT, now)
        mode = self.device.get(0x6061)  # the mode the drive is in (a refused 0x6060 leaves it)
        if self.state is not State.OPERATION_ENABLED or mode != cia402.MODE_PV:
            self._ramped = None
        if self.state is State.OPERATION_ENABLED:
            if mode == cia402.MODE_CST:
                plant.command_torque(self.scaling.torque_nm(self.device.get_or(0x6071)))
            else:
                target = self.velocity_sign() * self.scaling.rpm(self.device.get_or(0x60FF))
                plant.command_velocity(self._ramp(target, plant, now) if mode == cia402.MODE_PV else target)
        elif self.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            plant.command_velocity(0.0)  # braking ramp on the speed loop, torque limited
        else:
            plant.brake()

    def _ramp(self, target_rpm: float, plant: Plant, now: float) -> float:
        """PV: the speed command moved toward ``target_rpm`` by at most 0x6083 (away from 0) or 0x6084 (toward
        0) per second since the last step; it starts from the motor's speed."""
        at, command = self._ramped if self._ramped is not None else (now, plant.motor_speed_rpm)
        speeding_up = abs(target_rpm) > abs(command) and target_rpm * command >= 0.0
        index = 0x6083 if speeding_up else 0x6084
        if self.device.has(index):
            step = abs(self.scaling.rpm(self.device.get(index))) * (now - at)
            command += min(max(target_rpm - command, -step), step)
        else:
            command = target_rpm
        self._ramped = (now, command)
        return command

    def publish(self, plant: Plant) -> None:
        """Actual values into the objects the TPDOs map (raw units)."""
        device, scaling = self.device, self.scaling
        device.put(0x6041, self.statusword(plant))
        device.put(0x606C, scaling.velocity_units(self.velocity_sign() * plant.motor_speed_rpm))
        device.put(0x6077, round(_clip(scaling.torque_permille(plant.motor_torque_nm), INT16_MAX)))
        device.put(0x6078, round(_clip(scaling.current_permille(plant.phase_current_a), INT16_MAX)))
        device.put(0x6079, round(plant.params.dc_bus_v * 1000.0))
        self.refresh_mode()

    def velocity_sign(self) -> int:
        """CiA 402 0x607E polarity, bit 6 (velocity): set, 0x60FF and 0x606C count the other way round the motor."""
        return -1 if self.device.get_or(0x607E) & POLARITY_VELOCITY else 1

    def refresh_mode(self) -> None:
        """0x6061 follows 0x6060 when 0x6502 supports the mode (a drive stays in its mode otherwise)."""
        if "mode_display_stuck" in self.quirks:
            return
        mode = self.device.get_or(0x6060)
        if (
            mode == 0
            or not self._modes_listed
            or (0 < mode <= 32 and self.device.get(0x6502) >> (mode - 1) & 1)
        ):
            self.device.put(0x6061, mode)

    def statusword(self, plant: Plant | None) -> int:
        word = self.state.bits | 0x0010 | cia402.SW_REMOTE  # voltage enabled, remote
        if (
            plant is not None
            and self.state is State.OPERATION_ENABLED
            and abs(plant.motor_torque_nm) >= 0.99 * plant.params.torque_limit
        ):
            word |= cia402.SW_INTERNAL_LIMIT
        return word


@dataclass
class LoaderModel(_Cia402Model):
    """The load simulator's application: a CiA-402 drive in cyclic synchronous torque mode on the rudder stock.

    Served by the emulator only when the station lists a device with ``role: loader``. Like the pump's drive it
    supervises nothing by itself (communication loss is what its 0x1016 / 0x1400 sub 5 say, with the 0x6007
    reaction) and has a torque actuator of its own bandwidth: a first-order lag with torque and speed limits
    (plant_emulator/MODEL.md §9), whose torque the emulator adds to the plant's external load for each plant step.
    ``torque_nm`` is what it applies to the stock now.

    Signs: positive torque opposes positive rudder motion (the plant's load torque); its velocity is the stock's,
    positive the way its positive torque pushes, i.e. the negative rudder rate.
    """

    params: LoaderParams

    def reboot(self) -> None:
        """Application reset (power-on, NMT reset node): disabled, no torque, scaling from its objects."""
        self.state = State.SWITCH_ON_DISABLED
        self.torque_nm = 0.0
        self.limited = False
        self._previous_controlword = 0
        self.scaling: DriveScaling = drive_scaling(self.config, read=_unit_reader(self.device))
        self.refresh()

    def refresh(self) -> None:
        """After SDO traffic: 0x6061 follows 0x6060 at once."""
        self.device.put(0x6061, self.device.get_or(0x6060))
        self.device.put(0x6041, self.statusword())

    def step(self, dt: float, plant: Plant) -> float:
        """Advance the torque actuator over one plant step of ``dt`` (the stock's state at its start); the torque."""
        params = self.params
        target = 0.0
        self.limited = False
        if self.state is State.OPERATION_ENABLED and self.device.get_or(0x6060) == cia402.MODE_CST:
            target = self.scaling.torque_nm(self.device.get_or(0x6071))
            if abs(target) > params.torque_limit_nm:
                target, self.limited = math.copysign(params.torque_limit_nm, target), True
            rate = plant.rudder_speed_deg_s
            if (
                abs(rate) > params.speed_limit_deg_s and target * rate < 0.0
            ):  # pushing the way the stock already moves
                target, self.limited = 0.0, True
        if not self.state.power_enabled:
            self.torque_nm = 0.0  # power stage off: no torque at once
        else:
            self.torque_nm += (target - self.torque_nm) * -math.expm1(-dt / params.time_constant_s)
        return self.torque_nm

    def supervise(self, now: float) -> None:
        """The self-timed transitions: quick stop and the fault reaction end once the torque has gone."""
        settled = abs(self.torque_nm) < SETTLED_SHARE * self.params.torque_limit_nm
        if self.state is State.QUICK_STOP_ACTIVE and settled:
            self._set(State.SWITCH_ON_DISABLED, now)
        elif self.state is State.FAULT_REACTION_ACTIVE and settled:
            self._set(State.FAULT, now)

    def publish(self, plant: Plant) -> None:
        """Actual values into the objects its TPDO maps (raw units)."""
        device, scaling = self.device, self.scaling
        device.put(0x6041, self.statusword())
        device.put(0x6077, round(max(-INT16_MAX, min(INT16_MAX, scaling.torque_permille(self.torque_nm)))))
        device.put(0x606C, scaling.velocity_units(-plant.rudder_speed_deg_s / DEG_S_PER_RPM))
        device.put(0x6061, device.get_or(0x6060))

    def statusword(self) -> int:
        word = self.state.bits | 0x0010 | cia402.SW_REMOTE  # voltage enabled, remote
        return word | cia402.SW_INTERNAL_LIMIT if self.limited else word


@dataclass
class EncoderModel(_DeviceModel):
    """CiA-406 encoder: 0x6004 from the rudder angle; writing 0x6003 presets the current position."""

    noise_deg: float = 0.0
    noise: Noise = field(default_factory=lambda: seeded_noise(1))
    message: str = "ENCODER_TPDO1"  # its TPDO and the signal mapping 0x6004 (the fault injector's seam)
    signal: str = "Position"

    def reboot(self) -> None:
        base = DeviceConfig(
            profile="cia406",
            dbc_node=self.config.dbc_node,
            node_id=self.config.node_id,
            eds=self.config.eds,
            counts_per_rev=self.config.counts_per_rev,
        )
        self.scaling: EncoderScaling = encoder_scaling(base, read=_reader(self.device))
        self._offset = 0
        self._preset = self.device.get(0x6003) if self.device.has(0x6003) else 0

    def position(self, angle_deg: float) -> int:
        """The raw position value for ``angle_deg`` (noise added here, the injector's seam comes after)."""
        if self.noise_deg:
            angle_deg += self.noise.normal(self.noise_deg)
        return (self.scaling.position(angle_deg) + self._offset) % self.scaling.measuring_range

    def preset_check(self, angle_deg: float) -> None:
        """0x6003 written: from now on the current position reads as the preset value."""
        if self.device.has(0x6003) and (preset := self.device.get(0x6003)) != self._preset:
            self._preset = preset
            self._offset = (preset - self.scaling.position(angle_deg)) % self.scaling.measuring_range

    def publish(self, position: int) -> None:
        self.device.put(0x6004, position)


@dataclass
class PressureModel(_DeviceModel):
    """CiA-404 pressure transmitter, for its bound channels: input n in the representation its EDS has (0x9130
    INTEGER32 or 0x7130 INTEGER16 = bar · 10**decimals of 0x6132 sub n; 0x6130 REAL32 = bar / 0x6131's unit)."""

    signals: dict[str, str]  # channel (p1, p2) -> PDO signal (the injector's seam)
    message: str = "PRESS_TPDO1"
    noise_bar: float = 0.0
    noise: Noise = field(default_factory=lambda: seeded_noise(3))  # shared by all transmitters

    def reboot(self) -> None:
        subs = self.config.analog_channels.values()
        self._objects = {
            sub: next((i for i in AI_PROCESS_VALUES if self.device.has(i, sub)), AI_PV_INTEGER32)
            for sub in subs
        }
        base = DeviceConfig(
            profile="cia404",
            dbc_node=self.config.dbc_node,
            node_id=self.config.node_id,
            eds=self.config.eds,
            channels=self.config.analog_channels,
            decimals=(  # the station's only where an integer input has no 0x6132 of its own
                None
                if all(self.device.has(0x6132, s) for s in subs if self._objects[s] != AI_PV_REAL32)
                else self.config.decimals
            ),
        )
        self.scaling: PressureScaling = pressure_scaling(
            base, read=_reader(self.device), process_values=self._objects
        )
        channels = self.config.analog_channels
        self._inputs = {  # signal -> (index, sub) of the object it publishes
            signal: (self._objects[channels[channel]], channels[channel])
            for channel, signal in self.signals.items()
        }

    def values(self, plant: Plant) -> dict[str, float]:
        """Raw values per signal, noise drawn per channel in the station's order."""
        out: dict[str, float] = {}
        for channel, signal in self.signals.items():
            bar = plant.p1_bar if channel == "p1" else plant.p2_bar
            if self.noise_bar:
                bar += self.noise.normal(self.noise_bar)
            out[signal] = self.scaling.raw(channel, max(bar, 0.0))
        return out

    def publish(self, values: dict[str, float]) -> None:
        for signal, value in values.items():
            index, sub = self._inputs[signal]
            if index == AI_PV_REAL32:
                self.device.put(index, float(value), sub)
            elif index == AI_PV_INTEGER16:
                self.device.put(index, max(-INT16_MAX - 1, min(INT16_MAX, int(value))), sub)
            else:
                self.device.put(index, int(value), sub)


@dataclass(frozen=True)
class _MessagePlan:
    """What :meth:`DbcDevice.values` needs of one message, resolved once: its unbound signals' values, the
    quantities its bindings read, and per binding (signal, quantity, conversion to raw, signal range)."""

    bindings: Sequence[Binding]
    unbound: dict[str, float]
    wanted: frozenset[str]
    bound: tuple[tuple[str, str, Callable[[float], float], float, float], ...]

    @classmethod
    def of(cls, spec: MessageSpec, bindings: Sequence[Binding]) -> _MessagePlan:
        bound = []
        for binding in bindings:
            sig = spec.signal(binding.signal)
            bound.append(
                (binding.signal, binding.quantity, binding.conversion.to_raw, sig.minimum, sig.maximum)
            )
        return cls(
            bindings,
            {
                sig.name: _clip_to(0.0, sig.minimum, sig.maximum)
                for sig in spec.signals
                if sig.name not in (COUNTER, CRC)
            },
            frozenset(b.quantity for b in bindings),
            tuple(bound),
        )


@dataclass
class DbcDevice(NmtSlave):
    """A device described only by DBC messages (profile ``dbc``): the lab-built power meter (E2E, NMT, heartbeat),
    an IVT-S (alive counter only, no NMT: it sends from power-up). It sends the messages its station binds
    (``sends``: each with the bindings it carries), values from the plant and the power-meter physics
    (DC-link power with copper losses and idle draw, energy since reset) through each binding's inverse."""

    sends: Sequence[tuple[MessageSpec, tuple[Binding, ...]]] = ()
    heartbeat: str | None = None  # its heartbeat message, if the DBC gives one
    obeys_nmt: bool = True
    noise_w: float = 0.0
    noise: Noise = field(default_factory=lambda: seeded_noise(2))
    energy_offset_j: float = 0.0  # energy at the last reset
    _plans: dict[str, _MessagePlan] = field(default_factory=dict, repr=False, compare=False)  # by message

    def __post_init__(self) -> None:
        if not self.obeys_nmt:  # no NMT, no boot-up: operational from power-up
            self.nmt_state, self.boot_pending = NMT_STATE_OPERATIONAL, False

    def on_nmt(self, command: int) -> bool:
        return self.obeys_nmt and super().on_nmt(command)

    def values(self, spec: MessageSpec, bindings: Sequence[Binding], plant: Plant) -> dict[str, float]:
        """Every signal of ``spec`` but COUNTER/CRC: the bound ones from the plant, the others at 0 (within range)."""
        plan = self._plans.get(spec.name)
        if plan is None or plan.bindings is not bindings:  # made once: the same for every frame
            plan = self._plans[spec.name] = _MessagePlan.of(spec, bindings)
        quantities = self.quantities(plant, plan.wanted)
        values = dict(plan.unbound)
        for signal, quantity, to_raw, low, high in plan.bound:
            values[signal] = min(max(to_raw(quantities[quantity]), low), high)
        return values

    def quantities(self, plant: Plant, wanted: Set[str]) -> dict[str, float]:
        """The bench quantities ``wanted`` as this device measures them (one noise draw per power sample)."""
        out: dict[str, float] = {}
        if not wanted.isdisjoint(_ELECTRICAL):
            power = plant.electrical_power_w
            if self.noise_w:
                power += self.noise.normal(self.noise_w)
            voltage = plant.params.dc_bus_v
            out["power_w"], out["voltage_v"], out["current_a"] = power, voltage, power / voltage
        if "energy_j" in wanted:
            out["energy_j"] = plant.energy_j - self.energy_offset_j
        if "angle_deg" in wanted:
            out["angle_deg"] = plant.angle_deg
        if not wanted.isdisjoint(_PRESSURES):
            out.update(p1_bar=max(plant.p1_bar, 0.0), p2_bar=max(plant.p2_bar, 0.0))
        return out


def _clip_to(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)
