"""Running a campaign: a local process pool or a Dask cluster, with nothing lost.

Every finished run is one JSON row file under ``DIR/rows/`` (written atomically, keyed by run_id),
and ``DIR/campaign.parquet`` is rebuilt from them as runs finish and at the end. Running the same
spec into the same DIR again resumes: finished runs are skipped, none is run or counted twice. A run
that raises is a row with status ``error`` (``invalid`` for a user error such as an out-of-range
sampled value); a diverged run is a row with its status. A worker that dies mid-run costs a retry
of the runs it had in flight (local pool: up to ``MAX_ATTEMPTS``; Dask: its own retries); a run
that keeps killing its worker becomes a row with status ``worker-died``.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from avctl.campaign.spec import CampaignSpec, RunSpec, load_campaign
from avctl.errors import AvctlError, ConfigError

if TYPE_CHECKING:
    from avctl.settings.run import RunConfig
    from avctl.sim.result import RunResult

MAX_ATTEMPTS = 3
TIMING_COLUMNS = (
    "wall_time_s",
    "real_time_factor",
    "mpc_step_median_us",
    "mpc_step_p99_us",
    "controller_step_mean_us",
    "plan_median_ms",
    "plan_p99_ms",
    "worker_wall_s",
    "worker_pid",
    "attempts",
)
"""Row columns that depend on the machine, not on the run (left out when comparing rows)."""


def _row(spec: RunSpec, status: str = "", error: str = "") -> dict[str, Any]:
    """A row's identity: run, seed, parameters and the command that replays it."""
    return {
        "run_id": spec.run_id,
        "seed": spec.seed,
        **{f"param.{k}": v for k, v in spec.params.items()},
        "status": status,
        "message": "",
        "error": error,
        "command": spec.command(),
        "spec_hash": spec.fingerprint,
    }


LABEL_METRICS = (
    "planner",
    "traffic",
    "traffic_fallback",
    "solution_invalid_reason",
    "solution_impossible",
    "solution_unjudgeable",
)
"""The metrics a row keeps as text: what planned, who drove the traffic, why not SUMO, and why the
solution is not valid."""


def _run_and_judge(spec: RunSpec) -> RunResult:
    """A CommonRoad file's run with its solution's verdict in its metrics, as ``avctl run FILE``
    makes them (:func:`avctl.runs.run_into`, into a scratch directory, without figures): every
    planning problem solved, the row the first's; the feasibility test on one core (the pool has
    the others)."""
    import tempfile

    from avctl.runs import run_into
    from avctl.settings.run import load_run_config

    cfg = load_run_config(spec.config, list(spec.overrides), spec.scenario, spec.controller, spec.seed)
    with tempfile.TemporaryDirectory() as tmp:
        return run_into(cfg, spec.scenario, Path(tmp), figures=False, verdict_processes=1)[0]


def execute(spec: RunSpec, trace_dir: str | None = None) -> dict[str, Any]:
    """Run one campaign run and return its row; never raises for the run's own failures."""
    from avctl.sim.loop import run

    t0 = time.perf_counter()
    row = _row(spec)
    try:
        if spec.verdict:
            result = _run_and_judge(spec)
        else:
            result = run(spec.scenario, spec.controller, spec.config, list(spec.overrides), spec.seed)
        row["status"], row["message"] = result.status, result.message
        for k, v in result.metrics.items():
            if k != "status" and isinstance(v, (int, float)):
                row[k] = float(v)  # booleans (goal_reached, ego_at_fault) as 1.0 / 0.0
            elif k in LABEL_METRICS and isinstance(v, str):
                row[k] = v
        if trace_dir is not None:
            result.save(Path(trace_dir) / f"run_{spec.run_id:06d}")
    except AvctlError as exc:
        row["status"], row["error"] = "invalid", str(exc)
    except Exception as exc:  # noqa: BLE001 - a run's crash is a row, never a lost campaign
        row["status"], row["error"] = "error", f"{type(exc).__name__}: {exc}"
    row["worker_wall_s"] = time.perf_counter() - t0
    row["worker_pid"] = os.getpid()
    return row


