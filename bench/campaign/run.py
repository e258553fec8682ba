"""One run of a campaign, assembled and executed: reference, controller, recorder, trace, rig, clock and loop
put together on a connection, run through startup → enable → test → safe stop, then judged (metrics, limits,
the fault expectation) into its meta.json and its :class:`~bench.results.records.RunRecord`.

The whole of one run, so a worker process or a cluster node can do it alone (:func:`execute_run`).
"""

from __future__ import annotations

import dataclasses
import json
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from bench import controllers, references, rulebook
from bench.campaign.folders import run_dir_for
from bench.campaign.progress import Progress, RunLabel
from bench.campaign.provenance import now_iso, provenance
from bench.config import CampaignConfig, CampaignTest, ControllerSpec, FaultExpectation, StationConfig
from bench.controllers.base import ClosedLoopReference, ControllerContext
from bench.errors import BenchError
from bench.results import characterise, metrics
from bench.results.jsonio import write_json_atomic
from bench.results.longrun import make_recorders
from bench.results.recorder import SignalRecorder, TraceConverter, TraceRecorder, has_signals, read_signals
from bench.results.records import FaultReport, LimitCheck, RunMeta, RunRecord
from bench.results.schema import (
    BASE_COLUMNS,
    LOAD_COLUMN,
    LOAD_MEASURED_COLUMN,
    Outcome,
    Phase,
    test_phase,
    test_rows,
)
from bench.rig.clock import Clock
from bench.rig.connect import Connection, connect, make_clock, make_codec
from bench.rig.echo_clock import EchoClock
from bench.rig.load_simulator import LoaderRun
from bench.rig.loop import ControlLoop, RunResult, StopRequest, collect_before_startup, one_line_error
from bench.rig.realtime import RealtimeSetup, timing
from bench.rig.rig import Rig
from bench.rig.safety import SafetyLayer
from bench.rig.startup import check_interface
from drivers.errors import DeviceError
from drivers.protocol import Codec
from plant_emulator import loads
from plant_emulator.emulator import gear_nameplate
from plant_emulator.params import Preset


class RunFailed(Exception):
    """A run that raised outside the control loop: its error record, and whether the campaign can go on."""

    def __init__(self, record: RunRecord, fatal: bool) -> None:
        super().__init__(record.error)
        self.record, self.fatal = record, fatal


@dataclass(frozen=True)
class PlannedRun:
    """One run of the plan: its 1-based place, and what it runs (picklable: a worker process gets it whole).

    Spawned workers and Dask unpickle it by its qualified name, ``bench.campaign.run.PlannedRun``."""

    index: int
    preset: Preset
    test: CampaignTest
    spec: ControllerSpec
    repeat: int

    def run_dir(self, out: Path, repeats: int) -> Path:
        return run_dir_for(out, self.test.name, self.spec.name, self.preset.name, self.repeat, repeats)

    def label(self, total: int, repeats: int) -> RunLabel:
        return RunLabel(
            self.index,
            total,
            f"{self.test.name} / {self.spec.name} / {self.preset.name}"
            + (f" / rep{self.repeat}" if repeats > 1 else ""),
        )


@dataclass(frozen=True)
class RunSetup:
    """What one run is and where it goes: its campaign, station, preset, test, controller and repeat, written
    into ``run_dir`` (the record names that folder relative to the campaign folder ``out``)."""

    campaign: CampaignConfig
    station: StationConfig
    preset: Preset
    test: CampaignTest
    spec: ControllerSpec
    repeat: int
    run_dir: Path
    out: Path

    @classmethod
    def planned(
        cls, campaign: CampaignConfig, station: StationConfig, run: PlannedRun, out: Path
    ) -> RunSetup:
        """A planned run of ``campaign`` on ``station``, into its folder under ``out``."""
        return cls(
            campaign,
            station,
            run.preset,
            run.test,
            run.spec,
            run.repeat,
            run.run_dir(out, campaign.repeats),
            out,
        )


@dataclass(frozen=True)
class RunHooks:
    """What a run answers to while it runs: the stop it polls every period, the live view's row hook, the
    converter its raw trace goes to, and the progress bar it advances."""

    stop: StopRequest
    live: Callable[..., None] | None = None
    converter: TraceConverter | None = None
    progress: Progress | None = None


