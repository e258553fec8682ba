"""A run's raw trace in another format, made afterwards (``bench export RUN_DIR --to FORMAT``).

The source is the run's binary trace ``can.rec`` if it still has one (a killed run, or a failed conversion),
else its ``run.mf4``, else its ``can.log``; the target is written by the bench's own conversion (can.log, ASC,
BLF, MF4: what the run would have written), or by python-can's writers (CSV, TRC). Frames keep their
bench-time stamps; the ASC is dated by the run's start, as the bench's own ASC is.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

import can

from bench.errors import BenchError
from bench.results.cantrace import TRACE_NAME, candump_line, read_trace
from bench.results.mdf import MF4_NAME, mf4_frames, run_channel, run_meta, write_run_mf4
from bench.results.recorder import convert_log

#: ``--to`` -> the file written in the run folder (python-can picks the writer by its suffix)
EXPORT_NAMES = {
    "log": "can.log",
    "asc": "can.asc",
    "blf": "can.blf",
    "csv": "can.csv",
    "trc": "can.trc",
    "mf4": MF4_NAME,
}


class Exported(NamedTuple):
    """What ``bench export`` wrote, and the note on a can.rec whose last record a kill cut short, or None."""

    target: Path
    note: str | None


def export_run(run_dir: Path, fmt: str, out: Path | None = None) -> Exported:
    """Write ``run_dir``'s trace as ``fmt`` to ``out`` (default: :data:`EXPORT_NAMES` in the run folder).

    :raises BenchError: an unknown format, a folder with no trace, or a can.rec that is no trace.
    """
    if fmt not in EXPORT_NAMES:
        raise BenchError(f"export: --to {fmt} is not one of {', '.join(EXPORT_NAMES)}")
    rec, mf4, log = run_dir / TRACE_NAME, run_dir / MF4_NAME, run_dir / "can.log"
    if not any(path.is_file() for path in (rec, mf4, log)):
        raise BenchError(
            f"{run_dir}: no {TRACE_NAME}, {MF4_NAME} or can.log to export (not a run folder, or trace: none)"
        )
    target = out or run_dir / EXPORT_NAMES[fmt]
    if target.resolve() in (rec.resolve(), mf4.resolve(), log.resolve()) and target.exists():
        raise BenchError(f"{target}: already there (it is the run's own trace; give --out)")
    channel = run_channel(run_dir)
    note = (
        read_trace(rec).note if rec.is_file() else None
    )  # a broken can.rec is named before anything is written
    if fmt == "mf4":
        if not rec.is_file() and not log.is_file():
            raise BenchError(
                f"{run_dir}: no {TRACE_NAME} or can.log to make an MF4 from (its {MF4_NAME} is the run's MF4)"
            )
        return Exported(write_run_mf4(run_dir, rec if rec.is_file() else log, target, channel), note)
    partial = target.with_name(f"{target.stem}.part{target.suffix}")  # the writer is chosen by the suffix
    remade = partial.with_name(f"{target.stem}.part.log")  # the run's can.log made again from its MF4
    try:
        source = rec if rec.is_file() else log if log.is_file() else remade
        if source == remade and fmt in ("log", "asc", "blf"):
            _write_log(mf4, remade if fmt != "log" else partial, channel)
        if fmt in ("asc", "blf") or (fmt == "log" and source == rec):
            # the bench's own conversion, so byte for byte what the run would have written
            convert_log(source, partial, _started(run_dir, source), channel)
        elif fmt == "log" and source == log:
            shutil.copyfile(log, partial)
        elif fmt != "log":
            _write(_frames(rec, mf4, log, channel), partial)
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
        remade.unlink(missing_ok=True)
    return Exported(target, note)


def _frames(rec: Path, mf4: Path, log: Path, channel: str) -> Iterable[can.Message]:
    """The run's frames from the first of its traces there: can.rec, run.mf4, can.log."""
    if rec.is_file():
        return read_trace(rec).messages(channel)
    return mf4_frames(mf4, channel) if mf4.is_file() else can.LogReader(str(log))


def _write_log(mf4: Path, target: Path, channel: str) -> None:
    """The MF4's frames as candump lines, as the bench writes them: its can.log byte for byte."""
    with target.open("w", encoding="ascii") as file:
        file.writelines(candump_line(msg, channel) for msg in mf4_frames(mf4, channel))


def _write(frames: Iterable[can.Message], target: Path) -> None:
    with can.Logger(str(target)) as writer:
        for msg in frames:
            writer.on_message_received(msg)


def _started(run_dir: Path, trace: Path) -> float:
    """The run's start as a date (the ASC header's): the trace's own start as meta.json keeps it, else meta.json's
    start_time, else the trace file's time."""
    meta = run_meta(run_dir)
    if "started_epoch" in meta.get("trace", {}):
        return float(meta["trace"]["started_epoch"])
    start = meta.get("start_time")
    if start:
        return datetime.fromisoformat(start).timestamp()
    return trace.stat().st_mtime if trace.is_file() else 0.0
