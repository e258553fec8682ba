"""A campaign's summary: summary.json (every run's record, the comparison against the baseline) and
summary.md, built after every run, and rebuilt from the run folders of a campaign that did not finish."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from bench import montecarlo
from bench.campaign.folders import run_folders
from bench.campaign.provenance import now_iso
from bench.config import CampaignConfig
from bench.errors import BenchError
from bench.results import characterise, metrics
from bench.results.jsonio import dumps, dumps_with_items, write_json_atomic, write_text_atomic
from bench.results.recorder import has_signals, read_signals
from bench.results.records import (
    Comparison,
    FaultReport,
    MonteCarloResults,
    NotRun,
    PresetComparison,
    RunRecord,
    RunRecordDict,
    StoppedKeys,
    Summary,
    SummaryHeader,
)
from bench.results.schema import Outcome, test_phase, test_rows

#: The paper's two averages: which metric counts as "dynamic performance" per kind of test.
DYNAMIC_METRIC = {
    "step": "dead_zone_s",
    "sine": "iae_deg_s",
    "zigzag": "zz_overshoot1_deg",
    "autopilot": "heading_error_rms_deg",
}
POWER_METRIC = "peak_power_w"


def build_summary(
    header: SummaryHeader,
    records: list[RunRecord],
    baseline: str | None,
    interrupted: str | None,
    complete: bool,
    trace_errors: list[str] | None = None,
    not_run: list[NotRun] | None = None,
    run_dict: Callable[[RunRecord], RunRecordDict] = RunRecord.as_dict,
) -> Summary:
    """summary.json's content: ``status`` is ``complete`` only when every planned run has finished; ``not_run``:
    a stopped campaign's runs it never reached; ``run_dict``: a record as summary.json lists it."""
    stopped: StoppedKeys = {"not_run": not_run} if not_run is not None else {}
    results: MonteCarloResults = {}
    if header.get("montecarlo"):
        results["montecarlo_results"] = montecarlo.summarize(
            [run_dict(r) for r in records], str(header.get("campaign_file")), metrics.METRIC_NAMES
        )
    return {
        **header,
        "status": "complete" if complete else "partial",
        "finished": now_iso(),
        "interrupted": interrupted,
        "runs": [run_dict(r) for r in records],
        "comparison": comparison(records, baseline, header.get("tests")),
        "trace_errors": list(trace_errors or []),
        **stopped,
        **results,
    }


def write_summary(out: Path, summary: Summary) -> None:
    """summary.json and summary.md, each replaced atomically: a reader (or a kill) never sees half of one."""
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "summary.md", summary_markdown(summary))


class SummaryWriter:
    """The summary written after each run of a campaign, each finished run's record made into its dict and its
    JSON once: rebuilding every earlier run at every run grows with the square of the runs (a thousand-run
    Monte Carlo campaign would spend minutes on it). The files are the same as :func:`write_summary`'s."""

    def __init__(self, out: Path) -> None:
        self.out = out
        # by the record's id (the campaign keeps every record): the record, its dict, that dict's JSON
        self._runs: dict[int, tuple[RunRecord, RunRecordDict, str]] = {}

    def run_dict(self, record: RunRecord) -> RunRecordDict:
        """The record as summary.json lists it, made once (the runs' dicts of these summaries are only written)."""
        held = self._runs.get(id(record))
        if held is None or held[0] is not record:
            as_dict = record.as_dict()
            held = self._runs[id(record)] = (record, as_dict, dumps(as_dict))
        return held[1]

    def write(self, summary: Summary) -> None:
        """summary.json and summary.md of a summary built with :meth:`run_dict`."""
        texts = {id(as_dict): text for _, as_dict, text in self._runs.values()}
        runs = [texts[id(run)] for run in summary["runs"]]
        write_text_atomic(self.out / "summary.json", dumps_with_items(summary, "runs", runs) + "\n")
        write_text_atomic(self.out / "summary.md", summary_markdown(summary))


