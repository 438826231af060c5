"""The plant object: holds the state, advances it at its own fine step, and measures it.

``Plant.advance(command, env, dt)`` integrates the compiled two-track dynamics
(`avctl.vehicle.dynamics`) with RK4 at ``PlantSettings.step_s`` (1 ms by default; the step is
justified by the convergence test in ``tests/vehicle/test_plant.py``), holding the command and the
environment over ``dt``. The plant never knows who drives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

from avctl.config import check_nonnegative, check_positive
from avctl.errors import DivergenceError
from avctl.vehicle.dynamics import N_STATES, Out, State, evaluate, integrate, kernel_params
from avctl.vehicle.params import VehicleParams
from avctl.vehicle.tire import lateral_stiffness


@dataclass(frozen=True)
class Command:
    """What a controller sends to the car every control step."""

    throttle: float = 0.0
    """Throttle pedal [0, 1]."""
    brake_mpa: float = 0.0
    """Brake pressure command [MPa], 0 .. brake_max_pressure_mpa."""
    steer_rad: float = 0.0
    """Road-wheel angle command [rad], positive to the left."""


@dataclass(frozen=True)
class Environment:
    """Road and air at the car, held constant over one control step."""

    mu: float = 0.95
    """Road friction coefficient [-]."""
    grade_rad: float = 0.0
    """Road grade along the car's heading [rad], positive uphill."""
    bank_rad: float = 0.0
    """Road bank [rad], positive when the road slopes down to the car's left."""
    wind_x_mps: float = 0.0
    """Air velocity along ground X [m/s]."""
    wind_y_mps: float = 0.0
    """Air velocity along ground Y [m/s]."""

    def to_array(self) -> np.ndarray:
        return np.array([self.mu, self.grade_rad, self.bank_rad, self.wind_x_mps, self.wind_y_mps])


@dataclass(frozen=True)
class Measurement:
    """What the controllers and estimators see (with noise if the plant is set to add it)."""

    t: float
    """Time [s]."""
    x_m: float
    """Ground position X of the CG [m]."""
    y_m: float
    """Ground position Y of the CG [m]."""
    psi_rad: float
    """Yaw angle [rad] (continuous, not wrapped)."""
    vx_mps: float
    """Longitudinal body velocity [m/s]."""
    vy_mps: float
    """Lateral body velocity [m/s]."""
    r_rad_s: float
    """Yaw rate [rad/s]."""
    ax_mps2: float
    """Longitudinal acceleration an accelerometer at the CG reads [m/s^2]."""
    ay_mps2: float
    """Lateral acceleration an accelerometer at the CG reads [m/s^2]."""
    delta_rad: float
    """Road-wheel angle [rad]."""
    fy_front_n: float
    """Lateral force of the front axle, both tyres, in wheel axes [N]."""
    fy_rear_n: float
    """Lateral force of the rear axle [N]."""
    alpha_front_rad: float
    """Mean slip angle of the front tyres [rad]."""
    alpha_rear_rad: float
    """Mean slip angle of the rear tyres [rad]."""
    motor_torque_nm: float
    """Motor torque [N m]."""
    battery_current_a: float
    """Battery current of eq. 2 [A]."""

    @property
    def sideslip_rad(self) -> float:
        """Body side-slip angle beta = atan(v_y / v_x) [rad]."""
        return math.atan2(self.vy_mps, max(abs(self.vx_mps), 0.1))


NOISY_FIELDS = (
    "x_m",
    "y_m",
    "psi_rad",
    "vx_mps",
    "vy_mps",
    "r_rad_s",
    "ax_mps2",
    "ay_mps2",
    "delta_rad",
    "fy_front_n",
    "fy_rear_n",
    "alpha_front_rad",
    "alpha_rear_rad",
)


