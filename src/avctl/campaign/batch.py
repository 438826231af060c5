"""Many scenario files, one command: ``avctl run a.xml b.xml ...`` or ``avctl run DIR``.

Each file runs as ``avctl run FILE`` would (:func:`avctl.runs.run_into`: every planning problem,
the solution and CommonRoad's verdict, the figures unless ``--no-figures``) into ``OUT/NAME/``, on a
local process pool (:func:`avctl.campaign.runner.run_local`: warm workers, so that a file pays
for its run and not for the imports; the verdict's feasibility test on the cores a worker has) or
a Dask cluster (:func:`~avctl.campaign.runner.run_dask`). ``OUT/summary.json`` and the terminal
table report each file (:data:`ROW_KEYS`) and the total.

It resumes: a file whose outputs are complete (``OUT/NAME/done.json``, written last, with the
fingerprint of the file's bytes and of the settings it ran with) is skipped, its row read back;
``--force`` runs it again. A file that fails to load is a row with status ``invalid`` (a user
error, one line) or ``error``; it is tried again on the next run.

No file stops a batch: each has a wall-clock limit for its runs and its verdict together
(``--file-timeout``): a run still going then ends with status ``timeout`` (its trace kept), a
verdict still going is stopped and ``unjudgeable``, and the file's row says ``timeout`` (tried
again on a later run only with a longer limit); a file whose worker hangs past the limit and a
margin is stopped with its worker. A file whose worker dies is tried at most twice, then it is a
row with status ``worker-died``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from avctl import strict_json
from avctl.errors import AvctlError, ConfigError
from avctl.road.commonroad.interactive import folder_of, interactive_overrides, is_interactive, scenario_in

if TYPE_CHECKING:
    from avctl.sim.result import RunResult

SUFFIXES = (".xml", ".pb", ".toml")
"""Scenario files a folder's batch takes (CommonRoad files and scenario TOML files)."""
ROW_KEYS = (
    "file", "directory", "status", "error", "planning_problems", "solution_valid", "solution_impossible",
    "solution_unjudgeable", "goals_reached", "collisions", "collisions_ego_at_fault", "solution_cost",
    "solution_cost_function", "cost_tr1", "rank", "sim_time_s", "loop_wall_s", "verdict_s", "wall_s", "resumed",
)  # fmt: skip
"""A file's row in ``summary.json`` (docs/results.md)."""
DONE = "done.json"
PRELOAD = ("avctl.campaign.batch", "avctl.runs", "avctl.road.commonroad", "avctl.report.commonroad_verdict")
MAX_ATTEMPTS = 2
"""A file whose worker dies is tried this often."""
HANG_MARGIN_S = 60.0
"""A file still running this long past its time limit (a hang in native code, which the run's own
limit cannot stop) is stopped with its worker [s]."""


@dataclass(frozen=True)
class FileRun:
    """One file of a batch: what it runs with, where its outputs go."""

    run_id: int
    scenario: str
    out: str
    config: str | None
    overrides: tuple[str, ...]
    controller: str | None
    seed: int | None
    figures: bool
    animate: bool
    verdict_processes: int
    fingerprint: str
    time_limit_s: float | None = None
    """The wall time the file's runs and its verdict have together [s] (None: no limit)."""


def scenario_files(paths: list[str]) -> list[Path]:
    """The files of ``paths``: files as given, a folder's scenario files (:data:`SUFFIXES`, sorted)."""
    files: list[Path] = []
    for given in paths:
        p = Path(given)
        if is_interactive(p):
            files.append(scenario_in(p))
        elif p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix in SUFFIXES and f.is_file())
            found += [scenario_in(d) for d in sorted(p.iterdir()) if is_interactive(d)]
            if not found:
                raise ConfigError(f"{p}: no scenario files (*.xml, *.pb, *.toml) or competition folders in this folder")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise ConfigError(f"{p}: no such file or folder")
    return list(dict.fromkeys(files))


def file_names(files: list[Path]) -> list[str]:
    """A directory name for each file: its stem, numbered where two files share one."""
    seen: dict[str, int] = {}
    out = []
    for f in files:
        stem = folder.name if (folder := folder_of(f)) is not None else f.stem
        seen[stem] = seen.get(stem, 0) + 1
        out.append(stem if seen[stem] == 1 else f"{stem}-{seen[stem]}")
    return out