def execute_run(setup: RunSetup, hooks: RunHooks, via: Connection | Codec | None = None) -> RunRecord:
    """A planned run (:meth:`RunSetup.planned`) on the connection ``via``, or on one of its own (closed
    after), with the nameplate of the gear it runs (:func:`emulated_nameplate`).

    :raises RunFailed: as :func:`run_one`.
    """
    own = not isinstance(via, Connection)
    connection = (
        via
        if isinstance(via, Connection)
        else connect(setup.station, via or make_codec(setup.station), setup.preset)
    )
    try:
        station = emulated_nameplate(setup.station, setup.preset)
        return run_one(dataclasses.replace(setup, station=station), connection, hooks)
    finally:
        if own:
            connection.close()


def run_one(setup: RunSetup, connection: Connection, hooks: RunHooks) -> RunRecord:
    """One run into ``setup.run_dir``: assembled, executed, judged.

    An exception in the controller's step is the loop's ``error`` outcome; one outside the loop (a
    controller that cannot be built, a missing external emulator) is raised as :class:`RunFailed`
    with the error record, after meta.json got the final outcome ``error``. A :class:`DeviceError`
    is fatal (the bus or a device is gone; the next run would fail the same way).
    """
    try:
        parts = _assemble(setup, connection, hooks)
        result = _execute(setup, parts, hooks.converter)
        return _judge(setup, connection, parts, result)
    except Exception as error:  # one failed run becomes its error record; the campaign decides
        raise RunFailed(error_record(setup, error), fatal=isinstance(error, DeviceError)) from error


def error_record(setup: RunSetup, error: Exception) -> RunRecord:
    """The record of a run that raised, and its meta.json finished with outcome ``error`` (and an empty
    signals.csv if none)."""
    campaign, test, spec, run_dir = setup.campaign, setup.test, setup.spec, setup.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    meta_path = run_dir / "meta.json"
    meta: RunMeta
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        meta = {
            "campaign": campaign.name,
            "campaign_file": campaign.source,
            "test": dataclasses.asdict(test),
            "controller": {"name": spec.name, "type": spec.type, "params": dict(spec.params)},
            "preset": {"name": setup.preset.name},
            "station": dataclasses.asdict(setup.station),
            "repeat": setup.repeat,
            "start_time": now_iso(),
        }
    message = one_line_error(error)
    meta.update(
        {
            "outcome": Outcome.ERROR.value,
            "end_time": now_iso(),
            "error": message,
            "error_traceback": "".join(traceback.format_exception(error)).strip(),
        }
    )
    write_json_atomic(meta_path, meta)
    if not has_signals(run_dir):
        SignalRecorder(run_dir / "signals.csv", BASE_COLUMNS).close()
    return RunRecord(
        test=test.name,
        kind=test.reference.type,
        controller=spec.name,
        preset=setup.preset.name,
        repeat=setup.repeat,
        outcome=Outcome.ERROR.value,
        dir=str(run_dir.relative_to(setup.out)),
        metrics=dict.fromkeys(metrics.METRIC_NAMES),
        error=message,
        reference=dataclasses.asdict(test.reference),
    )


def emulated_nameplate(station: StationConfig, preset: Preset) -> StationConfig:
    """The station with the nameplate of the gear it runs: with an emulator, in process or external, that is
    the preset's (:func:`~plant_emulator.emulator.gear_nameplate`: pump, vane, inertias, oil column, leakage,
    efficiency and relief, never its friction, which the controllers must identify); an external emulator
    shows the same on its simulator node, checked as each run starts. A rig keeps the station's. The
    controllers' models and the plausibility check's oil compression then fit the gear under test. Campaign
    runs and metric-target twins use it; a replayed recording keeps the nameplate it was recorded with.

    :raises BenchError: the station file names a nameplate (``gear:``) that is not the preset's.
    """
    if station.emulator == "none":
        return station
    nameplate = gear_nameplate(preset)
    if station.gear_given and (wrong := station.gear.mismatches(nameplate)):
        key, ours, theirs = wrong[0]
        raise BenchError(
            f"station {station.name} ({station.source}), key gear.{key}: {ours:g}, the emulated "
            f"preset {preset.name}'s is {theirs:g} (with an emulator the gear is the preset's: "
            f"remove gear: from the station, or run a preset of that nameplate)"
        )
    return dataclasses.replace(station, gear=dataclasses.replace(station.gear, **nameplate))


def relief_bar(station: StationConfig, preset: Preset) -> float:
    """The relief setting the pressure metrics compare with: the emulator's preset, or the rig's nameplate."""
    return (station.gear.relief_pressure_pa if station.emulator == "none" else preset.plant.p_relief) / 1e5