@dataclass(frozen=True)
class PlantSettings:
    """Integration and sensor settings of the plant."""

    step_s: float = 0.001
    """RK4 step [s]; 1 ms is converged to < 1e-4 relative (see the convergence test)."""
    noise: bool = False
    """Add zero-mean Gaussian noise with the standard deviations below to measurements."""
    noise_position_m: float = 0.02
    """Std of X, Y [m] (RTK GNSS)."""
    noise_yaw_rad: float = 0.002
    """Std of psi [rad]."""
    noise_speed_mps: float = 0.02
    """Std of v_x, v_y [m/s]."""
    noise_yaw_rate_rad_s: float = 0.002
    """Std of r [rad/s]."""
    noise_accel_mps2: float = 0.05
    """Std of a_x, a_y [m/s^2]."""
    noise_steer_rad: float = 0.0005
    """Std of the road-wheel angle [rad]."""
    noise_force_n: float = 50.0
    """Std of each axle lateral force [N]."""
    noise_slip_rad: float = 0.0005
    """Std of each axle slip angle [rad]."""
    commonroad_vehicle: int = 2
    """Which CommonRoad parameter set the CommonRoad plants use: 1 Ford Escort, 2 BMW 320i, 3 VW
    Vanagon (their vehicle 4, a semi-trailer truck, has no parameters for these models)."""

    def __post_init__(self) -> None:
        check_positive(self, "step_s")
        check_nonnegative(self, *[f.name for f in fields(self) if f.name.startswith("noise_")])
        if self.commonroad_vehicle not in (1, 2, 3):
            raise ValueError(
                f"commonroad_vehicle must be 1, 2 or 3 (4, their truck, has no multibody or single-track "
                f"parameters), got {self.commonroad_vehicle}"
            )
        if self.step_s > 0.01:
            raise ValueError(f"step_s must be <= 0.01 s for the tyre dynamics, got {self.step_s}")

    def noise_std(self) -> dict[str, float]:
        """Std of each noisy measurement field."""
        return {
            "x_m": self.noise_position_m,
            "y_m": self.noise_position_m,
            "psi_rad": self.noise_yaw_rad,
            "vx_mps": self.noise_speed_mps,
            "vy_mps": self.noise_speed_mps,
            "r_rad_s": self.noise_yaw_rate_rad_s,
            "ax_mps2": self.noise_accel_mps2,
            "ay_mps2": self.noise_accel_mps2,
            "delta_rad": self.noise_steer_rad,
            "fy_front_n": self.noise_force_n,
            "fy_rear_n": self.noise_force_n,
            "alpha_front_rad": self.noise_slip_rad,
            "alpha_rear_rad": self.noise_slip_rad,
        }


class PlantInterface(Protocol):
    """What the loop needs of a plant (ours, or CommonRoad's through ``avctl.vehicle.commonroad``)."""

    t: float
    params: VehicleParams

    def reset(
        self,
        x_m: float = 0.0,
        y_m: float = 0.0,
        psi_rad: float = 0.0,
        speed_mps: float = 0.0,
        t: float = 0.0,
        yaw_rate_rad_s: float = 0.0,
        sideslip_rad: float = 0.0,
    ) -> None: ...

    def advance(self, command: Command, env: Environment, dt: float) -> None: ...

    def measure(self) -> Measurement: ...

    def true_measurement(self) -> Measurement: ...

    def diagnostics(self) -> dict[str, float]: ...


