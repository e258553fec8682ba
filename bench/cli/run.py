"""``bench run`` (a campaign, serially, in worker processes or on a cluster), ``bench live`` (the live window
on a bus or on a run's feed) and ``bench report`` (a campaign folder's report)."""

from __future__ import annotations

import argparse
import datetime as dt
import getpass
import shutil
import sqlite3
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from bench.campaign.load import load_campaign, with_rules
from bench.campaign.progress import ProgressBar, RunLabel, Tee
from bench.campaign.runner import run_campaign
from bench.campaign.witness import Terminal, WitnessDesk, load_answers, witnessed_steps
from bench.cli.common import EXIT_ERROR, EXIT_OK, Subparsers, exit_code, one_line, signals_stop
from bench.config import CampaignConfig, StationConfig, command_line_preset, load_station
from bench.errors import BenchError
from bench.gui.feed import LiveFeed, LiveQuestion, watch
from bench.gui.liveview import LOG_NAME, Viewer, display_problem
from bench.results.alarms import alarm_lines
from bench.results.console import class_rule_lines, summary_table, witness_lines
from bench.results.history import HistoryError, add_campaign, default_path, open_history
from bench.results.junit import write_junit
from bench.results.records import Summary
from bench.rig.loop import StopRequest
from bench.rig.monitor import listen
from drivers.logs import add_verbose_option
from drivers.sensors import BenchUnits


def add_parser(sub: Subparsers) -> None:
    """``run``, ``live`` and ``report`` on the ``bench`` parser's subparsers."""
    run = sub.add_parser("run", help="run a campaign (a shipped name or a YAML path)")
    run.add_argument("campaign")
    run.add_argument(
        "--station", default=None, help="shipped station name or YAML path (default: embedded emulator)"
    )
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<time>-<campaign>)")
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier campaign's results in --out (refused otherwise)",
    )
    run.add_argument(
        "--preset",
        action="append",
        default=None,
        help="run on this preset instead of the campaign's (repeatable)",
    )
    run.add_argument(
        "--continue-after-trip",
        action="store_true",
        help="on a rig (emulator: none) go on with the next run after a trip (by default a trip ends the campaign)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument(
        "--live", action="store_true", help="open the live window (gui extra); its STOP button trips the run"
    )
    run.add_argument("--live-window", type=float, default=10.0, help="seconds the live plots show")
    run.add_argument(
        "--live-keep",
        action="store_true",
        help="leave the live window open after the run (it closes with the run otherwise)",
    )
    run.add_argument(
        "--no-report", action="store_true", help="do not write report.html and the figures at the end"
    )
    run.add_argument(
        "--jobs",
        type=_positive_int,
        default=None,
        help="emulated runs in N worker processes (default: the usable cores, one per 4 runs; "
        "real hardware runs serially)",
    )
    run.add_argument(
        "--sample",
        type=_positive_int,
        default=None,
        metavar="K",
        help="a Monte Carlo campaign's sample K alone (the summary names the worst samples)",
    )
    run.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="send the runs to a Dask scheduler (tls://host:8786; the cluster extra)",
    )
    run.add_argument(
        "--cluster-security",
        type=Path,
        default=None,
        metavar="FILE.yaml",
        help="the bench's TLS certificates for --cluster tls://... (tls_ca_file, tls_client_cert, "
        "tls_client_key; default: the Dask configuration's distributed.comm.tls.*)",
    )
    run.add_argument(
        "--junit", type=Path, default=None, metavar="FILE.xml", help="also write the verdicts as JUnit XML"
    )
    run.add_argument(
        "--history",
        type=Path,
        default=None,
        metavar="FILE.sqlite",
        help="the results history to append the runs to (default: history.sqlite in the user's data folder)",
    )
    run.add_argument("--no-history", action="store_true", help="do not append the runs to the history")
    run.add_argument(
        "--rules",
        action="append",
        default=[],
        metavar="FILE_OR_NAME[:VARIANT]",
        help="apply a rules file's clauses as verdicts (shipped: solas-ii-1-29, cfr46-113-43, "
        "dnv-pt4-ch10:tug; repeatable; docs/rules.md)",
    )
    run.add_argument(
        "--operator",
        default=None,
        help="who ran the campaign, for the history and the witnessed steps' answers (default: the login name)",
    )
    run.add_argument(
        "--answers",
        type=Path,
        default=None,
        metavar="FILE.yaml",
        help="answers to the campaign's witnessed steps (witness id: answer), for runs without a terminal (CI)",
    )
    add_verbose_option(run)
    run.set_defaults(func=cmd_run)

    live = sub.add_parser(
        "live", help="live plots: watch a bus without running anything, or attach to a run's feed"
    )
    live.add_argument("--station", default="vcan", help="the bus to watch (passive: sends nothing)")
    live.add_argument("--feed", default=None, help="attach a window to this running campaign's feed instead")
    live.add_argument("--window", type=float, default=10.0, help="seconds shown, scrolling")
    live.add_argument("--duration", type=float, default=None, help="stop watching after this many seconds")
    add_verbose_option(live)
    live.set_defaults(func=cmd_live)

    report = sub.add_parser(
        "report", help="write report.html (self-contained) and PNG figures for a campaign folder"
    )
    report.add_argument("dir", type=Path, help="a campaign's output folder (holds summary.json)")
    report.set_defaults(func=cmd_report)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: needs 1 or more")
    return value


