"""The load simulator's application: a CiA-402 drive in cyclic synchronous torque mode on the rudder stock.

Served by the emulator only when the station lists a device with ``role: loader``. Like the pump's drive it
reads 0x6040/0x6071/0x6060 and writes 0x6041/0x6077/0x606C/0x6061 in its own units (0x6076, 0x60A9 read from
its objects), supervises nothing by itself (communication loss is what its 0x1016 / 0x1400 sub 5 say, with the
0x6007 reaction) and has a torque actuator of its own bandwidth: a first-order lag with torque and speed limits
(plant_emulator/MODEL.md §9), whose torque the emulator adds to the plant's external load for each plant step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from drivers import cia402
from drivers.cia402 import Command, State
from drivers.scaling import DriveScaling, drive_scaling
from drivers.units import DEG_S_PER_RPM
from plant_emulator.nodes import (
    INT16_MAX,
    _Cia402Model,
    _reader,
)
from plant_emulator.params import LoaderParams
from plant_emulator.plant import Plant

#: quick stop and the fault reaction end when the torque is below this share of the torque limit
SETTLED_SHARE: Final = 1e-3


@dataclass
class LoaderModel(_Cia402Model):
    """The loader's CiA-402 state machine and torque actuator; ``torque_nm`` is what it applies to the stock now.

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
        self.scaling: DriveScaling = drive_scaling(self.config, read=_reader(self.device))
        self.refresh()

    def refresh(self) -> None:
        """After SDO traffic: 0x6061 follows 0x6060 at once."""
        self.device.set(0x6061, self.device.get(0x6060))
        self.device.set(0x6041, self.statusword())

    def on_command(self, now: float) -> None:
        """Apply the controlword in 0x6040 (as the last RPDO left it), only while operational."""
        if not self.operational:
            return
        controlword = self.device.get(0x6040)
        command = cia402.decode_controlword(controlword, self._previous_controlword)
        self._previous_controlword = controlword
        if command is Command.FAULT_RESET and (self.device.get(0x603F) or self.device.get(0x1001)):
            self.device.clear_errors()
        self._set(cia402.transition(self.state, command), now)

    def step(self, dt: float, plant: Plant) -> float:
        """Advance the torque actuator over one plant step of ``dt`` (the stock's state at its start); the torque."""
        params = self.params
        target = 0.0
        self.limited = False
        if self.state is State.OPERATION_ENABLED and self.device.get(0x6060) == cia402.MODE_CST:
            target = self.scaling.torque_nm(self.device.get(0x6071))
            if abs(target) > params.torque_limit_nm:
                target, self.limited = math.copysign(params.torque_limit_nm, target), True
            rate = plant.rudder_speed_deg_s
            if abs(rate) > params.speed_limit_deg_s and target * rate < 0.0:  # pushing the way the stock already moves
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
        device.set(0x6041, self.statusword())
        device.set(0x6077, round(max(-INT16_MAX, min(INT16_MAX, scaling.torque_permille(self.torque_nm)))))
        device.set(0x606C, scaling.velocity_units(-plant.rudder_speed_deg_s / DEG_S_PER_RPM))
        device.set(0x6061, device.get(0x6060))

    def statusword(self) -> int:
        word = self.state.bits | 0x0010 | cia402.SW_REMOTE  # voltage enabled, remote
        return word | cia402.SW_INTERNAL_LIMIT if self.limited else word