class RowStore:
    """The finished runs of a campaign directory, one JSON file each."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.rows_dir = directory / "rows"
        self.rows_dir.mkdir(parents=True, exist_ok=True)

    def path(self, run_id: int) -> Path:
        return self.rows_dir / f"run_{run_id:06d}.json"

    def done_ids(self) -> set[int]:
        return {int(p.stem.split("_")[1]) for p in self.rows_dir.glob("run_*.json")}

    def set_aside_stale(self, runs: list[RunSpec]) -> int:
        """Move the stored rows that no run of ``runs`` produced (another spec's parameters, or a
        run the spec no longer has) to ``rows/stale/``, so they are run again, not sold as new;
        returns how many."""
        current = {r.run_id: r.fingerprint for r in runs}
        stale = []
        for p in self.rows_dir.glob("run_*.json"):
            row = json.loads(p.read_text())
            if current.get(int(row["run_id"])) != row.get("spec_hash"):
                stale.append(p)
        if stale:
            aside = self.rows_dir / "stale"
            aside.mkdir(exist_ok=True)
            for p in stale:
                os.replace(p, aside / p.name)
        return len(stale)

    def write(self, row: dict[str, Any]) -> None:
        path = self.path(int(row["run_id"]))
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(row, default=float, allow_nan=True))
        os.replace(tmp, path)  # atomic: a row is there whole or not at all

    def frame(self) -> pd.DataFrame:
        rows = [json.loads(p.read_text()) for p in sorted(self.rows_dir.glob("run_*.json"))]
        df = pd.DataFrame(rows)
        return df.sort_values("run_id").reset_index(drop=True) if len(df) else df

    def consolidate(self) -> pd.DataFrame:
        df = self.frame()
        if len(df):
            tmp = self.directory / "campaign.parquet.tmp"
            df.to_parquet(tmp, index=False)
            os.replace(tmp, self.directory / "campaign.parquet")
        return df


def _mp_context(preload: tuple[str, ...] = ()) -> multiprocessing.context.BaseContext:
    # forkserver: workers fork from a clean server process that has avctl imported (fast, and no
    # fork of a process with threads running, such as the progress bar's).
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["avctl.sim.loop", "avctl.campaign.runner", *preload])
        return ctx
    return multiprocessing.get_context("spawn")


class LocalPool:
    """A process pool kept across :func:`run_local` calls, so that its workers start (and load
    the compiled kernels) once, not once a call: a tuner's generations are many short calls.
    A pool that breaks (a worker died or was stopped) is replaced at the next call."""

    def __init__(self, workers: int, preload: tuple[str, ...] = ()) -> None:
        self.workers, self.preload = workers, preload
        self._pool: ProcessPoolExecutor | None = None

    def executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=_mp_context(self.preload))
        return self._pool

    def discard(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def _executor(shared: LocalPool | None, workers: int, preload: tuple[str, ...]) -> Any:
    """The shared pool's executor, or a pool of this call's own, shut down when it ends."""
    if shared is not None:
        yield shared.executor()
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(preload)) as pool:
        yield pool


Task = Callable[[Any], dict[str, Any]]
"""What a worker does with one job: its row (a module-level function, or a partial of one: pickled)."""


def _died(spec: RunSpec, error: str) -> dict[str, Any]:
    return _row(spec, status="worker-died", error=error)


def run_local(
    runs: Iterable[Any],
    workers: int,
    on_row: Callable[[dict[str, Any]], None],
    trace_dir: str | None = None,
    stop_after: int | None = None,
    task: Task | None = None,
    died: Callable[[Any, str], dict[str, Any]] = _died,
    preload: tuple[str, ...] = (),
    max_attempts: int = MAX_ATTEMPTS,
    hang_after_s: float | None = None,
    hung: Callable[[Any, float], dict[str, Any]] | None = None,
    pool: LocalPool | None = None,
) -> None:
    """Run on a local process pool, at most ``workers`` runs in flight; survive dying workers.
    ``task`` does one run (default :func:`execute`, keeping traces in ``trace_dir``); the runs have a
    ``run_id``; ``died`` is the row of one that killed its worker ``max_attempts`` times; ``preload``:
    modules the workers import before their first run. With ``hang_after_s``, a run still going
    that long after it started is stopped with the pool's workers: its row is ``hung(run,
    seconds)``, and the others in flight run again (no attempt of theirs counted). A run is
    given up only after a death it had its worker to itself for: a worker that dies with several
    runs in flight makes each of them a suspect that runs alone from then on. ``pool``: a
    :class:`LocalPool` to run on (of ``workers`` workers), left open for the next call."""
    task = task or partial(execute, trace_dir=trace_dir)
    remaining = list(runs)
    attempts: dict[int, int] = {}
    suspects: set[int] = set()  # in flight with others when a worker died: each now runs alone
    finished = 0
    while remaining:
        with _executor(pool, workers, preload) as executor:
            in_flight: dict[Any, RunSpec] = {}
            started: dict[Any, float] = {}
            queue = sorted(remaining, key=lambda s: s.run_id not in suspects)  # suspects first
            stopped: set[int] = set()  # runs whose pool was stopped for another's hang
            try:
                while queue or in_flight:
                    while queue and len(in_flight) < workers and _may_start(queue[0], in_flight, suspects):
                        spec = queue.pop(0)
                        fut = executor.submit(task, spec)
                        in_flight[fut], started[fut] = spec, time.monotonic()
                    done, _ = wait(in_flight, timeout=_next_hang(started, hang_after_s), return_when=FIRST_COMPLETED)
                    if not done and hang_after_s is not None:
                        overdue = [f for f in in_flight if time.monotonic() - started[f] >= hang_after_s]
                        for fut in overdue:
                            spec, seconds = in_flight.pop(fut), time.monotonic() - started.pop(fut)
                            row = hung(spec, seconds) if hung else died(spec, f"stopped after {seconds:.0f} s")
                            on_row({**row, "attempts": 1})
                            remaining.remove(spec)
                        stopped = {s.run_id for s in in_flight.values()}
                        _stop_workers(executor)  # the others in flight: BrokenProcessPool below
                        continue
                    for fut in done:
                        spec = in_flight.pop(fut)
                        started.pop(fut, None)
                        try:
                            row = fut.result()
                        except BrokenProcessPool:
                            in_flight[fut] = spec  # unfinished: its attempt is counted below
                            raise
                        on_row({**row, "attempts": attempts.get(spec.run_id, 0) + 1})
                        remaining.remove(spec)
                        finished += 1
                        if stop_after is not None and finished >= stop_after:
                            raise KeyboardInterrupt  # a test's stand-in for Ctrl-C
            except BrokenProcessPool:
                if pool is not None:
                    pool.discard()
                lost = [spec for spec in in_flight.values() if spec.run_id not in stopped]
                for spec in lost:
                    attempts[spec.run_id] = attempts.get(spec.run_id, 0) + 1
                if len(lost) > 1:  # which one killed the worker is unknown: each now runs alone
                    suspects.update(spec.run_id for spec in lost)
                elif lost and attempts[lost[0].run_id] >= max_attempts:  # it died alone: its own
                    n = attempts[lost[0].run_id]
                    on_row(died(lost[0], f"the worker process died {n} times running this run") | {"attempts": n})
                    remaining.remove(lost[0])


def _may_start(spec: Any, in_flight: dict[Any, Any], suspects: set[int]) -> bool:
    """Whether ``spec`` may join the runs in flight: a suspect of a worker's death runs alone, so
    that a second death is its own and not a neighbour's."""
    if not in_flight:
        return True
    return spec.run_id not in suspects and not any(s.run_id in suspects for s in in_flight.values())


