"""The commands on what runs left on disk, no bus: ``bench replay`` (a raw trace back into signals.csv's wire
columns), ``bench export`` (a run's trace in another format) and ``bench compare`` (a campaign's results, or
what changed between two, as Markdown)."""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path

from bench.cli.common import EXIT_OK, Subparsers
from bench.config import load_station
from bench.errors import BenchError
from bench.results.export import EXPORT_NAMES, export_run
from bench.results.records import Summary
from bench.results.replay import check_trace, replay
from bench.rig.connect import make_codec
from drivers.sensors import BenchUnits


def add_parser(sub: Subparsers) -> None:
    """``replay`` and ``compare`` on the ``bench`` parser's subparsers."""
    trace = sub.add_parser(
        "replay",
        help="decode a recorded raw trace (can.rec, can.log/.asc/.blf, run.mf4) back into signals.csv's "
        "wire columns (not reference, error, unquantised cmd_*, phase, flags, drive_state, internals)",
    )
    trace.add_argument("log", type=Path)
    trace.add_argument(
        "--out", type=Path, default=None, help="CSV to write (default: replay.csv beside the log)"
    )
    trace.add_argument(
        "--station",
        default=None,
        help="the station the trace was recorded on: its DBC files, "
        "devices and bindings (default: the shipped rig)",
    )
    trace.set_defaults(func=cmd_replay)

    export = sub.add_parser(
        "export",
        help="write a run's raw trace in another format afterwards, from its can.rec, run.mf4 or can.log",
    )
    export.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a run folder (with can.rec, run.mf4 or can.log)"
    )
    export.add_argument(
        "--to",
        required=True,
        choices=sorted(EXPORT_NAMES),
        help="the format (the file goes in the run folder)",
    )
    export.add_argument("--out", type=Path, default=None, help="write here instead of the run folder")
    export.set_defaults(func=cmd_export)

    compare = sub.add_parser(
        "compare",
        help="print a summary.json as the README's results table (Markdown); "
        "with two, what changed from the first to the second (runs matched by test/controller/preset)",
    )
    compare.add_argument(
        "summary", type=Path, nargs="+", metavar="SUMMARY", help="a summary.json or campaign folder; or two"
    )
    compare.add_argument(
        "--metrics",
        default=None,
        help="comma-separated metric columns (default: the paper's; "
        "with two campaigns, every metric either defines)",
    )
    compare.add_argument(
        "--no-paper", action="store_true", help="leave out the paper's numbers and the averages"
    )
    compare.add_argument("--faults", action="store_true", help="the fault campaign's table instead")
    compare.set_defaults(func=cmd_compare)

    history = sub.add_parser(
        "history", help="the runs of every campaign recorded in the results history, and a metric's trend"
    )
    history.add_argument(
        "--db", type=Path, default=None, help="the history file (default: the one bench run appends to)"
    )
    history.add_argument("--campaign", default=None, help="only this campaign's runs")
    history.add_argument("--test", default=None, help="only this test's runs")
    history.add_argument("--controller", default=None, help="only this controller's runs")
    history.add_argument("--metric", default=None, help="show this metric (only runs that measured it)")
    history.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE.png",
        help="draw --metric over time (.png, .svg, .pdf)",
    )
    history.add_argument(
        "--import",
        dest="import_dirs",
        type=Path,
        action="append",
        default=None,
        metavar="DIR",
        help="add a campaign folder's runs (one run with --no-history, or killed); repeatable",
    )
    history.set_defaults(func=cmd_history)


