"""The file's other road users (:class:`~avctl.road.traffic.Traffic`): every dynamic and static
obstacle with its recorded states, judged by :mod:`avctl.road.commonroad.collision`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avctl.road.commonroad.collision import collision_test
from avctl.road.commonroad.reading import LOG, exact_value, xy_of
from avctl.road.scenario import StartState
from avctl.road.traffic import RoadUser, Traffic


def _is_the_ego(obstacle: Any, start: StartState) -> bool:
    """An obstacle that starts where and as the planning problem's car does is the ego's own
    recording (files converted from other formats often keep it)."""
    init = obstacle.initial_state
    if exact_value(getattr(init, "time_step", 0)) != 0 or getattr(init, "position", None) is None:
        return False
    x, y = xy_of(init.position)
    same_heading = (
        abs(math.remainder(exact_value(getattr(init, "orientation", None)) - start.psi_rad, 2 * math.pi)) < 0.1
    )
    return math.hypot(x - start.x_m, y - start.y_m) < 0.5 and same_heading


def recorded_states(obstacle: Any) -> list[tuple[int, tuple[float, float, float, float]]]:
    """An obstacle's states as (time step, (x, y, orientation, speed)): its initial state, then its
    trajectory's (a position given as a shape: its centre)."""
    states = [obstacle.initial_state]
    trajectory = getattr(getattr(obstacle, "prediction", None), "trajectory", None)
    if trajectory is not None:
        states += list(trajectory.state_list)
    return [
        (int(exact_value(s.time_step)), (*xy_of(s.position), exact_value(getattr(s, "orientation", None)),
                                    exact_value(getattr(s, "velocity", None))))
        for s in states
    ]  # fmt: skip


def recorded_traffic(cr: Any, start: StartState, step0: int, others: tuple[Any, ...] = ()) -> Traffic:
    """Every dynamic and static obstacle (but the ego's own recording) and ``others`` (dynamic
    obstacles of the same file's other planning problems' solutions), with the drivability
    checker's collision test; times relative to the scenario's step ``step0``."""
    users, shapes = [], []
    # Static by where it is listed (``in`` would compare it with each static obstacle: commonroad-io
    # warns at each comparison of two kinds, a thousand lines in a run's log on a loading bay).
    listed = [(o, False) for o in [*cr.dynamic_obstacles, *others]] + [(o, True) for o in cr.static_obstacles]
    for obstacle, static in listed:
        if _is_the_ego(obstacle, start):
            LOG.info("obstacle %s starts where the car does: taken for the ego's own recording", obstacle.obstacle_id)
            continue
        shape = obstacle.obstacle_shape
        length = float(getattr(shape, "length", 2 * getattr(shape, "radius", 0.5)))
        width = float(getattr(shape, "width", 2 * getattr(shape, "radius", 0.5)))
        rows = recorded_states(obstacle)
        kept = rows[:1] if static else rows
        x, y, psi, v = (np.array(c) for c in zip(*(state for _, state in kept), strict=True))
        t = np.array([0.0 if static else (k - step0) * cr.dt for k, _ in kept])
        users.append(RoadUser(int(obstacle.obstacle_id), obstacle.obstacle_type.value, length, width, t, x, y, psi, v))
        shapes.append(obstacle)
    return Traffic(tuple(users), collision_test(shapes, users, cr.dt, step0) if users else None)
