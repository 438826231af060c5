"""``avctl tune``'s command: the sets, the constraint and the outputs around :func:`tune`.

Writes into OUT: ``best.toml`` (``avctl run --config OUT/best.toml``), ``history.parquet`` (every
candidate on every case, training and test), ``report.md`` and ``summary.json`` (train and test
side by side, the defaults against the best), ``convergence.png``, ``worst_test.png`` and, with
several objectives, ``pareto.png``; and prints the table.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from avctl import strict_json
from avctl.errors import ConfigError
from avctl.tuning.cases import Case, load_cases, split_by_location
from avctl.tuning.objective import Objective, check_metrics, parse_objective
from avctl.tuning.space import Space, as_toml, parse_param
from avctl.tuning.tuner import Candidate, Evaluator, Tuning, judge, tune

MPC_CONTROLLERS = {"e-mpc": "enhanced", "mpc": "standard"}
DEFAULT_MIN_DAMPING = 0.5
"""The least damping ``avctl tune`` keeps an MPC's closed loop at when it tunes ``mpc.*``
(what the shipped weights hold: ``benchmarks/mpc_damping.py``)."""
TIMING = ("wall_time_s", "real_time_factor", "worker_wall_s", "worker_pid", "attempts", "run_id",
          "mpc_step_median_us", "mpc_step_p99_us", "controller_step_mean_us", "plan_median_ms", "plan_p99_ms",
          "verdict_s", "traffic_step_median_ms", "traffic_step_p99_ms", "traffic_convert_s")  # fmt: skip
"""Row columns that measure the machine, not the run: left out of the history's comparisons."""


@dataclass
class TuneRequest:
    train: str
    params: list[str]
    objectives: list[str]
    tests: list[str] = field(default_factory=list)
    controller: str | None = None
    config: str | None = None
    overrides: list[str] = field(default_factory=list)
    optimizer: str = "improved-pso"
    budget: int = 40
    population: int = 8
    seed: int = 0
    test_share: float = 0.5
    min_damping: float | None = None
    workers: int | None = None
    scheduler: Any = None


def _sets(req: TuneRequest) -> tuple[list[Case], dict[str, list[Case]]]:
    """The training cases and the named test sets."""
    train = load_cases(req.train, req.controller, req.overrides, req.seed)
    if req.tests:
        tests = {_set_name(t): load_cases(t, req.controller, req.overrides, req.seed) for t in req.tests}
        if len(tests) != len(req.tests):
            raise ConfigError("--test: two test sets of one name")
        return train, tests
    train, held = split_by_location(train, req.seed, req.test_share)
    return train, {"held out": held}


def _set_name(source: str) -> str:
    p = Path(source)
    return p.stem if p.suffix == ".toml" else p.name


def _defaults(space: Space, case: Case) -> dict[str, Any]:
    """The tuned settings' values in the first case's configuration (the defaults)."""
    from avctl.config import to_dict
    from avctl.settings.run import load_run_config

    s = case.spec
    cfg = to_dict(load_run_config(s.config, list(s.overrides), s.scenario, s.controller, s.seed))
    out = {}
    for p in space.params:
        node: Any = cfg
        for part in p.key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"--param {p.key}: no such setting (see `config.toml` of a run)")
            node = node[part]
        if not isinstance(node, (int, float)) or isinstance(node, bool):
            raise ConfigError(f"--param {p.key}: a numeric setting is needed, its value is {node!r}")
        out[p.key] = node
    return out


def _check_range(space: Space, case: Case) -> None:
    """Each range's ends must be values the setting accepts (a negative mass is refused here,
    before any run)."""
    from avctl.settings.run import load_run_config

    s = case.spec
    for p in space.params:
        for end in (0.0, 1.0):
            try:
                load_run_config(s.config, [*s.overrides, f"{p.key}={p.value(end)!r}"], s.scenario, s.controller, s.seed)
            except ConfigError as exc:
                raise ConfigError(f"--param {p.key}={p.low:g}:{p.high:g}: {str(exc).removeprefix('--set: ')}") from None


def _mpc_settings_of(case: Case, values: dict[str, Any]) -> tuple[Any, Any]:
    """The MPC's settings and nominal car of a candidate, in the case's configuration."""
    from avctl.control.lateral import bicycle_of, mpc_settings_for
    from avctl.settings.run import load_run_config

    s = case.spec
    extra = [f"{k}={v!r}" for k, v in values.items()]
    cfg = load_run_config(s.config, [*s.overrides, *extra], s.scenario, s.controller, s.seed)
    car = cfg.nominal.vehicle
    return mpc_settings_for(cfg.mpc, MPC_CONTROLLERS[s.controller], car, cfg.sim.sample_time_s), bicycle_of(car)


