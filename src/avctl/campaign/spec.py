"""Campaign specs: a base run plus grid axes and random distributions over any ``--set`` key.

Format (TOML)::

    [campaign]
    name = "lane-change-robustness"
    scenario = "paper-lane-change"      # built-in name or scenario file (relative to the spec), or
                                        # a glob of files, "commonroad/*.xml", or a list of them:
                                        # a scenario axis
    controller = "e-mpc"
    samples = 200                       # random draws per grid point (1 without [random])
    seed = 2026                         # every run's seed derives from it
    config = "base.toml"                # optional run config, relative to the spec
    traces = false                      # keep each run's trace and config under runs/
    verdict = true                      # CommonRoad files: the solution's validity and cost (as
                                        # `avctl run FILE` records them; about a second a run)

    [base]                              # --set overrides for every run
    "plant.noise" = true

    [grid]                              # the cartesian product of these lists
    "scenario.speed_kph" = [60.0, 80.0]

    [random]                            # one distribution per key
    "scenario.mu" = { uniform = [0.5, 1.0] }
    "vehicle.mass_kg" = { uniform = [1260.0, 1890.0] }
    "rls.initial_scale" = { normal = [1.0, 0.2] }      # mean, std
    "scenario.wind_scale" = { choice = [0.0, 1.0, 2.0] }

Run ``i`` gets the seed drawn from ``SeedSequence(seed).spawn(n)[i]`` (a 63-bit integer) and its random
draws from the generator of that seed, so any run can be replayed alone from its row.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avctl.config import read_toml
from avctl.errors import ConfigError

DISTRIBUTIONS = ("uniform", "normal", "choice")


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: everything needed to run or replay it."""

    run_id: int
    seed: int
    scenario: str
    controller: str
    config: str | None
    overrides: tuple[str, ...]
    params: dict[str, Any] = field(default_factory=dict)
    """The swept values (grid and random), by --set key."""
    verdict: bool = False
    """A CommonRoad file's run also solves its other planning problems and asks CommonRoad's checker
    for its solution's verdict and cost (``[campaign].verdict``)."""

    def argv(self) -> list[str]:
        """The ``avctl run`` arguments that replay this run."""
        parts = ["run", self.scenario, "--controller", self.controller, "--seed", str(self.seed)]
        if self.config:
            parts += ["--config", self.config]
        for o in self.overrides:
            parts += ["--set", o]
        return parts

    def command(self) -> str:
        """The ``avctl run`` command line that replays this run, quoted for a POSIX shell."""
        return shlex.join(["avctl", *self.argv()])

    @property
    def fingerprint(self) -> str:
        """A hash of everything that decides the run's outcome (scenario, controller, configuration
        file, overrides, seed): a stored row with another one ran something else."""
        what = json.dumps([self.scenario, self.controller, self.config, list(self.overrides), self.seed])
        return hashlib.sha256(what.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    scenario: str
    """The spec's scenario entry (a name, a file, or a glob)."""
    scenarios: tuple[str, ...]
    """The scenarios it runs: one, or every file the glob matches (an axis outside the grid)."""
    controller: str
    samples: int
    seed: int
    config: str | None
    traces: bool
    verdict: bool
    base: dict[str, Any]
    grid: dict[str, list[Any]]
    random: dict[str, tuple[str, list[Any]]]
    source: str

    @property
    def n_runs(self) -> int:
        return len(self.scenarios) * math.prod(len(v) for v in self.grid.values()) * self.samples

    def runs(self) -> list[RunSpec]:
        """Every run of the campaign, in run_id order (scenario by scenario)."""
        points = list(itertools.product(*self.grid.values())) if self.grid else [()]
        per_scenario = [p for p in points for _ in range(self.samples)]
        cases = [(sc, p) for sc in self.scenarios for p in per_scenario]
        seeds = np.random.SeedSequence(self.seed).spawn(len(cases))
        out = []
        for i, ((scenario, point), ss) in enumerate(zip(cases, seeds, strict=True)):
            run_seed = int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))  # 63 bits
            rng = np.random.default_rng(run_seed)
            params: dict[str, Any] = dict(zip(self.grid, point, strict=True))
            for key, (dist, args) in self.random.items():
                params[key] = _draw(rng, dist, args)
            overrides = tuple(f"{k}={_toml(v)}" for k, v in {**self.base, **params}.items())
            if len(self.scenarios) > 1:
                params = {"scenario": Path(scenario).stem, **params}
            verdict = self.verdict and scenario.endswith((".xml", ".pb"))
            out.append(RunSpec(i, run_seed, scenario, self.controller, self.config, overrides, params, verdict))
        return out


def _draw(rng: np.random.Generator, dist: str, args: list[Any]) -> Any:
    if dist == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if dist == "normal":
        return float(rng.normal(args[0], args[1]))
    return args[int(rng.integers(len(args)))]


