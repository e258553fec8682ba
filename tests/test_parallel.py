"""Campaigns in parallel (--jobs, --cluster) give the serial results; Monte Carlo campaigns sample reproducibly."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest

from bench.campaign.load import load_campaign
from bench.campaign.parallel import ClusterPool, LocalPool, longest_first, open_cluster_warning
from bench.campaign.runner import plan_runs, run_campaign
from bench.cli import build_parser
from bench.cli import main as bench_main
from bench.cli.run import run_pool
from bench.errors import BenchError
from bench.montecarlo import MonteCarloSpec, sample_preset
from bench.results.recorder import read_signals
from drivers.yamlconfig import ConfigError
from plant_emulator.params import load_preset
from tests.conftest import ROOT, CampaignRun, text_station

TIMING = ("started", "finished", "wall_time_s")

MONTE_CARLO = """name: mc-tiny
montecarlo:
  samples: 3
  seed: 7
  parameters:
    plant.tc: {dist: uniform, low: 600.0, high: 1400.0}
    load_torque: {dist: normal, mean: 0.0, sd: 2000.0}
tests:
  - name: step
    reference: {type: step, amplitude_deg: 2.0, at_s: 0.05}
    duration_s: 0.4
controllers:
  - {name: pid, type: pid}
"""


def _untimed(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def _assert_same_as_serial(serial: Path, other: Path) -> None:
    runs = sorted(p.relative_to(serial) for p in serial.rglob("signals.csv"))
    assert runs and runs == sorted(p.relative_to(other) for p in other.rglob("signals.csv"))
    for run in runs:
        assert (serial / run).read_bytes() == (other / run).read_bytes(), run
    a, b = (json.loads((d / "summary.json").read_text()) for d in (serial, other))
    assert _untimed(a) == _untimed(b)


@pytest.fixture(scope="module")
def serial_quick(quick_run: CampaignRun) -> Path:
    return quick_run.out


def test_two_jobs_give_the_serial_files_and_summary(serial_quick: Path, tmp_path: Path) -> None:
    summary = run_campaign(load_campaign("quick"), text_station(), tmp_path / "jobs", pool=LocalPool(2))
    assert summary["status"] == "complete" and [r["test"] for r in summary["runs"]] == ["step_pos", "sine"]
    _assert_same_as_serial(serial_quick, tmp_path / "jobs")
    assert (
        tmp_path / "jobs" / "sine" / "pid" / "realistic" / "can.asc"
    ).stat().st_size > 0  # converted in the worker


@pytest.mark.heavy  # a Dask cluster's start: ≈9 CPU s
def test_a_local_dask_cluster_gives_the_serial_files_and_summary(serial_quick: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        run_campaign(
            load_campaign("quick"),
            text_station(),
            tmp_path / "cluster",
            pool=ClusterPool(cluster.scheduler_address),
        )
    _assert_same_as_serial(serial_quick, tmp_path / "cluster")


def _certificate(folder: Path, name: str) -> tuple[Path, Path, Path]:
    """A CA of its own and a certificate it signed (for servers and clients alike, as a Dask cluster's nodes use
    them), made with the openssl command: the CA file, the certificate and its key."""
    ca, ca_key, cert, key = (folder / f"{name}{part}.pem" for part in ("-ca", "-ca-key", "", "-key"))
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    (folder / "ext.cnf").write_text(
        "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
        "extendedKeyUsage=serverAuth,clientAuth\n"
    )
    for command in (
        [
            "req",
            "-x509",
            *ec,
            "-keyout",
            ca_key,
            "-out",
            ca,
            "-days",
            "2",
            "-subj",
            f"/CN={name}-ca",
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign",
        ],
        ["req", *ec, "-keyout", key, "-out", folder / f"{name}.csr", "-subj", f"/CN={name}"],
        [
            "x509",
            "-req",
            "-in",
            folder / f"{name}.csr",
            "-CA",
            ca,
            "-CAkey",
            ca_key,
            "-set_serial",
            "1",
            "-days",
            "2",
            "-extfile",
            folder / "ext.cnf",
            "-out",
            cert,
        ],
    ):
        subprocess.run(["openssl", *map(str, command)], check=True, capture_output=True)
    return ca, cert, key


@pytest.mark.slow  # the serial runs, the cluster's, and two refused connections: ≈20 s on a loaded machine
def test_a_tls_cluster_gives_the_serial_files_and_lets_in_only_its_certificates(
    serial_quick: Path, tmp_path: Path
) -> None:
    distributed, dask = pytest.importorskip("distributed"), pytest.importorskip("dask")
    ca, cert, key = _certificate(tmp_path, "lab")
    _certificate(tmp_path, "stranger")
    (tmp_path / "bench-tls.yaml").write_text(
        "tls_ca_file: lab-ca.pem\ntls_client_cert: lab.pem\ntls_client_key: lab-key.pem\n"
    )
    (tmp_path / "stranger.yaml").write_text(
        "tls_ca_file: lab-ca.pem\ntls_client_cert: stranger.pem\ntls_client_key: stranger-key.pem\n"
    )
    nodes = {
        f"tls_{role}_{part}": str(path)
        for role in ("scheduler", "worker", "client")
        for part, path in (("cert", cert), ("key", key))
    }
    security = distributed.Security(tls_ca_file=str(ca), require_encryption=True, **nodes)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tls://",
        security=security,
        dashboard_address=":0",
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        run_campaign(
            load_campaign("quick"),
            text_station(),
            tmp_path / "cluster",
            pool=ClusterPool(address, tmp_path / "bench-tls.yaml"),
        )
        _assert_same_as_serial(serial_quick, tmp_path / "cluster")
        with dask.config.set(
            {"distributed.comm.timeouts.connect": "5s"}
        ):  # another CA's certificate, or none
            for name, pool in (
                ("stranger", ClusterPool(address, tmp_path / "stranger.yaml")),
                ("plain", ClusterPool(address.replace("tls://", "tcp://"))),
            ):
                with pytest.raises(
                    BenchError, match=r"^--cluster (tls|tcp)://127\.0\.0\.1:\d+: cannot connect \(.+\)$"
                ):
                    run_campaign(load_campaign("quick"), text_station(), tmp_path / name, pool=pool)
                assert not (tmp_path / name).exists()  # refused before the folder is made


def test_a_tls_address_needs_certificates_and_a_certificate_file_a_tls_address(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    dask = pytest.importorskip("dask")
    with pytest.raises(
        BenchError, match=r"--cluster tls://10\.0\.0\.5:8786: TLS needs the bench's certificates"
    ):
        ClusterPool("tls://10.0.0.5:8786")
    with dask.config.set(
        {"distributed.comm.tls.ca-file": "ca.pem", "distributed.comm.tls.client.cert": "bench.pem"}
    ):
        assert (
            ClusterPool("tls://10.0.0.5:8786").security.tls_client_cert == "bench.pem"
        )  # the Dask configuration's
    certificates = tmp_path / "tls.yaml"
    certificates.write_text("tls_ca_file: ca.pem\ntls_client_cert: bench.pem\n")
    with pytest.raises(BenchError, match=r"needs a tls:// scheduler address, not tcp://10\.0\.0\.5:8786"):
        ClusterPool("tcp://10.0.0.5:8786", certificates)
    with pytest.raises(
        ConfigError, match=rf"^{certificates}, line 1, key tls_ca_file: no such file {tmp_path / 'ca.pem'}$"
    ):
        ClusterPool("tls://10.0.0.5:8786", certificates)
    certificates.write_text("tls_ca_file: ca.pem\ntls_client_certificate: bench.pem\n")
    with pytest.raises(
        ConfigError, match=rf"^{certificates}, line 2, key tls_client_certificate: unknown key"
    ):
        ClusterPool("tls://10.0.0.5:8786", certificates)


@pytest.mark.parametrize(
    ("address", "warns"),
    [
        ("tcp://10.1.2.3:8786", True),
        ("192.168.0.5:8786", True),
        ("ws://10.1.2.3:8786", True),
        ("tcp://[2001:db8::1]:8786", True),
        ("tcp://127.0.0.1:8786", False),
        ("tcp://127.0.1.1:8786", False),
        ("tcp://localhost:8786", False),
        ("tcp://[::1]:8786", False),
        ("tls://10.1.2.3:8786", False),
        ("inproc://10.1.2.3/1/2", False),
    ],
)
def test_plain_tcp_to_another_machine_is_warned_about_and_loopback_or_tls_is_not(
    address: str, warns: bool
) -> None:
    pytest.importorskip("distributed")
    warning = open_cluster_warning(address)
    assert (warning is not None) == warns, warning
    if warning is not None:
        assert (
            warning.startswith(f"--cluster {address} is plain ")
            and "tls://" in warning
            and "\n" not in warning
        )


def test_the_cli_warns_on_stderr_before_it_connects(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    args = build_parser().parse_args(["run", "quick", "--cluster", "tcp://192.0.2.7:8786"])
    assert isinstance(run_pool(args, text_station(), 30), ClusterPool)  # made, not connected
    assert capsys.readouterr().err == f"bench: {open_cluster_warning('tcp://192.0.2.7:8786')}\n"
    args = build_parser().parse_args(["run", "quick", "--cluster-security", "tls.yaml"])
    with pytest.raises(BenchError, match="--cluster-security goes with --cluster tls://HOST:PORT"):
        run_pool(args, text_station(), 30)


def test_runs_are_handed_out_longest_first_and_ties_keep_the_plan_order() -> None:
    plan = plan_runs(load_campaign("robustness"), [load_preset("realistic"), load_preset("paper")])
    order = longest_first(plan)
    assert sorted(order, key=lambda run: run.index) == plan
    assert [run.test.duration_s for run in order] == sorted(
        (run.test.duration_s for run in plan), reverse=True
    )
    for earlier, later in itertools.pairwise(order):
        assert earlier.test.duration_s > later.test.duration_s or earlier.index < later.index


@pytest.mark.heavy  # two spawned workers stopped by Ctrl-C: make test stays under 5 minutes
def test_ctrl_c_to_the_process_group_stops_every_worker_and_leaves_a_partial_summary(tmp_path: Path) -> None:
    campaign = tmp_path / "two.yaml"
    campaign.write_text(
        "name: two\ntests:\n  - name: short\n    reference: {type: step, amplitude_deg: 2.0, at_s: 0.1}\n"
        "    duration_s: 0.5\n  - name: long\n    reference: {type: sine, amplitude_deg: 5.0, frequency_hz: 0.2}\n"
        "    duration_s: 600.0\ncontrollers:\n  - {name: pid, type: pid}\n"
    )
    out = tmp_path / "out"
    bench = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bench",
            "run",
            str(campaign),
            "--jobs",
            "2",
            "--out",
            str(out),
            "--no-report",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    signals, deadline = out / "long" / "pid" / "realistic" / "signals.csv", time.monotonic() + 180
    while not (
        signals.exists()
        and signals.read_text().count("\n") > 1500
        and (out / "short" / "pid" / "realistic" / "run.mf4").exists()  # the short run ended
    ):
        assert time.monotonic() < deadline and bench.poll() is None, "the long run did not get going"
        time.sleep(0.05)
    os.killpg(bench.pid, signal.SIGINT)
    output, _ = bench.communicate(timeout=120)
    assert bench.returncode == 2, output
    assert "Traceback" not in output
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["status"], summary["interrupted"]) == ("partial", "SIGINT")
    assert [(r["test"], r["outcome"]) for r in summary["runs"]] == [
        ("short", "completed"),
        ("long", "interrupted"),
    ]
    assert json.loads((signals.parent / "meta.json").read_text())["stop_reason"] == "SIGINT"


TWO_LONG_RUNS = (
    "name: two-long\ntests:\n"
    "  - name: a\n    reference: {type: sine, amplitude_deg: 5.0, frequency_hz: 0.2}\n    duration_s: 600.0\n"
    "  - name: b\n    reference: {type: sine, amplitude_deg: 4.0, frequency_hz: 0.2}\n    duration_s: 600.0\n"
    "controllers:\n  - {name: pid, type: pid}\n"
)


def _workers(bench: psutil.Process) -> list[psutil.Process]:
    """The bench's pool workers: forked, with its command line (not multiprocessing's resource tracker, not the
    trace converter), or spawned."""
    own = bench.cmdline()
    return [p for p in bench.children() if p.cmdline() == own or "spawn_main" in " ".join(p.cmdline())]


def _alive(process: psutil.Process) -> bool:
    try:
        return process.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow  # two spawned workers start and get going: ≈25 s on a loaded 2-core machine
def test_a_killed_bench_takes_its_workers_with_it_and_their_runs_end_readable(tmp_path: Path) -> None:
    """SIGKILL (an OOM kill, a closed terminal) gives the parent no chance to clean up: the workers see it
    themselves, stop their runs as a stop would, and exit, instead of living on deaf to SIGTERM."""
    campaign = tmp_path / "two-long.yaml"
    campaign.write_text(TWO_LONG_RUNS)
    out, log = tmp_path / "out", tmp_path / "bench.log"
    with log.open("w") as output:
        bench = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bench",
                "run",
                str(campaign),
                "--jobs",
                "2",
                "--out",
                str(out),
                "--no-report",
                "--quiet",
            ],
            cwd=ROOT,
            stdout=output,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    signals = [out / test / "pid" / "realistic" / "signals.csv" for test in ("a", "b")]
    descendants: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 180
        while not all(s.exists() and s.stat().st_size > 5_000 for s in signals):
            assert time.monotonic() < deadline and bench.poll() is None, (
                f"the runs did not get going: {log.read_text()}"
            )
            time.sleep(0.05)
        descendants = psutil.Process(bench.pid).children(recursive=True)
        assert len(_workers(psutil.Process(bench.pid))) == 2, [p.cmdline() for p in descendants]
        bench.kill()
        bench.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while (alive := [p for p in descendants if _alive(p)]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not alive, f"alive 5 s after the bench was killed: {[(p.pid, p.cmdline()) for p in alive]}"
    finally:
        for process in descendants:  # whatever the assertion found is not left to run for 600 s
            with contextlib.suppress(psutil.NoSuchProcess):
                process.kill()
        bench.kill()
        bench.wait(timeout=10)
    for run in signals:
        meta = json.loads((run.parent / "meta.json").read_text())
        assert meta["stop_reason"] == "stopped: the bench process ended", meta["stop_reason"]
        rows = read_signals(run)  # its end put signals.csv into run.mf4, every column as long as the time
        assert len(rows["t_s"]) > 100 and {len(column) for column in rows.values()} == {len(rows["t_s"])}


def _running(dask_worker: Any) -> int:
    """On a cluster worker: how many tasks it is running (cancelled ones included: their thread still runs)."""
    return len(dask_worker.state.executing)


@pytest.mark.slow  # the cluster's and the bench's start, and two runs getting going: ≈25 s on a loaded machine
@pytest.mark.heavy  # a Dask cluster and a killed bench: make test stays under 5 minutes
def test_a_killed_bench_frees_the_cluster_workers_it_used(tmp_path: Path) -> None:
    """A cluster's workers are the user's (``dask worker``), not the bench's children: they stay. The runs end:
    the scheduler cancels a lost client's tasks, and each running run sees that and stops."""
    distributed = pytest.importorskip("distributed")
    campaign, scratch = (
        tmp_path / "two-long.yaml",
        tmp_path / "scratch",
    )  # the workers' scratch folders go there
    campaign.write_text(TWO_LONG_RUNS)
    scratch.mkdir()
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            env={"TMPDIR": str(scratch)},
        ) as cluster,
        distributed.Client(cluster) as observer,
    ):
        bench = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bench",
                "run",
                str(campaign),
                "--cluster",
                cluster.scheduler_address,
                "--out",
                str(tmp_path / "out"),
                "--no-report",
                "--quiet",
            ],
            cwd=ROOT,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 180
            while len([s for s in scratch.rglob("signals.csv") if s.stat().st_size > 5_000]) < 2:
                assert time.monotonic() < deadline and bench.poll() is None, (
                    "the two runs did not get going in 180 s"
                )
                time.sleep(0.05)
            assert sum(observer.run(_running).values()) == 2
        finally:
            bench.kill()
            bench.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while (left := sum(observer.run(_running).values())) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"{left} runs still running 5 s after the bench was killed"
        assert len(cluster.workers) == 2  # the workers themselves stay: they are the cluster's