def damping_constraint(case: Case) -> Any:
    """The least damping of the MPC's closed loop for a candidate's settings, in the first case's
    configuration (:func:`avctl.control.damping.least_damping`, on the nominal car)."""
    from avctl.control.damping import least_damping

    return lambda values: least_damping(*_mpc_settings_of(case, values))[0]


def mismatch_radius_of(case: Case, values: dict[str, Any]) -> float:
    """The largest pole of the candidate's loop with the car's tyres 0.6-1.6x the model's and the
    estimate frozen (:func:`avctl.control.damping.mismatch_radius`): reported, not constrained."""
    from avctl.control.damping import mismatch_radius

    return mismatch_radius(*_mpc_settings_of(case, values))


def _min_damping(req: TuneRequest, space: Space, controller: str) -> float:
    if req.min_damping is not None:
        if not 0.0 <= req.min_damping < 1.0:
            raise ConfigError(f"--min-damping must be in [0, 1), got {req.min_damping}")
        if req.min_damping > 0 and controller not in MPC_CONTROLLERS:
            raise ConfigError(f"--min-damping: the damping is known for e-mpc and mpc, not {controller}")
        return req.min_damping
    tunes_mpc = any(p.key.startswith("mpc.") for p in space.params)
    return DEFAULT_MIN_DAMPING if tunes_mpc and controller in MPC_CONTROLLERS else 0.0


def run_tuning(req: TuneRequest, out: Path, progress: bool = True) -> dict[str, Any]:
    """Tune and write everything; return the summary."""
    space = Space(tuple(parse_param(p) for p in req.params))
    objectives = [parse_objective(o) for o in (req.objectives or ["lateral_max_abs_m@worst"])]
    train, tests = _sets(req)
    first = train[0]
    controllers = {c.spec.controller for c in train}
    min_damping = _min_damping(req, space, first.spec.controller if len(controllers) == 1 else "several")
    _check_range(space, first)
    if req.workers is not None and req.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {req.workers}")
    workers = req.workers or os.cpu_count() or 1
    t = Tuning(space, objectives, train, req.optimizer, req.budget, req.population, req.seed,
               damping_constraint(first) if min_damping > 0 else None, min_damping,
               _defaults(space, first))  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    _warm_up(first, req.scheduler)
    with (
        _Bar(progress, req.budget * len(train)) as bar,
        Evaluator(out, workers, req.scheduler, bar.advance) as evaluator,
    ):
        tune(t, evaluator, lambda g, tt: bar.note(g, tt), check=lambda rows: check_metrics(objectives, rows))
        best = t.best()
        chosen = _chosen(t, best)
        test_rows = {name: judge(evaluator, cases, chosen) for name, cases in tests.items()}
    summary = _summary(t, best, chosen, tests, test_rows, evaluator)
    if min_damping > 0:
        summary["defaults_mismatch_radius"] = mismatch_radius_of(first, t.candidates[0].values)
        summary["best_mismatch_radius"] = mismatch_radius_of(first, best.values)
    write_outputs(t, best, chosen, tests, test_rows, summary, req, out)
    return summary


def _chosen(t: Tuning, best: Candidate) -> list[Candidate]:
    """The candidates judged on the test sets: the defaults, the best, and a front's members."""
    picked = {0: t.candidates[0], best.index: best}
    if len(t.objectives) > 1:
        picked.update({c.index: c for c in t.front()})
    return list(picked.values())


def _warm_up(case: Case, scheduler: Any) -> None:
    """Fill the compiled kernels' cache on two cores before the pool's workers need it."""
    if scheduler is not None:
        return
    from avctl.settings.run import load_run_config
    from avctl.sim.warmup import compile_first_run

    s = case.spec
    compile_first_run(s.scenario, load_run_config(s.config, list(s.overrides), s.scenario, s.controller, s.seed))


