"""The following policy: the road user ahead on the route shapes the speed the PID tracks.

Adaptive cruise control with a constant time gap (ours; the paper has no traffic). Each step the
road users present (:class:`~avctl.road.traffic.Traffic`, read at the current time) are projected
on the reference path; the nearest one ahead whose footprint reaches into the car's corridor is
the lead. A pedestrian or cyclist whose own trajectory enters the corridor ahead within
``preview_s`` (a vehicle: within ``VEHICLE_PREVIEW_S``), moving across the path (not along it),
is a standing target where it enters, unless it will have crossed well before the car, driving
on from its present speed, gets there.
With the bumper-to-bumper gap ``g`` and the lead's speed
along the path ``v_l``, the desired gap is ``g* = d_0 + T v`` and the speed to track

    v_follow = min(v_l + (g - g*) / tau,  sqrt(v_l^2 + 2 b (g - d_0)))      for g >= g*
    v_follow = min(v_l (g - d_0) / (g* - d_0), sqrt(v_l^2 + 2 b (g - d_0)))  for g < g*

(the first terms close the gap error in about ``tau``, or, inside the desired gap, drop behind
a lead in proportion rather than brake to a stop for a gap that is merely short; the second is the
speed from which a comfortable deceleration ``b`` still stops ``d_0`` behind a lead that stops),
never below zero. The gap's correction lowers the followed speed by no more than
``gap_recovery_decel_mps2`` (1 m/s^2: a car that cuts in close is dropped behind gently, as ACC
systems do; braking hard for a gap that is merely short stopped the car in a dense urban queue,
where the traffic behind ran into it); the stopping bound, which is safety, may ask for more.
The planner's speed (curvature, steering, friction) is the ceiling: the PID tracks
``min(v_planned, v_follow)``, so following never asks for more than the road allows and the
road never pushes the car into the lead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from avctl.road.path import Path, interp_uniform, project_point
from avctl.road.traffic import RoadUser, Traffic
from avctl.settings.control import FollowSettings

STANDING_LEAD_MPS = 0.5
"""A lead slower than this is treated as standing [m/s]."""
ALONG_MAX_RAD = math.radians(30.0)
"""A moving pedestrian or cyclist heading within this of the path runs along it, not across."""
CROSSING_STEP_S = 0.25
"""Time step at which a pedestrian's or cyclist's trajectory is read for a crossing [s]."""
CROSSING_CLEAR_S = 1.0
"""Time the car and a crossing road user keep between them at the crossing [s]."""
ARRIVAL_ACCEL_MPS2 = 1.5
"""Acceleration with which a car is assumed to drive on to a crossing [m/s^2] (the planner's)."""
VEHICLE_PREVIEW_S = 1.0
"""A vehicle's trajectory is read this far ahead for a crossing [s]: the last second before it
pulls into the car's way, not the whole of a pedestrian's preview (see :meth:`Follower._crossing`)."""
FINAL_APPROACH_DECEL_MPS2 = 0.5
"""Deceleration of the last metres up to a standing lead [m/s^2] (a gentle stop)."""


@dataclass(frozen=True)
class Lead:
    """The road user the car follows at one step."""

    user: RoadUser
    gap_m: float
    """Bumper-to-bumper gap along the path [m]."""
    speed_mps: float
    """Its speed along the path [m/s] (0 for a crossing pedestrian's target)."""


def _runs_along(path: Path, state: tuple[float, float, float, float], s_ego: float) -> bool:
    """Whether a moving road user heads within ``ALONG_MAX_RAD`` of the path's direction."""
    x, y, psi, v = state
    if v < STANDING_LEAD_MPS:
        return False
    p = path.project(x, y, s_guess=s_ego, back_m=50.0, ahead_m=200.0)
    return abs(math.remainder(psi - float(path.heading_at(p.s_m)), 2 * math.pi)) < ALONG_MAX_RAD


class Follower:
    """The lead and the speed to follow it at (see the module doc)."""

    def __init__(self, settings: FollowSettings, traffic: Traffic, path: Path, front_m: float, width_m: float):
        """``front_m``: the car's front end ahead of its reference point; ``width_m``: its width."""
        self.settings, self.traffic, self.path = settings, traffic, path
        self.front_m, self.half_width_m = front_m, 0.5 * width_m
        self.reset()

    def reset(self) -> None:
        self.v_last: float | None = None

    def lead(self, t: float, s_ego: float, v_ego: float = 0.0) -> Lead | None:
        """The nearest road user in the car's way ahead at time ``t`` for a car at ``s_ego``
        driving ``v_ego``, or None."""
        s = self.settings
        if not s.enabled or not len(self.traffic):
            return None
        found = self._nearest(t, s_ego, max(v_ego, 0.0))
        if found is None:
            self.v_last = None
        return found

    def ahead(self, t: float, s_ego: float, x_ego: float, y_ego: float) -> Lead | None:
        """The nearest road user ahead in the car's corridor, where the car is (``x_ego``,
        ``y_ego``: beside the route when it passes), at ``t``: no crossings, no state. What the
        trace logs under a planner's timed plan, which has made room for it. Within the lookahead
        (one farther along the path is no lead, even where its projection stops at the search's
        end); compiled, as the loop asks at every step (:func:`_nearest_ahead`)."""
        if not self.settings.enabled or not len(self.traffic):
            return None
        which, (x, y, psi, v) = self.traffic.snapshot(t)
        if not which.size:
            return None
        path, length, width = self.path, *self.traffic.sizes[:, which]
        lo, hi = path.window(s_ego, 2.0, self.settings.lookahead_m)
        i, gap, speed = _nearest_ahead(
            path.s, path.x, path.y, path.heading, lo, hi, x, y, psi, v, length, width, x_ego, y_ego, s_ego,
            self.front_m, self.half_width_m + self.settings.corridor_margin_m, self.settings.lookahead_m,
            path.length_m,
        )  # fmt: skip
        return None if i < 0 else Lead(self.traffic.users[which[i]], gap, speed)

    def _nearest(self, t: float, s_ego: float, v_ego: float) -> Lead | None:
        best: Lead | None = None
        for user, (x, y, psi, v) in self.traffic.at(t):
            preview = self.settings.preview_s if user.vulnerable else VEHICLE_PREVIEW_S
            found = self._in_the_way(user, x, y, psi, v, s_ego)
            if found is None and v >= STANDING_LEAD_MPS:
                found = self._crossing(user, t, s_ego, v_ego, preview)
            if found is not None and (best is None or found.gap_m < best.gap_m):
                best = found
        return best

    def _in_the_way(self, user: RoadUser, x: float, y: float, psi: float, v: float, s_ego: float) -> Lead | None:
        p = self.path.project(x, y, s_guess=s_ego, back_m=2.0, ahead_m=self.settings.lookahead_m)
        # Past the lookahead (where the projection stops at the search's end) it is no lead.
        if p.s_m <= s_ego or p.s_m >= self.path.length_m + 1.0 or p.s_m > s_ego + self.settings.lookahead_m:
            return None
        heading = float(self.path.heading_at(p.s_m))
        rel = psi - heading
        # Its footprint's half extent across the path.
        across = 0.5 * (abs(user.width_m * math.cos(rel)) + abs(user.length_m * math.sin(rel)))
        along = 0.5 * (abs(user.length_m * math.cos(rel)) + abs(user.width_m * math.sin(rel)))
        if abs(p.lateral_error_m) - across > self.half_width_m + self.settings.corridor_margin_m:
            return None
        gap = p.s_m - s_ego - self.front_m - along
        return Lead(user, gap, max(v * math.cos(rel), 0.0))

    def _crossing(self, user: RoadUser, t: float, s_ego: float, v_ego: float, preview_s: float) -> Lead | None:
        """A pedestrian or cyclist whose trajectory enters the corridor ahead of the car's front
        within the preview, moving across the path: a standing target where it enters. One moving
        along it is no crossing: ahead, in the corridor, it is a lead; beside or behind the car,
        it is being passed or passes. None either when, at the car's present speed, it will have
        left the corridor ``CROSSING_CLEAR_S`` before the car's front gets there.

        Vehicles are read ``VEHICLE_PREVIEW_S`` ahead only: without the right of way, which the
        map does not say, a 3 s preview of every car that may pull out stopped the car for those
        that would wait for it (measured: two CommonRoad files lost their goals to it); the last
        second before a car pulls in is not a question of right of way (measured: a car waiting at
        a T-junction drove off into an oncoming car turning across it)."""
        now = user.state(t)
        if now is None or _runs_along(self.path, now, s_ego):
            return None
        entry: Lead | None = None
        leaves = math.inf
        for k in range(1, 1 + round(preview_s / CROSSING_STEP_S)):
            state = user.state(t + CROSSING_STEP_S * k)
            if state is None:
                break
            found = self._in_the_way(user, state[0], state[1], state[2], 0.0, s_ego)
            if entry is None and found is not None:
                entry = found
            elif entry is not None and found is None:
                leaves = CROSSING_STEP_S * k
                break
        if entry is None or entry.gap_m <= 0.0:  # no crossing, or one beside the car
            return None
        # It has crossed CROSSING_CLEAR_S before the car's front gets there, driving on from its
        # present speed at ARRIVAL_ACCEL_MPS2 (a standing car does not stay standing: judged at its
        # present speed, every crossing ahead of it was harmless, it drove off into one).
        arrive = (math.sqrt(v_ego**2 + 2.0 * ARRIVAL_ACCEL_MPS2 * entry.gap_m) - v_ego) / ARRIVAL_ACCEL_MPS2
        if leaves + CROSSING_CLEAR_S < arrive:
            return None
        return entry

    def speed(self, lead: Lead, v_ego: float, dt: float) -> float:
        """The speed to track behind ``lead`` [m/s], ``dt`` after the last call [s]."""
        s = self.settings
        desired = s.standstill_m + s.time_gap_s * max(v_ego, 0.0)
        if lead.gap_m >= desired:
            closing = lead.speed_mps + (lead.gap_m - desired) / s.gap_time_constant_s
        else:  # too close: slower than the lead in proportion, down to standing at d_0
            closing = lead.speed_mps * (lead.gap_m - s.standstill_m) / max(desired - s.standstill_m, 1e-6)
        room = max(lead.gap_m - s.standstill_m, 0.0)
        if lead.speed_mps < STANDING_LEAD_MPS:
            # Behind a standing lead the time gap's law would creep up to d_0 for ever (the gap
            # error shrinks with the speed); a gentle stop at FINAL_APPROACH_DECEL_MPS2 ends it.
            closing = max(closing, math.sqrt(2.0 * FINAL_APPROACH_DECEL_MPS2 * room))
        stopping = math.sqrt(max(lead.speed_mps**2 + 2.0 * s.comfort_decel_mps2 * room, 0.0))
        # The gap's correction lowers the followed speed by no more than the gap-recovery rate;
        # only the stopping bound (safety) may ask for more.
        last = v_ego if self.v_last is None else self.v_last
        closing = max(closing, last - s.gap_recovery_decel_mps2 * dt)
        self.v_last = max(min(closing, stopping), 0.0)
        return self.v_last


@njit(cache=True)
def _nearest_ahead(table_s, xs, ys, hs, lo, hi, x, y, psi, v, length, width, x_ego, y_ego,  # type: ignore[no-untyped-def]
                   s_ego, front_m, corridor_m, lookahead_m, path_length_m):  # fmt: skip
    """:meth:`Follower.ahead` over the road users (x, y, psi, v, length, width): (the nearest's
    index or -1, its gap, its speed along the path). Each is projected on the path within the
    table window [lo, hi); one farther from the car than the lookahead, the car's distance from
    its station and the corridor allow cannot be in the corridor ahead and is not projected."""
    _, d_ego, _ = project_point(table_s, xs, ys, hs, lo, hi, x_ego, y_ego)
    ds = table_s[1] - table_s[0]
    q = min(max(s_ego, 0.0), table_s[-1])
    off = math.hypot(interp_uniform(q, table_s, xs) - x_ego, interp_uniform(q, table_s, ys) - y_ego)
    best, best_gap, best_speed = -1, math.inf, 0.0
    for i in range(x.shape[0]):
        extent = 0.5 * math.hypot(length[i], width[i])
        reach = lookahead_m + abs(s_ego - q) + off + abs(d_ego) + extent + corridor_m + 2.0 * ds + 1.0
        if (x[i] - x_ego) ** 2 + (y[i] - y_ego) ** 2 > reach**2:
            continue
        s, d, heading = project_point(table_s, xs, ys, hs, lo, hi, x[i], y[i])
        if not (s_ego < s < path_length_m + 1.0 and s <= s_ego + lookahead_m):
            continue
        rel = psi[i] - heading
        across = 0.5 * (abs(width[i] * math.cos(rel)) + abs(length[i] * math.sin(rel)))
        if abs(d - d_ego) - across > corridor_m:
            continue
        along = 0.5 * (abs(length[i] * math.cos(rel)) + abs(width[i] * math.sin(rel)))
        gap = s - s_ego - front_m - along
        if gap < best_gap:
            best, best_gap, best_speed = i, gap, max(v[i] * math.cos(rel), 0.0)
    return best, best_gap, best_speed
