"""The built-in scenarios, listed by ``avctl scenarios``.

Each factory takes the run's :class:`~avctl.road.scenario.ScenarioOptions` and the car's width (for
the ISO cone gates) and returns a :class:`~avctl.road.scenario.Scenario`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path as FsPath
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from avctl.errors import ScenarioError
from avctl.road.path import Path, from_curvature
from avctl.road.profile import Profile
from avctl.road.scenario import KPH, Scenario, ScenarioOptions, load_scenario_file
from avctl.road.wind import Wind
from avctl.vehicle.params import VehicleParams, load_vehicle

# The paper's figures (PAPER.md's table, re-derived by the data README from the authors' files).
PAPER_LANE_CHANGE = {
    "e-mpc": {
        "lateral_mse_m2": 2.12e-4,
        "lateral_max_abs_m": 0.053,
        "heading_mse_rad2": 1.23e-4,
        "speed_mse_mps2": 0.0213,
    },
    "mpc": {"lateral_mse_m2": 0.060, "lateral_max_abs_m": 0.56, "heading_mse_rad2": 6.76e-4, "speed_mse_mps2": 0.0213},
}
PAPER_GENERAL = {
    "e-mpc": {
        "global_y_mse_m2": 0.32,
        "global_y_max_abs_m": 1.16,
        "heading_mse_rad2": 6.56e-4,
        "speed_mse_mps2": 0.0187,
    },
}


def trace_path(name: str) -> FsPath:
    """A shipped trace file (see ``data/traces/README.md`` for its attribution)."""
    return FsPath(str(resources.files("avctl") / "data" / "traces" / name))


def _wind_from_trace(t: np.ndarray, speed_kph: np.ndarray, from_deg: np.ndarray) -> Wind:
    # The trace's wind speed is in km/h (PAPER.md / data README: "probably km/h").
    return Wind(Profile(t, speed_kph * KPH, "wind speed"), Profile(t, np.deg2rad(from_deg), "wind direction"))


def paper_lane_change(opts: ScenarioOptions, car: CarShape) -> Scenario:
    df = pd.read_csv(trace_path("kebbati_ecc2022_dlc_100hz.csv"))
    t = df["t_s"].to_numpy()
    return Scenario(
        name="paper-lane-change",
        description="the paper's lane change (Fig. 4-5): 14 -> 18 -> 15 m/s, wind 5-15 m/s from 90 sin(t) deg",
        path=Path(df["x_m"].to_numpy(), df["y_ref_m"].to_numpy(), smoothing_m=0.002),
        speed_mps=Profile(t, df["vx_ref_mps"].to_numpy(), "speed"),
        speed_along="t",
        duration_s=float(t[-1]),
        wind=_wind_from_trace(t, df["wind_speed_raw"].to_numpy(), df["wind_dir_deg"].to_numpy()),
        reference=df,
        paper_metrics=PAPER_LANE_CHANGE,
    )


def general_trace_scale(df: pd.DataFrame) -> float:
    """The factor that makes the general trace's geometry agree with its own speed.

    The trace's X-Y reference advances at a steady 0.435 of its logged speed (the lane change's at
    1.00), and the logged E-MPC position keeps pace with it at equal time, so the positions are not in
    metres of the speed's scale. Read as metres, the path has a 6.7 m hairpin taken at 16.8 m/s
    (a_y = 42 m/s^2) that eq. 15 would not even let the car steer through. We rescale the positions
    by (distance the speed covers) / (arc length of the X-Y polyline), about 2.3, measured here.
    """
    travelled = float(np.trapezoid(df["vx_ref_mps"], df["t_s"]))
    arc = float(np.sum(np.hypot(np.diff(df["X_m"]), np.diff(df["Y_ref_m"]))))
    return travelled / arc


def _paper_general(scale_geometry: bool) -> Scenario:
    df = pd.read_csv(trace_path("kebbati_ecc2022_general_traj_20hz.csv"))
    t = df["t_s"].to_numpy()
    k = general_trace_scale(df) if scale_geometry else 1.0
    df = df.assign(**{c: df[c] * k for c in ("X_m", "Y_ref_m", "Y_EMPC_m")})
    paper = {
        "e-mpc": {
            **PAPER_GENERAL["e-mpc"],
            "global_y_mse_m2": PAPER_GENERAL["e-mpc"]["global_y_mse_m2"] * k**2,
            "global_y_max_abs_m": PAPER_GENERAL["e-mpc"]["global_y_max_abs_m"] * k,
        }
    }
    name = "paper-general" if scale_geometry else "paper-general-raw"
    note = f"positions x {k:.3f} to agree with the speed" if scale_geometry else "positions as printed (see docs)"
    # The trace has no wind direction: we take the lane change's 90 sin(t) deg law (assumed).
    return Scenario(
        name=name,
        description=f"the paper's general trajectory (Fig. 6-8), 5-20 m/s, wind 7.5-15 m/s; {note}",
        path=Path(df["X_m"].to_numpy(), df["Y_ref_m"].to_numpy(), smoothing_m=0.01 * k),
        speed_mps=Profile(t, df["vx_ref_mps"].to_numpy(), "speed"),
        speed_along="t",
        duration_s=float(t[-1]),
        wind=_wind_from_trace(t, df["wind_speed_raw"].to_numpy(), 90.0 * np.sin(t)),
        reference=df,
        paper_metrics=paper,
    )


def paper_general(opts: ScenarioOptions, car: CarShape) -> Scenario:
    return _paper_general(scale_geometry=True)


def paper_general_raw(opts: ScenarioOptions, car: CarShape) -> Scenario:
    return _paper_general(scale_geometry=False)


# ---- ISO 3888 gated tracks ---------------------------------------------------------------------


class CarShape(NamedTuple):
    """The car under test as a cone track sees it: width, its front and rear ends ahead of and
    behind the reference point (the CG), and the CG's distance to the rear axle (the lever of its
    kinematic side slip) [m]."""

    width_m: float
    front_m: float
    rear_m: float
    cg_to_rear_axle_m: float

    @classmethod
    def of(cls, car: VehicleParams) -> CarShape:
        front = car.cg_to_front_axle_m + car.front_overhang_m
        return cls(car.width_m, front, car.length_m - front, car.cg_to_rear_axle_m)


@dataclass(frozen=True)
class Gate:
    """A straight gated section of a cone track: x from start to end, between two y edges [m]."""

    x_start_m: float
    x_end_m: float
    y_right_m: float
    y_left_m: float

    @property
    def width_m(self) -> float:
        return self.y_left_m - self.y_right_m

    @property
    def y_centre_m(self) -> float:
        return 0.5 * (self.y_left_m + self.y_right_m)


def iso3888_1_gates(car_width_m: float) -> list[Gate]:
    """ISO 3888-1 double lane change: sections 1, 3 and 5-6 (lengths 15, 25, 30 m; widths
    1.1 w + 0.25, 1.2 w + 0.25, 1.3 w + 0.25; 30 m and 25 m transitions; lane offset 3.5 m).

    We measure the 3.5 m offset between the right edges of lanes 1 and 3; lanes 1 and 5 share
    their right edge. The car moves to the left.
    """
    w1, w3, w5 = 1.1 * car_width_m + 0.25, 1.2 * car_width_m + 0.25, 1.3 * car_width_m + 0.25
    return [Gate(0.0, 15.0, 0.0, w1), Gate(45.0, 70.0, 3.5, 3.5 + w3), Gate(95.0, 125.0, 0.0, w5)]


def iso3888_2_gates(car_width_m: float) -> list[Gate]:
    """ISO 3888-2 obstacle avoidance: sections 1, 3 and 5 (lengths 12, 11, 12 m; widths 1.1 w + 0.25,
    w + 1, 1.3 w + 0.25 but at least 3 m; transitions 13.5 m and 12.5 m; total 61 m). Lane 3's right
    edge lies 1 m left of lane 1's left edge; lanes 1 and 5 share their right edge.
    """
    w1, w3, w5 = 1.1 * car_width_m + 0.25, car_width_m + 1.0, max(1.3 * car_width_m + 0.25, 3.0)
    return [Gate(0.0, 12.0, 0.0, w1), Gate(25.5, 36.5, w1 + 1.0, w1 + 1.0 + w3), Gate(49.0, 61.0, 0.0, w5)]


GATE_MARGIN_SHARE = 0.3
"""Share of a gate's spare width (each side, beyond the car and the cones' bases) that the car's
body keeps clear on the ISO reference line: the rest is the tracking's."""
CURVATURE_RATE_LENGTH_M = 5.0
"""Weight of the curvature rate against the curvature in the ISO line's objective: a length [m]."""
CONE_RADIUS_M = 0.15
"""Base radius of a traffic cone [m] (the cones-hit metric's)."""