class _Bar:
    """A progress bar of the runs (cached runs never counted), the best so far beside it."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled, self.total = enabled, total

    def __enter__(self) -> _Bar:
        if self.enabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("[bold]tune"), BarColumn(), TextColumn("{task.completed} runs"),
                                TextColumn("gen {task.fields[gen]}"), TextColumn("best {task.fields[best]}"),
                                TimeRemainingColumn(), transient=True)  # fmt: skip
            self.task = self.bar.add_task("runs", total=self.total, gen=0, best="-")
            self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.bar.stop()

    def advance(self, n: int) -> None:
        if self.enabled:
            self.bar.advance(self.task, n)

    def note(self, generation: int, t: Tuning) -> None:
        if self.enabled:
            best = t.best().scores
            self.bar.update(self.task, gen=generation + 1, best=" ".join(f"{s:.4g}" for s in best))


def _side(objectives: list[Objective], rows: list[dict[str, Any]], defaults: list[dict[str, Any]]) -> dict[str, Any]:
    """A set's figures for one candidate: each objective, each term, the runs failed (``defaults``:
    the defaults' rows of the set)."""
    out: dict[str, Any] = {"cases": len(rows), "failed_runs": sum(r.get("status") != "ok" for r in rows)}
    for o in objectives:
        out[f"objective: {o.text}"] = o.score(rows, defaults)
        if len(o.terms) > 1:
            out.update(o.breakdown(rows, defaults))
    if any("solution_valid" in r for r in rows):
        out["solutions_valid"] = int(sum(r.get("solution_valid") == 1.0 for r in rows))
    return out


def _summary(t: Tuning, best: Candidate, chosen: list[Candidate], tests: dict[str, list[Case]],
             test_rows: dict[str, list[list[dict[str, Any]]]], ev: Evaluator) -> dict[str, Any]:  # fmt: skip
    by = {c.index: i for i, c in enumerate(chosen)}
    sets: dict[str, Any] = {"train": {"defaults": _side(t.objectives, t.rows[0], t.rows[0]),
                                      "best": _side(t.objectives, t.rows[best.index], t.rows[0])}}  # fmt: skip
    for name, rows in test_rows.items():
        base = rows[by[0]]
        sets[f"test: {name}"] = {"defaults": _side(t.objectives, base, base),
                                 "best": _side(t.objectives, rows[by[best.index]], base)}  # fmt: skip
    return {
        "optimizer": t.optimizer,
        "seed": t.seed,
        "budget": t.budget,
        "population": t.population,
        "candidates": len(t.candidates) - 1,
        "infeasible": sum(not c.feasible for c in t.candidates),
        "min_damping": t.min_damping,
        "train_cases": len(t.train),
        "test_cases": {name: len(cases) for name, cases in tests.items()},
        "runs": ev.runs_done,
        "runs_from_cache": ev.runs_cached,
        "defaults": t.candidates[0].values,
        "best": best.values,
        "best_candidate": best.index,
        "best_damping": best.damping,
        "defaults_damping": t.candidates[0].damping,
        "sets": sets,
        "front": [{"candidate": c.index, "values": c.values, "scores": c.scores} for c in t.front()]
        if len(t.objectives) > 1
        else [],
    }


def history_frame(t: Tuning, chosen: list[Candidate], tests: dict[str, list[Case]],
                  test_rows: dict[str, list[list[dict[str, Any]]]]) -> pd.DataFrame:  # fmt: skip
    """One row a candidate and case: the training runs of every candidate, the test runs of the
    judged ones (an infeasible candidate: one row, with its damping and no run)."""
    records = []

    def add(c: Candidate, set_name: str, case: Case | None, row: dict[str, Any]) -> None:
        metrics = {k: v for k, v in row.items() if k not in TIMING and not k.startswith("param.")}
        rec = {"candidate": c.index, "generation": c.generation, "set": set_name,
               "case": case.name if case else "", "location": case.location if case else "",
               **{f"param.{k}": v for k, v in c.values.items()},
               **{f"objective_{i}": s for i, s in enumerate(c.scores)},
               "damping": c.damping, "feasible": c.feasible, **metrics}  # fmt: skip
        records.append(rec)

    for c in t.candidates:
        if c.index not in t.rows:
            add(c, "train", None, {"status": "infeasible"})
            continue
        for case, row in zip(t.train, t.rows[c.index], strict=True):
            add(c, "train", case, row)
    for name, rows in test_rows.items():
        for c, runs in zip(chosen, rows, strict=True):
            for case, row in zip(tests[name], runs, strict=True):
                add(c, f"test: {name}", case, row)
    df = pd.DataFrame.from_records(records)
    for col in df.columns:
        if df[col].dtype == object and col not in ("set", "case", "location"):
            df[col] = df[col].map(lambda v: v if v is None or isinstance(v, str) else str(v))
    return df