# ---- assembled, executed, judged ----------------------------------------------------------------------
@dataclass
class _Parts:
    """One run put together and not yet started: what executing and judging it need."""

    meta: RunMeta
    rig: Rig
    loop: ControlLoop
    recorder: SignalRecorder
    trace: TraceRecorder | None
    loader: LoaderRun | None


def _assemble(setup: RunSetup, connection: Connection, hooks: RunHooks) -> _Parts:
    """Everything of the run before it starts: its meta.json written first (outcome ``running``), then the
    recorder, the trace, the rig, the clock and the loop; the in-process emulator given the test's load."""
    campaign, station, test = setup.campaign, setup.station, setup.test
    setup.run_dir.mkdir(parents=True, exist_ok=True)
    reference = references.make(test.reference, campaign.base_dir)
    context = ControllerContext(
        station.gear,
        station.period_s,
        station.safety.speed_limit_rpm,
        station.safety.torque_limit_nm,
        setup.preset.name,
        campaign.base_dir,
    )
    controller = controllers.make(setup.spec, context)
    internals = tuple(sorted(controller.internals()))
    meta = _meta(setup, connection)
    write_json_atomic(setup.run_dir / "meta.json", meta)
    ship_columns = reference.columns() if isinstance(reference, ClosedLoopReference) else ()
    emulator = connection.emulator
    load = loads.make(test.load, campaign.base_dir) if test.load is not None else None
    # the load: a station's load simulator, commanded by the bench (commanded and measured torque recorded),
    # or else the in-process emulator's load input (the torque it applied recorded)
    load_torque = (
        (lambda: emulator.load_torque_nm)
        if emulator is not None and load is not None and station.loader is None
        else None
    )
    load_columns = (
        (LOAD_COLUMN, LOAD_MEASURED_COLUMN)
        if station.loader is not None and load is not None
        else (LOAD_COLUMN,)
        if load_torque is not None
        else ()
    )
    # in real time frames are not traced in stamp order (a late RPDO, a frame read after the next SYNC): they
    # are put in order within a window
    recorder, trace = make_recorders(
        campaign.recording_of(test),
        setup.run_dir,
        BASE_COLUMNS + internals + ship_columns + load_columns,
        station.trace_formats,
        station.bus.channel,
        reorder_window_s=2 * station.period_s if station.clock == "realtime" else 0.0,
        keep_signals=station.signals == "csv",
    )
    rig = Rig(station, connection.codec, connection.bus, emulator.pump if emulator else None, trace)
    loader = LoaderRun(rig.loader, load) if rig.loader is not None else None
    clock = make_clock(station, connection)
    rig.use_clock(clock)
    if test.faults and connection.emulator is None:
        raise BenchError(
            f"test {test.name}: campaign faults need emulator: in_process "
            "(use plant-emulator --fault for an external one)"
        )
    loop = ControlLoop(
        rig,
        clock,
        SafetyLayer(station.safety, station.period_s),
        controller,
        reference,
        test.duration_s,
        recorder,
        hooks.stop,
        _waiting(station, connection, clock),
        internals,
        _on_tick(setup, connection, hooks, recorder.columns),
        load_torque,
        loader,
    )
    if load_torque is not None and emulator is not None:
        emulator.set_load(load)
    meta["relief_bar"] = relief_bar(station, setup.preset)
    return _Parts(meta, rig, loop, recorder, trace, loader)


def _waiting(station: StationConfig, connection: Connection, clock: Clock) -> Callable[[], float]:
    """How long the loop waits for a period's frames: not at all in process, to just before the deadline in
    real time, the station's response timeout against an external emulator in lock-step."""

    def wait_s() -> float:
        if connection.in_process:
            return 0.0
        if clock.realtime:
            return max(0.0, clock.deadline_remaining() - 0.2 * station.period_s)
        return station.response_timeout_s

    return wait_s


def _on_tick(
    setup: RunSetup, connection: Connection, hooks: RunHooks, columns: Sequence[str]
) -> Callable[[Phase, float, Sequence[float]], None] | None:
    """The loop's per-period hook: arms the test's faults as the test starts, feeds live view and bar (None
    when it has none of them to do: the loop then makes no call a period)."""
    test, live, progress = setup.test, hooks.live, hooks.progress
    if not test.faults and live is None and progress is None:
        return None
    armed = {"done": not test.faults}

    def on_tick(phase: Phase, t: float, row: Any) -> None:
        if not armed["done"] and phase is Phase.RUN and connection.emulator is not None:
            connection.emulator.arm_faults(test.faults, offset_s=connection.emulator.now() - t)
            armed["done"] = True
        if live is not None:
            live(
                test=test.name,
                controller=setup.spec.name,
                preset=setup.preset.name,
                phase=phase,
                t=t,
                row=row,
                columns=columns,
            )
        if progress is not None and phase is Phase.RUN:
            progress.advance(t)

    return on_tick