def _next_hang(started: dict[Any, float], hang_after_s: float | None) -> float | None:
    """How long until the earliest run in flight has run ``hang_after_s`` [s] (None: no limit)."""
    if hang_after_s is None or not started:
        return None
    return max(min(started.values()) + hang_after_s - time.monotonic(), 0.0) + 0.05


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes (the pool then breaks: what was in flight raises)."""
    for process in list(getattr(pool, "_processes", {}).values()):  # the executor's own table of them
        with contextlib.suppress(OSError):
            process.kill()


def run_dask(
    runs: Iterable[Any],
    scheduler: Any,
    on_row: Callable[[dict[str, Any]], None],
    trace_dir: str | None = None,
    task: Task | None = None,
    died: Callable[[Any, str], dict[str, Any]] = _died,
    one_thread: str = "",
) -> None:
    """Run on a Dask cluster: ``scheduler`` is an address (tcp://host:port) or a Client/cluster;
    ``task`` and ``died`` as for :func:`run_local`. ``one_thread``: why each worker must run one
    thread (SUMO: one simulation a process), checked before any run, or ""."""
    task = task or partial(execute, trace_dir=trace_dir)
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise ConfigError("--scheduler needs Dask: pip install 'avctl[dask]'") from None
    own = isinstance(scheduler, str)
    try:
        client = (
            Client(scheduler, timeout="20s")
            if own
            else (scheduler if isinstance(scheduler, Client) else Client(scheduler))
        )
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        if one_thread:
            _one_thread_a_worker(client, one_thread)
        by_key = {}
        for spec in runs:
            fut = client.submit(
                task,
                spec,
                key=f"avctl-run-{spec.run_id}-{getattr(spec, 'seed', 0)}",
                pure=False,
                retries=MAX_ATTEMPTS - 1,
            )
            by_key[fut.key] = (fut, spec)
        for fut in as_completed([f for f, _ in by_key.values()]):
            try:
                on_row(fut.result())
            except Exception as exc:  # noqa: BLE001 - a task Dask gave up on is still a row
                on_row(died(by_key[fut.key][1], f"{type(exc).__name__}: {exc}"))
    finally:
        if own:
            client.close()


SUMO_ONE_THREAD = "the runs co-simulate their traffic in SUMO, which holds one simulation a process"


def co_simulates(runs: Iterable[RunSpec]) -> bool:
    """Whether a run's overrides put its traffic in SUMO (``traffic.mode=sumo``, quoted or not)."""
    return any(o.replace(" ", "").replace('"', "") == "traffic.mode=sumo" for r in runs for o in r.overrides)


def _one_thread_a_worker(client: Any, why: str) -> None:
    """Raise ConfigError unless every worker of the cluster runs one thread (``why`` it must)."""
    workers = client.scheduler_info().get("workers", {})
    many = {info.get("name") or address: info.get("nthreads") for address, info in workers.items()
            if info.get("nthreads", 1) != 1}  # fmt: skip
    if many:
        name, n = next(iter(many.items()))
        raise ConfigError(
            f"--scheduler: {why}, so each Dask worker must run one thread (dask worker --nthreads 1); "
            f"worker {name} runs {n}" + (f" and {len(many) - 1} more have several" if len(many) > 1 else "")
        )


def run_campaign(
    spec: CampaignSpec,
    out: str | Path,
    workers: int | None = None,
    scheduler: Any = None,
    progress: bool = True,
    stop_after: int | None = None,
) -> pd.DataFrame:
    """Run (or resume) a campaign into ``out``; returns the table of all its finished runs."""
    out = Path(out)
    store = RowStore(out)
    runs = spec.runs()
    stale = store.set_aside_stale(runs)
    if stale:
        print(
            f"{spec.name}: {stale} stored rows ran other parameters than this spec's (it changed since); "
            f"moved to {store.rows_dir / 'stale'} and running them again",
            file=sys.stderr,
        )
    done = store.done_ids()
    pending = [r for r in runs if r.run_id not in done]
    sumo = ""
    if pending:
        name, first = _check_first_run(pending[0])
        if first.traffic.mode == "sumo" or co_simulates(pending):
            sumo = SUMO_ONE_THREAD
        if scheduler is None:  # the workers share this machine's kernel cache: fill it on two cores
            from avctl.sim.warmup import compile_first_run

            compile_first_run(name, first)
    (out / "spec.json").write_text(json.dumps({"source": spec.source, "name": spec.name, "runs": len(runs)}))
    trace_dir = str(out / "runs") if spec.traces else None
    counts = {"done": len(done), "failed": 0}
    last_write = [time.monotonic()]

    def on_row(row: dict[str, Any]) -> None:
        store.write(row)
        counts["done"] += 1
        counts["failed"] += row.get("status") != "ok"
        if time.monotonic() - last_write[0] > 5.0:
            store.consolidate()
            last_write[0] = time.monotonic()
        if bar is not None:
            bar.update(task, completed=counts["done"], failed=counts["failed"])

    bar = None
    try:
        if progress and pending:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            bar = Progress(
                TextColumn(f"[bold]{spec.name}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TextColumn("failed {task.fields[failed]}"),
                TimeRemainingColumn(),
            )
            task = bar.add_task("runs", total=len(runs), completed=len(done), failed=0)
            bar.start()
        if scheduler is not None:
            run_dask(pending, scheduler, on_row, trace_dir, one_thread=sumo)
        else:
            run_local(pending, workers or os.cpu_count() or 1, on_row, trace_dir, stop_after)
    finally:
        if bar is not None:
            bar.stop()
        store.consolidate()
    return store.frame()


def _check_first_run(spec: RunSpec) -> tuple[str, RunConfig]:
    """Resolve the first run's configuration and scenario, so a bad spec fails before any worker;
    returns the scenario's name and the configuration."""
    from avctl.settings.run import load_run_config
    from avctl.sim.loop import scenario_for

    cfg = load_run_config(spec.config, list(spec.overrides), spec.scenario, spec.controller, spec.seed)
    scenario_for(spec.scenario, cfg)
    return spec.scenario, cfg


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    """The rows without their machine-dependent columns, for comparing two executions."""
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns]).sort_values("run_id").reset_index(drop=True)


def run_campaign_command(spec_path: str, workers: int | None, scheduler: str | None, out: str | None) -> int:
    """``avctl campaign``."""
    spec = load_campaign(spec_path)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    directory = Path(out or f"runs/campaign-{spec.name}")
    df = run_campaign(spec, directory, workers, scheduler)
    ok = int((df["status"] == "ok").sum()) if len(df) else 0
    print(f"{spec.name}: {len(df)} of {spec.n_runs} runs finished, {ok} ok, {len(df) - ok} failed")
    print(f"wrote {directory}/campaign.parquet (one row a run); `avctl report {directory}` for the report")
    return 0 if len(df) == spec.n_runs else 1
