"""`bench replay` rebuilds the signals from a recorded raw log, through the same decoders."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.cli import main as bench_main
from bench.recorder import read_signals


def test_replay_reproduces_the_recorded_signals(tmp_path: Path) -> None:
    assert bench_main(["run", "quick", "--out", str(tmp_path), "--quiet"]) == 0
    run = tmp_path / "step_pos" / "pid" / "realistic"
    for log in ("can.log", "can.asc"):
        out = tmp_path / f"replay-{log}.csv"
        assert bench_main(["replay", str(run / log), "--out", str(out)]) == 0
        replay, recorded = read_signals(out), read_signals(run / "signals.csv")
        assert len(replay["angle_deg"]) == len(recorded["angle_deg"])
        ok = ~np.isnan(recorded["angle_deg"])
        np.testing.assert_array_equal(replay["angle_deg"][ok], recorded["angle_deg"][ok])
        np.testing.assert_allclose(replay["cmd_speed_rpm"], recorded["cmd_speed_rpm"], atol=0.05)
        np.testing.assert_array_equal(replay["power_w"][ok], recorded["power_w"][ok])