def summary_markdown(summary: Summary) -> str:
    """The campaign's results (and, for fault runs, the fault table) as Markdown: what the README shows."""
    from bench.results.compare import fault_table, manoeuvre_table, markdown

    text = f"# {summary['campaign']}\n\n" + markdown(summary) + "\n"
    if manoeuvres := manoeuvre_table(summary):
        text += "\n## Class-rule manoeuvres\n\n" + manoeuvres + "\n"
    if characterised := characterise.markdown(summary["runs"]):
        text += "\n## Characterisation\n\n" + characterised + "\n"
    if any(run.get("fault") for run in summary["runs"]):
        text += "\n## Faults\n\n" + fault_table(summary) + "\n"
    if summary.get("montecarlo_results"):
        text += "\n## Monte Carlo\n\n" + montecarlo.markdown(summary["montecarlo_results"]) + "\n"
    if any(run.get("kind") in metrics.SHIP_KINDS for run in summary["runs"]):
        from bench.results.compare import ship_table

        text += "\n## Ship\n\n" + ship_table(summary) + "\n"
    return text


def baseline_name(campaign: CampaignConfig) -> str | None:
    """The controller the others are compared with: the first PID, or else the first controller."""
    for spec in campaign.controllers:
        if spec.type == "pid":
            return spec.name
    return campaign.controllers[0].name if campaign.controllers else None


def comparison(records: list[RunRecord], baseline: str | None, tests: list[str] | None = None) -> Comparison:
    """Improvement of each controller over the baseline, per test and averaged (README defines it).

    Only runs that ran their test to the end count, on both sides; each average says which of the
    campaign's ``tests`` it covers (``tests_compared``) and which it could not (``tests_left_out``).
    """
    if baseline is None:
        return {}
    table: Comparison = {"baseline": baseline, "controllers": {}}
    finished = [r for r in records if not r.cut_short]
    by_key = {(r.test, r.controller, r.preset, r.repeat): r for r in finished}
    presets = sorted({r.preset for r in records})
    planned = list(tests) if tests is not None else list(dict.fromkeys(r.test for r in records))
    controllers_seen = [c for c in dict.fromkeys(r.controller for r in records) if c != baseline]
    for name in controllers_seen:
        per_preset: dict[str, PresetComparison] = {}
        for preset in presets:
            per_test: dict[str, dict[str, float | None]] = {}
            dynamic: list[float] = []
            power: list[float] = []
            for record in finished:
                if record.controller != name or record.preset != preset:
                    continue
                base = by_key.get((record.test, baseline, preset, record.repeat))
                if base is None:
                    continue
                improvements = {
                    metric: metrics.improvement_pct(base.metrics.get(metric), record.metrics.get(metric))
                    for metric in metrics.METRIC_NAMES
                }
                per_test[record.test] = improvements
                if (dyn := improvements.get(DYNAMIC_METRIC.get(record.kind, "iae_deg_s"))) is not None:
                    dynamic.append(dyn)
                if (peak := improvements.get(POWER_METRIC)) is not None:
                    power.append(peak)
            per_preset[preset] = {
                "dynamic_improvement_pct": _mean(dynamic),
                "power_reduction_pct": _mean(power),
                "per_test": per_test,
                "tests_compared": [t for t in planned if t in per_test],
                "tests_left_out": [t for t in planned if t not in per_test],
            }
        table["controllers"][name] = per_preset
    return table


def _mean(values: list[float]) -> float | None:
    return float(sum(values) / len(values)) if values else None


# ---- a summary again from the run folders ------------------------------------------------------------
def campaign_summary(out: Path, write: bool = False) -> Summary:
    """``out/summary.json``, or (missing or partial) the summary rebuilt from the run folders, written back if
    ``write``.

    :raises BenchError: ``out`` has neither a summary.json nor a run folder with a meta.json.
    """
    path = out / "summary.json"
    old: dict[str, Any] = {}
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            old = {}
        if isinstance(old, dict) and old.get("status", "complete") == "complete" and "runs" in old:
            return cast(Summary, old)  # as a campaign wrote it
    summary = rebuild_summary(out, old if isinstance(old, dict) else {})
    if write:
        write_summary(out, summary)
    return summary


