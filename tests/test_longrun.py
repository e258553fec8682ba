"""Long-run recording: decimated signals, and a raw trace kept only around events (an injected EMCY trip)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
from pathlib import Path

import can
import numpy as np
import pytest

from bench.campaign.load import load_campaign
from bench.campaign.runner import run_campaign
from bench.config import load_station
from bench.results.cantrace import read_trace
from bench.results.longrun import RingTraceRecorder
from bench.results.recorder import read_signals
from bench.results.schema import DRIVE_STATE_CODES
from drivers.cia402 import State
from tests.conftest import TEXT_TRACE

RING_S = 0.5
CAMPAIGN = f"""\
name: longrun
presets: [realistic]
recording: {{mode: long, decimate: 10, ring_s: {RING_S}}}
tests:
  - name: emcy_late
    reference: {{type: sine, amplitude_deg: 3.0, frequency_hz: 0.5}}
    duration_s: 5.0
    faults: [{{kind: emcy, node: DRIVE, code: 0x2310, at_s: 3.0}}]
    expect: {{behaviour: trip, reason: emcy, within_periods: 1}}
controllers:
  - {{name: pid, type: pid, params: {{kp: 8.0, ki: 4.0}}}}
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("longrun")
    (folder / "longrun.yaml").write_text(CAMPAIGN)
    station = dataclasses.replace(load_station(None), trace=TEXT_TRACE)  # can.log and can.asc are read below
    summary = run_campaign(load_campaign(str(folder / "longrun.yaml")), station, folder / "out")
    assert summary["runs"][0]["outcome"] == "pass", summary["runs"][0]  # the trip it expects, nothing lost
    return folder / "out" / "emcy_late" / "pid" / "realistic"


def test_the_frames_around_the_trip_are_on_disk_and_the_rest_is_not(run_dir: Path) -> None:
    meta = json.loads((run_dir / "meta.json").read_text())
    trip_s = meta["trip"]["time_s"]
    emcy = [event for event in meta["trace"]["events"] if event["reason"].startswith("EMCY 0x081")]
    assert emcy and abs(emcy[0]["t_s"] - trip_s) < 0.01
    frames = list(can.LogReader(str(run_dir / "can.log")))
    stamps = np.array([msg.timestamp for msg in frames])
    syncs = np.array([msg.timestamp for msg in frames if msg.arbitration_id == 0x080])
    first = stamps[0]
    before = syncs[(syncs >= emcy[0]["t_s"] - RING_S + 0.002) & (syncs <= emcy[0]["t_s"])]
    assert len(before) >= int(RING_S / 1e-3) - 3  # every SYNC of the ring before the EMCY: one a period
    assert any(msg.arbitration_id == 0x081 for msg in frames)  # the EMCY itself
    assert stamps[-1] >= trip_s  # and the safe stop after it
    gap = stamps[(stamps > first + RING_S + 1e-6) & (stamps < emcy[0]["t_s"] - RING_S - 1e-6)]
    assert len(gap) == 0, gap[:5]  # between the start's ring and the trip's ring nothing was kept
    assert emcy[0]["t_s"] - RING_S - (first + RING_S) > 1.5  # a real gap: the fault is 3 s in
    assert meta["trace"]["dropped"] > meta["trace"]["frames"]  # 1.5 s of the 3.5 s run kept
    assert (run_dir / "can.asc").is_file()  # the station's formats, from the kept frames


def test_signals_are_decimated_but_keep_every_change_of_state(run_dir: Path) -> None:
    meta = json.loads((run_dir / "meta.json").read_text())
    signals = read_signals(run_dir / "signals.csv")
    rows = len(signals["t_s"])
    assert rows < meta["ticks_run"] / 5
    assert meta["samples_lost"] == 0 and meta["expectation_met"]
    phases = signals["phase"]
    assert set(np.unique(phases).astype(int)) == {0, 1, 2, 3}  # start-up, enable, test, stop all there
    states = signals["drive_state"].astype(int)
    changes = [int(v) for i, v in enumerate(states) if i == 0 or v != states[i - 1]]
    made = [DRIVE_STATE_CODES[State[name]] for _, name in meta["drive_transitions"]]
    assert [code for code in changes if code >= 0] == made  # every transition is a row, most rows are not


def test_a_mark_keeps_its_frames(tmp_path: Path) -> None:
    trace = RingTraceRecorder(tmp_path, ("log",), "can0", ring_s=0.01)
    for i in range(1000):
        if i == 500:
            trace.mark(0.5, "operator")
        trace(can.Message(arbitration_id=0x080, timestamp=round(i * 1e-3, 6), is_extended_id=False))
    trace.close()
    kept = [round(msg.timestamp, 6) for msg in read_trace(trace.path).messages("can0")]
    expected = [round(i * 1e-3, 6) for i in range(1000) if i <= 10 or 490 <= i <= 510 or i >= 989]
    assert kept == expected


def test_sigusr1_is_an_operator_mark(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGUSR1)
    trace = RingTraceRecorder(tmp_path, ("log",), "can0", ring_s=0.01)
    for i in range(1000):
        if i == 500:
            os.kill(os.getpid(), signal.SIGUSR1)
        trace(can.Message(arbitration_id=0x080, timestamp=round(i * 1e-3, 6), is_extended_id=False))
    trace.close()
    assert signal.getsignal(signal.SIGUSR1) is before  # given back
    (mark,) = [event for event in trace.events if event["reason"].startswith("operator")]
    assert 0.5 <= mark["t_s"] <= 0.503  # at the next frame or so
    kept = {round(msg.timestamp, 6) for msg in read_trace(trace.path).messages("can0")}
    assert {round(mark["t_s"] + k * 1e-3, 6) for k in range(-10, 11)} <= kept
    assert round(0.3, 6) not in kept
