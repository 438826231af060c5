"""What a CommonRoad run writes beside its trace: the scenario as a picture, and a solution file.

* ``scenario.png``: commonroad-io's renderer draws the lanelets, the other road users at the
  start and the goal region; over it, the ego's path (coloured by time), its footprint each
  second, the other road users' footprints at a few instants, and the plans as they were made,
  about one a second: a faint fan of the candidates, the chosen one solid (a fallback dashed red).
* ``solution.xml``: the driven trajectories of the file's planning problems as one CommonRoad
  solution (commonroad-io's ``CommonRoadSolutionWriter``), resampled at the file's time step, as
  states of the vehicle model of the car and the cost function the run declares (``[commonroad]``:
  by default the single-track model, ST, of the CommonRoad car the plant drives, the BMW 320i for
  our own plant, whose car CommonRoad does not list; the controller and the planner keep within
  its limits), so that CommonRoad's tools can read and check it; :func:`judge_solution` asks
  CommonRoad's own checker whether it is valid and feasible, and what it costs.
* ``traffic.xml`` (``--traffic sumo``): the scenario with its road users as they were simulated,
  the scenario the solution is judged against; where SUMO could not run the file, as recorded
  (``traffic_xml`` in the metrics says which).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np

from avctl.report.legend import (
    CANDIDATES,
    CHOSEN_PLAN,
    FALLBACK_PLAN,
    GOAL_EDGE,
    GOAL_REGION,
    OUR_CAR,
    add_legend,
    goal_outlines,
    kind_colour,
)
from avctl.road.traffic import footprint
from avctl.settings.commonroad import VEHICLE_TYPES
from avctl.sim.result import RunResult

LOG = logging.getLogger("avctl.commonroad")
REST_SPEED_MPS = 0.05
"""Below this speed [m/s] a written state is the car at rest (:func:`held_at_rest`)."""
KS_STEER_MIN_SPEED_MPS = 0.5
"""Below this speed a KS solution's kinematic steering angle divides by it instead [m/s]."""
_VEHICLE_IDS = {name: vid for vid, name in VEHICLE_TYPES.items()}


def _source(result: RunResult) -> Any:
    scenario = result.extras.get("scenario")
    return None if scenario is None else scenario.source


def scenario_figure(result: RunResult, path: Path) -> list[str]:
    """Write ``path`` (PNG) for a run of a CommonRoad file (nothing for other scenarios); returns the
    layers left out, and why: where commonroad-io's renderer fails on the map's traffic signs and
    lights (it has, on real files), the figure is drawn without them."""
    source = _source(result)
    if source is None:
        return []
    try:
        _draw_scenario(result, path, source[0].lanelet_network)
        return []
    except Exception as exc:  # noqa: BLE001 - their renderer's failure: one layer less, said so
        from commonroad.scenario.lanelet import LaneletNetwork

        why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:200]
        bare = LaneletNetwork.create_from_lanelet_list(list(source[0].lanelet_network.lanelets))  # (copies)
        for lanelet in bare.lanelets:  # the lanelets' references to the signs and lights left out
            lanelet.traffic_signs, lanelet.traffic_lights = set(), set()
        _draw_scenario(result, path, bare)
        return [f"traffic signs and lights ({why})"]


