"""CommonRoad scenario files (``avctl run path/to/scenario.xml``; ``pip install avctl[commonroad]``).

Read with ``commonroad-io``; the first planning problem poses the question:

* **Start.** The car starts exactly at the planning problem's initial state: position, orientation,
  speed (a standing start included), yaw rate and side slip.
* **Route.** ``commonroad-route-planner`` (the CommonRoad team's) plans the lanelet routes from
  the lanelets under the start to the goal and picks, of those that run the car's way and whose
  corners the car can brake for from its initial speed, the one with the fewest lane changes,
  then the shortest. A start on no lanelet routes from the nearest lanelet
  that runs the car's way; the car drives onto it.
* **Reference path.** The route's centre line, from just behind the car (a car more than
  ``JOIN_DISTANCE_M`` off it first joins it along a tangent curve; a goal off every lanelet is
  left for along another, :func:`path_to_goal`, unless it faces back), smoothed until its radius
  is nowhere below the car's turning radius (least smoothing first, up to ``SMOOTHING_MAX_M`` RMS);
  what is still tighter is reported by the run (:meth:`avctl.road.path.Path.tighter_than`). Then,
  for the declared car's limits (``commonroad.keep_declared_limits``), eased within its lanes
  (:func:`eased_path`): where the centre line's
  curvature steps (a junction's turn into a straight, a lanelet joint), the line the car drives
  leaves it by up to a few decimetres, so that its curvature changes at half the rate and a car
  whose steering is slow (the declared car's 0.4 rad/s) takes the turn at a driver's speed.
* **Speed.** The goal's speed interval (its middle), else the speed that reaches the goal region
  at the middle of its time interval along the route (held after a launch from the initial speed
  at ``GOAL_LAUNCH_ACCEL_MPS2``; the controller's arrival cap does the timing), else the initial
  speed, or
  ``DEFAULT_SPEED_KPH`` when that is near zero. Capped per lanelet by MAX_SPEED signs, else by
  ``DEFAULT_LIMIT_KPH`` for its lanelet type (none for untyped lanelets); the planner then caps it
  by curvature, steering and friction. ``--set scenario.speed_kph=`` overrides it.
* **Other road users** (:class:`~avctl.road.traffic.Traffic`): every dynamic and static obstacle
  with its trajectory; collisions are judged by ``commonroad-drivability-checker``.
* **Goal** (:class:`~avctl.road.traffic.Goal`): the planning problem's goal region's own test
  (position, time, speed, orientation, as given), at the file's time step.

commonroad-io's console messages (format deprecations and the like) go to the ``avctl.commonroad``
logger, which ``avctl run`` writes to ``run.log`` in the run's directory.
"""

from avctl.road.commonroad.collision import collides_at
from avctl.road.commonroad.reading import LOG, planning_problem_ids, read_once, solution_state
from avctl.road.commonroad.road_users import recorded_states
from avctl.road.commonroad.scenario import load_commonroad

__all__ = [
    "load_commonroad",
    "planning_problem_ids",
    "read_once",
    "solution_state",
    "recorded_states",
    "collides_at",
    "LOG",
]
