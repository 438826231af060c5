"""The planning layer: what the car is asked to drive, re-planned as it goes.

A planner (:class:`~avctl.planning.interfaces.Planner`) turns an observation (the car's state, the
map and route, the road users' expected futures, the goal) into a time-stamped trajectory over a
horizon (:class:`~avctl.planning.interfaces.Plan`); the coordinated controller tracks the latest.
``lane`` (:mod:`avctl.planning.lane`) is the route's centre line at the controller's own speed,
the paper's setup and the default for built-in scenarios; ``frenet``
(:mod:`avctl.planning.frenet`) samples lane changes, passing, following, stopping and arrival in the
goal's window in the route's Frenet frame, the default for CommonRoad files. It uses the road and
vehicle packages and the settings; the controller uses it.
"""
