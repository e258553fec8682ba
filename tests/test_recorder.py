"""The raw trace (the loop's binary can.rec, the text made from it) and the crash-tolerant signals reader."""

from __future__ import annotations

import io
import itertools
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.errors import BenchError
from bench.results.cantrace import RECORD, candump_line, candump_lines, read_trace, text_stamps
from bench.results.recorder import SignalRecorder, TraceRecorder, convert_log, read_signals

frames = st.builds(
    lambda ident, ext, data, rx, ts: can.Message(
        arbitration_id=ident if ext else ident & 0x7FF, is_extended_id=ext, data=data, is_rx=rx, timestamp=ts
    ),
    st.integers(0, 0x1FFFFFFF),
    st.booleans(),
    st.binary(max_size=8),
    st.booleans(),
    st.floats(0, 1e6, allow_nan=False).map(lambda x: round(x, 6)),
)


@settings(max_examples=200, deadline=None)
@given(frames)
def test_candump_lines_are_what_python_can_writes(msg: can.Message) -> None:
    buffer = io.StringIO()
    writer = can.CanutilsLogWriter(buffer, channel="vcan0")
    writer.on_message_received(msg)
    assert candump_line(msg, "vcan0") == buffer.getvalue()


def test_trace_round_trips_through_python_can_readers(tmp_path: Path) -> None:
    trace = TraceRecorder(tmp_path, "asc", "vcan0", block_frames=7)
    sent = [
        can.Message(
            arbitration_id=0x100 + i,
            data=bytes([i] * (i % 9)),
            timestamp=i * 1e-3,
            is_extended_id=False,
            is_rx=bool(i % 2),
        )
        for i in range(50)
    ]
    for msg in sent:
        trace(msg)
    assert trace.frames == 49  # 7 blocks of 7 flushed, one pending
    trace.close()
    assert convert_log(trace.path, tmp_path / "can.log", channel="vcan0") == 50
    assert convert_log(trace.path, tmp_path / "can.asc") == 50
    for path in (tmp_path / "can.log", tmp_path / "can.asc"):
        back = list(can.LogReader(str(path)))
        assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
            (m.arbitration_id, bytes(m.data)) for m in sent
        ]
    assert convert_log(trace.path, tmp_path / "can.blf") == 50
    assert len(list(can.LogReader(str(tmp_path / "can.blf")))) == 50


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 400), st.integers(-3, 3)), min_size=1, max_size=60), st.integers(0, 5)
)
def test_the_trace_is_written_in_stamp_order_within_its_window(
    tmp_path_factory, ticks: list[tuple[int, int]], window_ms: int
) -> None:
    """Frames traced out of order by less than the window come out sorted by stamp (ties in trace order);
    one older than a frame already written is kept as stamped and counted."""
    tmp = tmp_path_factory.mktemp("order")
    trace = TraceRecorder(tmp, "none", "vcan0", block_frames=4, reorder_window_s=window_ms * 1e-3)
    traced = [
        can.Message(arbitration_id=i % 0x800, timestamp=max(t + jitter, 0) * 1e-3, is_extended_id=False)
        for i, (t, jitter) in enumerate(sorted(ticks))
    ]
    for msg in traced:
        trace(msg)
    trace.close()
    back = list(read_trace(trace.path).messages("vcan0"))
    assert trace.frames == len(back) == len(traced)
    assert sorted(m.arbitration_id for m in back) == sorted(m.arbitration_id for m in traced)
    backwards = sum(b.timestamp < a.timestamp for a, b in itertools.pairwise(back))
    assert backwards <= trace.inversions
    if max(abs(jitter) for _, jitter in ticks) * 2 <= window_ms:  # every inversion is inside the window
        expected = sorted(traced, key=lambda m: m.timestamp)  # a stable sort: ties keep the trace's order
        assert trace.inversions == 0
        assert [(m.arbitration_id, round(m.timestamp, 6)) for m in back] == [
            (m.arbitration_id, round(m.timestamp, 6)) for m in expected
        ]