def write_outputs(t: Tuning, best: Candidate, chosen: list[Candidate], tests: dict[str, list[Case]],
                  test_rows: dict[str, list[list[dict[str, Any]]]], summary: dict[str, Any], req: TuneRequest,
                  out: Path) -> None:  # fmt: skip
    controller = t.train[0].spec.controller
    header = (
        f"# avctl tune: {len(t.space.params)} settings of {controller}, {t.optimizer}, seed {t.seed}, "
        f"{summary['candidates']} candidates on {len(t.train)} training cases ({req.train}).\n"
        f"# Objective{'s' if len(t.objectives) > 1 else ''}: {'; '.join(o.text for o in t.objectives)}\n"
        + "".join(f"# tuned with --set {o}\n" for o in req.overrides)
        + f"# Use: avctl run SCENARIO --config best.toml{' (with the same --set)' if req.overrides else ''}\n"
    )
    values: dict[str, Any] = {"run.controller": controller} if ":" not in controller else {}
    values.update(best.values)
    (out / "best.toml").write_text(as_toml(values, header))
    history_frame(t, chosen, tests, test_rows).to_parquet(out / "history.parquet", index=False)
    (out / "summary.json").write_text(strict_json.dumps(summary, indent=2))
    (out / "report.md").write_text(report_markdown(summary, t))
    convergence_figure(t, out / "convergence.png")
    if len(t.objectives) > 1:
        pareto_figure(t, out / "pareto.png")
    if test_rows:
        name = next(iter(test_rows))
        worst_cases_figure(t, chosen, best, tests[name], test_rows[name], out / "worst_test.png", name)


