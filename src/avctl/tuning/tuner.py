"""``avctl tune``: any controller's settings, tuned across a set of cases, judged on held-out ones.

Each generation's candidates are run on every training case as one batch of the campaign runner
(:func:`avctl.campaign.runner.run_local`, or :func:`~avctl.campaign.runner.run_dask` with a
scheduler), each run's row kept under ``OUT/cache/`` by the hash of its candidate and case
(:attr:`avctl.campaign.spec.RunSpec.fingerprint`): a tuning stopped and started again runs only
what it had not, and, its optimisers seeded, arrives at the same result. A candidate that breaks
a constraint (an MPC's closed loop damped less than ``min_damping``) is scored without running:
:data:`INFEASIBLE` plus how far it is off. The defaults are candidate 0: they calibrate the
objectives' failed-run values (:mod:`avctl.tuning.objective`) and stand beside the best on every
set.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from avctl.campaign.runner import SUMO_ONE_THREAD, LocalPool, co_simulates, run_dask, run_local
from avctl.campaign.spec import RunSpec
from avctl.errors import ConfigError
from avctl.tuning.cases import Case
from avctl.tuning.objective import Objective
from avctl.tuning.space import Space

OPTIMIZERS = ("improved-pso", "pso", "cma", "nsga2")
HANG_AFTER_S = 600.0
"""A run still going after this long [s] is stopped, and scores as failed (``avctl run FOLDER``'s
``--file-timeout`` default: no run of a built-in scenario or of the corpus comes near it)."""
INFEASIBLE = 1e6
"""The score of a candidate that breaks a constraint (plus its shortfall): worse than any run."""


@dataclass
class Candidate:
    index: int
    generation: int
    values: dict[str, Any]
    """The tuned settings (the defaults' own values for candidate 0)."""
    overrides: tuple[str, ...]
    scores: list[float] = field(default_factory=list)
    """One per objective, on the training set."""
    damping: float = math.nan
    feasible: bool = True


class Evaluator:
    """Runs candidates on cases through the campaign runner, with a cache keyed by run."""

    def __init__(self, out: Path, workers: int, scheduler: Any = None, progress: Callable[[int], None] | None = None):
        self.cache = out / "cache"
        self.cache.mkdir(parents=True, exist_ok=True)
        self.workers, self.scheduler, self.progress = workers, scheduler, progress
        self.pool = LocalPool(workers) if scheduler is None else None
        """One pool for every generation: its workers start once (close() ends it)."""
        self._next_id = 0
        self.runs_done = 0
        self.runs_cached = 0
        self.stop_after: int | None = None
        """Stop (KeyboardInterrupt) after this many runs of a batch: a test's Ctrl-C."""

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _path(self, spec: RunSpec) -> Path:
        return self.cache / f"{spec.fingerprint}.json"

    def specs(self, overrides: tuple[str, ...], cases: Sequence[Case]) -> list[RunSpec]:
        return [replace(c.spec, overrides=(*c.spec.overrides, *overrides)) for c in cases]

    def rows(self, batch: Sequence[list[RunSpec]]) -> list[list[dict[str, Any]]]:
        """Every run's row, for each candidate's list of runs; runs not in the cache run now."""
        pending: dict[str, RunSpec] = {}
        for specs in batch:
            for s in specs:
                if not self._path(s).exists() and s.fingerprint not in pending:
                    pending[s.fingerprint] = replace(s, run_id=self._next_id)
                    self._next_id += 1
        self.runs_cached += sum(len(specs) for specs in batch) - len(pending)
        if pending:
            by_id = {s.run_id: s for s in pending.values()}

            def on_row(row: dict[str, Any]) -> None:
                spec = by_id[row["run_id"]]
                tmp = self._path(spec).with_suffix(".tmp")
                tmp.write_text(json.dumps(row, default=str))
                os.replace(tmp, self._path(spec))
                self.runs_done += 1
                if self.progress:
                    self.progress(1)

            runs = sorted(pending.values(), key=lambda s: s.run_id)
            if self.scheduler is not None:
                run_dask(runs, self.scheduler, on_row, one_thread=SUMO_ONE_THREAD if co_simulates(runs) else "")
            else:
                run_local(runs, self.workers, on_row, stop_after=self.stop_after, hang_after_s=HANG_AFTER_S,
                          hung=_hung, pool=self.pool)  # fmt: skip
        return [[json.loads(self._path(s).read_text()) for s in specs] for specs in batch]


def _hung(spec: RunSpec, seconds: float) -> dict[str, Any]:
    return {"run_id": spec.run_id, "seed": spec.seed, "status": "hung", "error": f"stopped after {seconds:.0f} s",
            "command": spec.command()}  # fmt: skip


@dataclass
class Tuning:
    """What :func:`tune` needs, and what it found."""

    space: Space
    objectives: list[Objective]
    train: list[Case]
    optimizer: str = "improved-pso"
    budget: int = 40
    population: int = 8
    seed: int = 0
    constraint: Callable[[dict[str, Any]], float] | None = None
    """The damping of a candidate's closed loop (None: no constraint)."""
    min_damping: float = 0.0
    defaults: dict[str, Any] = field(default_factory=dict)
    candidates: list[Candidate] = field(default_factory=list)
    rows: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    """Each candidate's training rows, by candidate index."""

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"--optimizer {self.optimizer!r}: one of {', '.join(OPTIMIZERS)}")
        if self.optimizer != "nsga2" and len(self.objectives) > 1:
            raise ConfigError("several --objective make a Pareto front: use --optimizer nsga2")
        if self.population < 2:
            raise ConfigError(f"--population must be >= 2, got {self.population}")
        least = self.population * (2 if self.optimizer in ("improved-pso", "pso") else 1)
        if self.budget < least:
            what = "the swarm and one move" if least > self.population else "one generation"
            raise ConfigError(f"--budget {self.budget}: must hold {what} of --population {self.population} ({least})")
        if not self.train:
            raise ConfigError("avctl tune: the training set has no case")
        _check_available(self.optimizer)

    def best(self) -> Candidate:
        """The feasible candidate of the least first objective (the defaults if none beats them);
        on a front, the least sum of the objectives relative to the defaults'."""
        feasible = [c for c in self.candidates if c.feasible]
        ref = self.candidates[0].scores
        return min(feasible, key=lambda c: sum(s / r if r > 0 else s for s, r in zip(c.scores, ref, strict=True)))

    def front(self) -> list[Candidate]:
        """The non-dominated feasible candidates."""
        feasible = [c for c in self.candidates if c.feasible]
        return [c for c in feasible if not any(_dominates(o.scores, c.scores) for o in feasible)]


