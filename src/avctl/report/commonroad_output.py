"""What a CommonRoad run writes beside its trace: the scenario as a picture, and a solution file.

* ``scenario.png``: commonroad-io's renderer draws the lanelets, the other road users at the
  start and the goal region; over it, the ego's path (coloured by time), its footprint each
  second, and the other road users' footprints at a few instants.
* ``solution.xml``: the driven trajectory as a CommonRoad solution (commonroad-io's
  ``CommonRoadSolutionWriter``), resampled at the file's time step, as states of the kinematic
  single-track model (KS) of the CommonRoad car the plant drives (the BMW 320i for our own plant,
  whose car CommonRoad does not list), so that CommonRoad's tools can read and check it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from avctl.road.traffic import footprint
from avctl.sim.result import RunResult

VEHICLE_TYPES = {1: "FORD_ESCORT", 2: "BMW_320i", 3: "VW_VANAGON"}


def _source(result: RunResult) -> Any:
    scenario = result.extras.get("scenario")
    return None if scenario is None else scenario.source


def scenario_figure(result: RunResult, path: Path) -> Path | None:
    """Write ``path`` (PNG) for a run of a CommonRoad file; None for other scenarios."""
    source = _source(result)
    if source is None:
        return None
    import matplotlib.pyplot as plt
    from commonroad.visualization.mp_renderer import MPRenderer

    cr, problems, pid = source
    tr = result.trace
    car = result.config["vehicle"]
    xs, ys = tr.x_m.to_numpy(), tr.y_m.to_numpy()
    margin = 15.0
    limits = [xs.min() - margin, xs.max() + margin, ys.min() - margin, ys.max() + margin]
    fig, ax = plt.subplots(figsize=(9, 8))
    renderer = MPRenderer(plot_limits=limits, ax=ax)
    cr.lanelet_network.draw(renderer)
    problems.find_planning_problem_by_id(pid).goal.draw(renderer)
    renderer.render()
    scenario = result.extras["scenario"]
    t_end = float(tr.t_s.iloc[-1])
    for frac, alpha in ((0.0, 0.25), (0.5, 0.45), (1.0, 0.7)):
        t = frac * t_end
        for user, (x, y, psi, _) in scenario.traffic.at(t):
            _box(ax, x, y, psi, user.length_m, user.width_m, "tab:blue", alpha)
    points = ax.scatter(xs, ys, c=tr.t_s, cmap="viridis", s=4, zorder=30)
    fig.colorbar(points, ax=ax, label="time [s]", shrink=0.7)
    ahead = car["cg_to_front_axle_m"] + car["front_overhang_m"] - 0.5 * car["length_m"]
    for i in range(0, len(tr), max(1, round(1.0 / max(tr.t_s.diff().median(), 1e-3)))):
        psi = float(tr.psi_rad.iloc[i])
        cx, cy = xs[i] + ahead * math.cos(psi), ys[i] + ahead * math.sin(psi)
        _box(ax, cx, cy, psi, car["length_m"], car["width_m"], "tab:red", 0.5)
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    ax.set_title(f"{result.scenario}: {result.status} ({result.message})", fontsize=9)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _box(ax: Any, x: float, y: float, psi: float, length: float, width: float, color: str, alpha: float) -> None:
    outline = footprint(x, y, psi, length, width)
    ax.plot(outline[:, 0], outline[:, 1], color=color, alpha=alpha, lw=1.0, zorder=25)


def write_solution(result: RunResult, path: Path) -> Path | None:
    """Write the run's trajectory as a CommonRoad solution (see the module doc); None when the run
    was not of a CommonRoad file."""
    source = _source(result)
    if source is None:
        return None
    from commonroad.common.solution import (
        CommonRoadSolutionWriter,
        CostFunction,
        PlanningProblemSolution,
        Solution,
        VehicleModel,
        VehicleType,
    )
    from commonroad.scenario.state import KSState
    from commonroad.scenario.trajectory import Trajectory

    cr, _, pid = source
    tr = result.trace
    dt = float(cr.dt)
    steps = np.arange(0, int(math.floor(tr.t_s.iloc[-1] / dt + 1e-9)) + 1)
    t = steps * dt
    x, y = np.interp(t, tr.t_s, tr.x_m), np.interp(t, tr.t_s, tr.y_m)
    psi = np.interp(t, tr.t_s, tr.psi_rad)
    v = np.interp(t, tr.t_s, np.hypot(tr.vx_mps, tr.vy_mps))
    delta = np.interp(t, tr.t_s, tr.delta_rad)
    states = [
        KSState(
            position=np.array([x[k], y[k]]),
            steering_angle=float(delta[k]),
            velocity=float(v[k]),
            orientation=float(psi[k]),
            time_step=int(k),
        )  # fmt: skip
        for k in steps
    ]
    plant = result.config["run"]["plant"]
    vehicle = VEHICLE_TYPES[result.config["plant"]["commonroad_vehicle"]] if plant != "avctl" else "BMW_320i"
    solution = Solution(
        cr.scenario_id,
        [
            PlanningProblemSolution(
                planning_problem_id=pid,
                vehicle_model=VehicleModel.KS,
                vehicle_type=VehicleType[vehicle],
                cost_function=CostFunction.JB1,
                trajectory=Trajectory(0, states),
            )
        ],
    )
    CommonRoadSolutionWriter(solution).write_to_file(output_path=str(path.parent), filename=path.name, overwrite=True)
    return path