def _execute(setup: RunSetup, parts: _Parts, converter: TraceConverter | None) -> RunResult:
    """Start-up (the emulator's service port, commissioning; recorded in meta.json), then the loop; the
    recorder, the trace and a kernel SYNC closed whatever happens."""
    station, rig, meta = setup.station, parts.rig, parts.meta
    collect_before_startup(parts.loop.clock.realtime)
    try:
        if station.emulator != "none":
            info = rig.emulator_info(setup.preset.name if station.emulator == "external" else None)
            meta["emulator"] = info.as_dict()
        # the station's realtime: in real time, from commissioning (the start-up heartbeat thread it starts
        # inherits it: no gap before the first period) to the safe stop; host says what the loop thread had
        with RealtimeSetup(station.realtime, apply=station.clock == "realtime") as realtime:
            meta["host"].update(realtime.obtained, realtime=realtime.as_dict())
            try:
                rig.commission(parts.loop.controller.mode)  # before NMT start; a refusal ends the campaign
            finally:
                meta["commissioning"] = {name: record.as_dict() for name, record in rig.commissioned.items()}
                meta["bindings"] = {quantity: binding.as_dict() for quantity, binding in rig.bindings.items()}
                write_json_atomic(setup.run_dir / "meta.json", meta)
            result = parts.loop.run()
            if faults := rig.teardown(read_faults=result.drive_final_state.startswith("FAULT")):
                meta["drive_faults"] = {name: record.as_dict() for name, record in faults.items()}
                drive = faults.get(rig.station.drive[0])
                if (
                    drive is not None and result.trip is not None
                ):  # the trip's one line says what the drive says
                    result.trip = dataclasses.replace(
                        result.trip, detail=f"{result.trip.detail} ({drive.line()})"
                    )
            return result
    finally:
        rig.teardown()  # the heartbeat stops (a run that ended before its first period: its owner's thread)
        if isinstance(parts.loop.clock, EchoClock):
            parts.loop.clock.stop()  # the kernel's SYNC ran through the safe stop; it ends with the run
        parts.recorder.close()
        if parts.trace is not None:
            parts.trace.close()
            if converter is not None:
                converter.submit(parts.trace)


def _judge(setup: RunSetup, connection: Connection, parts: _Parts, result: RunResult) -> RunRecord:
    """The run's metrics from the rows on disk, its limits and fault expectation judged into the outcome, the
    final meta.json written, and its record."""
    test, meta, trace, loader = setup.test, parts.meta, parts.trace, parts.loader
    signals = read_signals(setup.run_dir / "signals.csv")
    run_rows = test_rows(signals)
    values: dict[str, float | None] = (
        metrics.compute(test_phase(signals), test.reference.type, meta["relief_bar"])
        if run_rows.any()
        else {n: None for n in metrics.METRIC_NAMES}
    )
    if run_rows.any():
        values.update(characterise.compute(test_phase(signals), meta))  # {} unless a characterisation test
    limits = _limits(setup, values, len(result.alarms))
    outcome = result.outcome
    if outcome is Outcome.PASS and not all(limit["passed"] for limit in limits):
        outcome = Outcome.FAIL
    kept_out = getattr(parts.recorder, "skipped_run_rows", 0)  # a long run's decimation: not lost
    fault_report = _fault_report(test, result, int(run_rows.sum()) + kept_out, setup.station.period_s)
    judged = (Outcome.PASS, Outcome.TRIP, Outcome.FAIL)
    if fault_report is not None and test.expect is not None and outcome in judged:
        outcome = Outcome.PASS if fault_report.get("expectation_met") else Outcome.FAIL
    elif outcome is Outcome.PASS and not limits:
        outcome = Outcome.COMPLETED  # a pass says something held; here nothing was asked
    if fault_report is not None and test.expect is not None and test.expect.clause:
        limits = [*limits, _expectation_verdict(test.expect, fault_report)]  # a verdict by its clause too
    meta.update(_result_meta(result, parts.rig, parts.loop, outcome, signals, run_rows))
    meta["limits"] = limits
    meta["alarms"] = list(result.alarms)
    if fault_report is not None:
        meta.update(cast(RunMeta, fault_report))  # its keys are meta.json's too
    if connection.emulator is not None and connection.emulator.injector is not None:
        meta["faults_injected"] = connection.emulator.injector.injected
    if trace is not None:
        meta["trace"] = trace.summary()
    if connection.emulator is not None and connection.emulator.load is not None:
        meta["load_peak_torque_nm"] = connection.emulator.load_peak_nm
    if loader is not None and loader.loaded:
        meta["load_peak_torque_nm"] = loader.peak_commanded_nm
        meta["load_peak_measured_nm"] = loader.peak_measured_nm
    write_json_atomic(setup.run_dir / "meta.json", meta)
    return RunRecord(
        test=test.name,
        kind=test.reference.type,
        controller=setup.spec.name,
        preset=setup.preset.name,
        repeat=setup.repeat,
        outcome=outcome.value,
        dir=str(setup.run_dir.relative_to(setup.out)),
        metrics=values,
        limits=limits,
        trip=result.trip.as_dict() if result.trip else None,
        error=result.error,
        fault=fault_report,
        sim_time_s=result.sim_time_s,
        wall_time_s=round(result.wall_time_s, 3),
        reference=dataclasses.asdict(test.reference),
        alarms=[dict(alarm) for alarm in result.alarms],
    )


