"""Wind over time: speed and the direction it comes from (see :mod:`avctl.vehicle.aero`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avctl.road.profile import Profile
from avctl.vehicle.aero import wind_velocity


@dataclass(frozen=True)
class Wind:
    """Wind as seen at the car: speed [m/s] and from-direction [rad] as profiles over time."""

    speed_mps: Profile
    from_rad: Profile
    scale: float = 1.0
    """Multiplier on the speed (campaigns sweep it)."""

    @staticmethod
    def calm() -> Wind:
        return Wind(Profile.constant(0.0, "wind speed"), Profile.constant(0.0, "wind direction"))

    def velocity(self, t: float) -> tuple[float, float]:
        """The air's ground-frame velocity (wind_x, wind_y) [m/s] at time ``t``."""
        return wind_velocity(self.scale * float(self.speed_mps(t)), float(self.from_rad(t)))

    def speed_range_mps(self) -> tuple[float, float]:
        v = self.scale * np.asarray(self.speed_mps.values)
        return float(v.min()), float(v.max())