def test_signals_survive_a_partial_last_line(tmp_path: Path) -> None:
    recorder = SignalRecorder(tmp_path / "s.csv", ("t_s", "x"), block_rows=2)
    for i in range(5):
        recorder.append((i * 0.001, float(i)))
    assert recorder.rows_written == 4  # the fifth is in memory
    with (tmp_path / "s.csv").open("a") as handle:
        handle.write("0.005,4.0")  # a kill in the middle of a write
    data = read_signals(tmp_path / "s.csv")
    assert list(data["x"]) == [0.0, 1.0, 2.0, 3.0]


def _python_can_asc(source: Path, target: Path, shift: float) -> None:
    """The reference: python-can's own reader and ASC writer, frame by frame."""
    with can.ASCWriter(str(target)) as writer:
        for msg in can.LogReader(str(source)):
            msg.timestamp += shift
            writer.on_message_received(msg)


any_frame = st.one_of(
    frames,
    st.builds(
        lambda ts: can.Message(is_error_frame=True, timestamp=ts, data=b"\x00" * 8),
        st.floats(0, 1e3).map(lambda x: round(x, 6)),
    ),
    st.builds(
        lambda ident, ts: can.Message(
            arbitration_id=ident, is_extended_id=False, is_remote_frame=True, timestamp=ts
        ),
        st.integers(0, 0x7FF),
        st.floats(0, 1e3).map(lambda x: round(x, 6)),
    ),
)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(any_frame, min_size=1, max_size=30),
    st.sampled_from(["vcan0", "can1", "rig"]),
    st.floats(1.6e9, 1.9e9),
)
def test_asc_is_byte_for_byte_what_python_can_writes(
    tmp_path_factory, sent: list[can.Message], channel: str, epoch: float
) -> None:
    """The fast ASC path must not change a byte of the file python-can's writer makes (the date line aside)."""
    tmp = tmp_path_factory.mktemp("asc")
    (tmp / "can.log").write_text("".join(candump_line(msg, channel) for msg in sent), encoding="ascii")
    assert convert_log(tmp / "can.log", tmp / "fast.asc", epoch) == len(sent)
    _python_can_asc(tmp / "can.log", tmp / "reference.asc", epoch)
    fast, reference = ((tmp / name).read_text().splitlines()[1:] for name in ("fast.asc", "reference.asc"))
    assert fast == reference


fd_frames = st.builds(
    lambda ident, ext, data, brs, esi, rx, ts: can.Message(
        arbitration_id=ident if ext else ident & 0x7FF,
        is_extended_id=ext,
        is_fd=True,
        bitrate_switch=brs,
        error_state_indicator=esi,
        data=data,
        is_rx=rx,
        timestamp=ts,
    ),
    st.integers(0, 0x1FFFFFFF),
    st.booleans(),
    st.binary(max_size=64),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.floats(-1.0, 1e6, allow_nan=False),
)
every_frame = st.one_of(
    frames,
    fd_frames,
    st.builds(
        lambda classes, data, ts: can.Message(
            is_error_frame=True, arbitration_id=classes, data=data, timestamp=ts, check=False
        ),
        st.integers(0, 0x1FF),
        st.binary(min_size=8, max_size=8),
        st.floats(-1.0, 1e3, allow_nan=False),
    ),
    st.builds(
        lambda ident, dlc, rx, ts: can.Message(
            arbitration_id=ident, is_remote_frame=True, dlc=dlc, is_rx=rx, timestamp=ts, is_extended_id=False
        ),
        st.integers(0, 0x7FF),
        st.integers(0, 8),
        st.booleans(),
        st.floats(-1.0, 1e3, allow_nan=False),
    ),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(every_frame, max_size=40), st.integers(1, 9))
def test_the_text_made_from_can_rec_is_what_the_loop_wrote_as_text(
    tmp_path_factory, sent: list[can.Message], block: int
) -> None:
    """Every kind of frame (data, extended, CAN FD up to 64 bytes, error, remote; any stamp) is kept in
    can.rec so that its candump line is the one the recorder wrote when it wrote text, byte for byte."""
    tmp = tmp_path_factory.mktemp("rec")
    trace = TraceRecorder(tmp, ("log",), "vcan0", block_frames=block)
    for msg in sent:
        trace(msg)
    trace.close()
    assert trace.frames == len(sent)
    back = read_trace(trace.path)
    assert back.note is None and len(back.records) == len(sent)
    assert "".join(candump_lines(back, "vcan0")) == "".join(candump_line(msg, "vcan0") for msg in sent)
    assert [back.data(i) for i in range(len(sent))] == [
        b"" if msg.is_remote_frame else bytes(msg.data) for msg in sent
    ]