#: bench calibrate's pool with two workers, each in a task that does not end. The first worker to run a task
#: touches ``a`` and then sleeps, so ``b`` is touched by the second: both files mean both workers are set up.
CALIBRATION_POOL = """
import concurrent.futures, multiprocessing, pathlib, sys, time
from bench.fit.calibrate import _pool_init
pool = concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("forkserver"), initializer=_pool_init)
for name in "ab":
    pool.submit(pathlib.Path.touch, pathlib.Path(sys.argv[1], name))
    pool.submit(time.sleep, 600)
time.sleep(600)
"""


@pytest.mark.slow  # two forkserver workers import the calibration: ≈10 s on a loaded 2-core machine
def test_a_killed_calibration_takes_its_forkserver_workers_with_it(tmp_path: Path) -> None:
    """bench calibrate's pool ends as well (forkserver: its workers are the fork server's children, not ours)."""
    parent = subprocess.Popen(
        [sys.executable, "-c", CALIBRATION_POOL, str(tmp_path)], cwd=ROOT, start_new_session=True
    )
    descendants: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 60
        while not ((tmp_path / "a").exists() and (tmp_path / "b").exists()):
            assert time.monotonic() < deadline and parent.poll() is None, (
                "the pool's two workers did not start in 60 s"
            )
            time.sleep(0.05)
        descendants = psutil.Process(parent.pid).children(recursive=True)
        assert len([p for p in descendants if p.ppid() != parent.pid]) == 2  # the fork server's two workers
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while (alive := [p for p in descendants if _alive(p)]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not alive, (
            f"alive 5 s after their parent was killed: {[(p.pid, p.cmdline()[:3]) for p in alive]}"
        )
    finally:
        for process in descendants:
            with contextlib.suppress(psutil.NoSuchProcess):
                process.kill()
        parent.kill()
        parent.wait(timeout=10)


def test_the_same_seed_draws_the_same_samples_whatever_their_number() -> None:
    base = load_preset("realistic")
    spec = MonteCarloSpec(samples=5, seed=3, parameters=load_campaign("montecarlo").montecarlo.parameters)  # type: ignore[union-attr]
    again = sample_preset(base, spec, 4)
    assert sample_preset(base, spec, 4) == again and again.name == "realistic~mc004"
    assert (
        sample_preset(base, MonteCarloSpec(samples=1, seed=3, start=4, parameters=spec.parameters), 4)
        == again
    )
    assert sample_preset(base, spec, 5).plant.tc != again.plant.tc
    assert 700.0 <= again.plant.tc <= 1300.0 and again.plant.ts_pos == base.plant.ts_pos


def test_monte_carlo_percentiles_worst_case_and_its_rerun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    campaign = tmp_path / "mc.yaml"
    campaign.write_text(MONTE_CARLO)
    assert bench_main(
        ["run", str(campaign), "--jobs", "1", "--out", str(tmp_path / "all"), "--quiet", "--no-report"]
    ) in (0, 1)
    summary = json.loads((tmp_path / "all" / "summary.json").read_text())
    assert [r["preset"] for r in summary["runs"]] == ["realistic~mc001", "realistic~mc002", "realistic~mc003"]
    row = summary["montecarlo_results"]["step / pid / realistic"]
    errors = [r["metrics"]["max_error_deg"] for r in summary["runs"]]
    assert row["percentiles"]["max_error_deg"] == {
        f"p{q}": pytest.approx(np.percentile(errors, q)) for q in (5, 50, 95)
    }
    assert {r["outcome"] for r in summary["runs"]} == {"completed"} and row["pass_rate"] is None  # no limits
    worst = row["worst"][0]
    assert worst["rerun"] == f"bench run {campaign} --sample {worst['sample']}"
    assert "Monte Carlo step / pid / realistic: 3 samples" in capsys.readouterr().out
    bench_main(
        [
            "run",
            str(campaign),
            "--sample",
            str(worst["sample"]),
            "--out",
            str(tmp_path / "one"),
            "--quiet",
            "--no-report",
        ]
    )
    alone = json.loads((tmp_path / "one" / "summary.json").read_text())["runs"]
    assert [r["preset"] for r in alone] == [worst["preset"]]
    original = next(r for r in summary["runs"] if r["preset"] == worst["preset"])
    assert alone[0]["metrics"] == original["metrics"]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (
            "    plant.nope: {dist: uniform, low: 1.0, high: 2.0}",
            r"line 6, key montecarlo.parameters.plant.nope: not a numeric preset value",
        ),
        (
            "    plant.tc: {dist: normal, mean: 1.0}",
            r"line 6, key montecarlo.parameters.plant.tc.*needs mean, sd",
        ),
        (
            "    plant.tc: {dist: triangle, low: 1.0}",
            r"line 6, key montecarlo.parameters.plant.tc.dist.*not one of",
        ),
    ],
)
def test_bad_monte_carlo_parameters_are_refused_with_file_line_and_key(
    tmp_path: Path, line: str, message: str
) -> None:
    path = tmp_path / "bad.yaml"
    lines = MONTE_CARLO.splitlines()
    lines[5] = line
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=str(path) + ".*" + message):
        load_campaign(str(path))