def fingerprint(file: Path, settings: dict[str, Any]) -> str:
    """What a file's outputs depend on: its bytes, the settings it ran with (and the config file's bytes)."""
    h = hashlib.sha256(file.read_bytes())
    if (folder := folder_of(file)) is not None:  # a competition folder: its network, routes, settings too
        for f in sorted(folder.iterdir()):
            if f.is_file():
                h.update(f.name.encode() + f.read_bytes())
    if settings.get("config"):
        h.update(Path(settings["config"]).read_bytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:16]


def run_file(job: FileRun) -> dict[str, Any]:
    """Run one file of a batch (in a worker) and return its row; never raises for the file's own failures."""
    from avctl.runs import run_into
    from avctl.settings.run import load_run_config

    t0 = time.perf_counter()
    row = _row(job)
    try:
        cfg = load_run_config(job.config, list(job.overrides), job.scenario, job.controller, job.seed)
        results = run_into(cfg, job.scenario, Path(job.out), job.figures, job.animate, job.verdict_processes,
                           job.time_limit_s)  # fmt: skip
        row.update(outcome(results))
    except AvctlError as exc:
        row["status"], row["error"] = "invalid", str(exc)
    except Exception as exc:  # noqa: BLE001 - a file's crash is a row, never a lost batch
        row["status"], row["error"] = "error", f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    if row["status"] not in ("invalid", "error"):
        _write_done(Path(job.out), {"fingerprint": job.fingerprint, "row": row, "time_limit_s": job.time_limit_s})
    return row


def outcome(results: list[RunResult]) -> dict[str, Any]:
    """A file's row from its runs (one a planning problem): the file's status is the first run's
    that is not ok; its solution's verdict; goals and collisions counted; times summed."""
    first = results[0].metrics
    status = next((r.status for r in results if r.status != "ok"), "ok")
    out: dict[str, Any] = {
        "status": "timeout" if first.get("verdict_timed_out") else status,
        "planning_problems": len(results),
        "goals_reached": sum(bool(r.metrics.get("goal_reached")) for r in results),
        "collisions": sum(r.status == "collision" for r in results),
        "collisions_ego_at_fault": sum(bool(r.metrics.get("ego_at_fault")) for r in results),
        "sim_time_s": _total(r.metrics.get("sim_time_s") for r in results),
        "loop_wall_s": _total(r.metrics.get("wall_time_s") for r in results),
    }
    for key in ("solution_valid", "solution_impossible", "solution_unjudgeable", "solution_cost",
                "solution_cost_function", "cost_tr1", "verdict_s"):  # fmt: skip
        value = first.get(key)
        out[key] = None if isinstance(value, float) and not math.isfinite(value) else value
    return out


def _total(values: Any) -> float:
    """The sum of the finite numbers among ``values`` (a run that ended at its first step has no
    loop time: NaN)."""
    return sum(float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v))


def _write_done(directory: Path, record: dict[str, Any]) -> None:
    tmp = directory / (DONE + ".tmp")
    tmp.write_text(strict_json.dumps(record, indent=1, default=str) + "\n")
    os.replace(tmp, directory / DONE)  # atomic: complete or not there


def _done_row(directory: Path, fingerprint: str, time_limit_s: float | None = None) -> dict[str, Any] | None:
    """The row of a file whose outputs are complete for this fingerprint, or None; a file that ran
    out of time counts as done only for a time limit no longer than the one it had."""
    try:
        record = json.loads((directory / DONE).read_text())
    except (OSError, ValueError):
        return None
    if record.get("fingerprint") != fingerprint or not (directory / "metrics.json").is_file():
        return None
    if record["row"].get("status") == "timeout" and _longer(time_limit_s, record.get("time_limit_s")):
        return None
    return {**record["row"], "resumed": True}


def _longer(limit: float | None, than: float | None) -> bool:
    """Whether time limit ``limit`` is longer than ``than`` (None: no limit)."""
    return than is not None and (limit is None or limit > than)


def _row(job: FileRun, status: str = "", error: str = "") -> dict[str, Any]:
    """A file's row before it ran: which file, where, and how it ended when it did not run."""
    return {"run_id": job.run_id, "file": job.scenario, "directory": Path(job.out).name, "status": status,
            "error": error, "resumed": False}  # fmt: skip


def _died(job: FileRun, error: str) -> dict[str, Any]:
    return _row(job, "worker-died", error)


