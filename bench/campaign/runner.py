"""Runs a campaign: every test × controller × preset × repeat, each into its own folder.

Writes per run ``signals.csv``, the raw trace (``can.rec``, then the station's trace files) and
``meta.json`` (first with outcome ``running``, so even a killed run says what it was), and
``summary.json`` with every metric, the limits and the comparison against the baseline: rewritten
(atomically) after every run with ``status: partial``, and ``complete`` once every planned run has
finished. This module plans and orchestrates; one run is :mod:`bench.campaign.run`, the summary
:mod:`bench.campaign.summary` (:func:`~bench.campaign.summary.rebuild_summary` makes it again from the run
folders of a killed campaign), where it all goes :mod:`bench.campaign.folders`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

from bench import montecarlo
from bench.campaign.folders import earlier_results, remove_results
from bench.campaign.load import check_friction_files
from bench.campaign.progress import Progress
from bench.campaign.provenance import now_iso
from bench.campaign.run import PlannedRun, RunFailed, RunHooks, RunSetup, emulated_nameplate, execute_run
from bench.campaign.summary import SummaryWriter, baseline_name, build_summary, write_summary
from bench.campaign.witness import WitnessDesk, prepared_desk
from bench.config import CampaignConfig, StationConfig, resolve_preset
from bench.errors import BenchError
from bench.results.recorder import TraceConverter
from bench.results.records import NotRun, RunRecord, RunRecordDict, Summary, SummaryHeader
from bench.rig.connect import Connection, connect, make_codec
from bench.rig.loop import StopRequest
from bench.rig.startup import check_interface
from plant_emulator.params import Preset, load_preset

RIG_PRESET = "rig"  # the preset label of runs on a station with emulator: none


def run_campaign(
    campaign: CampaignConfig,
    station: StationConfig,
    out: Path,
    stop: StopRequest | None = None,
    progress: Progress | None = None,
    live: Callable[..., None] | None = None,
    overwrite: bool = False,
    pool: RunPool | None = None,
    continue_after_trip: bool = False,
    witness: WitnessDesk | None = None,
) -> Summary:
    """Run everything, keeping ``summary.json`` up to date after every run; return the final summary.

    :param overwrite: replace the results of an earlier campaign in ``out`` (refused otherwise).
    :param pool: runs the in-process emulated runs in parallel (:mod:`bench.campaign.parallel`); other
        stations run serially.
    :param continue_after_trip: on a rig (``emulator: none``) a trip ends the campaign, the rest not run (the
        summary partial, its ``interrupted`` the trip), unless this is set: the next run would enable a drive
        nobody looked at. Emulated runs are independent: theirs go on.
    :param witness: where the campaign's witnessed steps are answered (default: the terminal, if stdin is one).
    :raises BenchError: ``out`` holds another campaign's results and ``overwrite`` is false.
    :raises TransportError: the station's bus cannot be opened (``out`` is not created then).
    """
    if out.exists() and not out.is_dir():
        raise BenchError(f"{out}: is a file; --out names a folder")
    refuse_unloaded(campaign, station)
    desk = prepared_desk(campaign, witness, parallel=pool is not None)
    previous = earlier_results(out)
    if previous and not overwrite:
        raise BenchError(
            f"{out}: already holds a campaign's results ({previous}); choose another --out or "
            "add --overwrite to replace them"
        )
    converter = TraceConverter(defer=station.clock == "realtime")
    stop = stop or StopRequest()
    hooks = RunHooks(stop, live, converter, progress)
    codec = make_codec(station)
    plan = _checked_plan(campaign, station, out)
    shared: Connection | None = None
    if station.emulator != "in_process":
        shared = connect(station, codec)  # before the folder exists: a bus that does not open leaves nothing
    elif pool is not None:
        pool.open()  # likewise a scheduler that does not answer
    try:
        if previous:
            remove_results(out)
        out.mkdir(parents=True, exist_ok=True)
    except BaseException:
        if shared is not None:
            shared.close()
        raise
    header = _header(campaign, station, plan)
    baseline = baseline_name(campaign)
    records: list[RunRecord] = []
    trace_errors: list[str] = []

    writer = SummaryWriter(out)

    def summary(
        complete: bool, run_dict: Callable[[RunRecord], RunRecordDict] = RunRecord.as_dict
    ) -> Summary:
        not_run = None
        if stop.reason is not None and not complete:  # stopped: the runs it never reached, by name
            done = {(r.test, r.controller, r.preset, r.repeat) for r in records}
            not_run = [
                NotRun(
                    test=run.test.name, controller=run.spec.name, preset=run.preset.name, repeat=run.repeat
                )
                for run in plan
                if (run.test.name, run.spec.name, run.preset.name, run.repeat) not in done
            ]
        return build_summary(
            header, records, baseline, stop.reason, complete, trace_errors, not_run, run_dict
        )

    def finished(record: RunRecord, fatal: bool = False, problems: Sequence[str] = ()) -> None:
        trace_errors.extend(problems)  # from a worker that converted its run's trace itself
        if fatal:
            stop.request(f"error: {record.error}")
        elif record.outcome == "trip" and station.emulator == "none" and not continue_after_trip:
            stop.request(rig_trip_stop(record))
        records.append(record)
        # in the plan's order, however runs finish
        records.sort(key=lambda r: order[(r.test, r.controller, r.preset, r.repeat)])
        writer.write(summary(False, writer.run_dict))

    order = {(run.test.name, run.spec.name, run.preset.name, run.repeat): run.index for run in plan}
    write_summary(out, summary(False))
    try:
        # emulated in-process runs only: hardware and external emulators run one at a time
        if pool is not None and shared is None:
            pool.run(campaign, station, plan, out, stop, progress, finished)
        for run in plan if pool is None or shared is not None else ():
            if stop.reason is not None:
                break
            if progress is not None:
                progress.start(run.label(len(plan), campaign.repeats))
            setup, context = (
                RunSetup.planned(campaign, station, run, out),
                run.label(len(plan), campaign.repeats).name,
            )
            waited = time.perf_counter()
            if desk is not None and not desk.hold_before(run.index, run.test, context, stop):
                break  # a hold point not passed: the stop says why
            if progress is not None and desk is not None:
                progress.held(time.perf_counter() - waited)
            try:
                record, fatal = execute_run(setup, hooks, shared or codec), False
            except RunFailed as failed:
                record, fatal = failed.record, failed.fatal
            if desk is not None:
                waited = time.perf_counter()
                record = desk.after(run.index, run.test, context, record, setup.run_dir, stop)
                if progress is not None:
                    progress.held(time.perf_counter() - waited)
            finished(record, fatal)
            if progress is not None:
                progress.finish_run(run.test.duration_s)
    finally:
        if shared is not None:
            shared.close()
        trace_errors.extend(converter.wait())
        final = summary(stop.reason is None and len(records) == len(plan))
        write_summary(out, final)
    return final


def rig_trip_stop(record: RunRecord) -> str:
    """The one line a rig campaign ends with after a trip (its ``interrupted`` reason)."""
    trip = record.trip or {}
    return (
        f"trip: {record.test} / {record.controller} tripped on the rig ({trip.get('reason')}: "
        f"{trip.get('detail')}); the remaining runs were not run (look at the rig, bench fault-reset if the "
        f"drive is in FAULT, or bench run --continue-after-trip)"
    )


class RunPool(Protocol):
    """Runs planned runs elsewhere (worker processes, a cluster), calling ``finished`` for each as it ends."""

    def open(self) -> None:
        """Reach what the runs need (a scheduler) before the campaign's folder is made; refuse in one line."""

    def run(
        self,
        campaign: CampaignConfig,
        station: StationConfig,
        plan: list[PlannedRun],
        out: Path,
        stop: StopRequest,
        progress: Progress | None,
        finished: Callable[[RunRecord, bool, Sequence[str]], None],
    ) -> None: ...


