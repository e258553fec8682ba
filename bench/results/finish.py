"""A finished run's raw trace made into the files its station asked for: the TraceConverter's worker process.

The loop's ``can.rec`` becomes can.log, ASC and BLF (:func:`~bench.results.recorder.convert_log`) and the
run's MF4 (:mod:`bench.results.mdf`); then the files the station did not ask for go (can.rec, and signals.csv
once run.mf4 holds it). Apart from the recorder, so the recorder (on the control path) never loads asammdf.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from bench.results.mdf import write_run_mf4
from bench.results.recorder import SIGNALS_NAME, convert_log


def finish_trace(
    source: Path,
    targets: Sequence[Path],
    started_epoch: float,
    removed: Sequence[Path] = (),
    channel: str = "can0",
) -> None:
    """A run's can.rec (bus ``channel``) converted to each of ``targets`` (an ``.mf4`` is the whole run:
    :mod:`bench.results.mdf`), then the ``removed`` files (can.rec, signals.csv not asked for) go; all stay if
    any conversion raises (what it made so far is removed). A signals.csv without rows stays (the MF4 has no
    signals group to hold its columns)."""
    try:
        for target in targets:
            if target.suffix.lower() == ".mf4":
                write_run_mf4(source.parent, source, target, channel)
            else:
                convert_log(source, target, started_epoch, channel)
    except BaseException:
        for target in targets:
            target.unlink(missing_ok=True)
        raise
    for path in removed:
        if path.name != SIGNALS_NAME or _has_rows(path):
            path.unlink(missing_ok=True)


def _has_rows(csv: Path) -> bool:
    with csv.open(encoding="utf-8") as file:
        return bool(file.readline()) and bool(file.readline().strip())


def _worker() -> None:
    """The TraceConverter's child: a job line on stdin
    (``SRC<TAB>STARTED<TAB>CHANNEL<TAB>REMOVED<TAB>DST...``), ``ok`` or ``failed<TAB>why`` on stdout.

    Low priority, and deaf to SIGINT and SIGTERM (its own session keeps a terminal's Ctrl-C away as
    well): the bench decides when to stop, and closing stdin ends the worker after its queue.
    """
    os.nice(10)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for line in sys.stdin:
        source, started, channel, removed, *targets = line.rstrip("\n").split("\t")
        folder = Path(source).parent
        try:
            finish_trace(
                Path(source),
                [Path(target) for target in targets],
                float(started),
                [folder / name for name in removed.split(",") if name],
                channel,
            )
        except Exception as error:  # noqa: BLE001 - one bad trace must not cost the others their conversion
            print(f"failed\t{type(error).__name__}: {error}".replace("\n", " "), flush=True)
        else:
            print("ok", flush=True)


if __name__ == "__main__":
    _worker()
