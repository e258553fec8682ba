"""Campaign runs in parallel: worker processes on this machine (``--jobs``) or a Dask cluster (``--cluster``).

Every lock-step run is independent and deterministic, so a run does the same wherever it runs; the
parent writes ``summary.json`` (in the plan's order) after each run that finishes, whatever the order.
Workers ignore SIGINT and SIGTERM (a terminal signals the whole process group; the bench decides):
on a stop the parent cancels what has not started and tells running runs to stop through their
:class:`StopRequest`, so they end ``interrupted`` as a serial run would. A parent that dies without a
word (SIGKILL, an OOM kill) is seen by the workers themselves (:func:`bench.campaign.pool_worker.exit_with_parent`).

Local workers write their run folders into the campaign folder themselves (same machine). Cluster
workers write into a scratch folder of their own and return the folder's files, which the bench
writes into the campaign folder: that needs no shared file system (README, "Campaigns in parallel").
Dask ships tasks as pickles, so whoever reaches a scheduler runs code on its workers: ``tls://`` with the
cluster's certificates is the way to reach one, and a plain-tcp address of another machine is warned about.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import importlib
import ipaddress
import multiprocessing as mp
import os
import socket
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.campaign import pool_worker
from bench.campaign.folders import inside
from bench.campaign.progress import Progress, RunLabel
from bench.campaign.run import PlannedRun, RunFailed, RunHooks, RunSetup, error_record, execute_run
from bench.config import CampaignConfig, StationConfig
from bench.errors import BenchError
from bench.results.finish import finish_trace
from bench.results.recorder import TraceConverter, TraceRecorder
from bench.results.records import RunRecord
from bench.rig.connect import codec_inputs, make_codec
from bench.rig.loop import StopRequest, one_line_error
from drivers.protocol import Codec
from drivers.yamlconfig import ConfigError, build, load_yaml


def usable_cores() -> int:
    """The cores this process may run on (affinity, ``PYTHON_CPU_COUNT``), not the machine's count."""
    count = getattr(os, "process_cpu_count", None)
    return max(1, (count() if count is not None else len(os.sched_getaffinity(0))) or 1)


@dataclass
class WorkerResult:
    """What a worker hands back: the record (None: the campaign stopped before the run began) and its trace problems."""

    index: int
    record: RunRecord | None
    fatal: bool = False
    trace_errors: list[str] = field(default_factory=list)
    files: dict[str, bytes] = field(
        default_factory=dict
    )  # cluster: the run folder's files, by path under the campaign folder


class InlineConverter(TraceConverter):
    """Converts each trace at once, in the worker: a worker has one run at a time and nothing else to do."""

    def __init__(self) -> None:
        super().__init__()
        self.failures: list[str] = []

    def submit(self, trace: TraceRecorder) -> None:
        if not trace.converted_paths:
            return
        try:
            finish_trace(
                trace.path, trace.converted_paths, trace.started_epoch, trace.removed_paths, trace.channel
            )
        except Exception as error:  # noqa: BLE001 - a bad trace keeps can.rec and a line, as TraceConverter
            names = ", ".join(path.name for path in trace.converted_paths)
            self.failures.append(f"{trace.path}: not converted to {names} ({type(error).__name__}: {error})")

    def wait(self) -> list[str]:
        failures, self.failures = self.failures, []
        return failures


def run_in_worker(
    campaign: CampaignConfig,
    station: StationConfig,
    run: PlannedRun,
    out: Path,
    stopped: Callable[[float], str | None],
    progress: Progress | None = None,
) -> WorkerResult:
    """One run with its own connection; ``stopped(timeout)`` waits up to ``timeout`` s and says the stop reason, if any."""
    if stopped(0.0) is not None:
        return WorkerResult(run.index, None)
    stop = StopRequest()
    with _watching(stop, stopped):
        converter = InlineConverter()
        try:
            record = execute_run(
                RunSetup.planned(campaign, station, run, out),
                RunHooks(stop, converter=converter, progress=progress),
                _worker_codec(station),
            )
            fatal = False
        except RunFailed as failed:
            record, fatal = failed.record, failed.fatal
    return WorkerResult(run.index, record, fatal, converter.wait())


#: this worker's codecs, by what they are made from (:func:`codec_inputs`): parsing the DBC costs about 20 ms a
#: run (a tenth of a short one); a serial campaign shares one codec over its runs as well
_codecs: dict[str, Codec] = {}


def _worker_codec(station: StationConfig) -> Codec:
    paths, node_ids, absent = codec_inputs(station)
    key = repr((paths, sorted(node_ids.items()), absent))
    if (codec := _codecs.get(key)) is None:
        codec = _codecs[key] = make_codec(station)
    return codec


