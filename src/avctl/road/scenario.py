"""Scenarios: what the car must follow, and the road and air it meets, plus their TOML format.

A scenario file (``avctl run my_road.toml``) has these tables; angles in degrees and speeds in km/h
at this edge only (converted once, here)::

    [scenario]
    name = "my road"
    description = "one line"
    duration_s = 30.0            # optional: default ends at the end of the path

    [path]                       # points in driving order, or csv = "points.csv" (x_m, y_m columns)
    x_m = [0.0, 50.0, 100.0, 150.0]
    y_m = [0.0, 0.0, 3.5, 3.5]
    smoothing_m = 0.0            # allowed RMS distance of the curve from the points

    [speed]                      # a number, or a list against `at`
    along = "s"                  # "s": knots are arc lengths [m]; "t": times [s]
    at = [0.0, 150.0]
    speed_kph = [60.0, 80.0]

    [wind]                       # optional; from_deg: where it comes from, CCW from ground X
    time_s = [0.0, 10.0]
    speed_kph = [0.0, 30.0]
    from_deg = 90.0

    [road]                       # optional; numbers, or lists against s_m
    mu = 0.95
    grade_deg = 0.0              # positive uphill
    bank_deg = 0.0               # positive when the road slopes down to the left

    [initial]                    # optional
    speed_kph = 60.0             # default: the reference speed at the start
    lateral_offset_m = 0.0
    heading_offset_deg = 0.0
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Literal

import numpy as np

from avctl.config import check_positive, check_range, from_dict, read_toml
from avctl.errors import ConfigError, ScenarioError
from avctl.road.area import RoadArea
from avctl.road.lanes import LaneMap
from avctl.road.path import Path
from avctl.road.profile import Profile
from avctl.road.traffic import Goal, Traffic
from avctl.road.wind import Wind
from avctl.vehicle.plant import Environment

KPH = 1.0 / 3.6
"""km/h -> m/s."""

Number = float | tuple[float, ...]


@dataclass(frozen=True)
class ScenarioOptions:
    """The ``[scenario]`` section of a run configuration: options a built-in scenario takes."""

    speed_kph: float | None = None
    """Constant reference speed for the built-ins that take one (ISO, Falcone, circle, straight)."""
    mu: float | None = None
    """Road friction override, in (0, 1.5]."""
    wind_scale: float = 1.0
    """Multiplier on the scenario's wind speed (0 = calm)."""
    crosswind_kph: float | None = None
    """A steady wind [km/h] from the left of the start's heading, in place of the scenario's own
    (then scaled by ``wind_scale``): the paper's crosswind test on any road."""
    duration_s: float | None = None
    """Override of the scenario's duration [s]."""
    radius_m: float | None = None
    """Radius of the `circle`, `junction-turn` and `s-bend` scenarios [m]."""
    lateral_offset_m: float | None = None
    """Start this far left of the path (negative: right), overriding the scenario's own [m]."""
    planning_problem: int | None = None
    """The planning problem of a CommonRoad file to drive (its id); None: each in turn (``avctl
    run``), or the first (``simulate``)."""

    def __post_init__(self) -> None:
        if self.speed_kph is not None:
            check_range(self, "speed_kph", 0.0, 250.0, lo_open=True)
        if self.mu is not None:
            check_range(self, "mu", 0.0, 1.5, lo_open=True)
        check_range(self, "wind_scale", 0.0, 10.0)
        if self.crosswind_kph is not None:
            check_range(self, "crosswind_kph", 0.0, 200.0)
        if self.duration_s is not None:
            check_positive(self, "duration_s")
        if self.radius_m is not None:
            check_range(self, "radius_m", 2.0, 1e5)
        if self.lateral_offset_m is not None:
            check_range(self, "lateral_offset_m", -10.0, 10.0)


