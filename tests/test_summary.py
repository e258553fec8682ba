"""summary.json after a stop: written as the campaign goes, cut-short runs out of the averages, rebuilt from the run folders."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench import controllers
from bench.campaign.load import load_campaign
from bench.campaign.runner import run_campaign
from bench.campaign.summary import SummaryWriter, build_summary, comparison, rebuild_summary, write_summary
from bench.cli import main as bench_main
from bench.config import (
    STATIONS_DIR,
    CampaignConfig,
    CampaignTest,
    ControllerSpec,
    ReferenceSpec,
    load_station,
)
from bench.controllers.base import Command, ControllerContext, Measurement, Setpoint
from bench.controllers.open_loop import OpenLoopParams
from bench.gui.report import write_report
from bench.results.compare import markdown
from bench.results.jsonio import dumps, dumps_with_items
from bench.results.mdf import MF4_NAME, mf4_frames
from bench.results.recorder import read_signals
from bench.results.records import RunRecord
from drivers.cia402 import MODE_CSV
from tests.conftest import ROOT

#: A finished short run, then one long enough to be stopped in the middle.
TWO_RUNS = """name: two-runs
tests:
  - name: short
    reference: {type: step, amplitude_deg: 2.0, at_s: 0.1}
    duration_s: 0.5
  - name: long
    reference: {type: sine, amplitude_deg: 5.0, frequency_hz: 0.2}
    duration_s: 600.0
controllers:
  - {name: pid, type: pid}
"""


def _start(tmp_path: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    campaign = tmp_path / "two-runs.yaml"
    campaign.write_text(TWO_RUNS)
    return subprocess.Popen(
        [sys.executable, "-m", "bench", "run", str(campaign), "--out", str(out), *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _wait_for_rows(path: Path, rows: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().count("\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {rows} rows within {timeout_s} s")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.heavy  # a bench process stopped by a signal, per parameter: make test stays under 5 minutes
def test_a_signal_to_the_whole_process_group_is_a_safe_partial_stop(
    tmp_path: Path, signum: signal.Signals
) -> None:
    """What a terminal's Ctrl-C does: every process of the foreground group gets it, the trace converter too."""
    out = tmp_path / "out"
    station = tmp_path / "station.yaml"  # the text files as well, to read them against run.mf4
    station.write_text(
        (STATIONS_DIR / "emulated.yaml").read_text() + "trace: [mf4, log, asc]\nsignals: csv\n"
    )
    bench = _start(tmp_path, out, "--station", str(station))
    _wait_for_rows(
        out / "long" / "pid" / "realistic" / "signals.csv", 1500
    )  # the short run is done and handed over
    os.killpg(bench.pid, signum)
    output, _ = bench.communicate(timeout=300)
    assert bench.returncode == 2, output
    assert "Traceback" not in output and "converting the raw trace failed" not in output
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["status"], summary["interrupted"]) == ("partial", signum.name)
    assert [(r["test"], r["outcome"]) for r in summary["runs"]] == [
        ("short", "completed"),
        ("long", "interrupted"),
    ]
    assert summary["trace_errors"] == []
    assert "Partial: 2 of 2 planned runs" in (out / "summary.md").read_text()
    head = re.search(r"test +controller +preset +outcome", output)
    assert head, output
    table = output[head.start() :]  # the console table, flagged as summary.md is
    assert re.search(r"\n\S*long\s+pid\s+realistic\s+interrupted †", table) and "completed †" not in table, (
        table
    )
    assert f"\npartial: 2 of 2 planned runs ({signum.name})\n" in table
    assert "† cut short (interrupted, tripped or an error): shown, left out of the comparison" in table
    page = (out / "report.html").read_text()
    assert f'<p class="banner">partial campaign: 2 of 2 planned runs ({signum.name})</p>' in page
    assert ">interrupted †</td>" in page and "† cut short (interrupted" in page
    for run in summary["runs"]:
        folder = out / run["dir"]
        assert len(read_signals(folder / "signals.csv")["t_s"]) > 500
        frames = len(list(can.LogReader(str(folder / "can.log"))))
        assert frames > 1000 and len(list(can.LogReader(str(folder / "can.asc")))) == frames
        assert len(list(mf4_frames(folder / MF4_NAME))) == frames