def _hung(job: FileRun, seconds: float) -> dict[str, Any]:
    why = f"still running {seconds:.0f} s after it started (its limit: {job.time_limit_s:g} s): stopped with its worker"
    return _row(job, "timeout", why)


def plan_batch(paths: list[str], out: Path, settings: dict[str, Any], verdict_processes: int,
               time_limit_s: float | None = None) -> list[FileRun]:  # fmt: skip
    """The batch's jobs, one a file (``settings``: config, overrides, controller, seed, figures,
    animate; ``time_limit_s``: each file's, its runs and verdict together)."""
    files = scenario_files(paths)
    return [
        FileRun(i, str(f), str(out / name), settings["config"], overrides_of(f, settings["overrides"]),
                settings["controller"], settings["seed"], settings["figures"], settings["animate"], verdict_processes,
                fingerprint(f, settings), time_limit_s)
        for i, (f, name) in enumerate(zip(files, file_names(files), strict=True))
    ]  # fmt: skip


def overrides_of(file: Path, overrides: list[str]) -> tuple[str, ...]:
    """A file's overrides: a competition folder's own (SUMO's traffic, its benchmark), then the user's."""
    folder = folder_of(file)
    return tuple(interactive_overrides(folder, overrides) if folder is not None else overrides)


def run_batch(
    jobs: list[FileRun], out: Path, workers: int, scheduler: Any = None, force: bool = False, sumo: bool = False
) -> dict[str, Any]:
    """Run (or resume) the jobs; write and return the summary (``summary.json``)."""
    from avctl.campaign.runner import SUMO_ONE_THREAD, run_dask, run_local

    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[int, dict[str, Any]] = {}
    pending = []
    for job in jobs:
        done = None if force else _done_row(Path(job.out), job.fingerprint, job.time_limit_s)
        if done is not None:
            rows[job.run_id] = {**done, "run_id": job.run_id}
        else:
            pending.append(job)
    if pending and scheduler is None:
        _warm_up(pending[0])

    def on_row(row: dict[str, Any]) -> None:
        rows[int(row["run_id"])] = row

    # The longest first, so that it does not start last and leave the other workers idle at the end.
    pending.sort(key=lambda job: _expected_work(Path(job.scenario)), reverse=True)
    if scheduler is not None:
        run_dask(pending, scheduler, on_row, task=run_file, died=_died, one_thread=SUMO_ONE_THREAD if sumo else "")
    elif pending:
        limit = max((j.time_limit_s or 0.0 for j in pending), default=0.0)
        run_local(pending, min(workers, len(pending)), on_row, task=run_file, died=_died, preload=PRELOAD,
                  max_attempts=MAX_ATTEMPTS, hang_after_s=limit + HANG_MARGIN_S if limit else None,
                  hung=_hung)  # fmt: skip
    summary = summarise([rows[j.run_id] for j in jobs if j.run_id in rows], workers, time.perf_counter() - t0)
    tmp = out / "summary.json.tmp"
    tmp.write_text(strict_json.dumps(summary, indent=2, default=str) + "\n")
    os.replace(tmp, out / "summary.json")
    return summary


def _expected_work(file: Path) -> tuple[int, int]:
    """What a file asks of a worker, to order by: its planning problems (each a run of its own;
    counted in an XML file's text), then its size (its road users and lanelets)."""
    data = file.read_bytes()
    return max(1, data.count(b"<planningProblem ")) if file.suffix == ".xml" else 1, len(data)


def _warm_up(job: FileRun) -> None:
    """Compile the first run's kernels before the workers start, so that they share the cache."""
    from avctl.settings.run import load_run_config
    from avctl.sim.warmup import compile_first_run

    try:
        compile_first_run(job.scenario, load_run_config(job.config, list(job.overrides), job.scenario,
                                                         job.controller, job.seed))  # fmt: skip
    except AvctlError:
        pass  # the file's own row says what is wrong with it