def test_a_monte_carlo_group_no_limit_judged_has_no_pass_rate() -> None:
    """``completed`` samples (no limit judged them) neither pass nor fail: a pass rate over them would read 0 %."""
    from bench.montecarlo import SAMPLE_MARK, markdown, summarize

    def run(n: int, outcome: str) -> dict[str, Any]:
        return {
            "test": "step",
            "controller": "pid",
            "preset": f"realistic{SAMPLE_MARK}{n}",
            "outcome": outcome,
            "metrics": {"max_error_deg": float(n)},
            "dir": f"d{n}",
        }

    unjudged = summarize([run(1, "completed"), run(2, "completed")], "c.yaml", ("max_error_deg",))
    assert unjudged["step / pid / realistic"]["pass_rate"] is None
    assert "– (no limits)" in markdown(unjudged)
    judged = summarize([run(1, "pass"), run(2, "fail"), run(3, "completed")], "c.yaml", ("max_error_deg",))
    assert judged["step / pid / realistic"]["pass_rate"] == 0.5


def test_a_scheduler_that_does_not_answer_is_one_line_and_leaves_no_folder(tmp_path: Path) -> None:
    """The connection comes before the campaign's folder, as an external emulator's bus does."""
    pytest.importorskip("distributed")
    dask = pytest.importorskip("dask")
    import socket

    with socket.socket() as probe:  # a loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with (
        dask.config.set({"distributed.comm.timeouts.connect": "1s"}),
        pytest.raises(BenchError, match=rf"^--cluster tcp://127\.0\.0\.1:{port}: cannot connect \(.+\)$"),
    ):
        run_campaign(
            load_campaign("quick"),
            text_station(),
            tmp_path / "out",
            pool=ClusterPool(f"tcp://127.0.0.1:{port}"),
        )
    assert not (tmp_path / "out").exists()