@dataclass(frozen=True)
class StartState:
    """Where and how the car starts when a scenario says so exactly (a CommonRoad planning problem)."""

    x_m: float
    y_m: float
    psi_rad: float
    speed_mps: float
    yaw_rate_rad_s: float = 0.0
    sideslip_rad: float = 0.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A path with a speed reference, a road and a wind, and where and how the car starts."""

    name: str
    description: str
    path: Path
    speed_mps: Profile
    """Reference speed [m/s] along ``speed_along``."""
    speed_along: Literal["t", "s"]
    duration_s: float
    """Simulated time [s]; the run also ends when the car reaches the end of the path."""
    wind: Wind = field(default_factory=Wind.calm)
    mu: Profile = field(default_factory=lambda: Profile.constant(0.95, "mu"))
    """Road friction along s."""
    grade_rad: Profile = field(default_factory=lambda: Profile.constant(0.0, "grade"))
    """Grade along s [rad], positive uphill."""
    bank_rad: Profile = field(default_factory=lambda: Profile.constant(0.0, "bank"))
    """Bank along s [rad], positive when the road slopes down to the left."""
    initial_speed_mps: float | None = None
    """Speed at t = 0 [m/s]; None: the reference speed at the start."""
    initial_lateral_offset_m: float = 0.0
    initial_heading_offset_rad: float = 0.0
    cones: np.ndarray | None = None
    """Cone positions (N x 2) [m] of a gated track, for the cones-hit metric."""
    reference: Any = None
    """The paper's own trace (a pandas DataFrame) for the paper scenarios, else None."""
    paper_metrics: dict[str, dict[str, float]] | None = None
    """The paper's reported figures by controller ("e-mpc", "mpc") and metric name."""
    options_used: tuple[str, ...] = ()
    """Which :class:`ScenarioOptions` fields this scenario accepts."""
    start: StartState | None = None
    """The exact start (pose, speed, yaw rate, side slip), when the scenario gives one; else the
    car starts at the path's start, offset as configured."""
    traffic: Traffic = field(default_factory=Traffic)
    """The other road users."""
    goal: Goal | None = None
    """What the run must reach, and by when."""
    road_end_s: float | None = None
    """Where along the path the mapped road ends (a CommonRoad route's end) [m]: the car stops
    with its front before it. None: the path's end is only where the run ends."""
    lanes: LaneMap | None = None
    """The lanes along the path, for a planner (a CommonRoad file's lanelets); None: one lane
    around the path."""
    speed_limit_mps: Profile | None = None
    """The posted speed limit along the path [m/s] (inf where none), when the map gives one."""
    source: Any = None
    """What the scenario was read from, for writers that need it (a CommonRoad file's
    ``(scenario, planning problem set, planning problem id)``)."""
    road_area: RoadArea | None = None
    """Where a car may be on the map (the union of a CommonRoad file's lanelets, as its checker's
    road boundary leaves it), for a planner's test of the footprint beyond its lanes; None: no
    bound but the lanes."""
    alternatives: tuple[Scenario, ...] = ()
    """Other routes the goal allows, each as this scenario along it (its path, lanes, speed, limits
    and the goal as seen from it; the same start, map and road users), for a planner that searches
    them when its route offers no way (a CommonRoad file: another branch at a junction for a goal
    of time alone, another lane to a goal region)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ScenarioError(f"{self.name}: duration_s must be > 0, got {self.duration_s}")
        if np.any(self.speed_mps.values < 0):
            raise ScenarioError(f"{self.name}: the speed reference is negative somewhere")
        if self.speed_along == "s" and self.speed_mps.knots[-1] > self.path.length_m * 1.05 + 1.0:
            raise ScenarioError(
                f"{self.name}: the speed profile runs to s = {self.speed_mps.knots[-1]:g} m but the path "
                f"is only {self.path.length_m:.1f} m long"
            )
        if np.any(self.mu.values <= 0) or np.any(self.mu.values > 1.5):
            raise ScenarioError(f"{self.name}: road mu must be in (0, 1.5]")
        if float(np.max(self.speed_mps.values)) <= 0:
            raise ScenarioError(f"{self.name}: the speed reference is zero everywhere")

    @property
    def v0(self) -> float:
        """Initial speed [m/s]."""
        return float(self.initial_speed_mps if self.initial_speed_mps is not None else self.speed_mps(0.0))

    def reference_speed(self, t: float, s: float) -> float:
        """The scenario's own speed reference at time ``t`` and arc length ``s`` [m/s]."""
        return float(self.speed_mps(t if self.speed_along == "t" else s))

    def environment(self, t: float, s: float) -> Environment:
        """Road and air at the car, at time ``t`` and arc length ``s``."""
        wx, wy = self.wind.velocity(t)
        return Environment(
            mu=float(self.mu(s)),
            grade_rad=float(self.grade_rad(s)),
            bank_rad=float(self.bank_rad(s)),
            wind_x_mps=wx,
            wind_y_mps=wy,
        )

    def initial_pose(self) -> tuple[float, float, float]:
        """Ground (X, Y, psi) at t = 0: the exact start, or the start of the path, offset as configured."""
        if self.start is not None:
            return self.start.x_m, self.start.y_m, self.start.psi_rad
        x0, y0 = self.path.position(0.0)
        h0 = float(self.path.heading_at(0.0))
        d = self.initial_lateral_offset_m
        return float(x0) - d * math.sin(h0), float(y0) + d * math.cos(h0), h0 + self.initial_heading_offset_rad

    def with_options(self, opts: ScenarioOptions) -> Scenario:
        """This scenario with the run's ``[scenario]`` options applied; unknown ones are errors."""
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(opts):
            value = getattr(opts, f.name)
            if value is None or (f.name == "wind_scale" and value == 1.0):
                continue
            if f.name in ("mu", "wind_scale", "crosswind_kph", "duration_s", "lateral_offset_m", "planning_problem"):
                continue  # every scenario takes these
            if f.name not in self.options_used:
                raise ConfigError(
                    f"scenario.{f.name}: {self.name!r} does not take this option"
                    + (f" (it takes: {', '.join(self.options_used)})" if self.options_used else "")
                )
        if opts.mu is not None:
            changes["mu"] = Profile.constant(opts.mu, "mu")
        wind = self.wind if opts.crosswind_kph is None else self.crosswind(opts.crosswind_kph / 3.6)
        if opts.wind_scale != 1.0 or wind is not self.wind:
            changes["wind"] = dataclasses.replace(wind, scale=opts.wind_scale)
        if opts.duration_s is not None:
            changes["duration_s"] = opts.duration_s
        if opts.lateral_offset_m is not None:
            changes["initial_lateral_offset_m"] = opts.lateral_offset_m
        return dataclasses.replace(self, **changes) if changes else self

    def crosswind(self, speed_mps: float) -> Wind:
        """A steady wind from the left of the start's heading (``from_rad``: CCW from ground X)."""
        from_left = self.initial_pose()[2] + math.pi / 2
        return Wind(Profile.constant(speed_mps, "wind speed"), Profile.constant(from_left, "wind direction"))

    def summary(self) -> dict[str, float]:
        """Lengths and ranges, for listings and tests."""
        v = self.speed_mps.values
        w = self.wind.speed_range_mps()
        return {
            "length_m": self.path.length_m,
            "duration_s": self.duration_s,
            "speed_min_mps": float(v.min()),
            "speed_max_mps": float(v.max()),
            "wind_min_mps": w[0],
            "wind_max_mps": w[1],
            "max_abs_curvature_1pm": float(np.max(np.abs(self.path.curvature))),
        }


