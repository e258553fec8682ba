"""A run's MF4 (``trace: [log, mf4]``), read back with asammdf: frames, signals, attachments, the DBC decode;
made from can.rec as it was from can.log; ``bench export`` from it and from a killed run's can.rec; the trace
list of a station."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import can
import numpy as np
import pytest
from asammdf import MDF

from bench.campaign.load import load_campaign
from bench.campaign.runner import run_campaign
from bench.cli import main
from bench.config import load_station
from bench.results.cantrace import read_trace
from bench.results.finish import finish_trace
from bench.results.mdf import MF4_NAME, mf4_frames, read_log_groups, trace_groups, write_run_mf4
from bench.results.recorder import TraceRecorder, convert_log, read_mf4_signals, read_signals
from bench.results.schema import column_unit


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The quick campaign's sine test, lock-step, with can.log and signals.csv kept beside the MF4 to compare with."""
    campaign = load_campaign("quick")
    campaign = dataclasses.replace(campaign, tests=tuple(t for t in campaign.tests if t.name == "sine"))
    station = dataclasses.replace(load_station(None), trace=("log", "mf4"), signals="csv")
    out = tmp_path_factory.mktemp("mf4")
    run_campaign(campaign, station, out)
    (folder,) = {path.parent for path in out.rglob("signals.csv")}
    return folder


def test_every_frame_of_can_log_is_in_the_data_frame_group(run_dir: Path) -> None:
    logged = list(can.LogReader(str(run_dir / "can.log")))
    assert len(logged) > 1000
    with MDF(str(run_dir / MF4_NAME)) as mdf:
        frames = mdf.get("CAN_DataFrame", raw=True)
        ident = frames.samples["CAN_DataFrame.ID"]
        length = frames.samples["CAN_DataFrame.DataLength"]
        payload = frames.samples["CAN_DataFrame.DataBytes"]
        direction = frames.samples["CAN_DataFrame.Dir"]
        assert len(frames.timestamps) == len(logged)
        assert frames.timestamps.tolist() == [msg.timestamp for msg in logged]
        assert ident.tolist() == [msg.arbitration_id for msg in logged]
        assert [bytes(payload[i, : length[i]]) for i in range(len(logged))] == [bytes(m.data) for m in logged]
        assert direction.tolist() == [0 if msg.is_rx else 1 for msg in logged]
        assert set(direction.tolist()) == {0, 1}  # the bench's own frames and the devices'


def test_every_signals_column_is_a_channel_with_its_unit(run_dir: Path) -> None:
    signals = read_signals(run_dir / "signals.csv")
    with MDF(str(run_dir / MF4_NAME)) as mdf:
        for name, column in signals.items():
            channel = mdf.get(name)
            assert channel.unit == column_unit(name), name
            np.testing.assert_array_equal(channel.timestamps, signals["t_s"])
            np.testing.assert_array_equal(channel.samples, column, err_msg=name)
        assert mdf.get("angle_deg").unit == "deg" and mdf.get("p1_bar").unit == "bar"


def test_the_signals_of_an_mf4_this_process_wrote_are_those_read_from_the_file(
    run_dir: Path, tmp_path: Path
) -> None:
    """A worker judges the run it has just converted from the columns it wrote, not a read-back: the same
    arrays as asammdf reads, contiguous; a file changed since is read again."""
    folder = tmp_path / "run"
    folder.mkdir()
    for name in ("signals.csv", "meta.json", "can.log"):
        (folder / name).write_bytes((run_dir / name).read_bytes())
    target = write_run_mf4(folder, folder / "can.log")
    remembered = read_mf4_signals(target)
    (tmp_path / "copy.mf4").write_bytes(target.read_bytes())
    from_file = read_mf4_signals(tmp_path / "copy.mf4")
    assert list(remembered) == list(from_file) == list(read_signals(folder / "signals.csv"))
    for name, column in from_file.items():
        assert remembered[name].flags.c_contiguous and remembered[name].dtype == column.dtype
        assert remembered[name].tobytes() == column.tobytes(), name
    target.write_bytes(MF4_NAME.encode())  # not an MF4 any more: the memory of it no longer counts
    with pytest.raises(Exception):  # noqa: B017 - asammdf's own error for a file that is no MF4
        read_mf4_signals(target)


def test_the_dbc_station_and_campaign_are_attached(run_dir: Path) -> None:
    meta = json.loads((run_dir / "meta.json").read_text())
    dbc = Path(meta["dbc"]["files"][0]["path"])
    with MDF(str(run_dir / MF4_NAME)) as mdf:
        attached = {
            str(a.file_name): mdf.extract_attachment(index)[0] for index, a in enumerate(mdf.attachments)
        }
    assert attached[dbc.name] == dbc.read_bytes()
    assert attached["quick.yaml"] == Path(meta["campaign_file"]).read_bytes()
    assert json.loads(attached["station.json"]) == meta["station"]


