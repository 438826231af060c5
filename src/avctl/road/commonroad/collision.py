"""The collision judge: commonroad-drivability-checker's collision objects of the road users, asked
only where a broad phase (each one's box over all time, its steps) says they may touch the car.
"""

from __future__ import annotations

import atexit
import gc
import math
from typing import Any

import numpy as np

from avctl.imports import collision_checker
from avctl.road.commonroad.reading import LOG
from avctl.road.traffic import RoadUser

_CHECKER_OBJECTS: list[list[Any]] = []


def _release_objects() -> None:
    for objects in _CHECKER_OBJECTS:
        objects.clear()
    gc.collect()


def _release_at_exit(objects: list[Any]) -> None:
    """Free the collision checker's compiled objects before the interpreter's teardown, which
    otherwise reports each one still alive on stderr (nanobind's leak report): a scenario held
    by a script's global would keep them to the end."""
    if not _CHECKER_OBJECTS:
        atexit.register(_release_objects)
    _CHECKER_OBJECTS.append(objects)


def collision_test(obstacles: list[Any], users: list[RoadUser], dt: float, step0: int):  # type: ignore[no-untyped-def]
    """``collision(t, x, y, psi, length, width)`` with commonroad-drivability-checker, or None
    without it (the run then judges no collisions and says so)."""
    try:
        import commonroad_dc.pycrcc as pycrcc

        collision_checker()  # its collision module imports matplotlib.pyplot and never calls it
        from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import create_collision_object
    except ImportError:
        LOG.warning("commonroad-drivability-checker is not installed: collisions are not judged")
        return None
    objects = [create_collision_object(o) for o in obstacles]
    _release_at_exit(objects)
    # The broad phase: the box each obstacle's occupancies stay in over all time, and the steps it
    # is there; only those whose box the car's circle reaches are asked (the loop asks every step,
    # of tens of parked cars).
    reach = np.array([_reach_m(o) for o in obstacles])
    box = np.array([[np.min(u.x_m), np.max(u.x_m), np.min(u.y_m), np.max(u.y_m)] for u in users]).reshape(-1, 4)
    box += reach[:, None] * [-1.0, 1.0, -1.0, 1.0]
    box[~np.isfinite(box).all(axis=1)] = [-math.inf, math.inf, -math.inf, math.inf]  # unknown: always asked
    timed = np.array([hasattr(o, "obstacle_at_time") for o in objects], dtype=bool)  # time-variant
    steps = np.array(
        [[o.time_start_idx(), o.time_end_idx()] if is_timed else [-(2**62), 2**62]
         for o, is_timed in zip(objects, timed, strict=True)],
        dtype=np.int64,
    ).reshape(-1, 2)  # fmt: skip
    # ... and, for those with a state at each scenario step (and the reach of their shape), the
    # circle around that step's state: a car on the same road is near by its box at every step.
    stepwise = [math.isfinite(reach[i]) and (u.t_s.size == 1 or bool(np.all(np.abs(np.diff(u.t_s) - dt) < 1e-9)))
                for i, u in enumerate(users)]  # fmt: skip
    # The static ones in one checker of their own, asked once a step (tens of parked cars beside
    # the road are near at every step); which one, only when it says there is a collision.
    statics = [pycrcc.CollisionChecker()]
    _release_at_exit(statics)
    for i in np.flatnonzero(~timed):
        statics[0].add_collision_object(objects[i])

    def collision(
        t: float, x: float, y: float, psi: float, length: float, width: float, skip: frozenset[int] = frozenset()
    ) -> RoadUser | None:
        ego = pycrcc.RectOBB(0.5 * length, 0.5 * width, psi, x, y)
        k = step0 + round(t / dt)
        r = 0.5 * math.hypot(length, width)
        near = (box[:, 0] - r <= x) & (x <= box[:, 1] + r) & (box[:, 2] - r <= y) & (y <= box[:, 3] + r)
        near &= (steps[:, 0] <= k) & (k <= steps[:, 1])
        if not (~timed & near).any() or not statics[0].collide(ego):
            near &= timed
        for i in np.flatnonzero(near):
            user = users[i]
            if user.id in skip:
                continue
            if stepwise[i]:
                at = user.state((k - step0) * dt)
                if at is None or (at[0] - x) ** 2 + (at[1] - y) ** 2 > (reach[i] + r) ** 2:
                    continue
            if collides_at(objects[i], ego, k):
                return user
        return None

    return collision


def collides_at(obj: Any, ego: Any, k: int) -> bool:
    """Whether the drivability checker's collision object ``obj`` touches ``ego`` at the
    scenario's time step ``k`` (a time-variant one only within its steps)."""
    if hasattr(obj, "obstacle_at_time"):  # a TimeVariantCollisionObject
        if not obj.time_start_idx() <= k <= obj.time_end_idx():
            return False
        obj = obj.obstacle_at_time(k)
    return bool(obj.collide(ego))


def _reach_m(obstacle: Any) -> float:
    """How far an obstacle's occupancy reaches from its state's position [m] (its shape's farthest
    point), or inf where its occupancies are not its shape at its states (a set-based prediction,
    an uncertain position, a shape of another kind)."""
    prediction = getattr(obstacle, "prediction", None)
    states = [obstacle.initial_state]
    if prediction is not None:
        if getattr(prediction, "trajectory", None) is None:
            return math.inf
        states += list(prediction.trajectory.state_list)
    if any(not isinstance(getattr(s, "position", None), np.ndarray) for s in states):
        return math.inf
    return _shape_reach(getattr(prediction, "shape", None) or obstacle.obstacle_shape)


def _shape_reach(shape: Any) -> float:
    """A shape's farthest point from its local origin [m], inf for a kind not known here."""
    kind = type(shape).__name__
    if kind == "ShapeGroup":
        return max((_shape_reach(s) for s in shape.shapes), default=math.inf)
    if kind == "Polygon":
        return float(np.max(np.hypot(*np.asarray(shape.vertices, dtype=float).T)))
    centre = float(np.hypot(*np.asarray(getattr(shape, "center", (0.0, 0.0)), dtype=float)))
    if kind == "Rectangle":
        return centre + 0.5 * math.hypot(float(shape.length), float(shape.width))
    if kind == "Circle":
        return centre + float(shape.radius)
    return math.inf