@pytest.mark.heavy  # a bench process killed mid-campaign: make test stays under 5 minutes
def test_a_killed_campaign_is_rebuilt_from_its_run_folders(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    bench = _start(tmp_path, out, "--no-report")
    _wait_for_rows(out / "long" / "pid" / "realistic" / "signals.csv", 1500)
    os.killpg(bench.pid, signal.SIGKILL)
    bench.wait(timeout=30)
    written = json.loads((out / "summary.json").read_text())  # as the campaign went: the short run is in
    assert written["status"] == "partial" and [r["outcome"] for r in written["runs"]] == ["completed"]
    (out / "summary.json").unlink()
    (out / "summary.md").unlink()
    assert bench_main(["compare", str(out), "--no-paper"]) == 0
    table = capsys.readouterr().out
    assert (
        "| short | pid | realistic | completed |" in table
        and "| long | pid | realistic | interrupted † |" in table
    )
    assert not (out / "summary.json").exists(), "compare only reads"
    assert bench_main(["report", str(out)]) == 0
    rebuilt = json.loads((out / "summary.json").read_text())
    assert rebuilt["status"] == "partial" and rebuilt["rebuilt_from_run_folders"]
    long = rebuilt["runs"][1]
    assert long["outcome"] == "interrupted" and "still says running" in long["error"]
    assert long["metrics"]["max_error_deg"] is not None  # from the rows on disk
    assert (out / "report.html").is_file() and (out / "summary.md").is_file()


def test_the_rebuilt_summary_of_a_finished_campaign_is_the_one_written(tmp_path: Path) -> None:
    run_campaign(load_campaign("quick"), load_station(None), tmp_path)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["status"] == "complete" and written["runs_planned"] == 2
    rebuilt = json.loads(json.dumps(rebuild_summary(tmp_path, written)))
    assert rebuilt["runs"] == written["runs"]
    assert rebuilt["comparison"] == written["comparison"]


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=12,
)


@given(
    header=st.dictionaries(st.text(max_size=5).filter(lambda k: k != "runs"), _JSON, max_size=4),
    runs=st.lists(_JSON, max_size=4),
)
def test_a_summary_from_its_runs_own_json_is_the_json_of_the_whole(header: dict, runs: list) -> None:
    assert dumps_with_items(header, "runs", [dumps(run) for run in runs]) == dumps({**header, "runs": runs})