def _check_available(optimizer: str) -> None:
    """CMA-ES and NSGA-II come with the ``tuning`` extra: say so before anything runs."""
    module = {"cma": "cma", "nsga2": "pymoo"}.get(optimizer)
    if module is None:
        return
    try:
        __import__(module)
    except ImportError:
        raise ConfigError(f"--optimizer {optimizer} needs {module}: pip install 'avctl[tuning]'") from None


def _dominates(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(x <= y for x, y in zip(a, b, strict=True)) and any(x < y for x, y in zip(a, b, strict=True))


def tune(
    t: Tuning,
    evaluator: Evaluator,
    on_generation: Callable[[int, Tuning], None] | None = None,
    check: Callable[[list[dict[str, Any]]], None] | None = None,
) -> Tuning:
    """Evaluate the defaults (``check`` sees their rows first: a metric no run has is a user's
    error), then run the optimiser within the budget (candidates, the defaults' not counted);
    fills ``t.candidates`` and ``t.rows``."""
    defaults = Candidate(0, -1, dict(t.defaults), ())
    _evaluate(t, evaluator, [defaults], calibrate=True, check=check)
    generation = [0]

    def batch(u: np.ndarray) -> np.ndarray:
        cands: list[Candidate] = []
        for x in np.atleast_2d(u):
            values = t.space.values(x)
            cands.append(Candidate(len(t.candidates) + len(cands), generation[0], values, t.space.overrides(values)))
        _evaluate(t, evaluator, cands)
        if on_generation:
            on_generation(generation[0], t)
        generation[0] += 1
        return np.array([c.scores for c in cands])

    x0 = np.clip(t.space.unit(t.defaults), 0.0, 1.0) if t.defaults else np.full(t.space.dims, 0.5)
    OPTIMISE[t.optimizer](batch, t, x0)
    return t


def _evaluate(
    t: Tuning,
    evaluator: Evaluator,
    cands: list[Candidate],
    calibrate: bool = False,
    check: Callable[[list[dict[str, Any]]], None] | None = None,
) -> None:
    runnable = []
    for c in cands:
        if t.constraint is not None and t.min_damping > 0:
            c.damping = t.constraint(c.values)
            c.feasible = c.damping >= t.min_damping
        if c.feasible:
            runnable.append(c)
        else:
            c.scores = [INFEASIBLE * (1.0 + t.min_damping - c.damping)] * len(t.objectives)
    rows = evaluator.rows([evaluator.specs(c.overrides, t.train) for c in runnable])
    if calibrate:
        if not runnable:
            raise ConfigError(f"the defaults break the constraint: damping {cands[0].damping:.3f} < {t.min_damping}")
        if check is not None:
            check(rows[0])
        for o in t.objectives:
            o.calibrate(rows[0])
    for c, r in zip(runnable, rows, strict=True):
        c.scores = [o.score(r, t.rows[0] if t.rows else r) for o in t.objectives]
        t.rows[c.index] = r
    t.candidates.extend(cands)


def _generations(t: Tuning) -> int:
    return max(t.budget // t.population, 1)


def _pso(batch: Callable[[np.ndarray], np.ndarray], t: Tuning, x0: np.ndarray) -> None:
    from avctl.tuning.pso import PSOSettings, minimize

    settings = PSOSettings(n_particles=t.population, generations=_generations(t) - 1)  # and the initial swarm
    bounds = np.tile([0.0, 1.0], (t.space.dims, 1))
    variant = "improved" if t.optimizer == "improved-pso" else "standard"
    minimize(lambda u: batch(u)[:, 0], bounds, np.random.default_rng(t.seed), settings, variant)


def _cma(batch: Callable[[np.ndarray], np.ndarray], t: Tuning, x0: np.ndarray) -> None:
    import cma

    options = {"bounds": [0.0, 1.0], "popsize": t.population, "seed": t.seed + 1, "verbose": -9,
               "maxfevals": _generations(t) * t.population, "tolfun": 0.0, "tolx": 0.0,
               "tolflatfitness": 10**6, "tolfunhist": 0.0, "tolstagnation": 10**6}  # fmt: skip
    es = cma.CMAEvolutionStrategy(list(x0), 0.3, options)
    for _ in range(_generations(t)):
        u = np.array(es.ask())
        es.tell(list(u), list(batch(u)[:, 0]))


def _nsga2(batch: Callable[[np.ndarray], np.ndarray], t: Tuning, x0: np.ndarray) -> None:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.evaluator import Evaluator as MooEvaluator
    from pymoo.core.problem import Problem
    from pymoo.problems.static import StaticProblem

    problem = Problem(n_var=t.space.dims, n_obj=len(t.objectives), xl=0.0, xu=1.0)
    algorithm = NSGA2(pop_size=t.population)
    algorithm.setup(problem, termination=("n_gen", _generations(t)), seed=t.seed, verbose=False)
    while algorithm.has_next():
        pop = algorithm.ask()
        f = batch(pop.get("X"))
        MooEvaluator().eval(StaticProblem(problem, F=f), pop)
        algorithm.tell(infills=pop)


OPTIMISE = {"improved-pso": _pso, "pso": _pso, "cma": _cma, "nsga2": _nsga2}


def judge(evaluator: Evaluator, cases: list[Case], which: list[Candidate]) -> list[list[dict[str, Any]]]:
    """The candidates' rows on a set they were not tuned on."""
    return evaluator.rows([evaluator.specs(c.overrides, cases) for c in which])
