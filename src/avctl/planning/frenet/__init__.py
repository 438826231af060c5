"""The sampling planner (``--planner frenet``): Werling et al. (ICRA 2010) in the route's Frenet frame.

Each plan samples, from the car's state projected on the route's reference path:

* **lateral** manoeuvres: quintics ``d(s)`` of the offset from the path, from the car's offset,
  slope and curvature to the centre of the lane it is in, of the route's lane, or of a neighbour
  (``scenario.lanes``: one that runs the same way, or a two-way road's oncoming lane where the line
  may be crossed), each centre and ``planning.lane_offsets_m`` beside it, over
  ``planning.lateral_times_s`` at the current speed (and gentler ones at walking pace). Offsets as
  functions of the station, not of time: a standing car does not move sideways;
* **longitudinal** manoeuvres: quartics reaching a speed (shares of the desired speed, the speed
  that arrives at the goal mid-window, a hard launch), quintics stopping at a station (before
  the end of the mapped road) and keeping the time gap behind the nearest road user of each lane,
  over ``planning.longitudinal_times_s``; held at their end speed (or standing) to the horizon.

Every pair is tested against the car's limits (:func:`joint_feasible`: the curvature the car can
steer and its change over ``planning.steer_rate_window_s`` at the car's steering rate, the lateral
acceleration, the friction circle of the assumed friction, the acceleration bound that falls with
speed, the road's speed cap, the drivable corridor with the footprint's corners, the road's end);
the feasible pairs are ordered by cost (lateral jerk, offset from the route's lane, a lane change,
time over an oncoming lane; longitudinal jerk and acceleration, the departure from the desired
speed, arrival outside the goal's time window; and the terms TR1 ranks by: the steering rate, the
offset from the lane centre, nearness to the road user ahead), and tested for collision against
every road user's predicted poses over the horizon, cheapest first
(:func:`avctl.planning.collision.first_collision`, with a car closing from behind as much as one
ahead). The first free one is the plan. None free within ``planning.max_collision_checks``: of
those tested and the braking manoeuvres the car can steer, the one whose first contact comes last
(or never, without the headway), logged and named in the plan's note.

The package, by job: :mod:`~avctl.planning.frenet.setting` (what the planner knows of the car and
the road, the run's fixed setting), :mod:`~avctl.planning.frenet.goal` (the desired speed, the
caps, the goal's timing), :mod:`~avctl.planning.frenet.longitudinal` and
:mod:`~avctl.planning.frenet.lateral` (the candidates), :mod:`~avctl.planning.frenet.costs` (the
pairs' costs), :mod:`~avctl.planning.frenet.checks` (the compiled checks against the car's limits,
the road and the road users), :mod:`~avctl.planning.frenet.choice` (the choice and the fallback)
and :mod:`~avctl.planning.frenet.planner` (the plan).
"""

from avctl.planning.frenet.checks import candidate_poses, joint_feasible
from avctl.planning.frenet.planner import FrenetPlanner
from avctl.planning.frenet.setting import CarModel, RoadSpeed

__all__ = ["CarModel", "FrenetPlanner", "RoadSpeed", "candidate_poses", "joint_feasible"]