def _draw_scenario(result: RunResult, path: Path, network: Any) -> None:
    import matplotlib.pyplot as plt
    from commonroad.visualization.draw_params import OccupancyParams, ShapeParams
    from commonroad.visualization.mp_renderer import MPRenderer

    _, problems, pid = _source(result)
    tr = result.trace
    xs, ys = tr.x_m.to_numpy(), tr.y_m.to_numpy()
    margin = 15.0
    limits = [xs.min() - margin, xs.max() + margin, ys.min() - margin, ys.max() + margin]
    fig, ax = plt.subplots(figsize=(9, 8))
    try:
        renderer = MPRenderer(plot_limits=limits, ax=ax)
        network.draw(renderer)
        goal_style = OccupancyParams(
            shape=ShapeParams(facecolor=GOAL_REGION, edgecolor=GOAL_EDGE, opacity=0.6, zorder=18)
        )
        problems.find_planning_problem_by_id(pid).goal.draw(renderer, goal_style)
        renderer.render()
        _draw_run(result, fig, ax, limits)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def _draw_run(result: RunResult, fig: Any, ax: Any, limits: list[float]) -> None:
    """Over the map: the traffic, the plans, the car's path and footprints."""
    tr = result.trace
    car = result.config["vehicle"]
    xs, ys = tr.x_m.to_numpy(), tr.y_m.to_numpy()
    scenario = result.extras["scenario"]
    t_end = float(tr.t_s.iloc[-1])
    kinds = []
    for frac, alpha in ((0.0, 0.25), (0.5, 0.45), (1.0, 0.7)):
        t = frac * t_end
        for user, (x, y, psi, _) in scenario.traffic.at(t):
            _box(ax, x, y, psi, user.length_m, user.width_m, kind_colour(user.kind), alpha)
            kinds.append(user.kind)
    plans = result.extras.get("plans") or []
    drawn = draw_plans(ax, plans, every_s=1.0)
    points = ax.scatter(xs, ys, c=tr.t_s, cmap="viridis", s=4, zorder=30)
    fig.colorbar(points, ax=ax, label="time [s]", shrink=0.7)
    ahead = car["cg_to_front_axle_m"] + car["front_overhang_m"] - 0.5 * car["length_m"]
    for i in range(0, len(tr), max(1, round(1.0 / max(tr.t_s.diff().median(), 1e-3)))):
        psi = float(tr.psi_rad.iloc[i])
        cx, cy = xs[i] + ahead * math.cos(psi), ys[i] + ahead * math.sin(psi)
        _box(ax, cx, cy, psi, car["length_m"], car["width_m"], OUR_CAR, 0.5)
    add_legend(ax, kinds, bool(drawn), bool(goal_outlines(scenario)), any(rec.note for rec in drawn),
               path="its path, coloured by time (footprint each second)", path_colour="#21918c")  # fmt: skip
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    who = ", traffic simulated in SUMO" if result.metrics.get("traffic") == "sumo" else ""
    ax.set_title(f"{result.scenario}: {result.status} ({result.message}){who}", fontsize=9)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    fig.tight_layout()


def draw_plans(ax: Any, records: list[Any], every_s: float) -> list[Any]:
    """The plans (:class:`~avctl.sim.replanning.PlanRecord`) made ``every_s`` apart at least: each
    one's candidates faint, the chosen one solid (a fallback's dashed red); returns those drawn."""
    last = -math.inf
    drawn = []
    for rec in records:
        if rec.t_s < last + every_s - 1e-9:
            continue
        last = rec.t_s
        drawn.append(rec)
        for cx, cy in rec.candidates:
            ax.plot(cx, cy, color=CANDIDATES, alpha=0.12, lw=0.6, zorder=20)
        style = {"color": FALLBACK_PLAN, "ls": "--"} if rec.note else {"color": CHOSEN_PLAN, "ls": "-"}
        ax.plot(rec.x_m, rec.y_m, lw=1.1, alpha=0.9, zorder=22, **style)
    return drawn


def _box(ax: Any, x: float, y: float, psi: float, length: float, width: float, color: str, alpha: float) -> None:
    outline = footprint(x, y, psi, length, width)
    ax.plot(outline[:, 0], outline[:, 1], color=color, alpha=alpha, lw=1.0, zorder=25)


def declared(result: RunResult) -> tuple[str, str, str]:
    """(vehicle type, vehicle model, cost function) a run's solution declares, as CommonRoad names
    them (``[commonroad]``, resolved by the run)."""
    c = result.config.get("commonroad", {})
    vehicle = c.get("vehicle_type") or 2
    return VEHICLE_TYPES[vehicle], c.get("vehicle_model", "ST"), c.get("cost_function", "JB1")