class Plant:
    """The simulated car.

    Parameters
    ----------
    params
        Vehicle parameters.
    settings
        Integration step and sensor noise.
    rng
        Source of measurement noise (only used when ``settings.noise``).
    """

    def __init__(
        self, params: VehicleParams, settings: PlantSettings | None = None, rng: np.random.Generator | None = None
    ) -> None:
        self.params = params
        self.settings = settings or PlantSettings()
        self.kernel = kernel_params(params)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.state = np.zeros(N_STATES)
        self.t = 0.0
        self._u = np.zeros(3)
        self._env = Environment().to_array()
        self._outputs: np.ndarray | None = None  # forces at the current state, computed on demand
        self._truth: Measurement | None = None  # the true measurement at the current state, likewise

    def reset(
        self,
        x_m: float = 0.0,
        y_m: float = 0.0,
        psi_rad: float = 0.0,
        speed_mps: float = 0.0,
        t: float = 0.0,
        yaw_rate_rad_s: float = 0.0,
        sideslip_rad: float = 0.0,
    ) -> None:
        """Place the car at ``speed_mps`` (the speed's direction ``sideslip_rad`` off the body's),
        turning at ``yaw_rate_rad_s``, with free-rolling wheels and the steering straight."""
        self.state[:] = 0.0
        self.state[State.X], self.state[State.Y], self.state[State.PSI] = x_m, y_m, psi_rad
        vx = speed_mps * math.cos(sideslip_rad)
        self.state[State.VX], self.state[State.VY], self.state[State.R] = (
            vx,
            speed_mps * math.sin(sideslip_rad),
            yaw_rate_rad_s,
        )
        self.state[State.OMEGA_FL : State.OMEGA_RR + 1] = vx / self.params.wheel_radius_m
        self.t = t
        self._u[:] = 0.0
        self._outputs = self._truth = None

    def advance(self, command: Command, env: Environment, dt: float) -> None:
        """Integrate for ``dt`` seconds with ``command`` and ``env`` held.

        Raises
        ------
        DivergenceError
            If the state became non-finite; ``self.state`` and ``self.t`` then hold the last
            finite state and its time.
        """
        self._u[:] = (command.throttle, command.brake_mpa, command.steer_rad)
        self._env = env.to_array()
        h = self.settings.step_s
        n = max(1, round(dt / h))
        self._outputs = self._truth = None
        done = integrate(self.state, self._u, self._env, self.kernel, dt / n, n)
        self.t += done * dt / n
        if done < n:
            raise DivergenceError(
                f"plant diverged at t = {self.t:.3f} s (v_x = {self.state[State.VX]:.3g} m/s, "
                f"r = {self.state[State.R]:.3g} rad/s)",
                self.t,
                self.state.copy(),
            )

    def outputs(self) -> np.ndarray:
        """The intermediate forces (indices `O`) at the current state.

        Cached until the state changes through `advance` or `reset` (code that writes
        ``state`` directly must call `invalidate`).
        """
        if self._outputs is None:
            self._outputs = evaluate(self.state, self._u, self._env, self.kernel)[1]
        return self._outputs

    def invalidate(self) -> None:
        """Forget cached outputs after writing to ``state`` directly."""
        self._outputs = self._truth = None

    def derivative(self) -> np.ndarray:
        """The state derivative at the current state, command and environment."""
        return evaluate(self.state, self._u, self._env, self.kernel)[0]

    def diagnostics(self) -> dict[str, float]:
        """What the logs show beyond the measurement: actuator states, the tyres' true per-tyre
        cornering stiffness at the current loads (axle means) [N/rad], to judge the RLS by, and the
        battery energy drawn since the reset, net of regeneration [J]."""
        out, kernel = self.outputs(), self.kernel
        k = [
            lateral_stiffness(
                out[Out.FZ_FL + i],
                kernel.tire_lat_k1_fz0,
                kernel.tire_lat_stiffness_load_curvature,
                kernel.tire_nominal_load_n,
            )
            for i in range(4)
        ]
        return {
            "throttle": float(self.state[State.THROTTLE]),
            "brake_mpa": float(self.state[State.BRAKE_MPA]),
            "cf_true_n_rad": 0.5 * (k[0] + k[1]),
            "cr_true_n_rad": 0.5 * (k[2] + k[3]),
            "battery_energy_j": float(self.state[State.ENERGY_J]),
        }

    def true_measurement(self) -> Measurement:
        """The measurement without noise (cached until the state changes, like `outputs`)."""
        if self._truth is None:
            self._truth = self._measure_truth()
        return self._truth

    def _measure_truth(self) -> Measurement:
        x = self.state.tolist()  # Python floats: a numpy scalar per field costs more than the rest
        out = self.outputs().tolist()
        return Measurement(
            t=float(self.t),
            x_m=x[State.X],
            y_m=x[State.Y],
            psi_rad=x[State.PSI],
            vx_mps=x[State.VX],
            vy_mps=x[State.VY],
            r_rad_s=x[State.R],
            ax_mps2=out[Out.AX_SPEC],
            ay_mps2=out[Out.AY_SPEC],
            delta_rad=x[State.DELTA],
            fy_front_n=out[Out.FY_FL] + out[Out.FY_FL + 1],
            fy_rear_n=out[Out.FY_FL + 2] + out[Out.FY_FL + 3],
            alpha_front_rad=0.5 * (out[Out.ALPHA_FL] + out[Out.ALPHA_FL + 1]),
            alpha_rear_rad=0.5 * (out[Out.ALPHA_FL + 2] + out[Out.ALPHA_FL + 3]),
            motor_torque_nm=out[Out.MOTOR_TORQUE],
            battery_current_a=out[Out.BATTERY_POWER] / self.params.battery_voltage_v,
        )

    def measure(self) -> Measurement:
        """The measurement the controllers get: true values plus noise when enabled."""
        m = self.true_measurement()
        return noisy(m, self.settings, self.rng) if self.settings.noise else m


def noisy(m: Measurement, settings: PlantSettings, rng: np.random.Generator) -> Measurement:
    """``m`` with zero-mean Gaussian noise of the settings' standard deviations added."""
    values = {f.name: getattr(m, f.name) for f in fields(m)}
    for name, std in settings.noise_std().items():
        if std > 0:
            values[name] += float(rng.normal(0.0, std))
    return Measurement(**values)
