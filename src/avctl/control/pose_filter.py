"""The pose the controllers steer by: odometry corrected by the position and yaw sensors.

Each control step the last estimate is carried forward with the motion sensors (speeds and yaw
rate, averaged over the step: a second-order, constant-acceleration integration) and pulled toward
the measured pose by a steady-state Kalman gain per channel. The gains come from the sensors' data
sheet, the noise levels of ``PlantSettings``: the odometry's error per step ``q = (sigma_v ts)^2``
(yaw: ``(sigma_r ts)^2``) against the pose sensor's ``r = sigma^2``. Noise-free sensors give a gain
of 1 (the measurement itself). A non-finite pose (a dropout) is bridged by the odometry alone.

Ours, not the paper's: the paper steers by CarSim's exact states. With 2 cm GNSS-grade position
noise and 2 mrad yaw noise, raw poses put the noise straight into the MPC's lateral and heading
errors at every step; measured, the E-MPC then loses the CommonRoad multibody car on the lane change.
"""

from __future__ import annotations

import math

from avctl.vehicle.plant import Measurement

MOTION_FIELDS = ("vx_mps", "vy_mps", "r_rad_s", "delta_rad")
POSE_FIELDS = ("x_m", "y_m", "psi_rad")


def steady_state_gain(q: float, r: float) -> float:
    """Kalman gain of a random walk (process variance ``q`` per step) measured with variance ``r``.

    The prior variance solves ``p = (1 - k) p + q`` with ``k = p / (p + r)``, i.e. ``p^2 - q p - q r = 0``.
    """
    if r <= 0.0:
        return 1.0
    if q <= 0.0:
        return 0.0
    p = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r))
    return p / (p + r)


class PoseFilter:
    """Pose estimate (x, y, psi) from the pose and motion sensors at each control step."""

    def __init__(self, ts: float, gain_position: float = 1.0, gain_yaw: float = 1.0) -> None:
        self.ts, self.k_pos, self.k_yaw = ts, gain_position, gain_yaw
        self.reset()

    @classmethod
    def from_sensors(cls, ts: float, plant) -> PoseFilter:  # type: ignore[no-untyped-def]  # PlantSettings
        """Gains from the sensors' noise levels (all 1 when the sensors are noise-free)."""
        if not plant.noise:
            return cls(ts)
        k_pos = steady_state_gain((plant.noise_speed_mps * ts) ** 2, plant.noise_position_m**2)
        k_yaw = steady_state_gain((plant.noise_yaw_rate_rad_s * ts) ** 2, plant.noise_yaw_rad**2)
        return cls(ts, k_pos, k_yaw)

    def reset(self) -> None:
        self.pose: tuple[float, float, float] | None = None
        self.motion: tuple[float, float, float] | None = None
        self.t_last = math.nan

    def update(self, m: Measurement) -> tuple[tuple[float, float, float] | None, bool]:
        """The pose estimate after measurement ``m``, and whether the pose sensor had a fault.

        None when there is nothing to estimate from: no finite motion sensors, or a pose fault
        before any good pose.
        """
        pose_ok = all(math.isfinite(getattr(m, f)) for f in POSE_FIELDS)
        if not all(math.isfinite(getattr(m, f)) for f in MOTION_FIELDS):
            return None, not pose_ok
        motion = (m.vx_mps, m.vy_mps, m.r_rad_s)
        if self.pose is None or self.motion is None:
            self.pose = (m.x_m, m.y_m, m.psi_rad) if pose_ok else None
            self.motion, self.t_last = motion, m.t
            return self.pose, not pose_ok
        # Over the time since the last usable reading: one sample, or a whole sensor gap.
        dt = m.t - self.t_last if math.isfinite(m.t) and m.t > self.t_last else self.ts
        x, y, psi = self._predict(self.pose, self.motion, motion, dt)
        if pose_ok:
            x, y = (m.x_m, m.y_m) if self.k_pos == 1.0 else (x + self.k_pos * (m.x_m - x), y + self.k_pos * (m.y_m - y))
            psi = m.psi_rad if self.k_yaw == 1.0 else psi + self.k_yaw * math.remainder(m.psi_rad - psi, 2 * math.pi)
        self.pose, self.motion, self.t_last = (x, y, psi), motion, m.t
        return self.pose, not pose_ok

    @staticmethod
    def _predict(pose, before, now, dt):  # type: ignore[no-untyped-def]
        """Carry the pose over ``dt`` [s] with the motion averaged between its two ends."""
        x, y, psi = pose
        vx, vy, r = (0.5 * (a + b) for a, b in zip(before, now, strict=True))
        psi_mid = psi + 0.5 * r * dt
        x += (vx * math.cos(psi_mid) - vy * math.sin(psi_mid)) * dt
        y += (vx * math.sin(psi_mid) + vy * math.cos(psi_mid)) * dt
        return x, y, psi + r * dt
