"""CiA-402 servo drive over CAN: the power state machine, velocity and torque modes, fault decoding.

The drive expects one DRIVE_RPDO1 per control period (it supervises the command), so the driver
does not send by itself: the owner of the control loop calls :meth:`ServoDrive.command` once per
period, and the driver fills in the controlword that moves the drive toward its goal. Set-points and
actual values travel in the drive's units (0x60A9 velocity units, per mille of the rated torque
0x6076), converted by its :class:`~drivers.scaling.DriveScaling`.

The mode of operation (0x6060) is not in a PDO: commissioning (drivers.commissioning, canopen's SDO
client) writes it before NMT start and waits for 0x6061 to show it; the driver only reports the
mode the drive displays (0x6061 in DRIVE_TPDO2).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import NamedTuple

import can

from drivers import cia402
from drivers.channel import Inbox, Outbox
from drivers.cia402 import Goal, State
from drivers.errors import ProtocolError, StaleDataError
from drivers.protocol import COUNTER, CRC
from drivers.scaling import DriveScaling

logger = logging.getLogger(__name__)
_UNSEEN = object()  # before the first period: any goal and state is news


class DriveStatus(NamedTuple):
    """What the drive last reported (a NamedTuple: immutable, and built every period)."""

    state: State
    statusword: int
    mode: int
    velocity_rpm: float
    torque_nm: float
    error_code: int
    dc_bus_v: float
    phase_current_a: float
    age_s: float

    @property
    def fault(self) -> bool:
        return self.state.faulted


class StateLog:
    """A CiA-402 drive's goal and reported state, logged (INFO) when either changes: what a rig engineer follows
    while a drive enables and disables. Fed once a period; an identity check each, a line only on a change."""

    def __init__(self, label: str) -> None:
        self.label = label
        self._goal: object = _UNSEEN
        self._state: object = _UNSEEN

    def update(self, goal: Goal, state: State | None) -> None:
        if goal is not self._goal:
            self._goal = goal
            logger.info("%s: goal %s", self.label, goal.name)
        if state is not self._state:
            self._state = state
            logger.info(
                "%s: state %s", self.label, state.name if state is not None else "unknown (no fresh status)"
            )


class ServoDrive:
    """The bench side of the servo drive.

    :param max_age_s: DRIVE_STATUS older than this raises :class:`StaleDataError` in :meth:`status`.
    :param name: the station's name for it, in log lines (``drive (node 1): state OPERATION_ENABLED``).
    """

    STATUS = "DRIVE_TPDO1"
    STATUS2 = "DRIVE_TPDO2"
    STATUS3 = "DRIVE_TPDO3"
    COMMAND = "DRIVE_RPDO1"

    def __init__(
        self,
        inbox: Inbox,
        outbox: Outbox,
        max_age_s: float,
        scaling: DriveScaling,
        node_id: int,
        name: str = "drive",
    ) -> None:
        self.inbox = inbox
        self.outbox = outbox
        self.max_age_s = max_age_s
        self.scaling = scaling
        self.node_id = node_id
        self.goal = Goal.DISABLED
        self._reset_phase = False
        # a station DBC may redefine the drive's PDOs without torque, for a velocity drive without 0x6071/0x6077
        command = outbox.codec.spec(self.COMMAND)
        self.sends_torque = command.has_signal("TargetTorque")
        # a DBC whose command signals are plain integers carries the values sent unchanged (a station DBC
        # may scale them: then the frame says what the drive got)
        self._exact_command = all(sig.integer for sig in command.signals if sig.name not in (COUNTER, CRC))
        self.reads_torque = outbox.codec.spec(self.STATUS).has_signal("TorqueActual")
        self._log = StateLog(f"{name} (node {node_id})")
        self._sent: Mapping[str, float] = {}
        self._cached: tuple[object, float, DriveStatus] | None = (
            None  # (sample, now, status): one decode per period
        )

    def status(self, now: float) -> DriveStatus:
        """:raises StaleDataError: no recent DRIVE_STATUS. :raises ProtocolError: invalid statusword."""
        sample = self.inbox.fresh(self.STATUS, now, self.max_age_s)
        if self._cached is not None and self._cached[0] is sample and self._cached[1] == now:
            return self._cached[2]
        statusword = int(sample.values["Statusword"])
        try:
            state = cia402.decode_statusword(statusword)
        except ValueError as error:
            raise ProtocolError(f"DRIVE_STATUS: {error}") from error
        status2 = self.inbox.latest(self.STATUS2)
        values2 = status2.values if status2 is not None else {}
        status3 = self.inbox.latest(self.STATUS3)
        scaling = self.scaling
        status = DriveStatus(
            state=state,
            statusword=statusword,
            mode=int(values2.get("ModeDisplay", 0)),
            velocity_rpm=scaling.rpm(int(sample.values["VelocityActual"])),
            torque_nm=scaling.torque_nm(int(sample.values["TorqueActual"]))
            if self.reads_torque
            else math.nan,
            error_code=int(values2.get("ErrorCode", 0)),
            dc_bus_v=float(status3.values["DcLinkVoltage"]) / 1000.0 if status3 is not None else 0.0,
            phase_current_a=scaling.current_a(int(values2.get("CurrentActual", 0))),
            age_s=now - sample.rx_time,
        )
        self._cached = (sample, now, status)
        return status

    def state(self, now: float) -> State | None:
        """The reported state, or None while no fresh status exists."""
        try:
            return self.status(now).state
        except (StaleDataError, ProtocolError):
            return None

    def command(
        self,
        now: float,
        velocity_rpm: float = 0.0,
        torque_nm: float = 0.0,
    ) -> can.Message | None:
        """Send this period's DRIVE_RPDO1: set-points plus the controlword toward :attr:`goal`.

        Returns the frame sent, or None when the transmit queue refused it (counted by the outbox's guard).

        Set-points are zeroed unless the drive is enabled and the goal is ENABLED, so a drive that
        comes up never sees a stale set-point.
        """
        state = self.state(now)
        self._log.update(self.goal, state)
        controlword, self._reset_phase = cia402.master_controlword(state, self.goal, self._reset_phase)
        if not (self.goal is Goal.ENABLED and state is State.OPERATION_ENABLED):
            velocity_rpm = torque_nm = 0.0
        values = {
            "Controlword": controlword,
            "TargetVelocity": self.scaling.velocity_units(velocity_rpm),
            **({"TargetTorque": self.scaling.torque_permille(torque_nm)} if self.sends_torque else {}),
        }
        self._sent = values
        return self.outbox.send(self.COMMAND, values, timestamp=now)

    def received(self, msg: can.Message) -> Mapping[str, float]:
        """The signals of ``msg`` (the command :meth:`command` just sent) as the drive decodes them."""
        return self._sent if self._exact_command else self.outbox.codec.decode(msg).values