# ---- the TOML format ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _ScenarioTable:
    name: str
    description: str = ""
    duration_s: float | None = None


@dataclass(frozen=True)
class _PathTable:
    x_m: tuple[float, ...] | None = None
    y_m: tuple[float, ...] | None = None
    csv: str | None = None
    smoothing_m: float = 0.0


@dataclass(frozen=True)
class _SpeedTable:
    speed_kph: Number
    along: Literal["t", "s"] = "s"
    at: tuple[float, ...] | None = None


@dataclass(frozen=True)
class _WindTable:
    speed_kph: Number = 0.0
    from_deg: Number = 0.0
    time_s: tuple[float, ...] | None = None


@dataclass(frozen=True)
class _RoadTable:
    mu: Number = 0.95
    grade_deg: Number = 0.0
    bank_deg: Number = 0.0
    s_m: tuple[float, ...] | None = None


@dataclass(frozen=True)
class _InitialTable:
    speed_kph: float | None = None
    lateral_offset_m: float = 0.0
    heading_offset_deg: float = 0.0


_TABLES = {
    "scenario": _ScenarioTable,
    "path": _PathTable,
    "speed": _SpeedTable,
    "wind": _WindTable,
    "road": _RoadTable,
    "initial": _InitialTable,
}


def _profile(values: Number, knots: tuple[float, ...] | None, scale: float, name: str) -> Profile:
    if isinstance(values, tuple):
        if knots is None:
            raise ScenarioError(f"{name}: a list of values needs its knots")
        return Profile(np.asarray(knots), np.asarray(values) * scale, name)
    return Profile.constant(values * scale, name)