def rebuild_summary(out: Path, old: dict[str, Any] | None = None) -> Summary:
    """The summary of the runs whose folders are in ``out`` (meta.json + signals.csv), always ``partial``.

    ``old`` (a partial summary.json) gives what the folders cannot: the planned tests and runs, the stop
    reason.
    """
    old = old or {}
    metas = [
        (json.loads((folder / "meta.json").read_text(encoding="utf-8")), folder)
        for folder in run_folders(out)
    ]
    if not metas:
        raise BenchError(
            f"{out}: no summary.json and no run folder with a meta.json (give a campaign's "
            "output folder or its summary.json)"
        )
    metas.sort(key=lambda item: (str(item[0].get("start_time", "")), str(item[1])))
    records = [_record_from_folder(meta, folder, out) for meta, folder in metas]
    first = metas[0][0]
    tests = old.get("tests") or list(dict.fromkeys(r.test for r in records))
    controllers_seen = [meta.get("controller", {}) for meta, _ in metas]
    baseline = next(
        (c.get("name") for c in controllers_seen if c.get("type") == "pid"), controllers_seen[0].get("name")
    )
    header: SummaryHeader = {
        "campaign": old.get("campaign", first.get("campaign")),
        "campaign_file": old.get("campaign_file", first.get("campaign_file")),
        "station": old.get("station", first.get("station", {}).get("name")),
        "started": old.get("started", first.get("start_time")),
        "tests": tests,
        "runs_planned": old.get("runs_planned"),
        "rebuilt_from_run_folders": True,
    }
    stopped = old.get("interrupted") or "the campaign did not finish (no complete summary.json)"
    summary = build_summary(
        header, records, baseline, stopped, complete=False, trace_errors=old.get("trace_errors")
    )
    last = max(str(meta.get("end_time", meta.get("start_time", ""))) for meta, _ in metas)
    summary["finished"] = old.get("finished", last)
    return summary


#: The fault figures a run's meta.json carries (written by :func:`bench.campaign.run.run_one`).
_FAULT_KEYS = (
    "fault",
    "fault_detected",
    "detection_latency_periods",
    "trip_reason",
    "drive_final_state",
    "samples_lost",
    "expected",
    "expectation_met",
)


def _record_from_folder(meta: dict[str, Any], folder: Path, out: Path) -> RunRecord:
    """A run's record from its folder; a run still ``running`` (killed) is ``interrupted``, its metrics from
    the rows on disk.

    ``meta`` is a meta.json as read from disk, not yet checked: this is where it is."""
    where = folder / "meta.json"
    try:
        test, reference = meta["test"], meta["test"]["reference"]
        controller, preset = meta["controller"]["name"], meta["preset"]["name"]
    except (KeyError, TypeError) as missing:
        raise BenchError(f"{where}: not a run's meta.json (no {missing})") from None
    outcome = str(meta.get("outcome", "running"))
    message = meta.get("error")
    if outcome == "running":
        outcome = Outcome.INTERRUPTED.value
        message = "the run did not finish: meta.json still says running (killed?)"
    values: dict[str, float | None] = {name: None for name in metrics.METRIC_NAMES}
    if has_signals(folder) and outcome != Outcome.ERROR.value:
        signals = read_signals(folder / "signals.csv")
        if "phase" in signals and test_rows(signals).any():
            values = metrics.compute(test_phase(signals), reference["type"], meta.get("relief_bar"))
            values.update(characterise.compute(test_phase(signals), meta))
    return RunRecord(
        test=test["name"],
        kind=reference["type"],
        controller=controller,
        preset=preset,
        repeat=int(meta.get("repeat", 1)),
        outcome=outcome,
        dir=str(folder.relative_to(out)),
        metrics=values,
        limits=list(meta.get("limits") or []),
        trip=meta.get("trip"),
        error=message,
        fault=cast(FaultReport, {k: meta[k] for k in _FAULT_KEYS if k in meta}) if "fault" in meta else None,
        sim_time_s=float(meta.get("sim_time_s") or 0.0),
        wall_time_s=round(float(meta.get("wall_time_s") or 0.0), 3),
        reference=dict(reference),
        alarms=list(meta.get("alarms") or []),
        witness=meta.get("witness"),
    )