def solution_states(result: RunResult) -> list[Any]:
    """The run's trajectory on the scenario's own time steps, from run time 0 to its end: the
    trace linearly interpolated (the states the goal was judged on, :class:`avctl.sim.loop.Referee`),
    as :func:`~avctl.road.commonroad.solution_state` writes them for the declared car and
    vehicle model. Position, heading, speed, yaw rate and side slip are the car's own; the steering
    angle is the declared car's that drives them (:func:`declared_steering`), within its rate."""
    from avctl.road.commonroad import solution_state

    vehicle, model, _ = declared(result)
    cr, problems, pid = _source(result)
    dt = float(cr.dt)
    step0 = int(getattr(problems.find_planning_problem_by_id(pid).initial_state, "time_step", 0) or 0)
    tr = result.trace
    steps = np.arange(0, int(math.floor(tr.t_s.iloc[-1] / dt + 1e-9)) + 1)
    t = steps * dt
    x, y = np.interp(t, tr.t_s, tr.x_m), np.interp(t, tr.t_s, tr.y_m)
    psi = np.interp(t, tr.t_s, tr.psi_rad)
    v = np.interp(t, tr.t_s, np.hypot(tr.vx_mps, tr.vy_mps))
    delta = np.interp(t, tr.t_s, tr.delta_rad)
    r = np.interp(t, tr.t_s, tr.r_rad_s)
    slip = held_at_rest(np.interp(t, tr.t_s, np.arctan2(tr.vy_mps, tr.vx_mps)), v)
    if model == "KS":
        vx, vy = np.interp(t, tr.t_s, tr.vx_mps), np.interp(t, tr.t_s, tr.vy_mps)
        x, y, psi, v, r = kinematic_states(_VEHICLE_IDS[vehicle], dt, x, y, psi, vx, vy, r)
    delta = declared_steering(_VEHICLE_IDS[vehicle], model, dt, v, r, slip, delta)
    return [solution_state(step0 + int(k), float(x[k]), float(y[k]), float(psi[k]), float(v[k]), float(delta[k]),
                           float(r[k]), float(slip[k]), model) for k in steps]  # fmt: skip