def _gated_path(gates: list[Gate], car: CarShape, approach_m: float = 60.0, exit_m: float = 50.0) -> Path:
    """The minimum-curvature line through the gates (ISO 3888), straight before and after.

    ``car``: the car under test. On a 0.5 m grid along the track, the line's offset y(x) minimises
    the summed squared second difference (its curvature, for the small slopes of a lane change)
    while the car's body, a rectangle, keeps ``GATE_MARGIN_SHARE`` of the gate's spare width
    from every cone's base inside each gate: the body's centre line at ``l`` ahead of the reference point lies at
    ``y + l (y' - l_r y'')`` (the body turned from the tangent by its kinematic side slip; the
    steady one of the linear bicycle at 80 km/h, of the other sign, measured worse: the body's
    slip lags the curvature through a lane change), for l
    every 0.6 m along it, each within the gate's edges less half the width, the cone's radius and
    the margin. The objective also weighs the curvature's rate over ``CURVATURE_RATE_LENGTH_M``,
    so that the curvature, and the steering, change smoothly where the line meets a gate. The
    approach and the exit keep the first and last gate's band. A QP solved with DAQP. This is the
    line a driver aims for at the standard's speeds; the gates' centre line is not one a car can
    take.
    """
    import daqp

    width, front, rear = car.width_m, car.front_m, car.rear_m
    lever = car.cg_to_rear_axle_m
    dx = 0.5
    x = np.arange(gates[0].x_start_m - approach_m, gates[-1].x_end_m + exit_m + dx, dx)
    n = x.size
    bands = []
    for g in gates:
        spare = 0.5 * (g.width_m - width) - CONE_RADIUS_M  # each side, the car centred in the gate
        inset = 0.5 * width + CONE_RADIUS_M + max(GATE_MARGIN_SHARE * spare, 0.0)
        bands.append((g.x_start_m, g.x_end_m, g.y_right_m + inset, g.y_left_m - inset))
    bands = [(-np.inf, gates[0].x_start_m, *bands[0][2:]), *bands, (gates[-1].x_end_m, np.inf, *bands[-1][2:])]
    if any(lo > hi for *_, lo, hi in bands):
        raise ScenarioError(f"ISO gates narrower than a car {width:g} m wide with its margins")
    rows, lower, upper = [], [], []
    # A turned body's corners sit half its width times the heading's sine ahead or behind its
    # stations: each gate's band reaches that far (0.6 m, the body's sampling too) beyond its cones.
    reach = 0.6
    for i in range(1, n - 1):
        for ell in np.linspace(-rear, front, 9):  # the body's centre line, every 0.6 m of a sedan
            for x0, x1, lo, hi in bands:
                if x0 - reach <= x[i] + ell <= x1 + reach:
                    row = np.zeros(n)
                    row[i] = 1.0
                    # The body turned from the tangent by its kinematic side slip l_r kappa ~ l_r y''.
                    row[i + 1] += ell / (2 * dx) - ell * lever / dx**2
                    row[i] += 2 * ell * lever / dx**2
                    row[i - 1] -= ell / (2 * dx) + ell * lever / dx**2
                    rows.append(row)
                    lower.append(lo)
                    upper.append(hi)
    # Second differences (curvature), and a light first-difference term that keeps the line straight
    # where the curvature leaves it free (the approach and the exit).
    d2 = (np.eye(n)[:-2] - 2 * np.eye(n, k=1)[:-2] + np.eye(n, k=2)[:-2]) / dx**2
    d1 = (np.eye(n, k=1)[:-1] - np.eye(n)[:-1]) / dx
    # Third differences (curvature rate: the steering rate at speed), over a length scale of
    # CURVATURE_RATE_LENGTH_M, so that the curvature is smooth where the line meets a gate.
    d3 = (d2[1:] - d2[:-1]) / dx
    h = 2.0 * (d2.T @ d2 + CURVATURE_RATE_LENGTH_M**2 * d3.T @ d3 + 1e-4 * d1.T @ d1 + 1e-9 * np.eye(n))
    a = np.array(rows)
    bu, bl = np.array(upper), np.array(lower)
    y, _, flag, _ = daqp.solve(h, np.zeros(n), a, bu, bl, np.zeros(bu.size, dtype=np.int32))
    if flag < 1:
        raise ScenarioError(f"ISO gates: no line through them for a car of {width:g} m (solver status {flag})")
    return Path(x - x[0], np.asarray(y))


