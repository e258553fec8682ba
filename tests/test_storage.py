"""What a run folder keeps by default (run.mf4 and meta.json: at most 0.15 MB per simulated second) and that
nothing the run recorded is lost: every traced frame is in run.mf4, every signal is its channel, and
``bench export`` makes the text traces from it as a run asking for them writes them, byte for byte."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import can
import numpy as np
import pytest

from bench.campaign.load import load_campaign
from bench.campaign.runner import run_campaign
from bench.config import load_station
from bench.results.export import export_run
from bench.results.finish import finish_trace
from bench.results.mdf import MF4_NAME, mf4_frames
from bench.results.recorder import SignalRecorder, TraceRecorder, has_signals, read_signals

BUDGET_MB_PER_S = 0.15


def _run_folders(out: Path) -> list[Path]:
    return sorted(path.parent for path in out.rglob("meta.json"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The quick campaign twice, lock-step: on the default station, and asking for every text file too."""
    campaign = load_campaign("quick")
    default = tmp_path_factory.mktemp("default")
    run_campaign(campaign, load_station(None), default)
    text = tmp_path_factory.mktemp("text")
    station = dataclasses.replace(load_station(None), trace=("mf4", "log", "asc", "blf"), signals="csv")
    run_campaign(campaign, station, text)
    return default, text


def test_a_default_run_folder_is_run_mf4_and_meta_within_the_budget(runs: tuple[Path, Path]) -> None:
    default, _ = runs
    folders = _run_folders(default)
    assert len(folders) == 2
    period_s = load_station(None).period_s
    for folder in folders:
        assert sorted(path.name for path in folder.iterdir()) == ["meta.json", MF4_NAME], folder
        simulated_s = len(read_signals(folder / "signals.csv")["t_s"]) * period_s
        size_mb = sum(path.stat().st_size for path in folder.iterdir()) / 1e6
        assert simulated_s > 1.0
        assert size_mb / simulated_s < BUDGET_MB_PER_S, (folder, size_mb, simulated_s)


def test_a_default_run_loses_no_frame_and_no_signal(runs: tuple[Path, Path]) -> None:
    default, text = runs
    for mine, theirs in zip(_run_folders(default), _run_folders(text), strict=True):
        meta = json.loads((mine / "meta.json").read_text())
        frames = list(mf4_frames(mine / MF4_NAME))
        assert len(frames) == meta["trace"]["frames"] > 1000
        logged = list(can.LogReader(str(theirs / "can.log")))  # lock-step: the same frames, the same stamps
        assert [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in frames] == [
            (m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in logged
        ]
        from_mf4 = read_signals(mine / "signals.csv")
        recorded = read_signals(theirs / "signals.csv")  # the text file the run wrote
        assert list(from_mf4) == list(recorded)
        for name, column in recorded.items():
            assert from_mf4[name].dtype == column.dtype
            np.testing.assert_array_equal(from_mf4[name], column, err_msg=name)


@pytest.mark.parametrize("fmt", ["log", "asc", "blf"])
def test_export_from_run_mf4_alone_is_the_runs_own_text_trace_byte_for_byte(
    runs: tuple[Path, Path], tmp_path: Path, fmt: str
) -> None:
    _, text = runs
    for folder in _run_folders(text):
        alone = tmp_path / folder.parent.parent.name
        alone.mkdir()
        for name in (MF4_NAME, "meta.json"):
            shutil.copy(folder / name, alone / name)
        written, note = export_run(alone, fmt)
        assert note is None
        assert written.read_bytes() == (folder / f"can.{fmt}").read_bytes(), written
        assert sorted(path.name for path in alone.iterdir()) == sorted([MF4_NAME, "meta.json", written.name])


def _recorded(tmp_path: Path, rows: int, keep_signals: bool) -> TraceRecorder:
    signals = SignalRecorder(tmp_path / "signals.csv", ("t_s", "angle_deg"))
    trace = TraceRecorder(tmp_path, ("mf4",), "can0", keep_signals=keep_signals)
    for i in range(rows):
        signals.append((i * 1e-3, 0.5 * i))
        trace(can.Message(arbitration_id=0x181, data=bytes([i % 256]), timestamp=round(i * 1e-3, 6)))
    signals.close()
    trace.close()
    return trace


def test_can_rec_and_signals_csv_stay_until_run_mf4_is_complete_then_go(tmp_path: Path) -> None:
    trace = _recorded(tmp_path, 250, keep_signals=False)
    written = read_signals(tmp_path / "signals.csv")
    # a run killed here keeps its binary trace and signals.csv, readable
    assert sorted(path.name for path in tmp_path.iterdir()) == ["can.rec", "signals.csv"]
    finish_trace(trace.path, trace.converted_paths, trace.started_epoch, trace.removed_paths, trace.channel)
    assert sorted(path.name for path in tmp_path.iterdir()) == [MF4_NAME]
    assert has_signals(tmp_path)
    back = read_signals(tmp_path / "signals.csv")
    assert list(back) == list(written)
    for name, column in written.items():
        np.testing.assert_array_equal(back[name], column)


def test_signals_csv_asked_for_or_without_rows_stays(tmp_path: Path) -> None:
    kept, empty = tmp_path / "kept", tmp_path / "empty"
    kept.mkdir()
    empty.mkdir()
    for folder, rows, keep in ((kept, 10, True), (empty, 0, False)):
        trace = _recorded(folder, rows, keep_signals=keep)
        finish_trace(
            trace.path, trace.converted_paths, trace.started_epoch, trace.removed_paths, trace.channel
        )
        assert sorted(path.name for path in folder.iterdir()) == [MF4_NAME, "signals.csv"], folder


def test_the_default_station_traces_run_mf4_alone() -> None:
    station = load_station(None)
    assert station.trace_formats == ("mf4",)
    assert station.signals == "mf4"