def held_at_rest(slip: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The side slip with each state at rest (below ``REST_SPEED_MPS``) holding the last one's
    before: at rest ``atan2(v_y, v_x)`` is the angle of the tyres' millimetre rocking, near +-pi
    where the car rolls back a hair. The single-track model carries the slip as a state, and the
    declared steering follows its rate (:func:`declared_steering`): a jump of 3 rad into rest
    turned the step before otherwise, and the checker found the stop infeasible (measured: the
    stop from 3.6 m/s on BEL_Aarschot-3_1, its slip 0.22 -> -2.94 rad at rest)."""
    out = slip.copy()
    for k in range(1, out.size):
        if v[k] < REST_SPEED_MPS:
            out[k] = out[k - 1]
    return out


def kinematic_states(vehicle_id: int, dt: float, x: np.ndarray, y: np.ndarray, psi: np.ndarray, vx: np.ndarray,
                     vy: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, ...]:  # fmt: skip
    """The car's motion as states of CommonRoad's kinematic model (KS) of car ``vehicle_id``:
    ``(x, y, orientation, speed, yaw rate)``. The checker reads a KS state's rear axle ``b``
    behind its position along its orientation and moves that axle along the orientation
    (:func:`~avctl.vehicle.commonroad.rear_axle_distance`, ``commonroad_dc.feasibility``). A car
    whose tyres slip moves the point ``b`` behind its centre of gravity sideways too (``v_y - b r``):
    the orientation written is the direction that point moves, the speed its speed, and the
    position ``b`` ahead of it along that orientation. The body's yaw and centre of gravity would
    leave the checker's kinematic model behind in a bend at speed. Without side motion the state
    is the car's own; below walking pace, where the direction of motion says nothing, the body's
    yaw."""
    from avctl.vehicle.commonroad import rear_axle_distance

    b = rear_axle_distance(vehicle_id)
    rear_x, rear_y = x - b * np.cos(psi), y - b * np.sin(psi)
    vy_rear = vy - b * r
    speed = np.hypot(vx, vy_rear)
    moving = speed >= KS_STEER_MIN_SPEED_MPS
    heading = psi + np.where(moving, np.arctan2(vy_rear, np.maximum(vx, 1e-6)), 0.0)
    yaw_rate = np.gradient(np.unwrap(heading), dt) if heading.size > 1 else r
    return rear_x + b * np.cos(heading), rear_y + b * np.sin(heading), heading, speed, yaw_rate


def declared_steering(vehicle_id: int, model: str, dt: float, v: np.ndarray, r: np.ndarray, slip: np.ndarray,
                      own: np.ndarray) -> np.ndarray:  # fmt: skip
    """The steering angles a solution of the declared car and model holds at its states (``dt``
    apart; speed ``v``, yaw rate ``r``, side slip ``slip``) [rad]. The car the plant drives is not
    the declared one: its own angle (``own``) turns the declared car otherwise, and CommonRoad's
    checker, which simulates each step from the state it reads, finds it infeasible (measured: a car
    at the friction limit, 0.18 rad of its own steering over-rotated the BMW 320i's single-track
    model by 0.1 rad in 0.25 s). For ST, the angle with which the declared car's single-track model
    turns as the car does over each step (:func:`avctl.vehicle.commonroad.single_track_steering`);
    for KS, the one that gives the yaw rate kinematically on its wheelbase (``atan(l r / v)``); the
    car's own below walking pace. Within the declared car's steering angle, and its rate from state
    to state (a forward and a backward pass)."""
    from avctl.vehicle.commonroad import declared_limits, single_track_steering, wheelbase

    limits = declared_limits(vehicle_id)
    if model == "KS":
        delta = np.arctan(wheelbase(vehicle_id) * r / np.maximum(v, KS_STEER_MIN_SPEED_MPS))
    else:
        ahead = lambda a: np.append(np.diff(a), np.diff(a)[-1:]) / dt if a.size > 1 else np.zeros_like(a)  # noqa: E731
        delta = single_track_steering(vehicle_id, dt, v, r, slip, ahead(v), ahead(r), ahead(slip))
        delta = np.where(np.isfinite(delta), delta, own)
    delta = np.clip(delta, -limits.steer_max_rad, limits.steer_max_rad)
    step = limits.steer_rate_max_rad_s * dt
    for order in (range(1, delta.size), range(delta.size - 2, -1, -1)):
        for k in order:
            near = delta[k - 1] if order.step > 0 else delta[k + 1]
            delta[k] = min(max(delta[k], near - step), near + step)
    return delta


def write_solution(results: RunResult | list[RunResult], path: Path) -> Path | None:
    """Write the runs' trajectories (one a planning problem of one CommonRoad file) as one
    CommonRoad solution (see the module doc); None when the runs were not of a CommonRoad file."""
    results = results if isinstance(results, list) else [results]
    if not results or _source(results[0]) is None:
        return None
    from commonroad.common.solution import (
        CommonRoadSolutionWriter,
        CostFunction,
        PlanningProblemSolution,
        Solution,
        VehicleModel,
        VehicleType,
    )
    from commonroad.scenario.trajectory import Trajectory

    solutions = []
    for result in results:
        states = solution_states(result)
        vehicle, model, cost = declared(result)
        solutions.append(
            PlanningProblemSolution(
                planning_problem_id=_source(result)[2],
                vehicle_model=VehicleModel[model],
                vehicle_type=VehicleType[vehicle],
                cost_function=CostFunction[cost],
                trajectory=Trajectory(states[0].time_step, states),
            )
        )
    solution = Solution(_source(results[0])[0].scenario_id, solutions)
    # The writer's own pretty printing (minidom) takes a second for 20,000 states; ElementTree indents
    # the same XML in a fiftieth of that.
    root = ElementTree.fromstring(CommonRoadSolutionWriter(solution).dump(pretty=False))
    ElementTree.indent(root, space="  ")
    path.write_bytes(ElementTree.tostring(root, encoding="utf-8", xml_declaration=True))
    return path


def write_traffic(result: RunResult, path: Path) -> Path:
    """Write the scenario a run drove in (its road users as simulated) as a CommonRoad file."""
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile

    cr, problems, _ = _source(result)
    writer = CommonRoadFileWriter(
        cr, problems, author="avctl", affiliation="", source="avctl --traffic sumo", tags=cr.tags
    )
    writer.write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return path


def ego_obstacle(result: RunResult, obstacle_id: int) -> Any:
    """A run's car as a CommonRoad dynamic obstacle (its footprint along its solution's states), for
    the runs of the same file's other planning problems to meet."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import InitialState, KSState
    from commonroad.scenario.trajectory import Trajectory

    car = result.config["vehicle"]
    ahead = car["cg_to_front_axle_m"] + car["front_overhang_m"] - 0.5 * car["length_m"]
    states = []
    for st in solution_states(result):
        c, s = math.cos(st.orientation), math.sin(st.orientation)
        centre = st.position + ahead * np.array([c, s])
        states.append(KSState(time_step=st.time_step, position=centre, orientation=st.orientation,
                              velocity=st.velocity, steering_angle=st.steering_angle))  # fmt: skip
    shape = Rectangle(car["length_m"], car["width_m"])
    first = states[0]
    init = InitialState(time_step=first.time_step, position=first.position, orientation=first.orientation,
                        velocity=first.velocity, yaw_rate=0.0, slip_angle=0.0)  # fmt: skip
    prediction = TrajectoryPrediction(Trajectory(first.time_step + 1, states[1:]), shape) if len(states) > 1 else None
    return DynamicObstacle(obstacle_id, ObstacleType.CAR, shape, init, prediction)