def test_can_rec_is_one_numpy_fromfile_as_the_docs_lay_it_out(tmp_path: Path) -> None:
    trace = TraceRecorder(tmp_path, ("log",), "can0")
    trace(
        can.Message(timestamp=0.25, arbitration_id=0x181, is_extended_id=False, data=b"\x01\x02", is_rx=True)
    )
    trace(
        can.Message(timestamp=0.5, arbitration_id=0x1ABCDE, is_extended_id=True, data=bytes(8), is_rx=False)
    )
    trace(
        can.Message(
            timestamp=0.75,
            arbitration_id=0x20,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=bytes(range(12)),
        )
    )
    trace.close()
    records = np.fromfile(trace.path, RECORD)
    # 3 frames, and 1 continuation record for the FD frame's 4 bytes past the 8
    assert RECORD.itemsize == 24 and (tmp_path / "can.rec").stat().st_size == 4 * 24
    assert records["t"].tolist() == [0.25, 0.5, 0.75, 0.75]
    assert records["id"].tolist() == [0x181, 0x80000000 | 0x1ABCDE, 0x20, 0x20]
    assert records["len"].tolist() == [2, 8, 12, 0]
    assert records["flags"].tolist() == [0x01, 0x00, 0x07, 0x80]  # python-can: received unless told
    assert records["data"][0].tolist() == [1, 2, 0, 0, 0, 0, 0, 0]
    assert records["data"][3].tobytes() == bytes([8, 9, 10, 11, 0, 0, 0, 0])


def test_a_record_cut_short_by_a_kill_is_left_out_with_a_note(tmp_path: Path) -> None:
    trace = TraceRecorder(tmp_path, ("log",), "can0")
    for i in range(3):
        trace(can.Message(timestamp=i * 1e-3, arbitration_id=0x181, data=bytes([i])))
    trace.close()
    whole = trace.path.read_bytes()
    trace.path.write_bytes(whole[:-5])
    back = read_trace(trace.path)
    assert len(back.records) == 2
    assert back.note is not None and str(trace.path) in back.note and "19 of 24 bytes" in back.note


@pytest.mark.parametrize(
    "content",
    [b"(0.000000) can0 181#00 R\n" * 2, bytes(16) + b"\xff" * 8, np.float64(np.nan).tobytes() + bytes(16)],
)
def test_a_file_that_is_no_trace_is_one_line_naming_it(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "can.rec"
    path.write_bytes(content)
    with pytest.raises(BenchError) as error:
        read_trace(path)
    assert str(path) in str(error.value) and "record 0" in str(error.value) and "\n" not in str(error.value)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(-1e7, 1e7, allow_nan=False),
            st.integers(-(10**9), 10**9).map(lambda n: n / 2e6),  # halves of a microsecond: the ties
            st.integers(0, 10**9).map(lambda n: n * 1e-3),
        ),
        min_size=1,
        max_size=50,
    )
)
def test_stamps_are_read_back_as_the_candump_text_gives_them(stamps: list[float]) -> None:
    values = np.array(stamps)
    assert text_stamps(values).tobytes() == np.array([float(f"{t:f}") for t in stamps]).tobytes()


def test_the_numpy_snippet_on_the_running_page_reads_can_rec(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.pages import fenced, page, section

    (snippet,) = [b for b in fenced(section(page("running.md"), "The raw trace")) if "np.fromfile" in b]
    trace = TraceRecorder(tmp_path, ("log",), "can0")
    trace(can.Message(timestamp=0.5, arbitration_id=0x181, is_extended_id=False, data=b"\x07"))
    trace(can.Message(timestamp=0.75, arbitration_id=0x20, is_extended_id=False, is_fd=True, data=bytes(20)))
    trace.close()
    monkeypatch.chdir(tmp_path)
    names: dict[str, object] = {}
    exec(snippet, names)  # noqa: S102 - the page's own snippet, run as a lab would
    frames = names["frames"]
    assert isinstance(frames, np.ndarray) and frames.dtype == RECORD
    assert frames["t"].tolist() == [0.5, 0.75] and frames["len"].tolist() == [1, 20]