def summarise(rows: list[dict[str, Any]], workers: int, wall_s: float) -> dict[str, Any]:
    """``summary.json``: each file's row (:data:`ROW_KEYS`) and the totals."""
    files = [{k: row.get(k) for k in ROW_KEYS} for row in rows]
    ranking = rank_by_cost(files)
    judged = [r for r in files if r["solution_valid"] is not None]
    unjudgeable = [r for r in files if r["solution_unjudgeable"]]
    costs = sorted(r["solution_cost"] for r in judged if r["solution_valid"] and r["solution_cost"] is not None)
    total = {
        "files": len(files),
        "ok": sum(r["status"] == "ok" for r in files),
        "failed": [r["file"] for r in files if r["status"] in ("invalid", "error", "worker-died")],
        "timeouts": [r["file"] for r in files if r["status"] == "timeout"],
        "solutions_valid": sum(bool(r["solution_valid"]) for r in judged),
        "solutions_judged": len(judged),
        "solutions_unjudgeable": len(unjudgeable),
        "solutions_impossible": sum(bool(r["solution_impossible"]) for r in judged),
        "goals_reached": sum(r["goals_reached"] or 0 for r in files),
        "planning_problems": sum(r["planning_problems"] or 0 for r in files),
        "collisions": sum(r["collisions"] or 0 for r in files),
        "collisions_ego_at_fault": sum(r["collisions_ego_at_fault"] or 0 for r in files),
        "solution_cost_median_valid": costs[len(costs) // 2] if costs else None,
        "sim_time_s": sum(r["sim_time_s"] or 0.0 for r in files),
        "loop_wall_s": sum(r["loop_wall_s"] or 0.0 for r in files),
        "verdict_s": sum(r["verdict_s"] or 0.0 for r in files),
        "files_wall_s": sum(r["wall_s"] or 0.0 for r in files if not r["resumed"]),
        "resumed": sum(bool(r["resumed"]) for r in files),
        "workers": workers,
        "wall_s": wall_s,
    }
    return {"files": files, "ranking": ranking, "total": total}


def rank_by_cost(files: list[dict[str, Any]]) -> list[str]:
    """The valid solutions' directories from the lowest declared cost up, as the CommonRoad
    competition ranks them (ties in the order given); sets each row's ``rank`` (1 the best; None
    for a file without a valid, costed solution)."""
    costed = [r for r in files if r.get("solution_valid") and r.get("solution_cost") is not None]
    ranked = sorted(costed, key=lambda r: r["solution_cost"])  # stable: ties keep the order given
    for r in files:
        r["rank"] = None
    for i, r in enumerate(ranked, 1):
        r["rank"] = i
    return [r["directory"] for r in ranked]


def table_rows(summary: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The terminal table: a row a file, the valid solutions first from the lowest cost up (their
    rank), the rest in the order given; then the total."""
    from avctl.report.tables import fmt

    header = ["rank", "file", "status", "valid", "impossible", "goals", "collisions (at fault)", "cost", "sim [s]",
              "wall [s]"]  # fmt: skip
    body = []
    by_rank = sorted(summary["files"], key=lambda r: (r.get("rank") is None, r.get("rank") or 0))
    for r in by_rank:
        valid = "-" if r["solution_valid"] is None else ("yes" if r["solution_valid"] else "no")
        valid = "not judged" if r["solution_unjudgeable"] else valid
        wall = fmt(r["wall_s"]) + (" (resumed)" if r["resumed"] else "")
        cost = fmt(r["solution_cost"]) + (f" {r['solution_cost_function']}" if r.get("solution_cost_function") else "")
        goals = f"{r['goals_reached'] or 0}/{r['planning_problems'] or 0}"
        body.append([str(r.get("rank") or ""), r["directory"], r["status"], valid,
                     "yes" if r["solution_impossible"] else "", goals,
                     f"{r['collisions'] or 0} ({r['collisions_ego_at_fault'] or 0})", cost,
                     fmt(r["sim_time_s"]), wall])  # fmt: skip
    t = summary["total"]
    body.append(["", f"total: {t['files']} files", f"{t['ok']} ok", f"{t['solutions_valid']}/{t['solutions_judged']}",
                 str(t["solutions_impossible"]), f"{t['goals_reached']}/{t['planning_problems']}",
                 f"{t['collisions']} ({t['collisions_ego_at_fault']})", fmt(t["solution_cost_median_valid"]),
                 fmt(t["sim_time_s"]), fmt(t["wall_s"])])  # fmt: skip
    return header, body


def settings_of(config: str | None, overrides: list[str], controller: str | None, seed: int | None, figures: bool,
                animate: bool) -> dict[str, Any]:  # fmt: skip
    """The settings a batch's files run with (what their fingerprint holds)."""
    return {"config": config, "overrides": list(overrides), "controller": controller, "seed": seed,
            "figures": figures, "animate": animate}  # fmt: skip


__all__ = ["FileRun", "plan_batch", "run_batch", "run_file", "scenario_files", "settings_of", "table_rows"]
