"""``--planner reactive``: commonroad-reactive-planner (the CommonRoad team's Frenet sampling
planner, BSD) behind the :class:`~avctl.planning.interfaces.Planner` protocol, for comparison.

It is run as its own examples run it: its default configuration updated with the file's scenario
and planning problem, its time step the file's, the route's reference path, the desired speed it
takes from the planning problem, and at each plan a reset to the car's state (its rear axle, as it
expects; its states shifted back to the car's reference point). Where it finds no trajectory the
plan raises, and the loop drives on the last plan or brakes (:mod:`avctl.sim.replanning`), as for
any planner. ``pip install 'avctl[reactive]'``; CommonRoad files only.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from avctl.errors import ConfigError
from avctl.planning.interfaces import Observation, Plan, PlannerSetup
from avctl.road.path import Path, project_many

LOG = logging.getLogger("avctl.planning")


class PlannerFailed(RuntimeError):
    """The reactive planner found no trajectory."""


class ReactivePeer:
    """commonroad-reactive-planner (see the module doc)."""

    name = "reactive"

    def __init__(self, setup: PlannerSetup) -> None:
        try:
            from commonroad_clcs.config import CLCSParams
            from commonroad_rp.reactive_planner import ReactivePlanner
            from commonroad_rp.utility.config import ReactivePlannerConfiguration
            from commonroad_rp.utility.utils_coordinate_system import CoordinateSystem
        except ImportError:
            why = "--planner reactive needs commonroad-reactive-planner: pip install 'avctl[reactive]'"
            raise ConfigError(why) from None
        source = setup.scenario.source
        if source is None:
            raise ConfigError("--planner reactive plans on CommonRoad files only (it needs the file's scenario)")
        cr, problems, problem_id = source
        self.scenario = setup.scenario
        config = ReactivePlannerConfiguration()
        config.update(scenario=cr, planning_problem=problems.planning_problem_dict[problem_id])
        config.planning.dt = float(cr.dt)
        config.planning.time_steps_computation = max(int(round(setup.config.planning.horizon_s / cr.dt)), 2)
        config.planning.__post_init__()  # the horizon follows the two
        # Its time sampling asserts a shortest manoeuvre of two steps at least (0.4 s by default:
        # on a file of 0.25 s steps it raised AssertionError at every plan).
        config.sampling.t_min = max(config.sampling.t_min, 2.0 * float(cr.dt))
        config.debug.logging_level = "CRITICAL"
        # One process: its kinematic check forks six workers per plan by default, which the plan's
        # time budget (a timer signal) can interrupt mid-exchange (measured: a run hung on USA_US101).
        config.debug.multiproc = False
        logging.getLogger("commonroad_rp").setLevel(logging.CRITICAL)
        self.dt = float(cr.dt)
        self.step0 = 0 if setup.scenario.goal is None else setup.scenario.goal.step0
        self.planner = ReactivePlanner(config)
        path = setup.scenario.path
        # Its own set_reference_path hands commonroad-clcs 2025.2 no parameters, which that version
        # requires: the coordinate system is built here with CLCS's defaults.
        reference = np.column_stack(path.position(path.s[:: max(1, int(round(1.0 / path.ds)))]))
        self.planner.set_reference_path(coordinate_system=CoordinateSystem(reference, clcs_params=CLCSParams()))
        self.rear_m = float(self.planner.vehicle_params.wb_rear_axle)
        self.reset()

    def reset(self) -> None:
        self._s_guess = 0.0

    def plan(self, obs: Observation) -> Plan:
        from commonroad_rp.state import ReactivePlannerState

        m, planner = obs.meas, self.planner
        k = self.step0 + int(round(obs.t_s / self.dt))
        c, s = math.cos(m.psi_rad), math.sin(m.psi_rad)
        v = max(math.hypot(m.vx_mps, m.vy_mps), 0.0)
        state = ReactivePlannerState(
            time_step=k, position=np.array([m.x_m - self.rear_m * c, m.y_m - self.rear_m * s]),
            orientation=m.psi_rad, velocity=v, acceleration=float(getattr(m, "ax_mps2", 0.0)),
            yaw_rate=m.r_rad_s, steering_angle=m.delta_rad,
        )  # fmt: skip
        planner.reset(initial_state_cart=state, collision_checker=planner.collision_checker,
                      coordinate_system=planner.coordinate_system)  # fmt: skip
        planner.set_desired_velocity(current_speed=v)
        result = planner.plan()
        if result is None:
            raise PlannerFailed("commonroad-reactive-planner found no trajectory")
        states = result[0].state_list
        psi = np.unwrap(np.array([st.orientation for st in states], dtype=float))
        x = np.array([st.position[0] for st in states], dtype=float) + self.rear_m * np.cos(psi)
        y = np.array([st.position[1] for st in states], dtype=float) + self.rear_m * np.sin(psi)
        t = obs.t_s + self.dt * (np.array([st.time_step for st in states], dtype=float) - k)
        speed = np.array([st.velocity for st in states], dtype=float)
        accel = np.array([getattr(st, "acceleration", 0.0) or 0.0 for st in states], dtype=float)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        keep = np.concatenate([[True], np.diff(arc) > 1e-6])  # a standing plan repeats its position
        if keep.sum() < 2:  # standing: a short stub along the heading to steer by
            x = np.array([x[0], x[0] + 0.5 * c])
            y = np.array([y[0], y[0] + 0.5 * s])
            psi, arc, keep = np.full(2, psi[0]), np.array([0.0, 0.5]), np.ones(2, dtype=bool)
            t, speed, accel = t[:2], np.zeros(2), np.zeros(2)
        kappa = np.gradient(np.unwrap(psi[keep]), arc[keep]) if keep.sum() > 2 else np.zeros(int(keep.sum()))
        path = Path.from_samples(arc[keep] - arc[0], x[keep], y[keep], psi[keep], kappa)
        s_route, _, _ = project_many(self.scenario.path, x[keep], y[keep], self._s_guess, 10.0, 400.0)
        self._s_guess = float(s_route[0])
        return Plan(
            t,
            x,
            y,
            psi,
            speed,
            accel,
            np.interp(arc, arc[keep], kappa),
            path,
            True,
            route_s_m=np.interp(path.s, arc[keep] - arc[0], s_route),
            kind=f"reactive, {speed[-1]:.1f} m/s",
        )


__all__ = ["PlannerFailed", "ReactivePeer"]