def _limits(setup: RunSetup, values: dict[str, float | None], alarms: int) -> list[LimitCheck]:
    """Each of the campaign's limits and rules (its ``rules:`` files) that applies to this run, with the run's
    value and whether it passed; a class-rule one with its clause."""
    gear = setup.station.gear
    quantities: dict[str, float | None] = {
        "relief_bar": relief_bar(setup.station, setup.preset),
        "design_pressure_bar": gear.design_pressure_pa / 1e5 if gear.design_pressure_pa else None,
        "steering_alarms": float(alarms),
    }
    test = setup.test
    ruled = rulebook.rule_limits(
        setup.campaign.rules, setup.campaign.base_dir, test.name, test.reference.type, quantities
    )
    checked: list[LimitCheck] = []
    for limit in (*setup.campaign.limits, *ruled):
        if limit.applies(test.name, setup.spec.name, setup.preset.name):
            value = values.get(limit.metric, quantities.get(limit.metric))
            check: LimitCheck = {
                "metric": limit.metric,
                "min": limit.min,
                "max": limit.max,
                "value": value,
                "passed": limit.passes(value),
            }
            for key in ("clause", "title", "source"):
                if text := getattr(limit, key):
                    check[key] = text
            checked.append(check)
    return checked


def _expectation_verdict(expect: FaultExpectation, report: FaultReport) -> LimitCheck:
    """A fault expectation with a clause as a class-rule verdict: the trip's or the alarm's latency in periods
    against ``within_periods`` (a ride-through: the run passing)."""
    key = {"trip": "detection_latency_periods", "alarm": "alarm_latency_periods"}.get(expect.behaviour)
    value = report.get(key) if key else None
    return {
        "metric": key or "ride_through",
        "min": None,
        "max": float(expect.within_periods) if key else None,
        "value": float(value) if isinstance(value, (int, float)) else None,
        "passed": bool(report.get("expectation_met")),
        "clause": expect.clause,
        "title": f"{expect.behaviour} {expect.reason}".strip(),
    }


def _fault_report(
    test: CampaignTest, result: RunResult, run_rows: int, period_s: float
) -> FaultReport | None:
    """The fault campaign's figures for one run (None for runs without faults)."""
    if not test.faults:
        return None
    start = min(f.at_s for f in test.faults)
    trip = result.trip
    detected = trip is not None and trip.test_time_s is not None and trip.test_time_s >= start - 1e-9
    latency = (
        round((trip.test_time_s - start) / period_s)
        if detected and trip and trip.test_time_s is not None
        else None
    )
    expected_rows = result.ticks_run + (1 if trip is not None and trip.test_time_s is not None else 0)
    report: FaultReport = {
        "fault": "+".join(f.kind for f in test.faults),
        "fault_detected": detected,
        "detection_latency_periods": latency,
        "trip_reason": trip.reason if trip else None,
        "drive_final_state": result.drive_final_state,
        "samples_lost": max(0, expected_rows - run_rows),
        "expected": dataclasses.asdict(test.expect) if test.expect else None,
    }
    if test.expect is not None:
        expect = test.expect
        if expect.behaviour == "trip":
            met = (
                detected
                and latency is not None
                and latency <= expect.within_periods
                and (not expect.reason or (trip is not None and trip.reason == expect.reason))
            )
            met = met and not result.drive_final_state.startswith(("OPERATION_ENABLED", "QUICK_STOP"))
        elif expect.behaviour == "alarm":  # raised, by name, within the periods from the fault's start
            alarm = next((a for a in result.alarms if a["name"] == (expect.reason or a["name"])), None)
            latency = round((alarm["start_s"] - start) / period_s) if alarm is not None else None
            report["alarm_latency_periods"] = latency
            met = latency is not None and 0 <= latency <= expect.within_periods
        else:
            met = result.outcome is Outcome.PASS
        report["expectation_met"] = bool(met and report["samples_lost"] == 0)
    return report


