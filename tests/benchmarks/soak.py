"""Soak (a benchmark, not a test): a long real-time run with faults on a schedule.

    .venv/bin/python tests/benchmarks/soak.py [--minutes 10] [--rate 1000]

A 5° sine at 1 kHz in real time over udp_multicast, the plant emulator in another process
(``--clock realtime``) injecting ride-through faults on a schedule (frame loss, delays,
duplicates, a bus flood, sensor noise, cold oil, a load step, leakage, air). Prints the bench
process's memory every 30 s of run time, then overruns, lateness, trips, rx counters and the samples
lost (periods expected from the run's length less rows on disk). Stale limits are widened to 20
periods and overruns are counted, not tripped on, so the VM's own scheduling noise does not end the
soak (this is about memory and data integrity; the loop benchmark measures timing); every trip is
still reported.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.config import CampaignConfig, CampaignTest, ControllerSpec, ReferenceSpec, load_station
from bench.recorder import read_signals
from bench.runner import run_campaign

ROOT = Path(__file__).resolve().parents[2]
RIDE_THROUGH = ["drop:{t}:2.0,share=0.05", "delay:{t}:2.0,message=ENCODER_ANGLE,delay_s=0.001", "duplicate:{t}:2.0",
                "flood:{t}:2.0,value=0.2", "encoder_noise:{t}:5.0,value=0.01", "friction_x2:{t}:10.0",
                "load_step:{t}:10.0,value=3000", "leakage_x10:{t}:10.0", "air_in_oil:{t}:10.0"]


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (this VM holds 500 Hz over udp_multicast)")
    args = parser.parse_args()
    seconds = args.minutes * 60
    rng = random.Random(2026)
    schedule = [rng.choice(RIDE_THROUGH).format(t=t) for t in range(20, int(seconds), 30)]
    port = 46000 + os.getpid() % 1000
    emulator = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--interface", "udp_multicast", "--port", str(port),
                                 "--clock", "realtime", *sum((["--fault", f] for f in schedule), [])],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert emulator.stdout is not None
    for line in emulator.stdout:
        if "serving on" in line:
            break
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        station = work / "soak.yaml"
        station.write_text(f"name: soak\nbus: {{interface: udp_multicast, channel: 239.74.163.2, options: {{port: {port}}}}}\n"
                           f"period_s: {1 / args.rate}\nclock: realtime\nemulator: external\n"
                           "safety: {stale_periods: 20, max_overruns: 1000000, heartbeat_timeout_s: 1.0, power_meter_max_age_s: 0.2}\n")
        campaign = CampaignConfig(name="soak", tests=(CampaignTest("sine", ReferenceSpec(type="sine", amplitude_deg=5.0,
                                  frequency_hz=0.2), seconds),), controllers=(ControllerSpec("pid", "pid", {}),))
        memory: list[tuple[float, float]] = []
        next_sample = {"t": 0.0}

        def live(**tick: Any) -> None:
            if tick["t"] >= next_sample["t"]:
                memory.append((tick["t"], rss_mib()))
                print(f"  t = {tick['t']:6.0f} s   RSS {memory[-1][1]:7.1f} MiB", flush=True)
                next_sample["t"] += 30.0

        print(f"soak: {args.minutes:g} min at {args.rate:g} Hz, {len(schedule)} scheduled faults: {', '.join(f.split(':')[0] for f in schedule)}")
        wall0 = time.perf_counter()
        summary = run_campaign(campaign, load_station(str(station)), work / "out", live=live)
        wall = time.perf_counter() - wall0
        run = summary["runs"][0]
        meta = json.loads((work / "out" / run["dir"] / "meta.json").read_text())
        rows = read_signals(work / "out" / run["dir"] / "signals.csv")
        run_rows = int((rows["phase"] == 2).sum())
        expected = meta["ticks_run"] + (1 if meta["trip"] else 0)
    emulator.terminate()
    emulator.wait(timeout=20)
    growth = memory[-1][1] - memory[1][1] if len(memory) > 2 else float("nan")
    print(f"outcome {run['outcome']}, trip {meta['trip']}")
    print(f"wall {wall:.0f} s for {meta['ticks_run']} periods; overruns {meta['overruns']} "
          f"({100 * meta['overruns'] / max(meta['ticks_run'], 1):.3f} %), lateness p50 {meta['lateness_p50_s'] * 1e6:.0f} µs, "
          f"p99 {meta['lateness_p99_s'] * 1e6:.0f} µs, max {meta['lateness_max_s'] * 1e3:.1f} ms")
    print(f"periods whose frames came late: {meta['sync_response_timeouts']}; rx {meta['rx']}")
    print(f"memory: {memory[1][1] if len(memory) > 1 else float('nan'):.1f} MiB after 30 s, {memory[-1][1]:.1f} MiB at the end "
          f"(growth {growth:+.1f} MiB)")
    print(f"samples lost: {expected - run_rows} (expected {expected}, on disk {run_rows})")


if __name__ == "__main__":
    main()