def _read_points_csv(path: FsPath) -> tuple[np.ndarray, np.ndarray]:
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc})") from None
    if not rows or "x_m" not in rows[0] or "y_m" not in rows[0]:
        raise ScenarioError(f"{path}: needs columns x_m and y_m")
    try:
        return np.array([float(r["x_m"]) for r in rows]), np.array([float(r["y_m"]) for r in rows])
    except (TypeError, ValueError):
        raise ScenarioError(f"{path}: x_m and y_m must be numbers") from None


def load_scenario_file(file: str | FsPath) -> Scenario:
    """Read a scenario TOML file (format above); every problem is a Config- or ScenarioError."""
    file = FsPath(file)
    data = read_toml(file)
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        raise ConfigError(f"{file}: unknown table [{unknown[0]}] (known: {', '.join(_TABLES)})")
    for required in ("scenario", "path", "speed"):
        if required not in data:
            raise ConfigError(f"{file}: missing table [{required}]")
    t: dict[str, Any] = {k: from_dict(cls, data.get(k, {}), f"{file.name}: [{k}]") for k, cls in _TABLES.items()}
    p: _PathTable = t["path"]
    try:
        if p.csv is not None:
            x, y = _read_points_csv(file.parent / p.csv)
        elif p.x_m is not None and p.y_m is not None:
            x, y = np.asarray(p.x_m), np.asarray(p.y_m)
        else:
            raise ScenarioError("[path]: give x_m and y_m, or csv")
        path = Path(x, y, smoothing_m=p.smoothing_m)
        sp: _SpeedTable = t["speed"]
        speed = _profile(sp.speed_kph, sp.at, KPH, "[speed]")
        w: _WindTable = t["wind"]
        wind = Wind(
            _profile(w.speed_kph, w.time_s, KPH, "[wind] speed_kph"),
            _profile(w.from_deg, w.time_s, math.pi / 180, "[wind] from_deg"),
        )
        r: _RoadTable = t["road"]
        ini: _InitialTable = t["initial"]
        sc: _ScenarioTable = t["scenario"]
        if sc.duration_s is not None:
            duration = sc.duration_s
        else:
            v_min = max(float(np.min(speed.values)), 1.0)
            duration = 1.2 * path.length_m / v_min + 5.0  # ends earlier at the path's end
        return Scenario(
            name=sc.name,
            description=sc.description,
            path=path,
            speed_mps=speed,
            speed_along=sp.along,
            duration_s=duration,
            wind=wind,
            mu=_profile(r.mu, r.s_m, 1.0, "[road] mu"),
            grade_rad=_profile(r.grade_deg, r.s_m, math.pi / 180, "[road] grade_deg"),
            bank_rad=_profile(r.bank_deg, r.s_m, math.pi / 180, "[road] bank_deg"),
            initial_speed_mps=None if ini.speed_kph is None else ini.speed_kph * KPH,
            initial_lateral_offset_m=ini.lateral_offset_m,
            initial_heading_offset_rad=math.radians(ini.heading_offset_deg),
        )
    except ScenarioError as exc:
        raise ScenarioError(f"{file}: {exc}") from None