def test_the_summary_written_after_each_run_is_write_summarys_and_makes_each_record_once(
    tmp_path: Path,
) -> None:
    records = [
        _record("step", name, "completed", 0.1 * k, 1e3 * k) for k, name in enumerate(("pid", "ibac"), 1)
    ]
    records[1].alarms = [{"name": "steering", "t_s": float("nan")}]
    header = {"campaign": "c", "tests": ["step"], "runs_planned": 2}
    writer = SummaryWriter(tmp_path / "cached")
    (tmp_path / "cached").mkdir()
    (tmp_path / "plain").mkdir()
    for done in (1, 2):
        summary = build_summary(header, records[:done], "pid", None, False, [], None, writer.run_dict)
        writer.write(summary)
        write_summary(tmp_path / "plain", summary)
        for name in ("summary.json", "summary.md"):
            assert (tmp_path / "cached" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes()
    assert writer.run_dict(records[0]) is writer.run_dict(records[0])
    assert (
        json.loads((tmp_path / "cached" / "summary.json").read_text())["runs"][1]["alarms"][0]["t_s"] is None
    )


def _record(test: str, controller: str, outcome: str, dead_zone_s: float, power_w: float) -> RunRecord:
    return RunRecord(
        test=test,
        kind="step",
        controller=controller,
        preset="realistic",
        repeat=1,
        outcome=outcome,
        dir="x",
        metrics={"dead_zone_s": dead_zone_s, "peak_power_w": power_w},
    )


def test_cut_short_runs_are_shown_but_left_out_of_the_averages() -> None:
    records = [
        _record("a", "pid", "pass", 0.1, 1000.0),
        _record("a", "ibac", "pass", 0.05, 500.0),
        _record("b", "pid", "pass", 0.1, 1000.0),
        _record("b", "ibac", "interrupted", 0.09, 100.0),
    ]
    values = comparison(records, "pid", ["a", "b", "c"])["controllers"]["ibac"]["realistic"]
    assert values["dynamic_improvement_pct"] == pytest.approx(50.0) and values[
        "power_reduction_pct"
    ] == pytest.approx(50.0)
    assert (values["tests_compared"], values["tests_left_out"]) == (["a"], ["b", "c"])
    summary = {
        "runs": [r.as_dict() for r in records],
        "comparison": comparison(records, "pid", ["a", "b", "c"]),
        "status": "partial",
        "runs_planned": 6,
        "interrupted": "SIGINT",
    }
    table = markdown(summary)
    assert "| b | ibac | realistic | interrupted † |" in table and "† cut short" in table
    assert "| ibac | realistic (without b, c) | +50.0 % | +50.0 % |" in table
    assert "Partial: 4 of 6 planned runs (SIGINT)." in table


def test_the_paper_rows_appear_only_beside_the_papers_tests(tmp_path: Path) -> None:
    quick = run_campaign(load_campaign("quick"), load_station(None), tmp_path)  # step_pos is a 2° step here
    assert "paper" not in markdown(quick)
    run = dict(quick["runs"][0], reference={"type": "step", "amplitude_deg": 5.0, "at_s": 0.2})
    assert "| step_pos | *paper: pid* | *prototype* |" in markdown(dict(quick, runs=[run]))


class _Boom:
    """A controller whose step raises after 100 periods."""

    mode = MODE_CSV

    def __init__(self, params: OpenLoopParams, context: ControllerContext) -> None:
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def update(self, dt: float, ref: Setpoint, meas: Measurement) -> Command:
        self.calls += 1
        if self.calls > 100:
            raise ZeroDivisionError("the model's\ngain is zero")
        return Command()

    def internals(self) -> dict[str, float]:
        return {}


class _Unbuildable:
    """A controller that cannot be built (a friction file gone, say): the run fails outside the loop."""

    def __init__(self, params: OpenLoopParams, context: ControllerContext) -> None:
        raise OSError("friction file gone")


def test_one_failed_run_is_an_error_record_and_the_campaign_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(controllers.REGISTRY, "boom", controllers.Entry(OpenLoopParams, _Boom))
    monkeypatch.setitem(controllers.REGISTRY, "unbuildable", controllers.Entry(OpenLoopParams, _Unbuildable))
    test = CampaignTest("step", ReferenceSpec(type="step", amplitude_deg=2.0, at_s=0.1), 0.5)
    campaign = CampaignConfig(
        name="t",
        tests=(test,),
        presets=("realistic",),
        controllers=(
            ControllerSpec("pid", "pid"),
            ControllerSpec("boom", "boom"),
            ControllerSpec("unbuildable", "unbuildable"),
            ControllerSpec("pid2", "pid"),
        ),
    )
    summary = run_campaign(campaign, load_station(None), tmp_path)
    assert [(r["controller"], r["outcome"]) for r in summary["runs"]] == [
        ("pid", "completed"),
        ("boom", "error"),
        ("unbuildable", "error"),
        ("pid2", "completed"),
    ]
    assert summary["status"] == "complete"
    assert summary["runs"][1]["error"] == "ZeroDivisionError: the model's gain is zero"
    assert summary["runs"][2]["error"] == "OSError: friction file gone"
    for run in summary["runs"][1:3]:
        meta = json.loads((tmp_path / run["dir"] / "meta.json").read_text())
        assert (
            meta["outcome"] == "error"
            and meta["error"] == run["error"]
            and "Traceback" in meta["error_traceback"]
        )
    boom_meta = json.loads((tmp_path / summary["runs"][1]["dir"] / "meta.json").read_text())
    assert boom_meta["drive_final_state"] == "SWITCH_ON_DISABLED"
    assert "error †" in (tmp_path / "summary.md").read_text()
    assert set(summary["comparison"]["controllers"]["boom"]["realistic"]["tests_left_out"]) == {"step"}
    page = write_report(tmp_path).read_text()
    assert "partial campaign" not in page and ">error †</td>" in page and "† cut short" in page
    averages = page[page.index('<table class="averages">') :]
    averages = averages[: averages.index("</table>")]
    assert (
        "<tr><td>boom</td><td>realistic (without step)</td><td>–</td><td>–</td><td>none</td><td>step</td></tr>"
        in averages
    ), averages
    assert re.search(
        r"<tr><td>pid2</td><td>realistic</td><td>[+-][\d.]+ %</td><td>[+-][\d.]+ %</td><td>step</td><td>none</td></tr>",
        averages,
    ), averages


def test_a_missing_external_emulator_leaves_a_final_outcome(tmp_path: Path, udp_port: int) -> None:
    from tests.conftest import station_file

    station = load_station(str(station_file(tmp_path, udp_port, clock="sync")))
    summary = run_campaign(load_campaign("quick"), station, tmp_path / "out")
    assert summary["status"] == "partial" and summary["interrupted"].startswith(
        "error: DeviceTimeoutError: no SDO answer from the emulator simulator node 126"
    )
    assert [r["outcome"] for r in summary["runs"]] == ["error"], (
        "the campaign stops: the next run would wait in vain too"
    )
    meta = json.loads((tmp_path / "out" / summary["runs"][0]["dir"] / "meta.json").read_text())
    assert meta["outcome"] == "error" and "simulator node 126" in meta["error"]


def test_out_holding_another_campaign_is_refused_unless_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert bench_main(["run", "quick", "--out", str(out), "--quiet", "--no-report"]) == 0
    (out / "notes.txt").write_text("mine")
    stale = out / "old_test" / "pid" / "realistic"
    stale.mkdir(parents=True)
    (stale / "meta.json").write_text(
        '{"campaign": "old", "test": {"name": "old_test"}, "controller": {"name": "pid"}, '
        '"preset": {"name": "realistic"}}'
    )  # where an earlier campaign's run folder goes
    (stale / "signals.csv").write_text("t_s\n")
    capsys.readouterr()
    assert bench_main(["run", "quick", "--out", str(out), "--quiet", "--no-report"]) == 2
    error = capsys.readouterr().err.strip()
    assert (
        error
        == f"bench: {out}: already holds a campaign's results (campaign quick); choose another --out or add --overwrite to replace them"
    )
    assert bench_main(["run", "quick", "--out", str(out), "--quiet", "--no-report", "--overwrite"]) == 0
    assert not (out / "old_test").exists() and (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["status"] == "complete"


def test_a_bus_that_does_not_open_leaves_no_folder(tmp_path: Path) -> None:
    station = tmp_path / "s.yaml"
    station.write_text("bus: {interface: nosuchinterface}\nemulator: external\n")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench",
            "run",
            "quick",
            "--station",
            str(station),
            "--out",
            str(tmp_path / "o"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2 and "cannot open CAN bus nosuchinterface" in result.stderr
    assert not (tmp_path / "o").exists()


def test_a_ctrl_c_while_the_report_is_written_exits_2_in_one_line_and_keeps_the_summary(
    tmp_path: Path,
) -> None:
    """The report stage made to wait, deterministically: its first figure is a FIFO that this test reads slowly.

    While the first bytes of that PNG are in the pipe (shrunk to one page) the bench is inside the report and
    cannot leave it; the whole process group gets SIGINT then, as from a terminal, and the pipe is drained.
    """
    import fcntl

    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    fifo = out / "figures" / "short-realistic.png"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        fcntl.fcntl(reader, fcntl.F_SETPIPE_SZ, 4096)
        campaign = tmp_path / "one-run.yaml"
        campaign.write_text(
            TWO_RUNS.split("  - name: long", maxsplit=1)[0] + "controllers:\n  - {name: pid, type: pid}\n"
        )
        bench = subprocess.Popen(
            [sys.executable, "-m", "bench", "run", str(campaign), "--out", str(out), "--quiet"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        png = _read_fifo(reader, bench, first_chunk_only=True)
        os.killpg(bench.pid, signal.SIGINT)
        png += _read_fifo(reader, bench, first_chunk_only=False)
    finally:
        os.close(reader)
    stdout, stderr = bench.communicate(timeout=120)
    assert png.startswith(b"\x89PNG") and len(png) > 4096, "the figure did not wait in the pipe"
    assert bench.returncode == 2, stdout + stderr
    assert (
        stderr.strip() == f"bench: interrupted while writing the report; bench report {out} writes it again"
    ), stderr
    assert "results in" in stdout and "report:" not in stdout
    assert json.loads((out / "summary.json").read_text())["status"] == "complete"
    assert not (out / "report.html").exists() and not (out / "report.html.part").exists()


def _read_fifo(
    fd: int, bench: subprocess.Popen[str], first_chunk_only: bool, timeout_s: float = 120.0
) -> bytes:
    """What the bench writes into the FIFO: its first chunk, or everything up to the writer's close."""
    import select

    data = b""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if bench.poll() is not None and not data:
            raise AssertionError(
                f"bench ended (exit {bench.returncode}) before writing the figure: {bench.communicate()}"
            )
        select.select([fd], [], [], 0.5)
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:  # the writer is there, nothing in the pipe yet
            continue
        if chunk:
            data += chunk
            if first_chunk_only:
                return data
        elif not first_chunk_only:
            return data  # the writer closed the FIFO
        else:
            time.sleep(0.01)  # no writer yet: a FIFO without one reads as empty at once
    raise AssertionError(
        f"the figure FIFO did not {'fill' if first_chunk_only else 'close'} within {timeout_s} s"
    )
