"""The configuration of the other road users (``[traffic]``): recorded, or co-simulated in SUMO
(:mod:`avctl.traffic.sumo`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from avctl.config import check_nonnegative, check_positive, check_range

CAR_FOLLOW_MODELS = ("Krauss", "IDM", "EIDM", "ACC", "CACC")
"""SUMO's car-following models offered (``--carfollow.model``)."""


@dataclass(frozen=True)
class TrafficSettings:
    """Who drives the other road users of a scenario file."""

    mode: Literal["recorded", "sumo"] = "recorded"
    """``recorded``: the file's trajectories, as they were (they cannot see our car). ``sumo``: each
    vehicle enters at its recorded state and SUMO drives it from then on, toward where its recording
    went and at its recorded speed while nothing is in the way: it brakes for our car, and is
    synchronised with it every step (``pip install 'avctl[sumo]'``)."""
    seed: int = -1
    """SUMO's random seed (``--seed``); -1: the run's own ``run.seed``."""
    sigma: float = 0.0
    """Driver imperfection of SUMO's models, 0 (none: deterministic driving) to 1 [-] (SUMO's
    ``sigma``; its default 0.5 makes Krauss drivers dawdle at random)."""
    tau_s: float = 0.5
    """The time gap SUMO's drivers keep to the vehicle ahead [s] (SUMO's ``tau``; its default is 1).
    Measured on USA_US101's jam: at 1 s the recorded queue, made to keep SUMO's gaps, fell up to 12 m
    behind its recording and our car missed its goal window; at 0.5 s within 5.4 m (median 1.3 m)."""
    accel_mps2: float = 2.6
    """Their largest acceleration [m/s^2] (SUMO's passenger car's)."""
    decel_mps2: float = 4.5
    """The deceleration they brake with when they must [m/s^2] (SUMO's passenger car's)."""
    emergency_decel_mps2: float = 9.0
    """The most they can brake [m/s^2] (SUMO's passenger car's)."""
    car_follow_model: Literal["Krauss", "IDM", "EIDM", "ACC", "CACC"] = "Krauss"
    """SUMO's car-following model for every vehicle (``--carfollow.model``)."""
    follow_recording: bool = True
    """While its recording lasts, a vehicle aims at its recorded speed and lane (SUMO still brakes
    it for what is ahead, our car too); beyond it, SUMO's own model at the recording's top speed.
    Off: SUMO's model from the start, at that speed (the recording only gives routes)."""
    prediction: Literal["intent", "present"] = "intent"
    """What the planner expects of the road users SUMO drives (it never sees their simulated future):
    ``present``, their present state extrapolated (constant acceleration along their heading);
    ``intent``, their recordings as their drivers' intentions, from where they are now
    (:class:`avctl.planning.prediction.IntentFutures`; measured: 12 of the 14 dev files valid,
    against 11 with ``present``)."""
    sumo_folder: str = ""
    """A CommonRoad competition folder whose own network, routes and settings SUMO simulates (set by
    ``avctl run FOLDER``; :mod:`avctl.road.commonroad.interactive`). Empty: the file's recorded
    vehicles, handed to SUMO."""
    map_match_m: float = 3.0
    """A vehicle whose first state is farther than this from every SUMO lane stays recorded [m]."""
    route_extension_m: float = 300.0
    """Routes go on this far beyond the last road the recording reached [m] (a recording that ends at
    a stop line does not mean the car vanished)."""

    def __post_init__(self) -> None:
        check_range(self, "sigma", 0.0, 1.0)
        check_positive(self, "tau_s", "accel_mps2", "decel_mps2", "emergency_decel_mps2", "map_match_m")
        check_nonnegative(self, "route_extension_m")
        if self.emergency_decel_mps2 < self.decel_mps2:
            raise ValueError(
                f"emergency_decel_mps2 ({self.emergency_decel_mps2}) must be at least decel_mps2 ({self.decel_mps2})"
            )