def _toml(v: Any) -> str:
    """A value as ``--set`` reads it back with its type (a string stays a string)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


_CAMPAIGN_KEYS = {"name", "scenario", "controller", "samples", "seed", "config", "traces", "verdict"}


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and check a campaign spec; every problem is a ConfigError naming the file and key."""
    path = Path(path)
    data = read_toml(path)
    where = path.name
    unknown = sorted(set(data) - {"campaign", "base", "grid", "random"})
    if unknown:
        raise ConfigError(f"{where}: unknown table [{unknown[0]}] (known: campaign, base, grid, random)")
    c = _campaign_table(data.get("campaign"), where)
    base, grid, rand = _override_tables(data, where)
    random = {key: _distribution(key, d, where) for key, d in rand.items()}
    overlap = set(grid) & set(random)
    if overlap:
        raise ConfigError(f"{where}: {sorted(overlap)[0]!r} is both a grid axis and a random one")
    scenario, scenarios = _scenarios(c["scenario"], path, where)
    config = c.get("config")
    if config is not None and not isinstance(config, str):
        raise ConfigError(f"{where}: [campaign].config: expected a file name, got {config!r}")
    return CampaignSpec(
        name=c["name"],
        scenario=scenario,
        scenarios=scenarios,
        controller=_controller(c.get("controller", "e-mpc"), path),
        samples=c.get("samples", 1),
        seed=c.get("seed", 0),
        config=None if config is None else _relative(config, path),
        traces=c.get("traces", False),
        verdict=c.get("verdict", True),
        base=dict(base),
        grid={k: list(v) for k, v in grid.items()},
        random=random,
        source=str(path),
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _campaign_table(c: Any, where: str) -> dict[str, Any]:
    """The [campaign] table, checked key by key."""
    if not isinstance(c, dict):
        raise ConfigError(f"{where}: missing table [campaign]")
    bad = sorted(set(c) - _CAMPAIGN_KEYS)
    if bad:
        raise ConfigError(f"{where}: [campaign] unknown key {bad[0]!r} (known: {', '.join(sorted(_CAMPAIGN_KEYS))})")
    if not isinstance(c.get("name"), str) or not c["name"]:
        raise ConfigError(f"{where}: [campaign].name: missing or not a string")
    scenario = c.get("scenario")
    entries = scenario if isinstance(scenario, list) else [scenario]
    if not entries or not all(isinstance(e, str) and e for e in entries):
        raise ConfigError(f"{where}: [campaign].scenario: missing, or not a string or a list of strings")
    samples, seed = c.get("samples", 1), c.get("seed", 0)
    if not _is_int(samples) or not 1 <= samples <= 1_000_000:
        raise ConfigError(f"{where}: [campaign].samples: expected an integer in 1 .. 1000000, got {samples!r}")
    if not _is_int(seed) or seed < 0:
        raise ConfigError(f"{where}: [campaign].seed: expected a non-negative integer, got {seed!r}")
    for key, default in (("traces", False), ("verdict", True)):
        if not isinstance(c.get(key, default), bool):
            raise ConfigError(f"{where}: [campaign].{key}: expected true or false")
    if not isinstance(c.get("controller", "e-mpc"), str):
        raise ConfigError(f"{where}: [campaign].controller: expected a string")
    return c


def _controller(controller: str, spec: Path) -> str:
    """A controller of the spec; a plugin file (``FILE.py:CLASS``) relative to the spec's folder."""
    file, sep, cls = controller.rpartition(":")
    return f"{_relative(file, spec)}:{cls}" if sep and file.endswith(".py") else controller


def _relative(file: str, spec: Path) -> str:
    """A file named in the spec, relative to the spec's folder unless absolute."""
    q = Path(file)
    return str(q if q.is_absolute() else (spec.parent / q))


def _scenarios(scenario: str | list[str], spec: Path, where: str) -> tuple[str, tuple[str, ...]]:
    """The spec's scenario entry (files made relative to the spec) and the scenarios it runs: one,
    every file a glob matches, or those of each entry of a list."""
    if isinstance(scenario, list):
        found = [_scenarios(e, spec, where) for e in scenario]
        return ", ".join(e for e, _ in found), tuple(dict.fromkeys(s for _, runs in found for s in runs))
    if any(ch in scenario for ch in "*?["):
        root = Path(scenario) if Path(scenario).is_absolute() else spec.parent / scenario
        scenarios = tuple(sorted(str(p) for p in root.parent.glob(root.name)))
        if not scenarios:
            raise ConfigError(f"{where}: [campaign].scenario: no file matches {scenario!r}")
        return scenario, scenarios
    if scenario.endswith((".toml", ".xml", ".pb")):
        scenario = _relative(scenario, spec)
    return scenario, (scenario,)


def _override_tables(data: dict[str, Any], where: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """[base], [grid] and [random], each a table of ``section.key`` entries; grid values lists."""
    tables = {name: data.get(name, {}) for name in ("base", "grid", "random")}
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [{name}] must be a table")
        for key in table:
            if key.count(".") < 1 or not all(key.split(".")):
                raise ConfigError(f"{where}: [{name}] key {key!r} must be section.key (as for --set)")
    for key, values in tables["grid"].items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: [grid].{key!r}: expected a non-empty list of values")
    return tables["base"], tables["grid"], tables["random"]


def _distribution(key: str, d: Any, where: str) -> tuple[str, list[Any]]:
    """One [random] entry: ``{uniform = [low, high]}``, ``{normal = [mean, std]}`` or ``{choice = [...]}``."""
    if not isinstance(d, dict) or len(d) != 1 or next(iter(d)) not in DISTRIBUTIONS:
        raise ConfigError(
            f"{where}: [random].{key!r}: expected one of {{uniform = [low, high]}}, "
            "{normal = [mean, std]}, {choice = [values...]}"
        )
    dist, args = next(iter(d.items()))
    if not isinstance(args, list) or not args:
        raise ConfigError(f"{where}: [random].{key!r}: {dist} needs a list")
    if dist in ("uniform", "normal"):
        finite = all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args)
        if len(args) != 2 or not finite:
            raise ConfigError(f"{where}: [random].{key!r}: {dist} needs two finite numbers")
        if dist == "uniform" and not args[0] < args[1]:
            raise ConfigError(f"{where}: [random].{key!r}: uniform needs low < high")
        if dist == "normal" and not args[1] >= 0:
            raise ConfigError(f"{where}: [random].{key!r}: normal needs std >= 0")
    return dist, args
