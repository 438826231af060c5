"""The cases ``avctl tune`` runs each candidate on: a training set, and test sets held out from it.

A set is a campaign spec (``*.toml``: built-in scenarios x perturbations of the truth, the
controller told nothing of them; :mod:`avctl.campaign.spec`) or CommonRoad files (a folder, a file,
a competition folder). Without a test set of its own, the cases are split, seeded, by location: every
case of a location is on one side. A CommonRoad file's location is its map (``DEU_Ffb`` of
``DEU_Ffb-1_3_T-1``: the country and the map's name, whatever its number and configuration); a
campaign's, its scenario when it runs several, else each run is its own.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avctl.campaign.spec import RunSpec, load_campaign
from avctl.errors import ConfigError

TEST_SHARE = 0.5
"""The share of the locations held out for the test when no test set is given."""


@dataclass(frozen=True)
class Case:
    """One run of a set, before a candidate's settings are added to it."""

    name: str
    """A readable label (the scenario, and the drawn perturbations)."""
    location: str
    spec: RunSpec


def location_of(scenario: str) -> str:
    """A CommonRoad file's map (country and map name), else the scenario's name."""
    stem = Path(scenario).name.split(".")[0]
    m = re.match(r"^(?:C-)?([A-Z]{2,3}_[A-Za-z]+)", stem)
    return m.group(1) if m else stem


def load_cases(source: str, controller: str | None, overrides: list[str], seed: int) -> list[Case]:
    """The cases of a campaign spec or of CommonRoad files; ``overrides`` come before each
    case's own; ``controller``, if given, drives every case."""
    p = Path(source)
    if p.suffix == ".toml" and p.is_file():
        return _campaign_cases(p, controller, overrides)
    if not p.exists():
        raise ConfigError(f"{source}: no such campaign spec, file or folder")
    return _file_cases(p, controller or "e-mpc", overrides, seed)


def _campaign_cases(path: Path, controller: str | None, overrides: list[str]) -> list[Case]:
    spec = load_campaign(path)
    runs = spec.runs()
    several = len(spec.scenarios) > 1
    cases = []
    for r in runs:
        r = RunSpec(r.run_id, r.seed, r.scenario, controller or r.controller, r.config,
                    (*overrides, *r.overrides), r.params, r.verdict)  # fmt: skip
        label = " ".join(f"{k.split('.')[-1]}={_short(v)}" for k, v in r.params.items() if k != "scenario")
        stem = Path(r.scenario).stem if r.scenario.endswith((".xml", ".pb", ".toml")) else r.scenario
        location = location_of(r.scenario) if several else f"{spec.name}#{r.run_id}"
        cases.append(Case(f"{stem} {label}".strip(), location, r))
    return cases


def _short(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _file_cases(path: Path, controller: str, overrides: list[str], seed: int) -> list[Case]:
    from avctl.campaign.batch import file_names, overrides_of, scenario_files

    files = scenario_files([str(path)])
    cases = []
    for i, (file, name) in enumerate(zip(files, file_names(files), strict=True)):
        spec = RunSpec(i, seed, str(file), controller, None, overrides_of(file, overrides), {}, verdict=True)
        cases.append(Case(name, location_of(name), spec))
    return cases


def split_by_location(cases: list[Case], seed: int, test_share: float = TEST_SHARE) -> tuple[list[Case], list[Case]]:
    """(train, test): the locations shuffled by ``seed``, the first ones held out until they hold
    ``test_share`` of the cases; each location on one side."""
    if not 0.0 < test_share < 1.0:
        raise ConfigError(f"--test-share must be between 0 and 1, got {test_share}")
    locations = sorted({c.location for c in cases})
    if len(locations) < 2:
        raise ConfigError(f"the cases are of {len(locations)} location: give a test set (--test) to hold out")
    order = np.random.default_rng(seed).permutation(len(locations))
    held: set[str] = set()
    target = test_share * len(cases)
    for i in order:
        if held and sum(c.location in held for c in cases) >= target:
            break
        held.add(locations[i])
    if len(held) == len(locations):  # keep one location to train on
        held.discard(locations[order[-1]])
    return [c for c in cases if c.location not in held], [c for c in cases if c.location in held]