# ---- meta.json ------------------------------------------------------------------------------------------
def _meta(setup: RunSetup, connection: Connection) -> RunMeta:
    """meta.json as the run starts: what it runs, on what, and where it comes from; outcome ``running``."""
    campaign, station, preset, spec = setup.campaign, setup.station, setup.preset, setup.spec
    meta: RunMeta = {
        "campaign": campaign.name,
        "campaign_file": campaign.source,
        "test": dataclasses.asdict(setup.test),
        "controller": {
            "name": spec.name,
            "type": spec.type,
            "params": dataclasses.asdict(controllers.check_spec(spec)),
        },
        "preset": {
            "name": preset.name,
            "description": preset.description,
            "values": dataclasses.asdict(preset),
        },
        "station": dataclasses.asdict(station),
        "interface": check_interface(station.bus).as_dict(),  # as the kernel said at this run's start-up
        "repeat": setup.repeat,
    }
    meta.update(provenance(connection.codec, station.bus.interface))
    meta["outcome"] = "running"
    return meta


def _result_meta(
    result: RunResult,
    rig: Rig,
    loop: ControlLoop,
    outcome: Outcome,
    signals: dict[str, np.ndarray],
    run_rows: np.ndarray,
) -> RunMeta:
    """What the run did, from the loop, the rig and the rows on disk (``run_rows`` masks the test phase)."""
    lateness = loop.clock.lateness
    done: RunMeta = {
        "outcome": outcome.value,
        "end_time": now_iso(),
        "trip": result.trip.as_dict() if result.trip else None,
        "error": result.error,
        "error_traceback": result.error_traceback,
        "stop_reason": result.stop_reason,
        "drive_final_state": result.drive_final_state,
        "drive_error_code": result.drive_error_code,
    }
    if result.loader_final_state is not None:
        done["loader_final_state"] = result.loader_final_state
    done.update(
        {
            "drive_transitions": result.transitions,
            "ticks_expected": result.ticks_expected,
            "ticks_run": result.ticks_run,
            "rows_on_disk": len(signals["t_s"]),
            "run_rows_on_disk": int(run_rows.sum()),
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
            "overruns": result.overruns,
            "overruns_in_test": int(signals["overrun"][run_rows].sum()),  # startup and enable left out
            "lateness_p50_s": lateness.percentile(50),
            "lateness_p99_s": lateness.percentile(99),
            "lateness_max_s": lateness.max_s if lateness.count else None,
            "timing": timing(loop.period_s, result.overruns, lateness, loop.execution),
            "rx": rig.inbox.stats.as_dict(),
            "bus": _bus_load(rig, result.wall_time_s),
            "sync_response_timeouts": rig.sync_response_timeouts,
            "safety_interventions": loop.safety.counts,
            "bus_errors": rig.bus_errors.as_dict(),
            "emcy": rig.emcy_log.as_dict(),
            "send_guard": rig.send_guard.as_dict(),
            "sync_echo": loop.clock.echo.as_dict() if isinstance(loop.clock, EchoClock) else None,
        }
    )
    return done


def _bus_load(rig: Rig, wall_time_s: float) -> dict[str, Any]:
    """Every frame on the bus against bus time in lock-step (frame time stamps), against wall time in real
    time."""
    if rig.station.clock == "sync":
        return rig.bus_load.as_dict(
            rig.bus_load.span_s, rig.station.bus.bitrate, "bus time (lock-step: simulated seconds)"
        )
    return rig.bus_load.as_dict(wall_time_s, rig.station.bus.bitrate, "wall time")
