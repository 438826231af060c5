"""Vehicle parameters: one frozen dataclass, loaded from a TOML preset (``data/vehicles``).

Every field is SI, its unit in its name. Sources: "Table I" (the paper), "[code]" (the authors'
published MATLAB/CarSim code), "assumed" (our choice, with the reason in the preset file).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

from avctl.config import check_nonnegative, check_positive, check_range, from_dict, read_toml
from avctl.errors import ConfigError

GRAVITY_MPS2 = 9.81
"""Gravitational acceleration [m/s^2]."""


@dataclass(frozen=True)
class VehicleParams:
    """Everything the plant needs to know about the car."""

    # --- body ---------------------------------------------------------------------------------
    mass_kg: float
    """Total mass [kg]. Table I."""
    yaw_inertia_kgm2: float
    """Yaw moment of inertia about the CG [kg m^2]. Table I (printed there as N.m)."""
    cg_to_front_axle_m: float
    """CG to front axle distance l_f (the paper's b) [m]. Table I / [code]."""
    cg_to_rear_axle_m: float
    """CG to rear axle distance l_r (the paper's a) [m]. Table I / [code]."""
    cg_height_m: float
    """CG height above ground, for load transfer [m]. Assumed."""
    track_front_m: float
    """Front track width [m]. Assumed."""
    track_rear_m: float
    """Rear track width [m]. Assumed."""
    width_m: float
    """Overall body width, for cone gates and footprints [m]. Assumed."""
    length_m: float
    """Overall body length [m]. Assumed."""
    front_overhang_m: float
    """Front bumper ahead of the front axle [m]. Assumed."""
    roll_stiffness_front_share: float
    """Share of lateral load transfer carried by the front axle [-]. Assumed."""
    load_transfer_time_constant_s: float
    """Lag of the quasi-static load transfer (pitch/roll settling) [s]. Assumed."""
    # --- aerodynamics and resistance ----------------------------------------------------------
    drag_coefficient: float
    """Aerodynamic drag coefficient C_d [-]. Table I."""
    frontal_area_m2: float
    """Frontal area A_f [m^2]. Table I."""
    air_density_kgm3: float
    """Air density rho [kg/m^3]. Table I."""
    side_force_coefficient: float
    """Side force coefficient on the side area [-]. Assumed."""
    side_area_m2: float
    """Projected side area for crosswind [m^2]. Assumed."""
    center_of_pressure_ahead_of_cg_m: float
    """Side-force centre of pressure ahead of the CG [m]; > 0 turns the nose downwind. Assumed."""
    rolling_resistance_coefficient: float
    """Rolling resistance C_r [-]. Table I."""
    # --- tyres ------------------------------------------------------------------------------------
    wheel_radius_m: float
    """Effective rolling radius R_w [m]. Table I."""
    wheel_inertia_kgm2: float
    """Spin inertia of one wheel I_w [kg m^2]. Table I."""
    wheel_damping_nms: float
    """Viscous spin damping of one wheel B_d [N m s/rad]. Table I."""
    tire_nominal_load_n: float
    """Nominal vertical load F_z0 of the load-dependent tyre terms [N]. Assumed."""
    tire_long_b: float
    """Longitudinal Magic Formula B (eq. 5) [-]. [code]."""
    tire_long_c: float
    """Longitudinal Magic Formula C [-]. [code]."""
    tire_long_d: float
    """Longitudinal Magic Formula D at mu = 1 [-]. [code]."""
    tire_long_e: float
    """Longitudinal Magic Formula E [-]. [code]."""
    tire_lat_b: float
    """Lateral Magic Formula B at the nominal load [-]. PAPER.md (common dry set)."""
    tire_lat_c: float
    """Lateral Magic Formula C [-]. PAPER.md."""
    tire_lat_d: float
    """Lateral Magic Formula D at mu = 1 and the nominal load [-]. PAPER.md."""
    tire_lat_e: float
    """Lateral Magic Formula E [-]. PAPER.md."""
    tire_lat_stiffness_load_curvature: float
    """p_Ky2: cornering stiffness ~ sin(2 atan(F_z / (p_Ky2 F_z0))) [-]. Assumed (MF 5.2 form)."""
    tire_lat_friction_load_sensitivity: float
    """p_Dy2: lateral peak D = D0 (1 + p_Dy2 (F_z - F_z0)/F_z0) [-]. Assumed."""
    tire_long_relaxation_length_m: float
    """Longitudinal relaxation length sigma_x of transient slip [m]. Assumed."""
    tire_low_speed_m_s: float
    """Speed below which slip definitions are regularised [m/s]. Assumed."""
    # --- powertrain (eq. 2-4) -----------------------------------------------------------------
    motor_max_torque_nm: float
    """Motor torque limit below base speed [N m]. [code]."""
    motor_max_power_w: float
    """Motor power limit above base speed [W]. [code]."""
    motor_max_speed_rad_s: float
    """Motor speed above which no torque is produced [rad/s]. [code]."""
    motor_efficiency: float
    """Motor efficiency eta of eq. 2 [-]. Table I."""
    battery_voltage_v: float
    """Battery voltage u_b of eq. 2 [V]. Assumed."""
    regen_braking: bool
    """Blended brakes: the motor brakes first, the friction brakes add the rest. The paper's model
    has friction brakes only (``false``). Assumed: on, as in every production EV."""
    regen_max_power_w: float
    """Generating power limit of the motor and inverter [W]. Assumed."""
    battery_max_charge_current_a: float
    """Charge current the battery accepts [A]; with u_b, the regeneration's power cap. Assumed."""
    regen_fade_speed_mps: float
    """Below this speed regeneration fades linearly to zero and the friction brakes take over [m/s].
    Assumed (EVs hand over to the friction brakes at walking pace)."""
    gear_ratio: float
    """Single-gear ratio k_g (eq. 3) [-]. Table I."""
    driven_axle: Literal["front", "rear", "all"]
    """Which axle the motor drives, through an open differential. Assumed: front."""
    throttle_time_constant_s: float
    """First-order lag of the throttle actuator [s]. [code]."""
    # --- brakes (eq. 6) -----------------------------------------------------------------------
    brake_friction_coefficient: float
    """Pad friction f_b [-]. Table I."""
    brake_bore_m: float
    """Brake actuator bore B_a [m]. [code]."""
    brake_pad_mean_radius_m: float
    """Brake pad mean radius R_m [m]. Table I."""
    brake_front_share: float
    """Share of total brake torque on the front axle [-]. Assumed."""
    brake_max_pressure_mpa: float
    """Brake pressure at full pedal [MPa]. [code]."""
    brake_time_constant_s: float
    """First-order lag of the brake actuator [s]. [code]."""
    brake_abs: bool
    """Anti-lock: brake torque fades out between the two ABS slips below. Assumed: on."""
    brake_abs_slip_start: float
    """Longitudinal slip at which ABS starts to release on a dry road (mu 1) [-]; on a road of mu,
    mu times it, as the tyre's peak slip (:func:`~avctl.vehicle.brakes.abs_factor`). Assumed."""
    brake_abs_slip_full: float
    """Longitudinal slip at which ABS has released the brake entirely on a dry road [-]; scaled by
    mu as the start. Assumed."""
    brake_hold_speed_rad_s: float
    """Wheel speed below which brake torque is regularised (static friction) [rad/s]. Assumed."""
    # --- steering actuator --------------------------------------------------------------------
    steer_max_rad: float
    """Road-wheel angle limit of the rack [rad]. Assumed."""
    steer_rate_max_rad_s: float
    """Road-wheel angle rate limit of the actuator [rad/s]. Assumed."""
    steer_time_constant_s: float
    """First-order lag of the steering actuator [s]. Assumed."""
    # --- stability electronics ----------------------------------------------------------------
    traction_control: bool = True
    """Traction control: the motor's torque fades out while a driven wheel's drive slip is between
    the two ABS slips above (the same tyre's peak), as ABS fades a wheel's brake. Assumed: on, as
    in every car with stability control. Without it, an open differential lets a lifted inner
    wheel spin: on the paper's lane change on mu 0.4, untold, the inner front wheel ran at twice
    the road's speed through the first lane change (slip 1.2) and gave its side force away."""

    def __post_init__(self) -> None:
        check_positive(
            self,
            "mass_kg",
            "yaw_inertia_kgm2",
            "cg_to_front_axle_m",
            "cg_to_rear_axle_m",
            "cg_height_m",
            "track_front_m",
            "track_rear_m",
            "width_m",
            "length_m",
            "load_transfer_time_constant_s",
            "frontal_area_m2",
            "air_density_kgm3",
            "wheel_radius_m",
            "wheel_inertia_kgm2",
            "tire_nominal_load_n",
            "tire_long_b",
            "tire_long_c",
            "tire_long_d",
            "tire_lat_b",
            "tire_lat_c",
            "tire_lat_d",
            "tire_lat_stiffness_load_curvature",
            "tire_long_relaxation_length_m",
            "tire_low_speed_m_s",
            "motor_max_torque_nm",
            "motor_max_power_w",
            "motor_max_speed_rad_s",
            "battery_voltage_v",
            "regen_fade_speed_mps",
            "gear_ratio",
            "throttle_time_constant_s",
            "brake_bore_m",
            "brake_pad_mean_radius_m",
            "brake_max_pressure_mpa",
            "brake_time_constant_s",
            "brake_hold_speed_rad_s",
            "steer_max_rad",
            "steer_rate_max_rad_s",
            "steer_time_constant_s",
        )
        check_nonnegative(
            self,
            "front_overhang_m",
            "drag_coefficient",
            "side_force_coefficient",
            "side_area_m2",
            "rolling_resistance_coefficient",
            "wheel_damping_nms",
            "brake_friction_coefficient",
            "regen_max_power_w",
            "battery_max_charge_current_a",
        )
        check_range(self, "roll_stiffness_front_share", 0.0, 1.0)
        check_range(self, "brake_front_share", 0.0, 1.0)
        check_range(self, "motor_efficiency", 0.0, 1.0, lo_open=True)
        check_range(self, "tire_long_e", -10.0, 1.0)
        check_range(self, "tire_lat_e", -10.0, 1.0)
        check_range(self, "tire_lat_friction_load_sensitivity", -1.0, 1.0)
        if not 0 < self.brake_abs_slip_start < self.brake_abs_slip_full < 1:
            raise ValueError("need 0 < brake_abs_slip_start < brake_abs_slip_full < 1")
        if self.steer_max_rad >= 1.2:
            raise ValueError(f"steer_max_rad must be < 1.2 rad, got {self.steer_max_rad}")

    @property
    def wheelbase_m(self) -> float:
        """Wheelbase l_f + l_r [m]."""
        return self.cg_to_front_axle_m + self.cg_to_rear_axle_m

    @property
    def drive_front_share(self) -> float:
        """The front axle's share of the drive [-] (an open differential between the axles of an
        all-wheel drive: half)."""
        return {"front": 1.0, "rear": 0.0, "all": 0.5}[self.driven_axle]

    @property
    def static_axle_loads_n(self) -> tuple[float, float]:
        """Static (front, rear) axle loads on a flat road [N]."""
        w = self.mass_kg * GRAVITY_MPS2
        return w * self.cg_to_rear_axle_m / self.wheelbase_m, w * self.cg_to_front_axle_m / self.wheelbase_m


def axle_grip_share(car: VehicleParams) -> tuple[float, float]:
    """What driving and braking at ``a_x`` take of the most loaded axle's grip, per the share a
    turn takes at ``a_y`` of the same size, (driving, braking) [-]: the friction circle in the
    car's accelerations is that much narrower in ``a_x`` (the speed planner's passes, the joint
    MPC's ellipse). Per axle, its share of the traction (by the
    driven axles) or of the braking (by the brake split) over its share of the weight, the
    largest of the two axles. A turn's side forces split as the weight does (each axle's
    ``F_y = m a_y l_other / L``), so at that ratio the two take the same share of an axle's grip.
    The load transfer is left out: the margin covers it (2 m/s^2 moves 4 % of the weight)."""
    front_weight = car.cg_to_rear_axle_m / car.wheelbase_m

    def share(front: float) -> float:
        return max(front / front_weight, (1.0 - front) / (1.0 - front_weight))

    return share(car.drive_front_share), share(car.brake_front_share)


def preset_path(name: str) -> Path:
    """The file of a shipped vehicle preset, such as ``paper_sedan``."""
    base = resources.files("avctl") / "data" / "vehicles"
    path = Path(str(base / f"{name}.toml"))
    if not path.is_file():
        names = sorted(p.stem for p in Path(str(base)).glob("*.toml"))
        raise ConfigError(f"unknown vehicle preset {name!r} (known: {', '.join(names)})")
    return path


def load_vehicle(name_or_path: str | Path = "paper_sedan", overrides: dict | None = None) -> VehicleParams:
    """Load a vehicle preset by name, or a complete vehicle TOML file by path.

    ``overrides`` (a dict of field -> value) is applied on top, with the same checks.
    """
    p = Path(name_or_path)
    path = p if p.suffix == ".toml" else preset_path(str(name_or_path))
    data = read_toml(path)
    table = data.get("vehicle", data)
    if overrides:
        table = {**table, **overrides}
    return from_dict(VehicleParams, table, f"{path.name}: [vehicle]")