@contextmanager
def _watching(stop: StopRequest, stopped: Callable[[float], str | None]) -> Iterator[None]:
    """A thread that passes the campaign's stop to this run's StopRequest (the loop polls it every period).

    Not joined at the run's end: it ends by itself at its next look (within 0.2 s), and a stop it still passes
    on goes to the finished run. Waiting for it kept the worker idle 0.1 s a run on average."""
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            if (reason := stopped(0.2)) is not None:
                stop.request(reason)
                return

    threading.Thread(target=watch, name="stop-watch", daemon=True).start()
    try:
        yield
    finally:
        done.set()


class _Tally:
    """Progress of a parallel campaign: runs done / running / left, as the label of the terminal bar."""

    def __init__(self, total: int, workers: int, progress: Progress | None) -> None:
        self.total, self.workers, self.progress = total, workers, progress
        self.done = 0
        self._shown: tuple[int, int] | None = None
        self._finished: set[int] = set()

    def show(self, waiting: int) -> None:
        running = min(self.workers, waiting)
        if self.progress is not None and (self.done, running) != self._shown:
            self._shown = (self.done, running)
            left = self.total - self.done - running
            self.progress.start(
                RunLabel(self.done, self.total, f"{self.done} done / {running} running / {left} left")
            )

    def finished(self, run: PlannedRun) -> None:
        self.done += 1
        self._finished.add(run.index)
        if self.progress is not None:
            self.progress.finish_run(run.test.duration_s)

    def reached(self, test_time_s: Sequence[float]) -> None:
        """The test time each run has reached (by plan index, 0 before it starts): the unfinished ones' sum is the
        bar's progress between finishes, so it moves (and estimates) before the first run ends."""
        if self.progress is not None:
            self.progress.advance(sum(t for i, t in enumerate(test_time_s) if i not in self._finished))


def _failed(
    campaign: CampaignConfig, station: StationConfig, run: PlannedRun, out: Path, error: BaseException
) -> WorkerResult:
    """A worker that died or could not return its run (a crash, a broken pool): the run's error record, fatal."""
    problem = error if isinstance(error, Exception) else RuntimeError(repr(error))
    record = error_record(RunSetup.planned(campaign, station, run, out), problem)
    return WorkerResult(run.index, record, fatal=True)


# ---- local worker processes (their start and end: bench.campaign.pool_worker) ----------------------------
#: per worker process, set once by the pool: "reached", shared with the parent, the test time each run of the
#: plan has reached (by plan index)
_reporting: dict[str, Any] = {}


def _init_reporting_worker(event: Any, reason: Any, reached: Any, life: tuple[int, int] | None) -> None:
    """:func:`pool_worker.init_run_worker`, and where this worker tells the parent how far its run got."""
    pool_worker.init_run_worker(event, reason, life)
    _reporting["reached"] = reached


@dataclass
class _Reached:
    """A worker's run telling the parent its test time through the shared array (the parent's bar shows it)."""

    index: int

    def start(self, run: RunLabel) -> None:
        pass

    def advance(self, run_time_s: float) -> None:
        _reporting["reached"][self.index] = run_time_s

    def finish_run(self, run_length_s: float) -> None:
        pass

    def held(self, wall_s: float) -> None:
        pass


def _local_task(campaign: CampaignConfig, station: StationConfig, run: PlannedRun, out: Path) -> WorkerResult:
    """The task a worker process runs (top level: it is pickled by name)."""
    with pool_worker.running_task:
        return run_in_worker(
            campaign, station, run, out, pool_worker.stopped, _Reached(run.index) if _reporting else None
        )


def longest_first(plan: Sequence[PlannedRun]) -> list[PlannedRun]:
    """The order to hand runs out in: longest test first (ties in plan order), so the campaign does not end on
    one long run while the other workers idle. Results are still written in plan order."""
    return sorted(plan, key=lambda run: -run.test.duration_s)


def warm_numba(run: PlannedRun) -> None:
    """Compile (or load) the plant integrator once here: forked workers start with it, spawned ones find it in
    numba's cache."""
    from plant_emulator.plant import Plant

    Plant(run.preset)


