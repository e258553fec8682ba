"""Whole campaigns: lock-step in process, the same over udp_multicast, interrupted, killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from bench.campaign.load import load_campaign
from bench.campaign.runner import run_campaign
from bench.cli import main as bench_main
from bench.config import load_station
from bench.results.cantrace import read_trace
from bench.results.mdf import mf4_frames
from bench.results.recorder import read_signals
from drivers.cia402 import State
from drivers.protocol import Codec
from tests.conftest import ROOT, CampaignRun, EmulatorProcess, station_file, text_station, udp_bus
from tests.helpers import simulator_drive_state

QUICK = load_campaign("quick")


def test_quick_campaign_in_lock_step(quick_run: CampaignRun) -> None:
    summary, tmp_path = quick_run.summary, quick_run.out
    assert [(r["test"], r["outcome"]) for r in summary["runs"]] == [("step_pos", "pass"), ("sine", "pass")]
    step = summary["runs"][0]
    assert 0.005 < step["metrics"]["dead_zone_s"] < 0.05
    assert step["metrics"]["peak_power_w"] > 1000
    assert all(limit["passed"] for limit in step["limits"])
    run_dir = tmp_path / step["dir"]
    assert {p.name for p in run_dir.iterdir()} == {"signals.csv", "can.log", "can.asc", "meta.json"}
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["outcome"] == "pass" and meta["drive_final_state"] == "SWITCH_ON_DISABLED"
    assert meta["dbc"]["sha256"] and meta["versions"]["python-can"] and meta["run_rows_on_disk"] == 1000
    assert meta["rx"]["crc_errors"] == 0 and meta["rx"]["accepted"] > 4000
    assert meta["overruns_in_test"] == 0 and meta["bus"]["frames"] > 5000 and meta["bus"]["load_pct"] > 0
    signals = read_signals(run_dir / "signals.csv")
    assert signals["angle_deg"][-1] == pytest.approx(2.0, abs=0.1)
    frames = list(can.LogReader(str(run_dir / "can.log")))
    assert len(frames) == len(list(can.LogReader(str(run_dir / "can.asc"))))
    sent = [f for f in frames if f.arbitration_id == 0x201]
    assert len(sent) >= 1000 and all(not f.is_rx for f in sent)


def test_lock_step_runs_are_repeatable_bit_for_bit(tmp_path: Path, quick_run: CampaignRun) -> None:
    run_campaign(QUICK, text_station(), tmp_path / "b")
    for run in ("step_pos/pid/realistic", "sine/pid/realistic"):
        for name in ("signals.csv", "can.log"):
            assert (quick_run.out / run / name).read_bytes() == (tmp_path / "b" / run / name).read_bytes()


def _udp_station(tmp_path: Path, port: int) -> Path:
    return station_file(tmp_path, port, clock="sync", response_timeout_s=5.0)


def test_the_same_campaign_over_udp_multicast_gives_the_same_result(
    tmp_path: Path, quick_run: CampaignRun, emulator_process: EmulatorProcess
) -> None:
    local = quick_run.summary
    remote = run_campaign(
        QUICK, load_station(str(_udp_station(tmp_path, emulator_process.port))), tmp_path / "udp"
    )
    assert [r["metrics"] for r in remote["runs"]] == [r["metrics"] for r in local["runs"]]
    for run in local["runs"]:
        a = (quick_run.out / run["dir"] / "signals.csv").read_bytes()
        b = (tmp_path / "udp" / run["dir"] / "signals.csv").read_bytes()
        assert a == b, f"{run['dir']} differs between in-process and udp_multicast"


def _long_campaign(tmp_path: Path) -> Path:
    path = tmp_path / "long.yaml"
    path.write_text(
        "name: long\ntests:\n  - name: sine\n    reference: {type: sine, amplitude_deg: 5.0, frequency_hz: 0.2}\n"
        "    duration_s: 600.0\ncontrollers:\n  - {name: pid, type: pid}\n"
    )
    return path


def _wait_for_rows(path: Path, rows: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().count("\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {rows} rows within {timeout_s} s")


def _ask_emulator_drive_state(port: int, codec: Codec) -> State:
    bus = udp_bus(port)
    try:
        return simulator_drive_state(bus)
    finally:
        bus.shutdown()


@pytest.mark.heavy  # a bench process stopped by SIGINT: make test stays under 5 minutes
def test_sigint_mid_run_leaves_the_drive_disabled_and_files_readable(
    tmp_path: Path, emulator_process: EmulatorProcess, codec: Codec
) -> None:
    out = tmp_path / "out"
    bench = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bench",
            "run",
            str(_long_campaign(tmp_path)),
            "--station",
            str(_udp_station(tmp_path, emulator_process.port)),
            "--out",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    signals = out / "sine" / "pid" / "realistic" / "signals.csv"
    _wait_for_rows(signals, 1500)
    assert _ask_emulator_drive_state(emulator_process.port, codec) is State.OPERATION_ENABLED
    bench.send_signal(signal.SIGINT)
    output, _ = bench.communicate(timeout=60)
    assert bench.returncode == 2, output
    assert "stopping safely" in output
    assert _ask_emulator_drive_state(emulator_process.port, codec) is State.SWITCH_ON_DISABLED
    meta = json.loads((signals.parent / "meta.json").read_text())
    assert meta["outcome"] == "interrupted" and meta["stop_reason"] == "SIGINT"
    assert meta["drive_final_state"] == "SWITCH_ON_DISABLED"
    data = read_signals(signals)
    assert len(data["t_s"]) == meta["rows_on_disk"] > 1500
    assert len(list(can.LogReader(str(signals.parent / "can.log")))) > 6 * 1500
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] == "SIGINT" and summary["runs"][0]["outcome"] == "interrupted"


@pytest.mark.heavy  # a bench process stopped by SIGTERM: make test stays under 5 minutes
def test_sigterm_is_a_safe_stop_too(tmp_path: Path) -> None:
    out = tmp_path / "out"
    bench = subprocess.Popen(
        [sys.executable, "-m", "bench", "run", str(_long_campaign(tmp_path)), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    signals = out / "sine" / "pid" / "realistic" / "signals.csv"
    _wait_for_rows(signals, 500)
    bench.send_signal(signal.SIGTERM)
    output, _ = bench.communicate(timeout=60)
    assert bench.returncode == 2, output
    meta = json.loads((signals.parent / "meta.json").read_text())
    assert (meta["outcome"], meta["stop_reason"], meta["drive_final_state"]) == (
        "interrupted",
        "SIGTERM",
        "SWITCH_ON_DISABLED",
    )


def test_sigkill_leaves_a_readable_signals_file(tmp_path: Path) -> None:
    out = tmp_path / "out"
    bench = subprocess.Popen(
        [sys.executable, "-m", "bench", "run", str(_long_campaign(tmp_path)), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    signals = out / "sine" / "pid" / "realistic" / "signals.csv"
    _wait_for_rows(signals, 2000)
    os.kill(bench.pid, signal.SIGKILL)
    bench.wait(timeout=30)
    data = read_signals(signals)
    assert len(data["t_s"]) >= 2000
    assert set(data) >= {"t_s", "angle_deg", "power_w", "cmd_speed_rpm", "safety_flags"}
    assert (data["t_s"][1:] > data["t_s"][:-1]).all(), "rows are whole and in order"
    trace = read_trace(signals.parent / "can.rec")  # the binary trace, up to its last block
    assert len(trace.records) > 5 * 2000
    assert json.loads((signals.parent / "meta.json").read_text())["outcome"] == "running"
    # bench export makes the files the run's end would have made from it: the text trace and run.mf4
    assert bench_main(["export", str(signals.parent), "--to", "log"]) == 0
    frames = list(can.LogReader(str(signals.parent / "can.log")))
    assert len(frames) == len(trace.records)
    assert bench_main(["export", str(signals.parent), "--to", "mf4"]) == 0
    assert len(list(mf4_frames(signals.parent / "run.mf4"))) == len(frames)


def test_a_refused_campaign_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Exit 1 (a limit failed) and 0 are tests/test_history.py's campaigns; a refused campaign is 2."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    assert bench_main(["run", str(bad)]) == 2
    assert "missing required key 'tests'" in capsys.readouterr().err


def test_a_missing_interface_is_a_one_line_error(tmp_path: Path) -> None:
    station = tmp_path / "s.yaml"
    station.write_text("bus: {interface: socketcan, channel: nosuchcan7}\nemulator: external\n")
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
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert (
        "bench: interface nosuchcan7: cannot read its link" in result.stderr
    )  # the start-up interface check
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    station.write_text("bus: {interface: nosuchinterface}\nemulator: external\n")
    work = tmp_path / "work"  # without --out: the default runs/<time>-quick/ goes under the current folder
    work.mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "bench", "run", "quick", "--station", str(station)],
        cwd=work,
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert (
        result.returncode == 2
        and "cannot open CAN bus nosuchinterface" in result.stderr
        and "Traceback" not in result.stderr
    )
    assert not any(work.iterdir()), "a bus that does not open leaves no output folder"


def test_a_rig_station_does_not_loop_over_emulator_presets(
    tmp_path: Path, emulator_process: EmulatorProcess
) -> None:
    """Presets are an emulator concept: with emulator: none each test runs once, labelled rig, and the
    bench sends nothing to a simulator node (there is none on a rig)."""
    from dataclasses import replace

    campaign = replace(QUICK, presets=("realistic", "paper"), tests=QUICK.tests[:1])
    station = replace(
        load_station(str(station_file(tmp_path, emulator_process.port, clock="realtime"))), emulator="none"
    )
    summary = run_campaign(campaign, station, tmp_path / "out")
    assert [r["preset"] for r in summary["runs"]] == ["rig"]
    assert summary["runs"][0]["outcome"] != "error", summary["runs"][0][
        "error"
    ]  # realtime on a loaded host may trip
    meta = json.loads((tmp_path / "out" / summary["runs"][0]["dir"] / "meta.json").read_text())
    assert "emulator" not in meta and meta["commissioning"]["drive"]["ok"]
    frames = list(can.LogReader(str(tmp_path / "out" / summary["runs"][0]["dir"] / "can.log")))
    assert not [f for f in frames if f.arbitration_id in (0x600 + 126, 0x580 + 126)]