def _cones(gates: list[Gate], x_shift: float, spacing_m: float = 3.0) -> np.ndarray:
    pts = []
    for g in gates:
        n = max(2, round((g.x_end_m - g.x_start_m) / spacing_m) + 1)
        for xc in np.linspace(g.x_start_m, g.x_end_m, n):
            pts += [(xc + x_shift, g.y_right_m), (xc + x_shift, g.y_left_m)]
    return np.array(pts)


def _iso(
    name: str, gates: list[Gate], car: CarShape, default_kph: float, opts: ScenarioOptions, description: str
) -> Scenario:
    approach = 60.0
    path = _gated_path(gates, car, approach)
    return _to_the_end(name, description, path, opts, default_kph, ("speed_kph",), _cones(gates, approach))


def iso3888_1(opts: ScenarioOptions, car: CarShape) -> Scenario:
    return _iso(
        "iso3888-1",
        iso3888_1_gates(car.width_m),
        car,
        80.0,
        opts,
        "ISO 3888-1 double lane change, cone gates from the car's width, 80 km/h",
    )


def iso3888_2(opts: ScenarioOptions, car: CarShape) -> Scenario:
    return _iso(
        "iso3888-2",
        iso3888_2_gates(car.width_m),
        car,
        70.0,
        opts,
        "ISO 3888-2 obstacle avoidance, cone gates from the car's width, 70 km/h",
    )