class LocalPool:
    """``--jobs N``: N worker processes, forked from the bench when it runs no other thread (then each starts with
    the bench's imports and its compiled plant, where a spawned one spends ≈2.7 CPU s on them: a tenth of the
    ``paper`` campaign), else spawned (no fork of a process with threads)."""

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs

    def open(self) -> None:
        """Nothing to reach before the campaign starts: the workers start with the runs."""

    def run(
        self,
        campaign: CampaignConfig,
        station: StationConfig,
        plan: list[PlannedRun],
        out: Path,
        stop: StopRequest,
        progress: Progress | None,
        finished: Callable[[RunRecord, bool, Sequence[str]], None],
    ) -> None:
        if not plan:
            return
        warm_numba(plan[0])
        forked = threading.active_count() == 1
        context = mp.get_context("fork" if forked else "spawn")
        life = os.pipe() if forked else None  # see pool_worker.exit_with_parent
        event = context.Event()
        reason: Any = context.Array(
            "c", 256
        )  # a SynchronizedString: the stop reason for the workers' records
        workers = min(self.jobs, len(plan))
        tally = _Tally(len(plan), workers, progress)
        reached: Any = context.Array(
            "d", max(run.index for run in plan) + 1, lock=False
        )  # written by one worker each
        executor = cf.ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_init_reporting_worker,
            initargs=(event, reason, reached, life),
        )
        try:
            futures = {
                executor.submit(_local_task, campaign, station, run, out): run for run in longest_first(plan)
            }
            waiting = set(futures)
            while waiting:
                tally.show(len(waiting))
                tally.reached(reached)
                done, waiting = cf.wait(waiting, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: futures[f].index):
                    if future.cancelled():
                        continue
                    try:
                        result = future.result()
                    except Exception as error:  # noqa: BLE001 - a dead worker is that run's error, the campaign stops
                        result = _failed(campaign, station, futures[future], out, error)
                    _hand_over(result, futures[future], tally, finished)
                if stop.reason is not None and not event.is_set():
                    reason.value = stop.reason.encode()[:255]
                    event.set()
                    for future in waiting:
                        future.cancel()
        finally:
            event.set()
            executor.shutdown(wait=True, cancel_futures=True)
            for end in life or ():
                os.close(end)


def _hand_over(
    result: WorkerResult,
    run: PlannedRun,
    tally: _Tally,
    finished: Callable[[RunRecord, bool, Sequence[str]], None],
) -> None:
    if result.record is None:  # it never began: the campaign had stopped
        return
    tally.finished(run)
    finished(result.record, result.fatal, result.trace_errors)


# ---- a Dask cluster -----------------------------------------------------------------------------
def _cluster_task(
    campaign: CampaignConfig, station: StationConfig, run: PlannedRun, stop_event: str
) -> WorkerResult:
    """On a cluster worker: the run in a scratch folder, its files returned (no shared file system needed)."""
    dd = _distributed()
    event = dd.Event(stop_event, client=dd.get_client())
    worker = dd.get_worker()
    key = worker.get_current_task()

    def stopped(timeout_s: float) -> str | None:
        """The campaign's stop; or the bench is gone (the scheduler cancels a lost client's tasks, and Dask lets a
        running one run to its end: here it stops within a period, so the worker is free); or the scheduler is."""
        try:
            if event.wait(timeout_s):
                return "stopped: the campaign was stopped"
        except OSError:  # CommClosedError: no scheduler to ask
            return "stopped: the scheduler is gone"
        task = worker.state.tasks.get(key)  # the worker's state machine (read only)
        return pool_worker.PARENT_GONE if task is None or task.state == "cancelled" else None

    os.environ.update(pool_worker.ONE_THREAD)
    with tempfile.TemporaryDirectory(prefix="rudder-bench-run-") as scratch:
        root = Path(scratch)
        result = run_in_worker(campaign, station, run, root, stopped)
        result.files = {
            str(path.relative_to(root)): path.read_bytes()
            for path in sorted(root.rglob("*"))
            if path.is_file()
        }
        result.trace_errors = [line.replace(scratch, "<worker>") for line in result.trace_errors]
    return result


def _write_files(out: Path, files: dict[str, bytes]) -> None:
    """A returned run folder into the campaign folder, each file replaced atomically."""
    for name, data in files.items():
        path = inside(out, out / name)  # a worker's file list names files of its run folder, nothing else
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part")
        tmp.write_bytes(data)
        os.replace(tmp, path)


