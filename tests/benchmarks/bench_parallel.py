"""Benchmark (not a test): a campaign serially, with ``--jobs 2`` and on a 2-worker Dask LocalCluster, in one run.

    .venv/bin/python tests/benchmarks/bench_parallel.py [--campaign robustness]

Prints the wall time of each, the speed-ups (target ≥ 1.7× with 2 jobs on a 2-core machine), whether
every run's signals.csv is byte-identical to the serial one, the cluster path's overhead per run
(its wall time against the local pool's, over the runs) and the machine's load average before and after.
First it measures the machine's own ceiling: one run of the campaign (its longest) alone in a process, then
the same run in two processes at once; two cores that slow each other down (shared caches, memory, hyperthreads
of one core, a host that does not give the VM two full cores) cap every parallel speed-up there.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

from bench.config import load_campaign, load_station
from bench.parallel import ClusterPool, LocalPool
from bench.runner import run_campaign


def timed(label: str, out: Path, pool: object, campaign: str) -> float:
    t0 = time.perf_counter()
    summary = run_campaign(load_campaign(campaign), load_station(None), out, pool=pool)  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    print(f"{label:>10s}: {wall:7.1f} s, {len(summary['runs'])} runs, status {summary['status']}", flush=True)
    return wall


def _one_run_s(campaign_name: str, out: str) -> float:
    """The campaign's longest run (first test by duration, first controller, first preset), timed inside its process."""
    campaign = load_campaign(campaign_name)
    test = max(campaign.tests, key=lambda t: t.duration_s)
    one = dataclasses.replace(campaign, tests=(test,), controllers=campaign.controllers[:1], presets=campaign.presets[:1],
                              limits=())
    run_campaign(one, load_station(None), Path(out) / "warm-up")  # imports, numba cache, EDS cache
    t0 = time.perf_counter()
    run_campaign(one, load_station(None), Path(out) / "timed")
    return time.perf_counter() - t0


def ceiling(campaign: str, root: Path) -> float:
    """Two runs at once against one alone, in the same run of this script: the most two workers can give here."""
    context = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(1, mp_context=context) as pool:
        alone = pool.submit(_one_run_s, campaign, str(root / "alone")).result()
    with cf.ProcessPoolExecutor(2, mp_context=context) as pool:
        pair = [pool.submit(_one_run_s, campaign, str(root / f"pair{i}")) for i in range(2)]
        together = [f.result() for f in pair]
    print(f"one run alone {alone:.2f} s, two at once {together[0]:.2f} / {together[1]:.2f} s: "
          f"ceiling {2 * alone / max(together):.2f}x", flush=True)
    return 2 * alone / max(together)


def same_signals(a: Path, b: Path) -> bool:
    runs = sorted(p.relative_to(a) for p in a.rglob("signals.csv"))
    return bool(runs) and all((a / r).read_bytes() == (b / r).read_bytes() for r in runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", default="robustness")
    args = parser.parse_args()
    from distributed import Client, LocalCluster

    print(f"load average before: {os.getloadavg()}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cap = ceiling(args.campaign, root / "ceiling")
        serial = timed("serial", root / "serial", None, args.campaign)
        jobs = timed("--jobs 2", root / "jobs", LocalPool(2), args.campaign)
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
                Client(cluster) as client:
            started = time.perf_counter() - t0
            client.run(lambda: __import__("bench.parallel"))  # the workers' imports, as a long-lived cluster has them
            cluster_s = timed("cluster", root / "cluster", ClusterPool(cluster.scheduler_address), args.campaign)
        runs = len(json.loads((root / "serial" / "summary.json").read_text())["runs"])
        print(f"cluster start-up {started:.1f} s (not in its time)")
        print(f"speed-up: --jobs 2 {serial / jobs:.2f}x, cluster {serial / cluster_s:.2f}x "
              f"(machine ceiling {cap:.2f}x: --jobs 2 reaches {serial / jobs / cap:.0%} of it)")
        print(f"cluster overhead per run vs --jobs 2: {(cluster_s - jobs) / runs * 1e3:+.0f} ms ({runs} runs, 2 at a time)")
        print(f"signals.csv byte-identical to serial: --jobs 2 {same_signals(root / 'serial', root / 'jobs')}, "
              f"cluster {same_signals(root / 'serial', root / 'cluster')}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