def falcone_reference(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tanh double lane change of Falcone et al. (2007): y(x) [m] and psi(x) [rad]."""
    dx1, dx2, dy1, dy2 = 25.0, 21.95, 4.05, 5.7
    z1 = 2.4 / 25.0 * (x - 27.19) - 1.2
    z2 = 2.4 / 21.95 * (x - 56.46) - 1.2
    y = dy1 / 2 * (1 + np.tanh(z1)) - dy2 / 2 * (1 + np.tanh(z2))
    psi = np.arctan(dy1 * (1 / np.cosh(z1)) ** 2 * (1.2 / dx1) - dy2 * (1 / np.cosh(z2)) ** 2 * (1.2 / dx2))
    return y, psi


def falcone_dlc(opts: ScenarioOptions, car: CarShape) -> Scenario:
    x = np.arange(0.0, 160.0, 0.25)
    v = (opts.speed_kph or 54.0) * KPH
    path = Path(x, falcone_reference(x)[0])
    return Scenario(
        name="falcone-dlc",
        description="tanh double lane change of Falcone et al. 2007, 15 m/s",
        path=path,
        speed_mps=Profile.constant(v, "speed"),
        speed_along="s",
        duration_s=path.length_m / v + 1.0,
        options_used=("speed_kph",),
    )


def circle(opts: ScenarioOptions, car: CarShape) -> Scenario:
    r = opts.radius_m or 50.0
    v = (opts.speed_kph or 50.0) * KPH
    a = np.linspace(-math.pi / 2, -math.pi / 2 + 1.5 * 2 * math.pi, 600)
    path = Path(r * np.cos(a), r * np.sin(a) + r)  # starts at the origin heading +X, centre (0, r)
    return Scenario(
        name="circle",
        description="1.5 laps of a 50 m radius circle at 50 km/h (steady-state cornering)",
        path=path,
        speed_mps=Profile.constant(v, "speed"),
        speed_along="s",
        duration_s=path.length_m / v,
        options_used=("speed_kph", "radius_m"),
    )


def straight(opts: ScenarioOptions, car: CarShape) -> Scenario:
    if opts.speed_kph is not None:
        speed = Profile.constant(opts.speed_kph * KPH, "speed")
    else:
        speed = Profile(np.array([0, 8, 14, 22, 28, 40.0]), np.array([50, 50, 80, 80, 40, 40.0]) * KPH, "speed")
    x = np.linspace(0.0, 1200.0, 50)
    return Scenario(
        name="straight",
        description="straight road, speed steps 50 -> 80 -> 40 km/h (speed tracking only)",
        path=Path(x, np.zeros_like(x)),
        speed_mps=speed,
        speed_along="t",
        duration_s=40.0,
        options_used=("speed_kph",),
    )


def _to_the_end(
    name: str,
    description: str,
    path: Path,
    opts: ScenarioOptions,
    default_kph: float,
    options_used: tuple[str, ...],
    cones: np.ndarray | None = None,
) -> Scenario:
    """A track at a constant asked speed that ends by distance, at its path's end: the planner may
    slow the car as the track needs, and the time limit (2 s a metre: walking pace) only stops a
    car that no longer makes progress."""
    v = (opts.speed_kph or default_kph) * KPH
    return Scenario(
        name=name,
        description=description,
        path=path,
        speed_mps=Profile.constant(v, "speed"),
        speed_along="s",
        duration_s=path.length_m / 0.5 + 10.0,
        cones=cones,
        options_used=options_used,
    )


def junction_turn(opts: ScenarioOptions, car: CarShape) -> Scenario:
    """A right-angle junction turn: 30 m straight, a 90 deg arc between two short clothoids
    (2 m each), 30 m straight; 50 km/h asked, the planner sets what the turn allows."""
    r = opts.radius_m or 6.0
    ramp = 2.0
    arc = r * math.pi / 2 - ramp  # the clothoids turn through ramp / r together
    path = from_curvature([(30.0, 0, 0), (ramp, 0, 1 / r), (arc, 1 / r, 1 / r), (ramp, 1 / r, 0), (30.0, 0, 0)])
    description = f"90 deg junction turn of {r:g} m radius, 50 km/h asked"
    return _to_the_end("junction-turn", description, path, opts, 50.0, ("speed_kph", "radius_m"))


def s_bend(opts: ScenarioOptions, car: CarShape) -> Scenario:
    """An S-bend: two opposite 90 deg arcs of the same radius, joined by clothoids (4 m each)."""
    r = opts.radius_m or 10.0
    ramp = 4.0
    arc = r * math.pi / 2 - ramp
    k = 1.0 / r
    path = from_curvature(
        [
            (30.0, 0, 0),
            (ramp, 0, k),
            (arc, k, k),
            (ramp, k, 0),
            (ramp, 0, -k),
            (arc, -k, -k),
            (ramp, -k, 0),
            (40.0, 0, 0),
        ]
    )
    description = f"S-bend of two {r:g} m radius arcs, 50 km/h asked"
    return _to_the_end("s-bend", description, path, opts, 50.0, ("speed_kph", "radius_m"))


BUILTINS: dict[str, Callable[[ScenarioOptions, CarShape], Scenario]] = {
    "paper-lane-change": paper_lane_change,
    "paper-general": paper_general,
    "paper-general-raw": paper_general_raw,
    "iso3888-1": iso3888_1,
    "iso3888-2": iso3888_2,
    "falcone-dlc": falcone_dlc,
    "circle": circle,
    "straight": straight,
    "junction-turn": junction_turn,
    "s-bend": s_bend,
}

DESCRIPTIONS = {
    "paper-lane-change": "the paper's lane change (Fig. 4-5): 14-18 m/s, 8.6 s, varying wind",
    "paper-general": "the paper's general trajectory (Fig. 6-8): bends, 5-20 m/s, 84.6 s, wind; geometry x2.3",
    "paper-general-raw": "the general trajectory with its positions as printed (too tight for its speed)",
    "iso3888-1": "ISO 3888-1 double lane change with cone gates, 80 km/h (speed_kph)",
    "iso3888-2": "ISO 3888-2 obstacle avoidance with cone gates, 70 km/h (speed_kph)",
    "falcone-dlc": "Falcone et al. 2007 tanh double lane change, 54 km/h (speed_kph)",
    "circle": "1.5 laps of a circle, 50 m at 50 km/h (radius_m, speed_kph)",
    "straight": "straight road, speed steps 50-80-40 km/h (speed_kph for constant)",
    "junction-turn": "90 deg junction turn of 6 m radius, at the speed the planner allows (radius_m, speed_kph)",
    "s-bend": "S-bend of two 10 m radius arcs, at the speed the planner allows (radius_m, speed_kph)",
}


def load_scenario(
    name_or_file: str,
    opts: ScenarioOptions | None = None,
    car: CarShape | None = None,
    turning_radius_m: float = 4.2,
    others: tuple[Any, ...] = (),
    ease: bool = True,
) -> Scenario:
    """A built-in scenario by name or a scenario TOML or CommonRoad file by path, with ``opts``
    applied; ``car``: the outline of the car under test (ISO 3888's gates and line are laid for
    it; the paper's sedan by default); ``turning_radius_m``: the controller's car's, which a
    CommonRoad route is smoothed to; ``others``: more road users of a CommonRoad file (dynamic
    obstacles: its other planning problems' cars); ``ease``: a CommonRoad route's sharp turns eased
    within its lanes (off: the lanes' centre line, as mapped)."""
    opts = opts or ScenarioOptions()
    car = car or CarShape.of(load_vehicle())
    if name_or_file in BUILTINS:
        scenario = BUILTINS[name_or_file](opts, car)
    elif name_or_file.endswith(".toml"):
        scenario = load_scenario_file(name_or_file)
    elif name_or_file.endswith((".xml", ".pb")):
        from avctl.road.commonroad import load_commonroad

        scenario = load_commonroad(name_or_file, turning_radius_m, opts.speed_kph, opts.planning_problem, others,
                                   car.width_m, car.front_m, ease)  # fmt: skip
    else:
        raise ScenarioError(
            f"unknown scenario {name_or_file!r}: give a built-in name ({', '.join(BUILTINS)}), a .toml file or a "
            "CommonRoad .xml/.pb file"
        )
    return scenario.with_options(opts)