def table_rows(summary: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The terminal's table: each figure of each set, the defaults against the best."""
    sets = summary["sets"]
    header = ["figure"]
    for name in sets:
        header += [f"{name}: defaults", f"{name}: tuned", "change"]
    keys = list(next(iter(sets.values()))["defaults"])
    body = []
    for key in keys:
        row = [_unit_label(key)]
        for side in sets.values():
            a, b = side["defaults"].get(key), side["best"].get(key)
            row += [_fmt(a), _fmt(b), _change(a, b)]
        body.append(row)
    return header, body


UNITS = {"_m2": "m^2", "_mps2": "(m/s)^2", "_m": "m", "_mps3": "m/s^3", "_rad2": "rad^2", "_deg": "deg",
         "_wh": "Wh", "_wh_per_km": "Wh/km", "_s": "s", "_rad_s": "rad/s"}  # fmt: skip
"""Metric suffixes and their units (docs/results.md's naming)."""


def _unit_label(key: str) -> str:
    if key.startswith("objective:") and "+" in key:
        return key
    if "@ratio" in key:
        return f"{key} [-]"
    metric = key.split("@")[0].split("*")[-1].removeprefix("objective: ")
    for suffix, unit in sorted(UNITS.items(), key=lambda kv: -len(kv[0])):
        if metric.endswith(suffix):
            return f"{key} [{unit}]"
    return key


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _change(a: Any, b: Any) -> str:
    if (
        isinstance(a, int)
        or not isinstance(a, (int, float))
        or not isinstance(b, (int, float))
        or not a
        or math.isnan(a)
        or math.isnan(b)
    ):
        return ""
    return f"{100.0 * (b - a) / abs(a):+.1f} %"


def report_markdown(summary: dict[str, Any], t: Tuning) -> str:
    header, body = table_rows(summary)
    lines = [
        "# Tuning report",
        "",
        f"{t.optimizer}, seed {t.seed}: {summary['candidates']} candidates ({summary['infeasible']} broke the "
        f"damping constraint, >= {t.min_damping:g}), {summary['train_cases']} training cases, test sets "
        + ", ".join(f"{k} ({v} cases)" for k, v in summary["test_cases"].items())
        + f". Runs: {summary['runs']} now, {summary['runs_from_cache']} from the cache.",
        "",
        *_stability_lines(summary),
        "| setting | defaults | tuned |",
        "|---|---|---|",
        *[f"| `{k}` | {_fmt(summary['defaults'][k])} | {_fmt(v)} |" for k, v in summary["best"].items()],
        "",
        "Train and test, the defaults against the tuned settings (a failed run scores the metric's worst value):",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *["| " + " | ".join(r) + " |" for r in body],
        "",
        "![convergence](convergence.png)",
    ]
    if summary["test_cases"]:
        lines += ["", "![the worst test cases](worst_test.png)"]
    if summary["front"]:
        lines += ["", f"The front: {len(summary['front'])} candidates.", "", "![front](pareto.png)"]
    return "\n".join(lines) + "\n"


def _stability_lines(summary: dict[str, Any]) -> list[str]:
    """The MPC's loop, the defaults against the best: the damping kept, the mismatch reported."""
    if "best_mismatch_radius" not in summary:
        return []
    return [
        f"The closed loop's least damping (kept >= {summary['min_damping']:g}): defaults "
        f"{summary['defaults_damping']:.3f}, tuned {summary['best_damping']:.3f}. Its largest pole with the "
        f"car's tyres 0.6-1.6x the model's and the estimate frozen (< 1: stable; reported, not kept): "
        f"defaults {summary['defaults_mismatch_radius']:.3f}, tuned {summary['best_mismatch_radius']:.3f}.",
        "",
    ]


def convergence_figure(t: Tuning, path: Path) -> None:
    from matplotlib.ticker import MaxNLocator

    from avctl.report.canvas import subplots

    fig, axes = subplots(1, len(t.objectives), figsize=(7 * len(t.objectives), 4), squeeze=False)
    gens = sorted({c.generation for c in t.candidates if c.generation >= 0})
    for i, (ax, o) in enumerate(zip(axes[0], t.objectives, strict=True)):
        best, mean = [], []
        running = t.candidates[0].scores[i]
        for g in gens:
            scores = [c.scores[i] for c in t.candidates if c.generation == g and c.feasible]
            running = min([running, *scores])
            best.append(running)
            mean.append(np.median(scores) if scores else np.nan)
        ax.plot(gens, best, "o-", label="best so far")
        ax.plot(gens, mean, ".--", label="generation's median (feasible)")
        ax.axhline(t.candidates[0].scores[i], color="k", lw=0.8, ls=":", label="defaults")
        ax.set_xlabel("generation")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(o.text)
        ax.set_title(f"{t.optimizer}: training objective")
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def pareto_figure(t: Tuning, path: Path) -> None:
    from avctl.report.canvas import subplots

    fig, ax = subplots(figsize=(7, 5))
    feasible = np.array([c.scores[:2] for c in t.candidates[1:] if c.feasible])
    front = np.array(sorted(c.scores[:2] for c in t.front()))
    if feasible.size:
        ax.scatter(feasible[:, 0], feasible[:, 1], s=12, c="0.7", label="candidates")
    ax.plot(front[:, 0], front[:, 1], "o-", label="front")
    d = t.candidates[0].scores
    ax.scatter([d[0]], [d[1]], marker="*", s=160, edgecolor="k", facecolor="w", label="defaults")
    ax.set_xlabel(t.objectives[0].text)
    ax.set_ylabel(t.objectives[1].text)
    ax.set_title("training objectives: the non-dominated candidates")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def worst_cases_figure(t: Tuning, chosen: list[Candidate], best: Candidate, cases: list[Case],
                       rows: list[list[dict[str, Any]]], path: Path, name: str, n: int = 10) -> None:  # fmt: skip
    """The test cases where the first objective's first metric is worst for the tuned settings,
    beside the defaults' values."""
    from avctl.report.canvas import subplots

    o = t.objectives[0]
    metric = o.metrics[0]
    by = {c.index: i for i, c in enumerate(chosen)}
    tuned, base = o.values(rows[by[best.index]], metric), o.values(rows[by[0]], metric)
    worst = o.worst.get(metric, math.inf)
    both_failed = (tuned >= worst) & (base >= worst)  # failed or invalid either way: nothing to compare
    order = [i for i in np.argsort(-tuned) if not both_failed[i]][:n]
    fig, ax = subplots(figsize=(8, 0.45 * len(order) + 1.5))
    y = np.arange(len(order))
    ax.barh(y - 0.2, base[order], 0.4, label="defaults")
    ax.barh(y + 0.2, tuned[order], 0.4, label="tuned")
    ax.set_yticks(y, [cases[i].name for i in order], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel(_unit_label(metric))
    left_out = f" ({int(both_failed.sum())} failed with both, left out)" if both_failed.any() else ""
    ax.set_title(f"{name}: the worst test cases, tuned{left_out}", fontsize=10)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