def plan_runs(campaign: CampaignConfig, presets: list[Preset]) -> list[PlannedRun]:
    """Every preset × test × controller × repeat, in the order a serial campaign runs them."""
    combos = [
        (preset, test, spec, repeat)
        for preset in presets
        for test in campaign.tests
        for spec in campaign.controllers
        for repeat in range(1, campaign.repeats + 1)
    ]
    return [PlannedRun(index, *combo) for index, combo in enumerate(combos, 1)]


def _header(campaign: CampaignConfig, station: StationConfig, plan: list[PlannedRun]) -> SummaryHeader:
    """What summary.json says from the start: the campaign, the station, the start time, the plan."""
    header: SummaryHeader = {
        "campaign": campaign.name,
        "campaign_file": campaign.source,
        "station": station.name,
        "started": now_iso(),
        "tests": [test.name for test in campaign.tests],
        "runs_planned": len(plan),
    }
    if campaign.montecarlo:
        header["montecarlo"] = dataclasses.asdict(campaign.montecarlo)
    return header


def _checked_plan(campaign: CampaignConfig, station: StationConfig, out: Path) -> list[PlannedRun]:
    """The campaign's plan, checked before anything exists: every run folder inside ``out``, every station
    nameplate the preset's, every friction file there, the bus interface up.

    :raises BenchError: the first that is not.
    """
    presets = [load_preset(resolve_preset(name, campaign.base_dir)) for name in campaign.presets]
    if station.emulator == "none":  # presets are an emulator concept: the rig is the rig, once
        presets = [
            dataclasses.replace(presets[0], name=RIG_PRESET, description="the real rig (emulator: none)")
        ]
    plan = plan_runs(campaign, montecarlo.expand(presets, campaign.montecarlo))
    for run in plan:
        run.run_dir(out, campaign.repeats)
        emulated_nameplate(station, run.preset)  # a nameplate not the preset's: refused before any run
    check_friction_files(campaign, [run.preset.name for run in plan])
    interface = check_interface(station.bus)
    if not interface.ok:
        raise BenchError(interface.line)
    return plan


def refuse_unloaded(campaign: CampaignConfig, station: StationConfig) -> None:
    """A test with a ``load:`` needs something to apply it: the station's load simulator, or the in-process
    emulator.

    :raises BenchError: naming the station and the tests, so a rig run is never silently unloaded.
    """
    needing = [test.name for test in campaign.tests if test.load is not None]
    if needing and station.loader is None and station.emulator != "in_process":
        tests = f"test{'s' if len(needing) > 1 else ''} {', '.join(needing)}"
        raise BenchError(
            f"station {station.name}: {tests} need a load on the rudder stock, and there is no "
            f"load simulator in station {station.name} (emulator: {station.emulator}; add a "
            f"cia402 device with role: loader, or run on the in-process emulator)"
        )
