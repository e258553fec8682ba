"""The bench's sensor quantities (rudder angle, chamber pressures, DC power) read through the station's bindings.

Each quantity comes from the one device signal :mod:`drivers.bindings` binds it to, converted into
bench units (deg, bar, W, V, A, J) by that binding. A required quantity read older than its
binding's stale age raises :class:`~drivers.errors.StaleDataError` naming the quantity and the
device, so a dead sensor can never be mistaken for a steady one; optional ones (voltage, current,
energy) are the newest value or NaN/None. A device's status is its EMCY: ``ok`` is false while its
newest EMCY reports an error (code not 0). p1 and p2 may come from two transmitters: the reading's
age is the older one's and ``ok`` needs both.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import NamedTuple

from drivers.bindings import Binding, station_bindings
from drivers.channel import Inbox
from drivers.devices import DeviceConfig
from drivers.errors import StaleDataError
from drivers.protocol import Codec
from drivers.scaling import DriveScaling, drive_scaling, eds_reader


# The readings are NamedTuples: immutable, and built every period (a frozen dataclass costs twice as much)
class EncoderReading(NamedTuple):
    angle_deg: float
    ok: bool
    age_s: float


class PowerReading(NamedTuple):
    voltage_v: float  # NaN when unbound or not received yet
    current_a: float
    power_w: float
    energy_j: float | None  # newest energy, None until the first one (or unbound)
    age_s: float


class PressureReading(NamedTuple):
    p1_bar: float
    p2_bar: float
    ok: bool
    age_s: float


class Sensors:
    """Readers of the bound quantities on one :class:`~drivers.channel.Inbox`."""

    def __init__(self, inbox: Inbox, bindings: Mapping[str, Binding]) -> None:
        self.inbox = inbox
        self.bindings = dict(bindings)
        self._angle, self._p1, self._p2, self._power = (
            bindings[q] for q in ("angle_deg", "p1_bar", "p2_bar", "power_w")
        )
        self._voltage, self._current, self._energy = (
            bindings.get(q) for q in ("voltage_v", "current_a", "energy_j")
        )

    def _fresh(self, binding: Binding, now: float) -> tuple[float, float]:
        try:
            sample = self.inbox.fresh(binding.message, now, binding.max_age_s)
        except StaleDataError as error:
            raise StaleDataError(
                f"{binding.quantity} from {binding.device}: {error}", binding.quantity, binding.device
            ) from None
        return binding.to_bench(sample.values[binding.signal]), now - sample.rx_time

    def _ok(self, binding: Binding) -> bool:
        if binding.emcy is None:
            return True
        sample = self.inbox.latest(binding.emcy)
        return sample is None or int(sample.values["ErrorCode"]) == 0

    def latest(self, quantity: str) -> float | None:
        """The newest value of ``quantity`` in bench units, None when unbound or not received yet."""
        return self._newest(self.bindings.get(quantity))

    def _newest(self, binding: Binding | None) -> float | None:
        sample = self.inbox.latest(binding.message) if binding is not None else None
        return (
            binding.to_bench(sample.values[binding.signal])
            if binding is not None and sample is not None
            else None
        )

    def encoder(self, now: float) -> EncoderReading:
        angle, age = self._fresh(self._angle, now)
        return EncoderReading(angle, self._ok(self._angle), age)

    def pressure(self, now: float) -> PressureReading:
        p1, age1 = self._fresh(self._p1, now)
        p2, age2 = self._fresh(self._p2, now)
        return PressureReading(p1, p2, self._ok(self._p1) and self._ok(self._p2), max(age1, age2))

    def power(self, now: float) -> PowerReading:
        power, age = self._fresh(self._power, now)
        voltage, current = self._newest(self._voltage), self._newest(self._current)
        nan = float("nan")
        return PowerReading(
            nan if voltage is None else voltage,
            nan if current is None else current,
            power,
            self._newest(self._energy),
            age,
        )


class BenchUnits:
    """Raw signals in bench units (rpm, N·m, deg, bar, W, J) for tools that read frames without the drivers
    (``bench replay``, ``bench live``): the drive's PDOs by its scaling, the sensors by their bindings;
    other signals are already in bench units. ``sources``: quantity -> (message, signal)."""

    def __init__(self, bindings: Mapping[str, Binding], drive: DriveScaling) -> None:
        self._convert: dict[tuple[str, str], Callable[[float], float]] = {
            ("DRIVE_TPDO1", "VelocityActual"): lambda raw: drive.rpm(int(raw)),
            ("DRIVE_TPDO1", "TorqueActual"): lambda raw: drive.torque_nm(int(raw)),
            ("DRIVE_RPDO1", "TargetVelocity"): lambda raw: drive.rpm(int(raw)),
            ("DRIVE_RPDO1", "TargetTorque"): lambda raw: drive.torque_nm(int(raw)),
        }
        for binding in bindings.values():
            self._convert[(binding.message, binding.signal)] = binding.to_bench
        self.sources = {quantity: (b.message, b.signal) for quantity, b in bindings.items()}

    @classmethod
    def for_devices(
        cls, codec: Codec, devices: Mapping[str, DeviceConfig], base_dir: Path | None = None
    ) -> BenchUnits:
        """Scaled as the devices' EDS defaults and station overrides say (nothing is read from a device)."""
        drive = next(d for d in devices.values() if d.profile == "cia402" and d.role == "drive")
        return cls(
            station_bindings(devices, codec, base_dir=base_dir),
            drive_scaling(drive, eds_reader(drive, base_dir)),
        )

    def value(self, message: str, signal: str, raw: float) -> float:
        convert = self._convert.get((message, signal))
        return convert(raw) if convert is not None else float(raw)


__all__ = ["BenchUnits", "EncoderReading", "PowerReading", "PressureReading", "Sensors", "StaleDataError"]