def cmd_replay(args: argparse.Namespace) -> int:
    """The trace is checked before the station is loaded, so a wrong file is named first."""
    log: Path = args.log
    check_trace(log)
    station = load_station(args.station)
    codec = make_codec(station)
    out = args.out or log.with_name("replay.csv")
    replayed = replay(log, out, codec, BenchUnits.for_devices(codec, station.devices, station.base_dir))
    if replayed.note:
        print(f"note: {replayed.note}")
    print(f"replayed {log}: {replayed.rows} periods, rx {replayed.rx} -> {out}")
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    target, note = export_run(args.run_dir, args.to, args.out)
    if note:
        print(f"note: {note}")
    print(f"exported {args.run_dir} -> {target}")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    """SUMMARY is a summary.json or its campaign folder; a missing or partial one is rebuilt from the run folders."""
    from bench.results.compare import DEFAULT_METRICS, METRICS, diff_table, fault_table, markdown
    from bench.results.metrics import METRIC_NAMES

    if len(args.summary) > 2:
        raise BenchError(f"compare: give one campaign, or two to compare ({len(args.summary)} given)")
    metrics = tuple(name.strip() for name in args.metrics.split(",")) if args.metrics else None
    valid = METRIC_NAMES if len(args.summary) == 2 else METRICS
    for name in metrics or ():
        if name not in valid:
            raise BenchError(f"--metrics: unknown metric {name!r} (valid: {', '.join(valid)})")
    if len(args.summary) == 2:
        if args.faults:
            raise BenchError("--faults: the fault table is one campaign's; give one")
        first, second = (_compare_input(path) for path in args.summary)
        print(diff_table(first, second, (str(args.summary[0]), str(args.summary[1])), metrics))
        return EXIT_OK
    summary = _compare_input(args.summary[0])
    if args.faults:
        if not any(run.get("fault") for run in summary["runs"]):
            raise BenchError(
                f"{args.summary[0]}: no run of campaign {summary.get('campaign', '?')} injected a fault, "
                "so there is no fault table (the faults campaign has them)"
            )
        print(fault_table(summary))
        return EXIT_OK
    print(markdown(summary, metrics or DEFAULT_METRICS, not args.no_paper))
    return EXIT_OK


def _compare_input(path: Path) -> Summary:
    """The summary ``bench compare`` was given: a summary.json, or a campaign folder (rebuilt if partial or missing)."""
    from bench.campaign.summary import campaign_summary
    from bench.results.compare import load_summary

    if path.is_dir():
        return campaign_summary(path)
    summary = load_summary(path)
    return campaign_summary(path.parent) if summary.get("status") == "partial" else summary


def cmd_history(args: argparse.Namespace) -> int:
    """List (and plot) the history's runs; ``--import`` adds campaign folders first."""
    from bench.campaign.summary import campaign_summary
    from bench.results import history

    path = args.db or history.default_path()
    if not args.import_dirs and not path.is_file():
        raise BenchError(f"history {path}: no such file (bench run writes it; give --db FILE)")
    if args.plot is not None and args.metric is None:
        raise BenchError("history --plot: name the metric to draw with --metric")
    with history.open_history(path) as connection:
        for folder in args.import_dirs or ():
            if not folder.is_dir():
                raise BenchError(
                    f"history --import {folder}: no such folder (give a campaign's output folder)"
                )
            added = history.add_campaign(connection, folder, campaign_summary(folder), None)
            print(f"history: {added} runs of {folder} added to {path}")
        if args.metric is not None and args.metric not in (known := history.metric_names(connection)):
            raise BenchError(
                f"history --metric {args.metric}: not in {path} (has: {', '.join(known) or 'no metrics'})"
            )
        runs = history.query(
            connection,
            campaign=args.campaign,
            test=args.test,
            controller=args.controller,
            metric=args.metric,
        )
    for line in history.table(runs, args.metric):
        print(line)
    print(f"{len(runs)} runs in {path}")
    if args.plot is not None:
        from bench.gui.report import write_trend

        series: dict[str, list[tuple[dt.datetime, float]]] = {}
        for run in runs:
            if run.value is not None:
                key = f"{run.test}, {run.controller}, {run.preset}"
                series.setdefault(key, []).append((dt.datetime.fromisoformat(run.started), run.value))
        if not series:
            raise BenchError(f"history --plot: no run matches with a value of {args.metric}")
        try:
            print(f"trend: {write_trend(args.plot, args.metric, series)}")
        except ValueError as error:
            raise BenchError(str(error)) from None
    return EXIT_OK
