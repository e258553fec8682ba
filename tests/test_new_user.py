"""A new user's first hour: the README's first command, then the outputs and commands the docs document.

Runs in an empty temporary folder as a user would, without make (which would build a venv): the README's first
command is ``make demo``, so the test runs the ``bench`` command line of the Makefile's ``demo`` recipe. What the
docs promise is read from their structure (the output layout block, the signals.csv, summary.json and
meta.json tables, the generated results table), never from sentences, so the test fails when the docs and the
bench part ways.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from bench.results.recorder import read_signals
from tests.pages import ROOT, fenced, generated, names, page, section, table

pytestmark = [pytest.mark.slow, pytest.mark.heavy]  # the paper campaign: ≈90 CPU s (its report's figures too)

RUNNING = page("running.md")
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "QT_QPA_PLATFORM": "offscreen"}


def _bench(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bench", *args],
        cwd=cwd,
        env=ENV,
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _demo_args() -> list[str]:
    """The ``bench`` arguments of the Makefile's ``demo`` recipe (what ``make demo`` runs)."""
    recipe = re.search(r"^demo:.*\n\t(.+)$", (ROOT / "Makefile").read_text(), re.MULTILINE)
    assert recipe, "Makefile: no demo recipe"
    words = shlex.split(recipe.group(1))
    assert words[0].endswith("/bench"), words
    return words[1 : words.index("||")] if "||" in words else words[1:]  # "|| test $? -eq 1": limits failed


@dataclass
class Demo:
    work: Path  # the new user's folder
    out: Path  # the campaign's output folder
    summary: dict[str, Any]
    stdout: str


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Demo]:
    work = tmp_path_factory.mktemp("new-user")
    args = _demo_args()
    result = _bench(work, *args)
    out = work / args[args.index("--out") + 1]
    summary = json.loads((out / "summary.json").read_text())
    failed = any(
        run["outcome"] == "fail" for run in summary["runs"]
    )  # the paper campaign's limits judge the compensators
    assert result.returncode == (1 if failed else 0), result.stderr[-3000:]
    yield Demo(work, out, summary, result.stdout)


def test_the_first_command_writes_a_complete_campaign_and_prints_its_table(demo: Demo) -> None:
    assert demo.summary["status"] == "complete" and len(demo.summary["runs"]) == demo.summary["runs_planned"]
    table = demo.stdout.splitlines()  # "and prints a summary table": a header, a rule, a row per run
    assert table[0].split()[:4] == ["test", "controller", "preset", "outcome"] and set(table[1]) == {"-"}
    assert [line.split()[:3] for line in table[2 : 2 + len(demo.summary["runs"])]] == [
        [run["test"], run["controller"], run["preset"]] for run in demo.summary["runs"]
    ]


def _layout() -> tuple[list[str], list[str]]:
    """The Output layout block: the campaign folder's entries, and a run folder's files."""
    block = fenced(section(RUNNING, "Output layout"))[0]
    top = re.findall(r"^  (\S+)", block, re.MULTILINE)
    # a run's files, but those written on request only ("run.mf4  with trace: [mf4, ...]: ...") and those
    # only a run that goes on, or was killed, has ("can.rec  while the run goes on ...")
    per_run = [
        name
        for name, what in re.findall(r"^    (\S+)\s+(.*)$", block, re.MULTILINE)
        if not what.startswith(("with ", "while "))
    ]
    return top, per_run


def test_every_output_of_the_layout_exists(demo: Demo) -> None:
    top, per_run = _layout()
    runs = demo.summary["runs"]
    assert {"summary.json", "summary.md", "report.html"} <= set(
        top
    ) and "meta.json" in per_run  # the parse works
    for entry in top:
        if entry.startswith("<test>/"):  # a run folder per run: <test>/<controller>/<preset>[/rep<k>]/
            for run in runs:
                folder = demo.out / entry.replace("[/rep<k>]", "").replace("<test>", run["test"]).replace(
                    "<controller>", run["controller"]
                ).replace("<preset>", run["preset"])
                assert folder.is_dir() and folder == demo.out / run["dir"], folder
                for name in per_run:
                    assert (folder / name).is_file() and (folder / name).stat().st_size > 0, folder / name
        elif "<test>" in entry:  # figures/<test>-<preset>.png
            for run in runs:
                figure = demo.out / entry.replace("<test>", run["test"]).replace("<preset>", run["preset"])
                assert figure.is_file() and figure.stat().st_size > 10_000, figure
        else:
            assert (demo.out / entry).is_file(), entry