def test_asammdf_decodes_the_raw_frames_with_the_attached_dbc(run_dir: Path, tmp_path: Path) -> None:
    """The controlword and statusword as the DBC decodes them are those signals.csv recorded off the wire."""
    with MDF(str(run_dir / MF4_NAME)) as mdf:
        index = next(i for i, a in enumerate(mdf.attachments) if str(a.file_name).endswith(".dbc"))
        data, name, _ = mdf.extract_attachment(index)
        dbc = tmp_path / str(name)
        dbc.write_bytes(data)
        decoded = mdf.extract_bus_logging({"CAN": [(str(dbc), 0)]})
        controlword = decoded.get("Controlword").samples
        statusword = decoded.get("Statusword").samples
    signals = read_signals(run_dir / "signals.csv")

    def changes(values: np.ndarray) -> list[int]:
        values = values[~np.isnan(values)] if values.dtype.kind == "f" else values
        return [int(v) for i, v in enumerate(values) if i == 0 or v != values[i - 1]]

    assert changes(signals["controlword"]) == changes(controlword)
    assert len(changes(controlword)) >= 3  # shutdown, switch on, enable operation
    recorded = signals["statusword"][signals["statusword"] >= 0]
    assert set(changes(recorded)) <= set(statusword.tolist())
    assert changes(recorded)[-1] == int(statusword[-1])