def _distributed(module: str = "distributed") -> Any:
    """The ``distributed`` package (the cluster extra), untyped: it ships no annotations for mypy to check."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise BenchError(
            "--cluster needs the distributed package: pip install 'rudder-bench[cluster]'"
        ) from None


#: Schemes whose connections are encrypted and authenticated (both sides show a certificate of the cluster's CA).
_TLS_SCHEMES = ("tls", "wss")


def open_cluster_warning(address: str) -> str | None:
    """The one-line warning for a scheduler address that lets in whoever reaches it: no TLS, and a host other
    than this machine. Dask ships tasks as pickles, so a client of the scheduler runs code on every worker."""
    addressing = _distributed("distributed.comm.addressing")
    scheme, location = addressing.parse_address(address)  # no scheme: Dask's default, tcp
    if scheme in _TLS_SCHEMES or scheme == "inproc":
        return None
    try:
        host, _ = addressing.parse_host_port(location, default_port=8786)
    except ValueError:
        return None  # not an address: the connection says so
    if _is_loopback(host):
        return None
    return (
        f"--cluster {address} is plain {scheme}: anyone who reaches that port can run code on every worker "
        '(Dask ships tasks as pickles) and read the runs; use tls:// with certificates (README, "Campaigns in parallel")'
    )


def _is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine alone: a loopback address, ``localhost``, or a name resolving to loopback only."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        found = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return all(ipaddress.ip_address(str(info[4][0])).is_loopback for info in found)


@dataclass(frozen=True)
class ClusterCertificates:
    """``--cluster-security FILE.yaml``: the bench's TLS identity on a cluster, paths relative to the file. The keys
    are Dask's own ``Security`` arguments (what ``distributed.comm.tls.ca-file`` / ``.client.cert`` / ``.client.key``
    give in the Dask configuration)."""

    tls_ca_file: str  # the cluster's CA: it signed the scheduler's and the workers' certificates
    tls_client_cert: str  # the bench's certificate, signed by that CA
    tls_client_key: str | None = None  # its private key (None: it is in the certificate file)


def load_cluster_certificates(path: Path) -> dict[str, str]:
    """The certificate files a ``--cluster-security`` file names, as ``Security`` arguments; one-line errors."""
    data = load_yaml(path)
    certificates = build(ClusterCertificates, data, str(path))
    files = {}
    for key, name in dataclasses.asdict(certificates).items():
        if name is not None:
            file = path.parent / name
            if not file.is_file():
                raise ConfigError(f"{path}, line {data.key_lines[key]}, key {key}", f"no such file {file}")
            files[key] = str(file)
    return files


class ClusterPool:
    """``--cluster ADDRESS``: the runs as tasks on a Dask distributed scheduler (``dask scheduler`` / ``dask worker``).

    A ``tls://`` address connects with the certificates of ``certificates`` (a :class:`ClusterCertificates` file)
    or else of the Dask configuration; without either it is refused before anything starts.
    """

    def __init__(self, address: str, certificates: Path | None = None) -> None:
        dd = _distributed()
        self.address = address
        self._client: Any = None  # a distributed.Client from open() until run() ends
        tls = dd.comm.addressing.parse_address(address)[0] in _TLS_SCHEMES
        if certificates is not None:
            if not tls:
                raise BenchError(
                    f"--cluster-security {certificates}: needs a tls:// scheduler address, not {address}"
                )
            self.security = dd.Security(require_encryption=True, **load_cluster_certificates(certificates))
        else:
            self.security = dd.Security()  # the Dask configuration's distributed.comm.tls.*
            if tls and not (self.security.tls_ca_file and self.security.tls_client_cert):
                raise BenchError(
                    f"--cluster {address}: TLS needs the bench's certificates: --cluster-security FILE.yaml "
                    "(tls_ca_file, tls_client_cert, tls_client_key), or distributed.comm.tls.ca-file, "
                    ".client.cert and .client.key in the Dask configuration"
                )

    def open(self) -> None:
        """Connect to the scheduler (before the campaign's folder exists: a refused connection leaves nothing)."""
        if self._client is not None:
            return
        try:
            self._client = _distributed().Client(self.address, security=self.security, set_as_default=False)
        except (OSError, ValueError) as error:  # refused, timed out, a certificate the scheduler refuses
            raise BenchError(f"--cluster {self.address}: cannot connect ({one_line_error(error)})") from None

    def run(
        self,
        campaign: CampaignConfig,
        station: StationConfig,
        plan: list[PlannedRun],
        out: Path,
        stop: StopRequest,
        progress: Progress | None,
        finished: Callable[[RunRecord, bool, Sequence[str]], None],
    ) -> None:
        dd = _distributed()
        self.open()
        client, self._client = self._client, None
        name = f"rudder-bench-stop-{uuid.uuid4().hex}"
        event = dd.Event(name, client=client)
        futures: dict[Any, PlannedRun] = {}
        try:
            workers = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
            tally = _Tally(len(plan), workers, progress)
            # pure=False and a key per run: runs have side effects, and two equal ones must both run
            for run in longest_first(plan):
                futures[
                    client.submit(
                        _cluster_task,
                        campaign,
                        station,
                        run,
                        name,
                        pure=False,
                        key=f"{name}-run{run.index:05d}",
                    )
                ] = run
            waiting = set(futures)
            while waiting:
                tally.show(len(waiting))
                try:
                    with client.as_current():
                        done, waiting = dd.wait(list(waiting), timeout=0.2, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                for future in sorted(done, key=lambda f: futures[f].index):
                    try:
                        result = future.result()
                    except Exception as error:  # noqa: BLE001 - a lost task is that run's error, the campaign stops
                        result = _failed(campaign, station, futures[future], out, error)
                    _write_files(out, result.files)
                    _hand_over(result, futures[future], tally, finished)
                if stop.reason is not None and not event.is_set():
                    event.set()  # runs not begun return at once; running ones stop through their StopRequest
        finally:
            client.cancel(list(futures))
            event.set()
            client.close()
