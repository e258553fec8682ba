"""Rudder-angle encoder, DC power meter and chamber-pressure drivers: newest value, its age, its status.

Each ``read(now)`` raises :class:`~drivers.errors.StaleDataError` when the newest valid frame is
older than the allowed age (a few cycle times, taken from the DBC by the owner), so a dead sensor
can never be mistaken for a steady one.
"""
from __future__ import annotations

from dataclasses import dataclass

from drivers.channel import Inbox
from drivers.errors import StaleDataError


@dataclass(frozen=True, slots=True)
class EncoderReading:
    angle_deg: float
    ok: bool
    age_s: float


@dataclass(frozen=True, slots=True)
class PowerReading:
    voltage_v: float
    current_a: float
    power_w: float
    energy_j: float | None  # newest PMETER_ENERGY, None until the first one
    age_s: float


@dataclass(frozen=True, slots=True)
class PressureReading:
    p1_bar: float
    p2_bar: float
    ok: bool
    age_s: float


class Encoder:
    MESSAGE = "ENCODER_ANGLE"

    def __init__(self, inbox: Inbox, max_age_s: float) -> None:
        self.inbox = inbox
        self.max_age_s = max_age_s

    def read(self, now: float) -> EncoderReading:
        sample = self.inbox.fresh(self.MESSAGE, now, self.max_age_s)
        return EncoderReading(
            angle_deg=float(sample.values["Angle"]),
            ok=int(sample.values["EncoderStatus"]) == 0,
            age_s=now - sample.rx_time,
        )


class PowerMeter:
    MESSAGE = "PMETER_POWER"
    ENERGY = "PMETER_ENERGY"

    def __init__(self, inbox: Inbox, max_age_s: float) -> None:
        self.inbox = inbox
        self.max_age_s = max_age_s

    def read(self, now: float) -> PowerReading:
        sample = self.inbox.fresh(self.MESSAGE, now, self.max_age_s)
        energy = self.inbox.latest(self.ENERGY)
        return PowerReading(
            voltage_v=float(sample.values["Voltage"]),
            current_a=float(sample.values["Current"]),
            power_w=float(sample.values["Power"]),
            energy_j=float(energy.values["Energy"]) if energy is not None else None,
            age_s=now - sample.rx_time,
        )


class PressureSensor:
    MESSAGE = "PRESSURE"

    def __init__(self, inbox: Inbox, max_age_s: float) -> None:
        self.inbox = inbox
        self.max_age_s = max_age_s

    def read(self, now: float) -> PressureReading:
        sample = self.inbox.fresh(self.MESSAGE, now, self.max_age_s)
        return PressureReading(
            p1_bar=float(sample.values["P1"]),
            p2_bar=float(sample.values["P2"]),
            ok=int(sample.values["PressureStatus"]) == 0,
            age_s=now - sample.rx_time,
        )


__all__ = ["Encoder", "EncoderReading", "PowerMeter", "PowerReading", "PressureReading", "PressureSensor", "StaleDataError"]
