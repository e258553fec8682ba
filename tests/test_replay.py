"""`bench replay` rebuilds the wire columns of signals.csv from a recorded raw log; the trace files
read back with python-can in time order and with a real date; meta.json counts every frame."""

from __future__ import annotations

import datetime as dt
import json
import re
from pathlib import Path

import can
import numpy as np
import pytest

from bench.cli import main as bench_main
from bench.config import STATIONS_DIR
from bench.results.recorder import TraceRecorder, read_signals
from bench.results.schema import BASE_COLUMNS, WIRE_COLUMNS


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The quick campaign on the shipped emulated station, asking for the text trace these tests read."""
    out = tmp_path_factory.mktemp("quick")
    station = out / "station.yaml"
    station.write_text((STATIONS_DIR / "emulated.yaml").read_text() + "trace: [log, asc]\n")
    assert (
        bench_main(["run", "quick", "--station", str(station), "--out", str(out), "--quiet", "--no-report"])
        == 0
    )
    return out


def test_replay_reproduces_every_wire_column_exactly(quick_run: Path, tmp_path: Path) -> None:
    run = quick_run / "step_pos" / "pid" / "realistic"
    recorded = read_signals(run / "signals.csv")
    assert set(WIRE_COLUMNS) <= set(BASE_COLUMNS)
    # the controller's output is not what the drive got: the wire quantises it (and zeroes it until enabled)
    assert np.any(recorded["cmd_speed_rpm"] != recorded["wire_speed_rpm"])
    for log in ("can.log", "can.asc"):
        out = tmp_path / f"replay-{log}.csv"
        assert bench_main(["replay", str(run / log), "--out", str(out)]) == 0
        replay = read_signals(out)
        assert set(replay) - {"sync_counter"} == set(WIRE_COLUMNS)
        for column in WIRE_COLUMNS:  # value for value, NaN where the recorder had none
            np.testing.assert_array_equal(replay[column], recorded[column], err_msg=f"{log}: {column}")


def test_trace_times_never_go_back_and_the_asc_header_is_dated(quick_run: Path) -> None:
    run = quick_run / "step_pos" / "pid" / "realistic"
    for name in ("can.log", "can.asc"):
        times = np.array([msg.timestamp for msg in can.LogReader(str(run / name))])
        assert len(times) > 1000 and np.all(np.diff(times) >= 0), name
    trigger = re.search(r"^Begin Triggerblock (.+)$", (run / "can.asc").read_text(), re.MULTILINE)
    assert trigger is not None
    when = dt.datetime.strptime(trigger.group(1).strip(), "%a %b %d %H:%M:%S.%f %Y")
    assert abs((when - dt.datetime.now()).total_seconds()) < 600


def test_bus_load_counts_every_frame_against_bus_time_in_lock_step(quick_run: Path) -> None:
    run = quick_run / "step_pos" / "pid" / "realistic"
    bus = json.loads((run / "meta.json").read_text())["bus"]
    frames = list(can.LogReader(str(run / "can.log")))
    assert bus["frames"] == len(frames)  # the bench's own frames too, the udp echo never twice
    assert bus["bits"] == sum((67 if m.is_extended_id else 47) + 8 * len(m.data) for m in frames)
    assert bus["time_basis"].startswith("bus time")
    assert bus["span_s"] == pytest.approx(frames[-1].timestamp - frames[0].timestamp)
    assert bus["load_pct"] == pytest.approx(100 * bus["bits"] / bus["span_s"] / 1e6)
    assert 10 < bus["load_pct"] < 100


@pytest.mark.parametrize(
    ("tail", "reason"),
    [
        (b"\xac\xed garbage\n", "not UTF-8 text (byte 0xac at column 1)"),
        (b"(1.5) can0\n", "not enough values to unpack"),
    ],
)
def test_a_broken_trace_is_named_by_its_line_and_leaves_no_csv(
    quick_run: Path, tmp_path: Path, tail: bytes, reason: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A real trace, good for 2000 lines and then broken: one line naming the file and the broken line, and no
    replay CSV (nor its part file) left behind; the good part alone replays to the CSV and nothing else."""
    lines = (
        (quick_run / "step_pos" / "pid" / "realistic" / "can.log")
        .read_bytes()
        .splitlines(keepends=True)[:2000]
    )
    good, broken = tmp_path / "good.log", tmp_path / "broken.log"
    good.write_bytes(b"".join(lines))
    broken.write_bytes(b"".join(lines) + tail + lines[-1])
    out = tmp_path / "out" / "replay.csv"
    out.parent.mkdir()
    capsys.readouterr()
    assert bench_main(["replay", str(broken), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"bench: {broken}, line 2001: not a readable .log trace: {err.split('trace: ', 1)[1]}"
    assert reason in err and err.count("\n") == 1, err
    assert list(out.parent.iterdir()) == []
    assert bench_main(["replay", str(good), "--out", str(out)]) == 0
    assert list(out.parent.iterdir()) == [out] and len(read_signals(out)["t_s"]) > 100


def test_replay_reads_a_killed_runs_can_rec_as_its_can_log(
    quick_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A killed run keeps only can.rec: replay reads it as it reads the can.log made from it, and a last
    record cut short by the kill is a note, not an error."""
    run = quick_run / "step_pos" / "pid" / "realistic"
    trace = TraceRecorder(tmp_path, ("log",), "rudder-bench")
    for msg in can.LogReader(str(run / "can.log")):
        trace(msg)
    trace.close()
    with trace.path.open("ab") as file:
        file.write(bytes(7))
    assert bench_main(["replay", str(trace.path), "--out", str(tmp_path / "rec.csv")]) == 0
    assert "a last record cut short (7 of 24 bytes) left out" in capsys.readouterr().out
    assert bench_main(["replay", str(run / "can.log"), "--out", str(tmp_path / "log.csv")]) == 0
    assert (tmp_path / "rec.csv").read_bytes() == (tmp_path / "log.csv").read_bytes()
