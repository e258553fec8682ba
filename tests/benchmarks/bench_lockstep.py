"""Benchmark (not a test): a lock-step campaign on an older revision and on today's tree, interleaved.

    .venv/bin/python tests/benchmarks/bench_lockstep.py [--old 1776278] [--campaign paper] [--rounds 3]
        [--jobs N] [--also-old REV]

Each round runs ``bench run CAMPAIGN --quiet --no-report`` (and ``--no-history`` where the revision has
it) once from each tree, the order alternating, each in a process of its own: the wall time includes the
interpreter's start, the imports, the emulator's build and the commissioning of every run, as a user waits
for them. Printed per round: wall time, the CPU seconds of the run's processes (the bench, its workers, the
trace converter), simulated seconds per wall second (the runs' ``sim_time_s`` from ``summary.json``), the
machine's load average, and the speed-up of today against each older revision; the medians at the end, and
the median of the rounds' own ratios (each round's two runs are neighbours in time). The
older trees come from ``git archive`` (no worktree registered, nothing of this checkout touched); each tree
runs a short warm-up campaign first, untimed, with its modules compiled to bytecode before (as pip leaves an
installed tree; where PYTHONDONTWRITEBYTECODE is set, each start would otherwise compile them from source,
about 0.25 s, for either tree). Target: today at least 1.5x 1776278 on ``paper``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench_loop import (
    old_tree,
    run_in_tree,
)  # the sibling script (run as a script: its folder is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
#: one short run, untimed, from each tree before the rounds: the plant's compiled code in numba's cache, as in
#: a tree that has run before (an archived tree has none: its first run would compile it, seconds of CPU)
WARM_UP = """name: warm-up
presets: [realistic]
tests:
  - {name: step, reference: {type: step, amplitude_deg: 1.0, at_s: 0.1}, duration_s: 0.3}
controllers:
  - {name: pid, type: pid, params: {kp: 11.0, ki: 4.0, kd: 0.0}}
"""


def run_flags(tree: Path) -> list[str]:
    """``bench run``'s flags: quiet, no report, the user's history untouched (where the revision has one)."""
    help_text = run_in_tree(tree, [sys.executable, "-m", "bench", "run", "--help"]).stdout
    return ["--quiet", "--no-report", *(["--no-history"] if "--no-history" in help_text else [])]


def _children_cpu() -> float:
    """User and system CPU seconds of every finished child process (and of their children they waited for)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_run(tree: Path, campaign: str, out: Path, flags: list[str]) -> tuple[float, float, float]:
    """(wall seconds, CPU seconds, simulated seconds) of one ``bench run`` from ``tree``; exit 1 (a limit
    failed) is a result."""
    command = [sys.executable, "-m", "bench", "run", campaign, "--out", str(out), *flags]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    done = run_in_tree(tree, command, check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if done.returncode not in (0, 1):
        raise SystemExit(
            f"{tree}: bench run {campaign} exited {done.returncode}: {done.stderr.strip()[-300:]}"
        )
    runs = json.loads((out / "summary.json").read_text())["runs"]
    return wall, cpu, sum(float(run.get("sim_time_s") or 0.0) for run in runs)


def compile_modules(tree: Path) -> None:
    """The tree's packages compiled to bytecode (``__pycache__``, ignored by git), as an installed tree has them."""
    packages = [str(tree / name) for name in ("bench", "drivers", "plant_emulator")]
    run_in_tree(tree, [sys.executable, "-m", "compileall", "-q", *packages])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--old", default="1776278", help="the older revision to compare with")
    parser.add_argument("--also-old", action="append", default=[], help="another older revision (repeatable)")
    parser.add_argument(
        "--campaign", default="paper", help="the shipped campaign (or a campaign YAML) to run"
    )
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--jobs", type=int, default=None, help="bench run --jobs (default: its own default)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        trees = {revision: old_tree(revision, work) for revision in [args.old, *args.also_old]}
        trees["today"] = ROOT
        flags = {
            name: run_flags(tree) + (["--jobs", str(args.jobs)] if args.jobs else [])
            for name, tree in trees.items()
        }
        warm_up = work / "warm-up.yaml"
        warm_up.write_text(WARM_UP)
        for name, tree in trees.items():  # untimed: a fresh tree compiles its plant for numba's cache first
            compile_modules(tree)
            timed_run(tree, str(warm_up), work / f"warm-up-{name}", flags[name])
        walls: dict[str, list[float]] = {name: [] for name in trees}
        cpus: dict[str, list[float]] = {name: [] for name in trees}
        print(
            f"lock-step campaign {args.campaign!r}, bench run {' '.join(flags['today'])}, start-up included"
        )
        for round_ in range(1, args.rounds + 1):
            order = list(trees) if round_ % 2 else list(reversed(trees))
            for name in order:
                load = os.getloadavg()[0]
                wall, cpu, simulated = timed_run(
                    trees[name], args.campaign, work / f"out-{name}-{round_}", flags[name]
                )
                walls[name].append(wall)
                cpus[name].append(cpu)
                print(
                    f"  round {round_}, {name:8s}: {wall:6.1f} s wall, {cpu:6.1f} s CPU, {simulated:.1f} s "
                    f"simulated = {simulated / wall:4.1f} simulated s per wall s (load {load:4.1f})",
                    flush=True,
                )
            for name in trees:
                if name != "today":
                    wall_ratio, cpu_ratio = (
                        walls[name][-1] / walls["today"][-1],
                        cpus[name][-1] / cpus["today"][-1],
                    )
                    print(
                        f"  round {round_}: today {wall_ratio:.2f}x as fast as {name} (CPU {cpu_ratio:.2f}x)"
                    )
        for name in trees:
            if name != "today":
                old, today = statistics.median(walls[name]), statistics.median(walls["today"])
                old_cpu, today_cpu = statistics.median(cpus[name]), statistics.median(cpus["today"])
                print(
                    f"median: {name} {old:.1f} s ({old_cpu:.1f} s CPU), today {today:.1f} s "
                    f"({today_cpu:.1f} s CPU): today {old / today:.2f}x as fast "
                    f"(CPU {old_cpu / today_cpu:.2f}x)"
                )
                # each round's pair ran back to back: its ratio does not carry the machine's drift between rounds
                paired = statistics.median(a / b for a, b in zip(walls[name], walls["today"], strict=True))
                paired_cpu = statistics.median(a / b for a, b in zip(cpus[name], cpus["today"], strict=True))
                print(f"median of the rounds' ratios: {paired:.2f}x wall, {paired_cpu:.2f}x CPU")


if __name__ == "__main__":
    main()