#: Without --jobs, a worker is started for every this many runs (up to the usable cores): a pool's start, its
#: stop and the runs' trip back cost about as much as a short run, so small campaigns stay serial.
RUNS_PER_DEFAULT_WORKER = 4


def run_pool(args: argparse.Namespace, station: StationConfig, runs: int) -> Any:
    """The RunPool for ``--jobs``/``--cluster`` (None: serial); only in-process emulated runs go parallel."""
    from bench.campaign.parallel import ClusterPool, LocalPool, open_cluster_warning, usable_cores

    if args.cluster_security is not None and args.cluster is None:
        raise BenchError("--cluster-security goes with --cluster tls://HOST:PORT")
    asked = args.jobs is not None or args.cluster is not None
    if station.emulator != "in_process":
        if asked:
            print(
                f"bench: station {station.name} has emulator: {station.emulator}: its runs go one at a time "
                "(--jobs/--cluster are for in-process emulated runs)",
                file=sys.stderr,
            )
        return None
    if args.live:
        if asked:
            raise BenchError("--live shows one run at a time: leave out --jobs and --cluster")
        return None
    if args.cluster is not None:
        if args.jobs is not None:
            raise BenchError(
                "--jobs and --cluster: choose one (a cluster's workers say how many run at once)"
            )
        cluster = ClusterPool(args.cluster, args.cluster_security)
        if (warning := open_cluster_warning(args.cluster)) is not None:
            print(f"bench: {warning}", file=sys.stderr)
        return cluster
    jobs = args.jobs if args.jobs is not None else min(usable_cores(), runs // RUNS_PER_DEFAULT_WORKER)
    jobs = min(jobs, runs)
    return LocalPool(jobs) if jobs > 1 else None


def _campaign(args: argparse.Namespace) -> CampaignConfig:
    """The campaign to run: the file's, on ``--preset``'s presets instead of its own, ``--sample`` K alone."""
    campaign = with_rules(load_campaign(args.campaign), getattr(args, "rules", []))
    if args.preset:
        campaign = replace(campaign, presets=tuple(command_line_preset(p) for p in args.preset))
    if args.sample is not None:
        if campaign.montecarlo is None:
            raise BenchError(f"--sample {args.sample}: campaign {campaign.name} has no montecarlo section")
        campaign = replace(campaign, montecarlo=replace(campaign.montecarlo, start=args.sample, samples=1))
    return campaign


def cmd_run(args: argparse.Namespace) -> int:
    campaign = _campaign(args)
    station = load_station(args.station)
    out = args.out or Path("runs") / f"{dt.datetime.now():%Y%m%d-%H%M%S}-{campaign.name}"
    stop = StopRequest()
    runs = len(campaign.tests) * len(campaign.controllers) * len(campaign.presets) * campaign.repeats
    pool = None if witnessed_steps(campaign) else run_pool(args, station, runs)
    history = None if args.no_history else args.history or default_path()
    if history is not None:
        with open_history(history):  # a history that cannot be written is refused before anything runs
            pass
    plan_s = (
        sum(t.duration_s for t in campaign.tests)
        * len(campaign.controllers)
        * len(campaign.presets)
        * campaign.repeats
    )
    bar = None if args.quiet else ProgressBar(plan_s)
    feed = LiveFeed(station.period_s, stop) if args.live else None
    out_was_there = out.exists()
    desk = _witness_desk(args, campaign)
    viewer = _open_viewer(feed, out, args.live_window) if feed is not None else None
    if feed is not None and viewer is not None:
        desk.sources = (*desk.sources, LiveQuestion(feed))
    wall0 = time.perf_counter()
    try:
        with signals_stop(stop):
            summary = run_campaign(
                campaign,
                station,
                out,
                stop=stop,
                progress=Tee(bar, feed, viewer),
                live=feed,
                overwrite=args.overwrite,
                pool=pool,
                continue_after_trip=args.continue_after_trip,
                witness=desk,
            )
    except BaseException:
        if viewer is not None and not out_was_there:
            viewer.end(keep=False)
            viewer = None
            _remove_if_only_the_window_log(out)
        raise
    finally:
        if bar is not None:
            bar.close()
        if feed is not None:
            feed.close()
        if viewer is not None:
            viewer.check()
            viewer.end(keep=args.live_keep)
    _print_results(summary, campaign)
    if args.junit is not None:
        print(f"JUnit: {write_junit(args.junit, summary)}")
    if history is not None:
        _record_history(history, out, summary, args.operator)
    state = (
        ""
        if summary["status"] == "complete"
        else f" (partial: {len(summary['runs'])} of {summary['runs_planned']} runs)"
    )
    print(
        f"\n{len(summary['runs'])} runs in {time.perf_counter() - wall0:.1f} s; results in {out}/summary.json{state}"
    )
    if not args.no_report and not _write_report(out):
        return EXIT_ERROR
    return exit_code(summary)


def _witness_desk(args: argparse.Namespace, campaign: CampaignConfig) -> WitnessDesk:
    """Where the witnessed steps are answered: ``--answers`` first, then the terminal (and the live window)."""
    answers = load_answers(args.answers, campaign) if args.answers is not None else {}
    sources = (Terminal(),) if sys.stdin.isatty() else ()
    return WitnessDesk(args.operator or _login(), answers, sources, str(args.answers or ""))


def _print_results(summary: Summary, campaign: CampaignConfig) -> None:
    """The campaign's tables on stdout; what went wrong beside the runs (trace, a refused start-up) on stderr."""
    for line in summary_table(summary):
        print(line)
    for line in [*class_rule_lines(summary, campaign.limits), *witness_lines(summary)]:
        print(line)
    for line in alarm_lines(summary["runs"]):  # 46 CFR 113.43-3, supervised in every run
        print(line)
    for key, row in (summary.get("montecarlo_results") or {}).items():
        worst = row["worst"][0] if row["worst"] else None
        rate = "no limits" if row["pass_rate"] is None else f"pass rate {100 * row['pass_rate']:.0f} %"
        print(
            f"Monte Carlo {key}: {row['samples']} samples, {rate}"
            + (f"; worst sample {worst['sample']} ({worst['outcome']}): {worst['rerun']}" if worst else "")
        )
    for problem in summary["trace_errors"]:
        print(f"bench: {problem}", file=sys.stderr)
    if (reason := summary.get("interrupted") or "").startswith(("error: ", "trip: ")):
        # a refused start-up, or a trip on the rig, ended the campaign
        print(f"bench: {one_line(ValueError(reason.removeprefix('error: ')))}", file=sys.stderr)


def _record_history(path: Path, out: Path, summary: Summary, operator: str | None) -> None:
    """Append the campaign's runs to the history; a failure is one line (the runs are on disk: ``bench history
    --import`` adds them later)."""
    try:
        with open_history(path) as connection:
            added = add_campaign(connection, out, summary, operator or _login())
    except (HistoryError, sqlite3.Error) as error:
        print(
            f"bench: history {path}: not recorded ({error}); bench history --import {out} adds it",
            file=sys.stderr,
        )
        return
    print(f"history: {added} runs added to {path}")


def _login() -> str | None:
    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no login name (a container without the user in /etc/passwd)
        return None


def _write_report(out: Path) -> bool:
    """The report at the end of a run (skipped with one line if the folder holds no summary).

    A Ctrl-C now comes after the safe stop (the handler is gone): the runs and summary.json are on disk,
    so it ends the report with one line and False (exit 2), not a traceback.
    """
    from bench.gui.report import ReportUnavailable, write_report

    try:
        path = write_report(out)
    except ReportUnavailable as error:
        print(f"bench: no report: {error}", file=sys.stderr)
        return True
    except KeyboardInterrupt:
        print(
            f"\nbench: interrupted while writing the report; bench report {out} writes it again",
            file=sys.stderr,
        )
        return False
    print(f"report: {path}")
    return True


def cmd_report(args: argparse.Namespace) -> int:
    """The report of a campaign folder; a missing or partial summary.json is rebuilt from the run folders first."""
    from bench.campaign.summary import campaign_summary
    from bench.gui.report import ReportUnavailable, write_report

    if not args.dir.is_dir():
        raise BenchError(f"{args.dir}: no such folder (give a campaign's output folder)")
    campaign_summary(args.dir, write=True)
    try:
        print(write_report(args.dir))
    except ReportUnavailable as error:
        raise BenchError(str(error)) from None
    return EXIT_OK


def _remove_if_only_the_window_log(out: Path) -> None:
    """A run refused before it started leaves no folder: not even the one the live window's log opened."""
    if out.is_dir() and {path.name for path in out.iterdir()} <= {LOG_NAME}:
        shutil.rmtree(out)


def _open_viewer(feed: LiveFeed, out: Path, window_s: float) -> Viewer | None:
    """``bench run --live``: the window, its messages in ``out/live-window.log``; without a display, one warning and no window."""
    problem = display_problem()
    if problem is not None:
        print(
            f"bench: --live: {problem}; the run goes on without it (feed {feed.name})",
            file=sys.stderr,
            flush=True,
        )
        return None
    out.mkdir(parents=True, exist_ok=True)
    viewer = Viewer(feed.name, window_s, out / LOG_NAME)
    print(
        f"bench: live feed {feed.name} (window pid {viewer.pid}; another window: bench live --feed {feed.name})",
        flush=True,
    )
    return viewer


def cmd_live(args: argparse.Namespace) -> int:
    problem = display_problem()
    if problem is not None:
        raise BenchError(problem)
    if args.feed is not None:
        from bench.gui.liveview import main as view

        return view([args.feed, "--window", str(args.window)])
    station, inbox, bus = listen(args.station)
    where = station.bus.to_bus_config().describe()
    stop = StopRequest()
    feed: LiveFeed | None = None
    viewer: Viewer | None = None
    try:  # from here on the bus is shut down however it ends
        feed = LiveFeed(station.period_s, seconds=max(60.0, args.window))
        feed.start(RunLabel(0, 0, f"watching {where} (passive)"))
        # its messages on our stderr: the window is all this does
        viewer = window = Viewer(feed.name, args.window, log=None, after_death="")
        print(
            f"bench live: watching {where}; feed {feed.name}; close the window or Ctrl-C to end", flush=True
        )
        t0 = time.monotonic()
        with signals_stop(stop):
            watch(
                bus,
                inbox,
                feed,
                BenchUnits.for_devices(inbox.codec, station.devices, station.base_dir),
                lambda: (
                    stop.reason is not None
                    or not window.check()
                    or (args.duration is not None and time.monotonic() - t0 >= args.duration)
                ),
            )
    finally:
        bus.shutdown()
        if feed is not None:
            feed.close()
        died = viewer.process.poll() if viewer is not None else None
        if viewer is not None:
            viewer.end(keep=False)
    return EXIT_ERROR if died else EXIT_OK
