"""One run on the rig: startup → enable → test → safe stop, one control period at a time.

Each period does, in this order and nothing else: wait for the period (clock), send SYNC and
collect this period's frames, read the sensors, run the safety checks, run the controller, pass
its command through the safety layer, send DRIVE_RPDO1, append the row to the recorder. A trip,
an interrupt or an exception ends the test phase; the stop phase (quick stop, then disable) always
runs, and the drive's own supervision (0x1016 heartbeat consumer, 0x1400 sub 5 RPDO deadline or node
guarding, with the 0x6007 reaction, configured and read back by commissioning before NMT start) covers the
case where the bench or the bus itself is gone.

Bus-level trips come from the rig after its part of the period (``bus_off``, ``emcy``,
``tx_queue_full``); after a bus-off the run never enables the drive again. A command frame the
transmit queue refused is skipped (the drive keeps the previous one until its RPDO supervision
acts); the wire columns keep the last command that went out.

RPDO timing. With the Python clock the loop sends SYNC, collects the period's OnSync answers until
0.2 period before the next SYNC, then computes and sends DRIVE_RPDO1, which the drive applies at
the next SYNC. With the kernel's SYNC (:class:`~bench.rig.echo_clock.EchoClock`) the period starts at
the SYNC's echo and the same holds, except that the collection ends 0.2 period before the end of
the drives' synchronous window (``sync.window_us``, 0x1007) when one is set: a drive discards a
synchronous RPDO that arrives after its window, so the command goes out inside it and a sensor
answer later than that is used in the next period (flag 64, within the stale limits).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import gc
import math
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from bench.controllers.base import ClosedLoopReference, Command, Controller, Measurement, Setpoint
from bench.references import Reference
from bench.results.alarms import AlarmRecord, SteeringFailureAlarm
from bench.results.recorder import SignalRecorder
from bench.results.schema import Outcome, Phase, Row, drive_state_code
from bench.rig.clock import Clock, LatenessStats
from bench.rig.load_simulator import LoaderRun
from bench.rig.rig import Readings, Rig
from bench.rig.safety import Flag, SafetyLayer, Trip
from drivers.cia402 import Goal, State
from drivers.emcy import describe_error
from drivers.errors import ProtocolError, StaleDataError
from drivers.units import RPM_TO_RAD_S


@dataclass
class RunResult:
    outcome: Outcome = Outcome.PASS
    trip: Trip | None = None
    error: str | None = None  # one line: the exception's type and message
    error_traceback: str | None = None  # the whole traceback, for meta.json
    ticks_run: int = 0
    ticks_expected: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    overruns: int = 0
    drive_final_state: str = "unknown"
    drive_error_code: int | None = None
    loader_final_state: str | None = None  # the load simulator's state after the stop (stations with one)
    stop_reason: str = ""
    transitions: list[tuple[float, str]] = field(default_factory=list)
    alarms: list[AlarmRecord] = field(default_factory=list)  # raised in the test phase (46 CFR 113.43-3)


class _Tripped(Exception):
    def __init__(self, trip: Trip) -> None:
        super().__init__(trip.reason)
        self.trip = trip


class StopRequest:
    """Set from a signal handler or a STOP button; the loop polls it once per period (no exception mid-frame).

    ``trip=True`` (the STOP button) ends the run as a safety trip ``operator_stop``; otherwise it is
    an interruption. Either way the drive gets quick stop, then disable, and the campaign ends.
    """

    def __init__(self) -> None:
        self.reason: str | None = None
        self.trip = False

    def request(self, reason: str, trip: bool = False) -> None:
        if self.reason is None:
            self.reason, self.trip = reason, trip


class ControlLoop:
    """Runs one test with one controller on one rig.

    :param wait_s: wall time to wait for a period's OnSync frames (0 with an in-process emulator).
    :param on_tick: called with (phase, test time, row) after each period (progress, live view).
    :param reference: a function of time, or a :class:`ClosedLoopReference` that also gets the period's
        measurement; its ``columns()`` follow the controller's internals in the row.
    :param load_torque: what the load applies now, N·m (LOAD_COLUMN, last in the row), for a test with a load.
    :param loader: the station's load simulator for this run: enabled with the drive when the test has a load,
        commanded every period, disabled on every stop; for a test with a load its commanded and measured torque
        end the row (instead of ``load_torque``).
    """

    def __init__(
        self,
        rig: Rig,
        clock: Clock,
        safety: SafetyLayer,
        controller: Controller,
        reference: Reference | ClosedLoopReference,
        duration_s: float,
        recorder: SignalRecorder,
        stop: StopRequest,
        wait_s: Callable[[], float],
        internals: Sequence[str] = (),
        on_tick: Callable[[Phase, float, Sequence[float]], None] | None = None,
        load_torque: Callable[[], float] | None = None,
        loader: LoaderRun | None = None,
    ) -> None:
        self.rig = rig
        self.clock = clock
        self.safety = safety
        self.controller = controller
        self.reference = reference
        self._closed_loop = reference if isinstance(reference, ClosedLoopReference) else None
        self._reference_columns = self._closed_loop.columns() if self._closed_loop is not None else ()
        self.duration_s = duration_s
        self.recorder = recorder
        self.stop = stop
        self.wait_s = wait_s
        self.internals = tuple(internals)
        self.on_tick = on_tick
        self.load_torque = load_torque
        self.loader = loader
        self.period_s: float = clock.period_s
        self.config = rig.station.safety
        self.result = RunResult(ticks_expected=round(duration_s / self.period_s))
        window = max(1, round(self.config.plausibility_window_s / self.period_s))
        self._plausibility: collections.deque[tuple[float, float, float]] = collections.deque(
            maxlen=window + 1
        )
        self._flow_angle = 0.0  # integral of the net pump flow (pump minus leakage) as rudder angle, rad
        self._plausibility_t: float | None = None  # bench time of the last plausibility check
        self._t_run0 = 0.0  # bench time at which the test phase began
        self._tick = 0
        self._last_state: State | None = None
        self._wire = (float("nan"),) * 3  # the last DRIVE_CMD sent: TargetVelocity, TargetTorque, Controlword
        self.execution = LatenessStats()  # each period's work: from its start to the next period's wait
        self._period_start: float | None = None
        self.alarm = SteeringFailureAlarm()  # the order against the measured angle, every test period

    # ---- the public entry --------------------------------------------------------------------
    def run(self) -> RunResult:
        wall0 = time.perf_counter()
        if self.clock.realtime:
            # long-lived objects out of the collector's way: no multi-ms gen-2 pauses mid-run. The collection
            # itself ran before the start-up (:func:`collect_before_startup`): it holds the GIL for hundreds of
            # ms on a big heap, which here would silence the heartbeat's owner thread
            gc.freeze()
        self.clock.start()
        self.controller.reset()
        self.safety.reset()
        try:
            self._startup()
            self._enable()
            self._test()
        except _Interrupted:
            self.result.outcome = Outcome.INTERRUPTED
        except _Tripped as tripped:
            self.result.outcome = Outcome.TRIP
            trip = tripped.trip
            if self._t_run0 > 0:
                trip = dataclasses.replace(trip, test_time_s=round(trip.time_s - self._t_run0, 9))
            self.result.trip = trip
        except Exception as error:  # noqa: BLE001 - becomes the run's ERROR outcome, with its traceback
            self.result.outcome = Outcome.ERROR
            self.result.error = one_line_error(error)
            self.result.error_traceback = "".join(traceback.format_exception(error)).strip()
        except BaseException:  # KeyboardInterrupt without our handler, SystemExit: stop, then let it go
            self.result.outcome = Outcome.INTERRUPTED
            self._finish(wall0)
            raise
        self._finish(wall0)
        return self.result

    def _finish(self, wall0: float) -> None:
        self._safe_stop()
        status2 = self.rig.inbox.latest("DRIVE_TPDO2")
        code = (
            status2.values.get("ErrorCode") if status2 is not None else None
        )  # a minimal drive has no 0x603F
        self.result.drive_error_code = int(code) if code is not None else None
        trip = self.result.trip
        if trip is not None and trip.reason == "drive_fault" and self.result.drive_error_code:
            # the code travels in DRIVE_TPDO2 (10 ms), often after the statusword showed the fault
            self.result.trip = dataclasses.replace(
                trip,
                detail=f"{trip.detail.split(', error')[0]}, error {describe_error(self.result.drive_error_code)}",
            )
        self.result.sim_time_s = self.result.ticks_run * self.period_s
        self.result.wall_time_s = time.perf_counter() - wall0
        self.result.overruns = self.clock.overruns
        self.result.alarms = self.alarm.raised

    # ---- phases ------------------------------------------------------------------------------
    def _startup(self) -> None:
        """After commissioning: NMT start, then SYNC until every node reports operational and every sensor has answered."""
        self.rig.drive.goal = Goal.DISABLED
        self.rig.start_nodes(0.0)
        limit = math.ceil(self.config.startup_timeout_s / self.period_s)
        for _ in range(limit):
            now, _ = self._begin_period()
            self._check_interrupt()
            ready = self.rig.ready(now)
            self._send_command(now, Command())
            self._record(
                now, Phase.STARTUP, Setpoint(0.0), Command(), Flag.NONE, False, self._try_measure(now)
            )
            if ready:
                return
        problem = self.rig.heartbeat_problem(self._now(), self.config.heartbeat_timeout_s)
        detail = f"{problem[0]}: {problem[1]}" if problem else "a sensor did not answer SYNC"
        raise _Tripped(
            Trip(
                "startup_timeout",
                f"not ready {self.config.startup_timeout_s} s after NMT start ({detail})",
                self._now(),
                self._tick,
            )
        )

    def _enable(self) -> None:
        if not self.rig.supervision_confirmed:  # commissioning refuses first; this is the last line
            raise RuntimeError(
                "refusing to enable the drive: its communication-loss supervision was not "
                "configured and read back"
            )
        errors = self.rig.bus_errors
        if not errors.may_enable:  # the bus went off in this run: a restarted controller does not undo it
            raise _Tripped(
                Trip(
                    "bus_off",
                    f"not enabling: bus-off at {errors.bus_off_at:.3f} s in this run ({errors.last})",
                    self._now(),
                    self._tick,
                )
            )
        self.rig.drive.goal = Goal.ENABLED
        if self.loader is not None:
            self.loader.enable()  # with the drive, for a test with a load
        limit = math.ceil(self.config.enable_timeout_s / self.period_s)
        for _ in range(limit):
            now, overrun = self._begin_period()
            self._check_interrupt()
            meas, flags = self._measure(now, require_enabled=False)
            self._send_command(now, Command())
            self._record(now, Phase.ENABLE, Setpoint(meas.angle_deg), Command(), flags, overrun, meas)
            if self._last_state is State.OPERATION_ENABLED and (
                self.loader is None or self.loader.enabled(now)
            ):
                return
        waiting = (
            f"drive still {self._state_name()}"
            if self._last_state is not State.OPERATION_ENABLED
            else "load simulator not enabled or not yet applying its torque"
        )
        raise _Tripped(
            Trip(
                "enable_timeout", f"{waiting} after {self.config.enable_timeout_s} s", self._now(), self._tick
            )
        )

    def _test(self) -> None:
        self._t_run0 = self._now()
        dt = self.period_s
        for k in range(self.result.ticks_expected):
            now, overrun = self._begin_period()
            self._check_interrupt()
            meas, flags = self._measure(now, require_enabled=True)
            t = now - self._t_run0
            if self._closed_loop is not None:
                angle, rate, accel = self._closed_loop.update(t, dt, meas)
            else:
                angle, rate, accel = self.reference(t)  # type: ignore[operator]
            ref, ref_flags = self.safety.limit_reference(Setpoint(angle, rate, accel))
            command = self.controller.update(dt, ref, meas)
            limited, cmd_flags = self.safety.limit_command(command, self.controller.mode, meas.angle_deg, dt)
            if ref_flags or cmd_flags:  # seldom: an IntFlag's | is a Python call
                flags |= ref_flags | cmd_flags
            self.safety.count(flags)
            if self.alarm.update(t, ref.angle_deg, meas.angle_deg):  # an alarm, not an intervention
                flags |= Flag.STEERING_ALARM
            self._send_command(now, limited)
            self._record(now, Phase.RUN, ref, limited, flags, overrun, meas)
            self.result.ticks_run = k + 1

    def _safe_stop(self) -> None:
        """Quick stop until the drive has left its powered states, then disable; never raises."""
        drive = self.rig.drive
        try:
            drive.goal = Goal.QUICK_STOP
            limit = math.ceil(self.config.stop_timeout_s / self.period_s)
            stopped_ticks = silent_ticks = 0
            for _ in range(limit):
                now, _ = self._begin_period(check=False)
                state = drive.state(now)
                silent_ticks = silent_ticks + 1 if state is None else 0
                if silent_ticks > self.config.stale_periods:
                    break  # the drive cannot be reached: its configured supervision reacts (0x6007)
                loader_off = self.loader is None or self.loader.stop(now)  # its torque to zero, then disabled
                if state is not None and not state.power_enabled:
                    drive.goal = Goal.DISABLED
                    stopped_ticks += loader_off
                self._send_command(now, Command())
                self._record(
                    now, Phase.STOP, Setpoint(0.0), Command(), Flag.NONE, False, self._try_measure(now)
                )
                if stopped_ticks >= 3:
                    break
            drive.goal = Goal.DISABLED
            if self.loader is not None:
                self.loader.simulator.goal = Goal.DISABLED
            now, _ = self._begin_period(check=False)
            self._send_command(now, Command())
            self.rig.end_run(now)  # right after the last RPDO: pre-operational before any deadline falls due
            self._record(now, Phase.STOP, Setpoint(0.0), Command(), Flag.NONE, False, self._try_measure(now))
            state = drive.state(now)
            self.result.drive_final_state = (
                state.name
                if state is not None
                else "unknown (no drive status; its configured supervision reacts)"
            )
            if self.loader is not None:
                loader_state = self.loader.simulator.state(now)
                self.result.loader_final_state = (
                    loader_state.name
                    if loader_state is not None
                    else "unknown (no loader status; its configured supervision reacts)"
                )
        except Exception as error:  # noqa: BLE001 - the stop path must finish; reported, not raised
            self.result.drive_final_state = f"unknown (stop failed: {type(error).__name__}: {error})"
            with contextlib.suppress(Exception):  # if the bus still takes it; the failed stop is reported
                self.rig.end_run(self._now())
        finally:
            self.recorder.flush()

    # ---- one period ----------------------------------------------------------------------------
    def _now(self) -> float:
        return self._tick * self.period_s

    def _begin_period(self, check: bool = True) -> tuple[float, bool]:
        if self._period_start is not None:
            self.execution.add(time.perf_counter() - self._period_start)
        now, overrun = self.clock.tick()
        self._period_start = time.perf_counter()
        self._tick += 1
        if overrun and check:
            trip = self.safety.note_overrun(now, self._tick)
            if trip is not None:
                self._record_trip_row(now, self._t_run0 > 0, True)
                raise _Tripped(trip)
        self.rig.cycle(now, self.wait_s())
        if check and self.rig.trip is not None:
            reason, detail = self.rig.trip
            self._record_trip_row(now, self._t_run0 > 0, overrun)
            raise _Tripped(Trip(reason, detail, now, self._tick))
        return now, overrun

    def _check_interrupt(self) -> None:
        if self.stop.reason is not None:
            self.result.stop_reason = self.stop.reason
            if self.stop.trip:
                raise _Tripped(Trip("operator_stop", self.stop.reason, self._now(), self._tick))
            raise _Interrupted()

    def _measure(self, now: float, require_enabled: bool) -> tuple[Measurement, Flag]:
        rig = self.rig
        flags = Flag.NONE
        try:
            readings = rig.read(now)
        except StaleDataError as error:
            self._record_trip_row(now, require_enabled, False)
            raise _Tripped(Trip(_stale_reason(error), str(error), now, self._tick)) from None
        status, encoder, pressure, _ = readings
        self._note_state(status.state, now)
        if max(encoder.age_s, pressure.age_s, status.age_s) > 0.5 * self.period_s:
            flags |= Flag.SENSOR_HELD
        trip = None
        if status.fault:
            trip = Trip(
                "drive_fault",
                f"drive in {status.state.name}, error {describe_error(status.error_code)}",
                now,
                self._tick,
            )
        elif require_enabled and status.state is not State.OPERATION_ENABLED:
            trip = Trip(
                "drive_disabled", f"drive left OPERATION_ENABLED: {status.state.name}", now, self._tick
            )
        elif not encoder.ok:
            trip = Trip("encoder_error", "encoder reports an error status", now, self._tick)
        elif not pressure.ok:
            trip = Trip("pressure_error", "pressure transmitter out of range", now, self._tick)
        else:
            trip = self.safety.check_angle(encoder.angle_deg, now, self._tick)
            if trip is None and (problem := rig.heartbeat_problem(now, self.config.heartbeat_timeout_s)):
                trip = Trip(f"heartbeat_{problem[0].lower()}", f"{problem[0]}: {problem[1]}", now, self._tick)
            if (
                trip is None
                and self.loader is not None
                and (problem := self.loader.problem(now, require_enabled))
            ):
                trip = Trip(*problem, now, self._tick)
            if trip is None and require_enabled:
                trip = self._check_plausibility(
                    encoder.angle_deg, status.velocity_rpm, pressure.p1_bar - pressure.p2_bar, now
                )
        meas = _measurement(now, readings)
        if trip is not None:
            self._record(
                now,
                Phase.RUN if require_enabled else Phase.ENABLE,
                Setpoint(encoder.angle_deg),
                Command(),
                Flag.TRIPPED,
                False,
                meas,
            )
            raise _Tripped(trip)
        return meas, flags

    def _check_plausibility(
        self, angle_deg: float, motor_rpm: float, load_bar: float, now: float
    ) -> Trip | None:
        """The angle must move as the pump flow says: a stuck encoder whose counter still runs is otherwise
        indistinguishable from a stuck rudder. The flow that went into compressing the oil (C_h·Δp_L, a rudder
        that has not broken away yet) and into leakage (C_t·p_L) is the gear's nameplate physics, not a mismatch
        (plant_emulator/MODEL.md §1); what is left may differ by ``encoder_plausibility_deg``."""
        limit = self.config.encoder_plausibility_deg
        if limit <= 0:
            return None
        gear = self.rig.station.gear
        load_pa = load_bar * 1e5
        # over the bench time since the last check, not a nominal period: after a real-time stall the clock
        # starts afresh (bench time jumps with the wall clock) and the rudder moved for the whole gap
        dt = now - self._plausibility_t if self._plausibility_t is not None else self.period_s
        self._plausibility_t = now
        self._flow_angle += (
            (gear.pump_m3_rad * motor_rpm * RPM_TO_RAD_S - gear.leakage_m3_s_pa * load_pa)
            * dt
            / gear.vane_displacement_m3_rad
        )
        self._plausibility.append((angle_deg, self._flow_angle, load_pa))
        if len(self._plausibility) < self._plausibility.maxlen:  # type: ignore[operator]
            return None
        angle0, flow0, load0 = self._plausibility[0]
        compressed = gear.capacitance_m3_pa * (load_pa - load0) / gear.vane_displacement_m3_rad
        expected = math.degrees(self._flow_angle - flow0 - compressed)
        moved = angle_deg - angle0
        if abs(expected - moved) > limit:
            return Trip(
                "encoder_implausible",
                f"pump flow moved the rudder {expected:+.2f}° in {self.config.plausibility_window_s:g} s "
                f"(after {math.degrees(compressed):+.2f}° into oil compression), the encoder says {moved:+.2f}°",
                now,
                self._tick,
            )
        return None

    def _record_trip_row(self, now: float, in_test: bool, overrun: bool) -> None:
        """A period that trips before it has a measurement is on disk too (samples_lost stays 0)."""
        self._record(
            now,
            Phase.RUN if in_test else Phase.ENABLE,
            Setpoint(float("nan")),
            Command(),
            Flag.TRIPPED,
            overrun,
        )

    def _try_measure(self, now: float) -> Measurement | None:
        """The newest values without any judgement (startup and stop rows), or None if incomplete."""
        try:
            readings = self.rig.read(now)
        except (StaleDataError, ProtocolError):
            return None
        self._note_state(readings.status.state, now)
        return _measurement(now, readings)

    def _note_state(self, state: State, now: float) -> None:
        if state is not self._last_state:
            self.result.transitions.append((round(now, 6), state.name))
            self._last_state = state

    def _state_name(self) -> str:
        return self._last_state.name if self._last_state is not None else "silent"

    def _send_command(self, now: float, command: Command) -> None:
        msg = self.rig.drive.command(now, velocity_rpm=command.velocity_rpm, torque_nm=command.torque_nm)
        self.rig.check_sends()
        if self.loader is not None:
            self._send_load(
                self.loader, now
            )  # after the drive's command, the one the synchronous window is kept for
        if msg is None:  # the transmit queue refused it: counted; the wire columns keep the last command sent
            return
        self.rig.record_sent(msg)
        sent = self.rig.drive.received(
            msg
        )  # the command as the drive gets it: quantised, zeroed until enabled
        scaling = self.rig.drive.scaling  # in bench units, as bench replay reads them back
        self._wire = (
            scaling.rpm(int(sent["TargetVelocity"])),
            scaling.torque_nm(int(sent["TargetTorque"])) if "TargetTorque" in sent else float("nan"),
            float(sent["Controlword"]),
        )

    def _send_load(self, loader: LoaderRun, now: float) -> None:
        """LOADER_RPDO1: the load model's torque at the measured angle (nan while the encoder has not answered)."""
        try:
            angle = self.rig.sensors.encoder(now).angle_deg
        except (StaleDataError, ProtocolError):
            angle = float("nan")
        msg = loader.send(now, angle)
        self.rig.check_sends()
        if msg is not None:
            self.rig.record_sent(msg)

    def _record(
        self,
        now: float,
        phase: Phase,
        ref: Setpoint,
        command: Command,
        flags: Flag,
        overrun: bool,
        meas: Measurement | None = None,
    ) -> None:
        status = self.rig.inbox.latest("DRIVE_TPDO1")
        statusword = int(status.values["Statusword"]) if status is not None else -1
        energy = self.rig.sensors.latest("energy_j")
        if meas is None:
            nan = float("nan")
            meas = Measurement(now, nan, nan, nan, nan, nan, nan)
        test_t = round(now - self._t_run0, 9) if phase >= Phase.RUN else float("nan")
        row: tuple[float, ...] = Row(
            t_s=round(now, 9),
            test_t_s=test_t,
            phase=int(phase),
            ref_deg=ref.angle_deg,
            angle_deg=meas.angle_deg,
            error_deg=ref.angle_deg - meas.angle_deg,
            cmd_speed_rpm=command.velocity_rpm,
            cmd_torque_nm=command.torque_nm,
            motor_speed_rpm=meas.motor_speed_rpm,
            motor_torque_nm=meas.motor_torque_nm,
            power_w=meas.power_w,
            p1_bar=meas.p1_bar,
            p2_bar=meas.p2_bar,
            energy_j=energy if energy is not None else float("nan"),
            drive_state=drive_state_code(self._last_state),
            statusword=statusword,
            safety_flags=int(flags),
            overrun=int(overrun),
            wire_speed_rpm=self._wire[0],
            wire_torque_nm=self._wire[1],
            controlword=self._wire[2],
        )
        if self.internals:
            values = self.controller.internals() if phase is Phase.RUN else {}
            row += tuple([float(values.get(name, math.nan)) for name in self.internals])
        if self._closed_loop is not None:
            values = self._closed_loop.internals() if phase is Phase.RUN else {}
            row += tuple([float(values.get(name, math.nan)) for name in self._reference_columns])
        if self.load_torque is not None:
            row += (
                float(self.load_torque()),
            )  # in every phase: the water acts on the rudder from the first period
        elif self.loader is not None and self.loader.loaded:
            row += self.loader.row()  # what the model asked for, what the loader measured
        self.recorder.append(row)
        if self.on_tick is not None:
            self.on_tick(phase, now - self._t_run0, row)


class _Interrupted(Exception):
    pass


def collect_before_startup(realtime: bool) -> None:
    """A real-time run's full garbage collection, before the start-up's first frame (and the first bench heartbeat
    a drive consumes); the loop then freezes what is left (:meth:`ControlLoop.run`)."""
    if realtime:
        gc.collect()
        gc.freeze()


def one_line_error(error: BaseException) -> str:
    """``Type: message`` on one line: what a summary table and a console line can show."""
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _measurement(now: float, readings: Readings) -> Measurement:
    status, encoder, pressure, power = readings
    return Measurement(
        now,
        encoder.angle_deg,
        status.velocity_rpm,
        status.torque_nm,
        pressure.p1_bar,
        pressure.p2_bar,
        power.power_w,
    )


#: the trip reason of a stale quantity (its detail names the quantity and the device)
_STALE_REASONS = {
    "angle_deg": "stale_encoder",
    "p1_bar": "stale_pressure",
    "p2_bar": "stale_pressure",
    "power_w": "stale_power_meter",
}


def _stale_reason(error: StaleDataError) -> str:
    if error.quantity:
        return _STALE_REASONS.get(error.quantity, "stale_data")
    return "stale_drive" if str(error).startswith("DRIVE_TPDO1") else "stale_data"