def test_summary_md_is_the_results_table(demo: Demo) -> None:
    tables = (demo.out / "summary.md").read_text().split("\n\n", 1)[1].strip()  # below its title
    assert generated("results.md", "make demo") == tables, (
        "re-run `make demo` and paste runs/demo-paper/summary.md into docs/results.md"
    )


def _documented_columns() -> list[str]:
    return [name for row in table(section(RUNNING, "signals.csv")) for name in names(row[0])]


def test_signals_csv_has_the_documented_columns_then_the_controller_internals(demo: Demo) -> None:
    documented = _documented_columns()
    assert documented[:2] == ["t_s", "test_t_s"] and "controlword" in documented  # the parse works
    for run in demo.summary["runs"]:
        header = list(read_signals(demo.out / run["dir"] / "signals.csv"))  # run.mf4's signals, in order
        assert header[: len(documented)] == documented, run["dir"]
        assert not set(header[len(documented) :]) & set(documented)


def _documented_keys(heading: str) -> set[str]:
    return {name for row in table(section(RUNNING, heading)) for name in names(row[0])}


def _written_by_the_bench() -> set[str]:
    """Every string literal and dataclass field of the bench: a documented key that is neither is stale."""
    nodes = [n for path in (ROOT / "bench").rglob("*.py") for n in ast.walk(ast.parse(path.read_text()))]
    literals = {n.value for n in nodes if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    fields = {n.target.id for n in nodes if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    return literals | fields


def test_meta_json_and_summary_json_hold_what_the_docs_list(demo: Demo) -> None:
    meta_keys, summary_keys = _documented_keys("meta.json"), _documented_keys("summary.json")
    runs_row = next(row for row in table(section(RUNNING, "summary.json")) if names(row[0]) == ["runs"])
    run_keys = set(names(runs_row[1]))
    assert not (meta_keys | summary_keys | run_keys) - _written_by_the_bench()
    assert not set(demo.summary) - summary_keys, "summary.json keys the docs do not list"
    for run in demo.summary["runs"]:
        assert not set(run) - run_keys, "run record keys the docs do not list"
        meta = json.loads((demo.out / run["dir"] / "meta.json").read_text())
        assert not set(meta) - meta_keys, f"meta.json keys the docs do not list ({run['dir']})"
        assert meta["outcome"] == run["outcome"] in ("completed", "pass", "fail")


def test_list_protocol_compare_and_report_work_as_documented(demo: Demo) -> None:
    listed = _bench(demo.work, "list")
    assert listed.returncode == 0, listed.stderr
    assert re.search(rf"\b{demo.summary['campaign']}\b", listed.stdout)

    protocol = _bench(demo.work, "protocol")
    assert protocol.returncode == 0 and protocol.stdout.strip() == generated("protocol.md", "bench protocol")

    summary_md = (demo.out / "summary.md").read_text()
    for target in (demo.out.relative_to(demo.work), demo.out.relative_to(demo.work) / "summary.json"):
        compared = _bench(demo.work, "compare", str(target))
        assert compared.returncode == 0, compared.stderr
        assert (
            compared.stdout.strip() and compared.stdout.strip() in summary_md
        )  # the Markdown table of Results

    (demo.out / "report.html").unlink()
    shutil.rmtree(demo.out / "figures")
    report = _bench(demo.work, "report", str(demo.out.relative_to(demo.work)))
    assert report.returncode == 0, report.stderr
    assert (demo.out / "report.html").is_file() and any((demo.out / "figures").glob("*.png"))
    assert (
        "<img" in (demo.out / "report.html").read_text()
        or "data:image/png" in (demo.out / "report.html").read_text()
    )