def test_bench_export_rebuilds_can_log_from_the_mf4(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "back.log"
    assert main(["export", str(run_dir), "--to", "log", "--out", str(out)]) == 0
    original = (run_dir / "can.log").read_bytes()
    (run_dir / "can.log").rename(tmp_path / "kept.log")  # so the export has only the MF4 to read
    try:
        assert main(["export", str(run_dir), "--to", "log", "--out", str(out)]) == 0
        assert out.read_bytes() == original
        assert main(["export", str(run_dir), "--to", "csv", "--out", str(tmp_path / "t.csv")]) == 0
        assert len(list(can.LogReader(str(tmp_path / "t.csv")))) == original.count(b"\n")
    finally:
        (tmp_path / "kept.log").rename(run_dir / "can.log")


def test_bench_export_names_a_folder_without_a_trace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["export", str(tmp_path), "--to", "asc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path) in err[0] and "can.rec" in err[0] and "can.log" in err[0]


def test_an_mf4_only_trace_leaves_the_mf4_alone(tmp_path: Path) -> None:
    trace = TraceRecorder(tmp_path, ("mf4",), "can0")
    sent = [
        can.Message(arbitration_id=0x181, data=bytes([i, 1, 2]), timestamp=round(i * 1e-3, 6))
        for i in range(20)
    ]
    for msg in sent:
        trace(msg)
    trace.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["can.rec"]  # the trace while the run goes on
    finish_trace(trace.path, trace.converted_paths, trace.started_epoch, trace.removed_paths, trace.channel)
    assert sorted(p.name for p in tmp_path.iterdir()) == [MF4_NAME]
    back = list(mf4_frames(tmp_path / MF4_NAME))
    assert [(m.timestamp, bytes(m.data)) for m in back] == [(m.timestamp, bytes(m.data)) for m in sent]


def test_a_failed_conversion_keeps_can_rec_and_leaves_no_part(tmp_path: Path) -> None:
    trace = TraceRecorder(tmp_path, ("log", "mf4"), "can0", keep_signals=False)
    trace(can.Message(arbitration_id=0x181, data=b"\x00", timestamp=0.0, is_extended_id=False))
    trace.close()
    (tmp_path / "signals.csv").write_text("t_s,angle_deg\n0,1\n0.001\n")  # a short row: loadtxt refuses it
    with pytest.raises(ValueError):
        finish_trace(trace.path, trace.converted_paths, 0.0, trace.removed_paths, trace.channel)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["can.rec", "signals.csv"]  # can.log made, then gone


@pytest.mark.parametrize(
    ("trace", "formats"),
    [
        ("asc", ("log", "asc")),
        ("none", ()),
        ("mf4", ("log", "mf4")),
        ("[mf4]", ("mf4",)),
        ("[mf4, asc]", ("mf4", "asc")),
        ("[log, asc]", ("log", "asc")),
    ],
)
def test_a_station_trace_is_a_name_or_a_list(tmp_path: Path, trace: str, formats: tuple[str, ...]) -> None:
    path = tmp_path / "station.yaml"
    path.write_text(f"name: s\ntrace: {trace}\n")
    assert load_station(str(path)).trace_formats == formats


def test_an_unknown_trace_format_is_one_line_naming_the_key(tmp_path: Path) -> None:
    from drivers.yamlconfig import ConfigError

    path = tmp_path / "station.yaml"
    path.write_text("name: s\ntrace: [mf4, mdf]\n")
    with pytest.raises(ConfigError, match=r"trace.*'mdf' is not one of log, asc, blf, mf4"):
        load_station(str(path))


def test_the_asammdf_snippet_on_the_running_page_runs(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.pages import fenced, page, section

    (snippet,) = [b for b in fenced(section(page("running.md"), "The run MF4")) if "from asammdf" in b]
    monkeypatch.chdir(tmp_path)
    code = snippet.replace("runs/quick/sine/pid/realistic/run.mf4", str(run_dir / MF4_NAME))
    exec(code, {})  # noqa: S102 - the page's own snippet, run as a reader would
    unit, frames, statusword = capsys.readouterr().out.split()
    assert unit == "deg" and int(frames) > 1000
    assert int(float(statusword)) == int(read_signals(run_dir / "signals.csv")["statusword"][-1])


def test_bench_replay_reads_the_mf4_as_it_reads_can_log(run_dir: Path, tmp_path: Path) -> None:
    assert main(["replay", str(run_dir / MF4_NAME), "--out", str(tmp_path / "mf4.csv")]) == 0
    assert main(["replay", str(run_dir / "can.log"), "--out", str(tmp_path / "log.csv")]) == 0
    assert (tmp_path / "mf4.csv").read_bytes() == (tmp_path / "log.csv").read_bytes()


def test_the_converter_worker_makes_the_mf4_and_drops_can_rec(tmp_path: Path) -> None:
    from bench.results.recorder import TraceConverter

    trace = TraceRecorder(tmp_path, ("mf4",), "can0")
    for i in range(50):
        trace(
            can.Message(
                arbitration_id=0x181, data=bytes([i]), timestamp=round(i * 1e-3, 6), is_extended_id=False
            )
        )
    trace.close()
    converter = TraceConverter()
    converter.submit(trace)
    assert converter.wait() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == [MF4_NAME]
    assert [bytes(m.data) for m in mf4_frames(tmp_path / MF4_NAME)] == [bytes([i]) for i in range(50)]


def test_an_mf4_is_not_made_from_an_mf4(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / MF4_NAME).write_bytes((run_dir / MF4_NAME).read_bytes())
    assert main(["export", str(folder), "--to", "mf4", "--out", str(tmp_path / "again.mf4")]) == 2
    assert "no can.rec or can.log to make an MF4 from" in capsys.readouterr().err
    assert not (tmp_path / "again.mf4").exists()


def test_run_mf4_from_can_rec_is_the_one_from_the_can_log_the_loop_wrote(
    run_dir: Path, tmp_path: Path
) -> None:
    """The converter's vectorised bus-logging groups are python-can's reading of the text, record for record
    (error, remote and CAN FD frames among them), so run.mf4 is what it was when the loop wrote can.log."""
    frames = list(can.LogReader(str(run_dir / "can.log")))[:3000]
    frames[100:100] = [
        can.Message(timestamp=frames[99].timestamp, is_error_frame=True, arbitration_id=0x80, data=bytes(8)),
        can.Message(timestamp=frames[99].timestamp, is_error_frame=True, arbitration_id=0x04, data=bytes(8)),
        can.Message(timestamp=frames[99].timestamp, arbitration_id=0x123, is_remote_frame=True, dlc=2),
        can.Message(timestamp=frames[99].timestamp, arbitration_id=0x12, is_fd=True, data=bytes(range(20))),
        can.Message(timestamp=frames[99].timestamp, arbitration_id=0x1234, is_extended_id=True, data=b"\x01"),
    ]
    trace = TraceRecorder(tmp_path, ("mf4",), "vcan0")
    for msg in frames:
        trace(msg)
    trace.close()
    convert_log(trace.path, tmp_path / "can.log", channel="vcan0")
    from_rec = trace_groups(read_trace(trace.path), "vcan0")
    for name, logged in read_log_groups(tmp_path / "can.log").items():
        stamps, records = from_rec[name]
        assert stamps.tobytes() == np.asarray(logged.stamps, dtype="<f8").tobytes()
        assert records.tobytes() == logged.records(name).tobytes() and len(records)


def test_bench_export_recovers_a_killed_runs_files_from_can_rec(run_dir: Path, tmp_path: Path) -> None:
    """A killed run leaves can.rec (its last record perhaps cut short): ``bench export`` makes its can.log and
    run.mf4 from it, as the run's end would have, and says what the kill cut off."""
    killed = tmp_path / "killed"
    killed.mkdir()
    for name in ("meta.json", "signals.csv"):
        (killed / name).write_bytes((run_dir / name).read_bytes())
    trace = TraceRecorder(killed, ("log", "mf4"), "rudder-bench")
    logged = list(can.LogReader(str(run_dir / "can.log")))
    for msg in logged:
        trace(msg)
    trace.close()
    with (killed / "can.rec").open("ab") as file:
        file.write(bytes(10))  # a record the kill cut short
    assert main(["export", str(killed), "--to", "log"]) == 0
    assert (killed / "can.log").read_bytes() == (run_dir / "can.log").read_bytes()
    assert main(["export", str(killed), "--to", "mf4"]) == 0
    again = list(mf4_frames(killed / MF4_NAME))
    assert [(m.timestamp, bytes(m.data)) for m in again] == [(m.timestamp, bytes(m.data)) for m in logged]
    assert read_signals(killed / "signals.csv")["t_s"].size > 0


def test_a_broken_can_rec_is_one_line_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "can.rec").write_bytes(b"(0.000000) can0 181#00 R\n" * 3)
    assert main(["export", str(tmp_path), "--to", "log"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "can.rec") in err[0]
    assert not (tmp_path / "can.log").exists()
