"""The configuration sections of the controllers: the speed PID and its pedal logic, the LPV-MPC,
the estimators, the following policy, the speed planner and the classical peers. Each field is
documented with its meaning, unit and source ("Table II", "[code]", "ours"); the code each
configures imports it from here (and re-exports it), so that the schema sits below every package
that reads it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from avctl.config import check_nonnegative, check_positive, check_range
from avctl.vehicle.params import VehicleParams


@dataclass(frozen=True)
class MPCSettings:
    """LPV-MPC settings; defaults are Table II (see ``data/controllers`` for the [code] preset)."""

    cost: Literal["standard", "enhanced"] = "enhanced"
    """Eq. 20 (``standard``, the paper's "MPC") or eq. 25 (``enhanced``, the paper's "E-MPC")."""
    horizon: int = 9
    """Prediction horizon N_p [steps]. Table II."""
    control_horizon: int = 9
    """Control horizon N_c [steps]; the paper does not give it, we take N_p."""
    sample_time_s: float = 0.1
    """Controller sample time T_s [s]. Table II."""
    q_lateral: float = 35.0
    """Weight on the lateral error [1/m^2]. Table II, Q = diag(35, 3.25)."""
    q_heading: float = 3.25
    """Weight on the heading error [1/rad^2]. Table II."""
    heading_weight_speed_mps: float = 3.0
    """Schedule the heading weight with speed, ``q_heading (1 + (v_x / this)^2)`` [m/s] (ours; 0 keeps
    Table II's constant weight). The heading error is the cross-track rate over v_x
    (``de_y/dt ~ v_x e_psi``), so a constant heading weight damps the cross-track motion less and
    less as the speed grows; the scheduled one keeps a cross-track-rate weight at every speed."""
    q_yaw_rate: float = 0.25
    """Weight on the yaw rate's deviation from the path's, ``r - v_x kappa`` [s^2/rad^2] (ours; 0 is
    the paper's cost): damps the yaw motion the output weights leave free."""
    q_cross_track_rate: float = 1.0
    """Weight on the cross-track rate ``de_y/dt = v_y + v_x e_psi`` [s^2/m^2] (ours; 0 is the
    paper's cost). Unlike a heading weight it does not fight the side slip a car has in a steady
    bend (there the heading error is ``-beta`` but the cross-track rate is zero)."""
    r_steer_rate: float = 1.25
    """Weight on the steering increment [1/rad^2]. Table II."""
    beta: float = 2.0
    """Enhanced cost's decay base: stage j weighs beta^-j. Table II has 3.5; ours is 2.0: with 3.5
    the stage weights fall by 43 within three steps, the cost sees little beyond the steering lag
    and the closed loop's fast mode is damped at 0.33-0.45 above 15 m/s; with 2.0 at >= 0.52 over
    the whole grid of ``benchmarks/mpc_damping.py`` (with this cost's other weights), and the
    paper's runs are as accurate or more (docs/robustness.md)."""
    rho: float = 15.0
    """Enhanced cost's quadratic slack weight. Table II."""
    rho_linear: float = 1000.0
    """Enhanced cost's linear slack weight (exact penalty; ours, see the module doc)."""
    slack_max: float = 0.5
    """Upper bound of the slack eps, as a share of each softened bound (Table II's epsilon; ours:
    the rows are scaled by their bounds, so that one slack means the same for the side-slip
    velocity, the lateral error and the yaw rate)."""
    steer_max_rad: float = math.pi / 6
    """|u| bound of eq. 23 [rad]. Table II."""
    steer_step_max_rad: float = math.pi / 12
    """|du| bound of eq. 22, per step [rad]. Table II."""
    sideslip_steer_bound: bool = True
    """Tighten the steering bound by eq. 15 at the current speed (where it applies: see
    ``sideslip_free_lateral_accel_mps2``)."""
    sideslip_free_lateral_accel_mps2: float = 4.0
    """Eq. 15 applies only where the steering it allows would turn the car harder than this
    [m/s^2]; below that speed (about 7 m/s) the bound rises to the steering that turns the car at
    this lateral acceleration, up to the car's lock (:mod:`avctl.control.stability`). 0 applies
    eq. 15 at every speed (the paper). Ours: 4 m/s^2 is brisk urban cornering, well inside a dry
    road's grip; at the paper's speeds it changes nothing."""
    lateral_error_max_m: float = 1.0
    """State constraint on the lateral error [m] (eq. 24; the paper gives no limits)."""
    sideslip_state_bound: bool = True
    """State constraint |v_y| <= v_x tan(beta_max) (eq. 13 on the model's state)."""
    yaw_rate_friction_share: float = 0.0
    """State constraint |r| <= share mu g / v_x (0 disables). The paper gives no limits for eq. 24;
    this one keeps the plan within the tyres' grip (as in envelope control, Beal and Gerdes 2013):
    measured on ``s_bend_wet.toml`` (0.3 m initial offset, mu 0.6): the E-MPC with the exact
    steering lag loses control without it and holds with 0.9; with its default (rate-limited)
    steering model it holds without it."""
    discretisation: Literal["zoh", "euler"] = "zoh"
    """Exact zero-order hold, or the paper's forward Euler."""
    steering_lag_s: float = 0.0
    """Steering actuator lag in the prediction model [s]; 0 is the paper's model (the command is
    applied at once). With ``match_actuator`` the coordinator sets it (``steering_lag_model``)."""
    match_actuator: bool = True
    """Make the MPC know the car's steering actuator (ours): its rate limit caps
    ``steer_step_max_rad`` and its lag enters the model (``with_steering_lag``). Measured: with the
    paper's instant-steering model both costs go unstable on a 0.05 s, 1 rad/s actuator, and a du
    bound above the actuator's rate turns a 0.3 m initial offset into a limit cycle."""
    steering_lag_model: Literal["auto", "exact", "rate-limited"] = "auto"
    """Which lag ``match_actuator`` puts in the model: the actuator's own time constant
    (``exact``; ``auto`` is the same, for both costs), or that plus half the ramp of a full,
    rate-limited step (``rate-limited``, :func:`~avctl.control.lpv_model.rate_limited_lag`: 0.1 s
    for ours and the CommonRoad BMW). The slower model detunes the loop while the actuator
    saturates, but in small moves it inverts an actuator slower than the car's: around the
    unsaturated actuator its linear loop has a real pole beyond -1 at 7.5-20 m/s for both costs
    (``mismatch_*`` in ``benchmarks/mpc_damping.py``). With the terminal cost, the exact lag holds
    every case of ``benchmarks/bench_robustness.py``."""
    min_speed_mps: float = 1.0
    """The model is scheduled at no less than this speed (it is singular at v_x = 0) [m/s]."""
    rejoin_lateral_accel_mps2: float = 3.0
    """A lateral error is closed along a reference whose lateral speed changes by no more than
    this and reaches no more than ``sqrt(a |e_y|)`` (so that it can stop within ``a``), heading no
    more than ``REJOIN_HEADING_MAX_RAD`` across the path [m/s^2] (:func:`rejoin_reference`; the
    lateral bound of eq. 24 widens to a car already beyond it; ours; 0 is the paper's zero reference, which asks
    for the whole offset at the first step: measured, a 1.5 m offset at 25 m/s then swung the lateral
    acceleration by +-8.8 m/s^2 and spun the car). Errors of a few centimetres close within a step
    either way."""
    disturbance_time_constant_s: float = 0.8
    """Estimate the lateral and yaw acceleration the model does not predict, with this time
    constant, and predict with it (offset-free MPC, :mod:`avctl.control.disturbance`) [s]; 0 is off
    (the paper's MPC). Measured: 0.2 s is the most accurate on our plant (general run 4.6 cm) but
    on the commonroad-mb plant it falls into a 1.25 Hz limit cycle (DEU_A9 0.53 m, the lane change
    on mu 0.5 0.26 m), and around tyres 0.6-1.6 x the model's its linear loop is unstable at
    35 m/s (``tyre_mismatch_spectral_radius`` of ``benchmarks/mpc_damping.py``: 1.34); 0.35-0.6 s
    still leave DEU_A9 or an ISO 3888-1 cone on that plant; 0.8 s holds every case on both plants
    (0.94 with that mismatch)."""
    terminal_weight: Literal["last-stage", "first-stage"] = "first-stage"
    """What the terminal cost is scaled by: the first stage's weight (beta^-1 for the enhanced
    cost), or the last one's (beta^-Np, the tail of eq. 25's decay, which is too light to matter:
    measured, it leaves the E-MPC's closed-loop poles where they were)."""
    input_decay: bool = False
    """Enhanced cost: decay the increments' weights as the outputs' (eq. 25, on); off weighs every
    increment as the first (ours). With eq. 25's decay the later increments cost next to nothing,
    so they alone meet the terminal cost and the first move stays the greedy one-step answer:
    measured, the closed loop then keeps its 0.1 damping with or without a terminal cost."""
    terminal_cost: bool = True
    """Weigh the last predicted state by the infinite-horizon cost-to-go ``P`` of the model at the
    current schedule (the stabilising Riccati solution with the same Q and R), scaled by the last
    stage's weight (beta^-Np for the enhanced cost). Ours, not the paper's: with it the horizon's
    end no longer cuts the future off, so the loop is stable by construction at every speed,
    stiffness and steering model (``benchmarks/mpc_damping.py``)."""

    def __post_init__(self) -> None:
        check_positive(
            self,
            "horizon",
            "control_horizon",
            "sample_time_s",
            "steer_max_rad",
            "steer_step_max_rad",
            "beta",
            "min_speed_mps",
            "lateral_error_max_m",
        )
        check_nonnegative(
            self,
            "q_lateral",
            "q_heading",
            "rho",
            "rho_linear",
            "slack_max",
            "steering_lag_s",
            "yaw_rate_friction_share",
            "sideslip_free_lateral_accel_mps2",
            "rejoin_lateral_accel_mps2",
            "disturbance_time_constant_s",
        )
        if not self.r_steer_rate > 0:
            raise ValueError(f"r_steer_rate must be > 0 (the QP needs it), got {self.r_steer_rate}")
        if self.control_horizon > self.horizon:
            raise ValueError(f"control_horizon ({self.control_horizon}) must not exceed horizon ({self.horizon})")
        if self.horizon > 100:
            raise ValueError(f"horizon must be <= 100 steps, got {self.horizon}")


@dataclass(frozen=True)
class JointSettings:
    """The joint LPV-MPC's longitudinal half (``--controller joint-mpc``; its lateral half takes
    ``[mpc]``'s settings, its constraints softened as the enhanced cost's). Ours: the paper's
    future work."""

    cost: Literal["standard", "enhanced"] = "standard"
    """The stage weights of its cost: eq. 20's, all alike (``standard``), or eq. 25's decay
    ``beta^-j`` (``enhanced``); the constraints are softened by slacks either way (the friction
    ellipse needs them), their exact penalty scaled by the stages' total weight. Measured: with
    eq. 20's stages the dry paper runs' lateral MSE is 8.7e-06 (lane change) and 1.19e-04
    (general) against 1.66e-05 and 1.61e-04 with eq. 25's, the general run's speed MSE 0.0099
    against 0.0174; on ``benchmarks/bench_limits.py``'s 120 cases it is worse than the better
    pair controller on 25 against 32, smaller in 64 of them and larger in 29 (both never
    failing where the pair ends ok); least closed-loop damping 0.529 against 0.525 (with
    ``r_jerk`` 0.07, as the figures before)."""

    q_speed: float = 35.0
    """Weight on the speed error [1/(m/s)^2]. Measured on the two paper runs (dry): 20 tracks the
    lane change's speed 23 % worse than the PID, 50 the general run's path 20 % worse than the
    E-MPC (the speed then follows the plan's every step); 35 with ``r_jerk`` 0.07 sat between
    (with eq. 25's stage weights; for ``r_jerk`` now, see there)."""
    q_station: float = 2.0
    """Weight on the station error to a timed plan [1/m^2] (none without one). The station and the
    speed close a slow loop through the powertrain's lag; at 2 its slowest pole is 0.95 (0.98 at
    0.2), its damping above the lateral loop's (``benchmarks/mpc_damping.py``)."""
    r_jerk: float = 0.15
    """Weight on the jerk of the acceleration command, ``(du_a / T_s)^2`` [s^6/m^2]. Measured with
    eq. 20's stage weights: at 0.07 the dry runs' speed MSE is 0.0142 (lane change) and 0.0099
    (general), the lane change's jerk RMS 0.98, and on ``bench_limits.py`` the joint MPC is worse
    than the better pair controller on 25 cases (median largest error 0.151 m); at 0.15 0.0163,
    0.0141, 0.94, 24 cases and 0.114 m; at 0.6 19 cases, but 3 runs fail where the pair's do not
    and the lane change's speed MSE is 0.050."""
    jerk_max_mps3: float = 10.0
    """Bound on the acceleration command's rate [m/s^3] (the pedal logic limits the jerk felt)."""
    friction_margin: float = 0.95
    """The friction ellipse's radius is this share of ``mu_hat g``. Measured on the dry general
    run: at 0.9 the facets bind in the sharp bend's transient and the lateral MSE is 1.13x the
    E-MPC's, at 0.95 1.10x; at mu 0.6 untold the largest error is 0.029 m at either."""
    friction_facet_spacing_deg: float = 36.0
    """The angle between the facets of the friction ellipse, tangents to its circle all around,
    one at each stage's reference point [deg]: the polygon is at most ``1 / cos(half of it)``
    outside the circle (5 % at 36 deg: with the margin, within ``mu_hat g``). Each facet is a row
    of the QP: the step is 1.8x the lateral MPC's at 45 deg, 1.9x at 36, 1.95x at 30."""
    speed_weight_friction_power: float = 4.0
    """The speed error's weight is ``q_speed min(mu_hat, 1)^this`` (ours): on a road of less grip
    the speed loop asks for proportionally gentler accelerations (at 4 its bandwidth scales with
    mu; see :meth:`~avctl.control.joint_mpc.JointMPC.speed_weight`). 0 keeps ``q_speed`` on every
    road. On a dry road (``mu_hat`` 1) nothing changes. Measured on ``benchmarks/bench_limits.py``
    (with the speed bound that never brakes): worse than the better pair controller on 16 cases
    of 120 at 0, 9 at 2, 11 at 3, 10 at 4 and at 5; the geometric mean of its largest error over
    the pair's 0.96, 0.95, 0.91, 0.91 and 0.92."""
    pedal_rise_rows: bool = True
    """The QP knows the pedal logic's limit on the rise of the wheel force (``pid.jerk_max_mps3``:
    releasing the brake, applying the throttle): the predicted acceleration rises no faster,
    softened by the speed's slack (ours). Without it the model releases a hard braking within the
    brakes' lag, the pedals take seconds, and the car falls far below the plan: on ISO 3888-2,
    entered 4 m/s above it, to 1.5 m/s where the plan asked for 8.4 (speed MSE 7.3 (m/s)^2, 2.1
    with it); on ``bench_limits.py`` it is 1.05 m wide there on mu 0.4 against 0.07 m with it. The
    paper's dry runs never bind it."""
    plan_terminal: bool = True
    """The terminal cost's steady state is the plan's acceleration at the horizon's end, and the
    horizon is to end above the plan by what the pedals' release will lose where the free
    response brakes harder than the plan there (``(a_plan - a)^2 / (2 j)`` at
    ``pid.jerk_max_mps3``; ours). Off: a steady speed, whose pull to end every braking ramp
    within the horizon left the car 0.54 m/s above the plan through the brakings of the general
    run at mu 0.4 in wind x2 (2.35 m off the path in its last bend, 0.72 m with it). Measured on
    ``benchmarks/bench_limits.py``, before the plant's ABS acted at the road's own peak slip:
    worse than the better pair controller on 13 cases against 15, the geometric mean of its
    largest error 0.98 of that without; with the release's loss left out, ISO 3888-2 (entered
    4 m/s above the plan) fell 6.2 m/s below it."""
    speed_tolerance_mps: float = 0.2
    """The speed's bound is the planner's plus this [m/s] (what noise may add)."""
    disturbance_time_constant_s: float = 0.4
    """Time constant of the estimate of the acceleration the model misses [s] (offset-free speed):
    the pedal logic's coasting band and jerk limits are outside the model, and 0.4 s tracks the
    paper runs' speed 10-25 % closer than 1 s."""
    disturbance_hold_grip_share: float = 0.5
    """That estimate is held while the step plans to use more than this share of the friction
    ellipse (conditional integration, ours): near the grip, what the car misses is the tyres'
    limit, and a command raised to make it up spins the driven wheels and takes the side force
    the path needs. Measured on ``benchmarks/bench_limits.py``'s 120 cases: without the hold
    (above 1) the joint MPC ended 104 of them ok and was worse than the pair on 48 (with the
    facets on the path's need), at 0.7 105 and 40, at 0.5 108 and 32, at 0.3 108 and 32; the dry
    general run's lateral MSE 1.67e-04 -> 1.61e-04, its speed MSE 0.0111 -> 0.0174."""

    def __post_init__(self) -> None:
        if self.cost not in ("standard", "enhanced"):
            raise ValueError(f"cost must be 'standard' or 'enhanced', got {self.cost!r}")
        check_range(self, "disturbance_hold_grip_share", 0.0, 10.0)
        check_positive(self, "jerk_max_mps3", "friction_margin", "friction_facet_spacing_deg",
                       "disturbance_time_constant_s")  # fmt: skip
        check_nonnegative(self, "q_speed", "q_station", "speed_tolerance_mps", "speed_weight_friction_power")
        if not self.r_jerk > 0:
            raise ValueError(f"r_jerk must be > 0 (the QP needs it), got {self.r_jerk}")
        check_range(self, "friction_facet_spacing_deg", 10.0, 90.0)


@dataclass(frozen=True)
class PIDSettings:
    """Speed PID gains and the pedal logic.

    The gains' units follow the mode: in ``production`` the output is an acceleration [m/s^2], so
    Kp is in 1/s, Ki in 1/s^2, Kd dimensionless; in ``paper`` it is the signed pedal (throttle
    share above zero, minus the brake pressure in MPa below), Kp in 1/(m/s) and so on. The paper
    mode's gains for the paper's runs ship in ``data/controllers`` and load only in that mode.
    """

    mode: Literal["production", "paper"] = "production"
    """``production``: feed-forward, acceleration and jerk limits, nominal-model pedal map with a
    coasting band and hysteresis, standstill hold. ``paper``: eq. 16 straight to the pedals."""
    kp: float = 2.419703
    """Proportional gain (units: see above). Production default: improved PSO on the comfort
    objective over both paper runs' profiles at once, seed 0, with the feed-forward filter:
    ``avctl tune-pid paper-lane-change paper-general --seed 0``."""
    ki: float = 0.05
    """Integral gain; the production search keeps it >= 0.05 1/s^2 so that a grade or a heavier car
    than the nominal leaves no steady speed error (the two paper runs alone would drop it)."""
    kd: float = 0.936766
    """Derivative gain."""
    derivative_filter_s: float = 0.1
    """Time constant of the derivative's first-order filter [s]. Assumed."""
    feedforward_gain: float | None = None
    """Gain on the planner's acceleration; unset means 1 in production (the acceleration itself)
    and 0 in paper mode (the paper's setup, where it would be in pedal per m/s^2)."""
    feedforward_preview_s: float | None = None
    """How far ahead the feed-forward reads the planned acceleration [s]: unset means the nominal
    car's throttle lag in production (the pedal's delay, compensated), 0 in paper mode."""
    feedforward_filter_s: float = 0.3
    """Production: time constant of a first-order filter on the feed-forward acceleration [s]
    (0: none). The planned acceleration steps between the passes' limits, and read through the
    preview of a capped profile it jumps; filtered, the lane change's speed MSE falls from 0.0198
    to 0.0143 and the general run's pedal reversals from 26 to 20 (measured 0.2-0.4 s alike)."""
    brake_max_mpa: float = 5.0
    """Brake pressure at the negative saturation [MPa]. [code]."""
    traction_cut: bool = True
    """No throttle while a driven axle's measured slip angle is past its tyres' peak on the road
    the friction estimate reads (:class:`~avctl.control.stability.TractionCut`; ours, in both
    modes, for every controller). It never fires on the paper's dry runs. Measured on
    ``benchmarks/bench_limits.py``: see ``docs/controllers.md``."""
    accel_max_mps2: float = 3.0
    """Production: largest acceleration demand [m/s^2]."""
    decel_max_mps2: float = 10.0
    """Production: largest deceleration demand [m/s^2]: a full stop on a dry road, ABS holding the
    tyres at their peak (at 8 m/s^2 the car rear-ends a braking lead the paper's PID stops behind)."""
    jerk_max_mps3: float = 3.0
    """Production: largest rate of rise of the wheel force a pedal command leads to, over the mass
    [m/s^3] (applying the throttle, releasing the brake). At 2 m/s^3 the lane change's speed MSE
    is twice the paper's."""
    brake_jerk_max_mps3: float = 3.0
    """Production: the same for a falling wheel force (releasing the throttle, applying the brake)."""
    emergency_decel_mps2: float = 5.0
    """Production: a demand for more deceleration than this applies the brake without jerk limit
    [m/s^2]."""
    coast_band_mps2: float = 0.3
    """Production: half-width of the coasting band, as an acceleration [m/s^2]."""
    standstill_brake_mpa: float = 1.0
    """Production: brake pressure holding the car at a standstill [MPa] (holds it on a 30 % grade)."""

    def __post_init__(self) -> None:
        if self.mode not in ("production", "paper"):
            raise ValueError(f"mode must be 'production' or 'paper', got {self.mode!r}")
        check_nonnegative(
            self,
            "kp",
            "ki",
            "kd",
            "derivative_filter_s",
            "coast_band_mps2",
            "standstill_brake_mpa",
            "feedforward_filter_s",
        )
        for name in ("feedforward_gain", "feedforward_preview_s"):
            if getattr(self, name) is not None:
                check_nonnegative(self, name)
        check_positive(
            self,
            "brake_max_mpa",
            "accel_max_mps2",
            "decel_max_mps2",
            "jerk_max_mps3",
            "brake_jerk_max_mps3",
            "emergency_decel_mps2",
        )

    @property
    def ff_gain(self) -> float:
        """The feed-forward gain in effect."""
        if self.feedforward_gain is not None:
            return self.feedforward_gain
        return 1.0 if self.mode == "production" else 0.0

    @property
    def ff_filter_s(self) -> float:
        """The feed-forward filter's time constant in effect [s] (none in paper mode)."""
        return self.feedforward_filter_s if self.mode == "production" else 0.0

    def preview_s(self, car: VehicleParams) -> float:
        """The feed-forward's preview in effect [s], for the nominal ``car``."""
        if self.feedforward_preview_s is not None:
            return self.feedforward_preview_s
        return car.throttle_time_constant_s if self.mode == "production" else 0.0

    def law(self, widened: bool = False) -> np.ndarray:
        """The production law's numbers, in :func:`production_step`'s order; ``widened``: for a
        plan within the car's own limits (``planning.widen``), whose acceleration is what the drive
        gives and whose throttle rises as fast as its lag lets it: no acceleration cap of the law's
        own, nor a jerk limit on the throttle."""
        return np.array(
            [
                self.derivative_filter_s,
                self.ff_gain,
                math.inf if widened else self.accel_max_mps2,
                self.decel_max_mps2,
                math.inf if widened else self.jerk_max_mps3,
                self.brake_jerk_max_mps3,
                self.emergency_decel_mps2,
                self.coast_band_mps2,
                self.standstill_brake_mpa,
                self.brake_max_mpa,
            ]
        )


@dataclass(frozen=True)
class RLSSettings:
    """Settings of the cornering-stiffness estimator."""

    enabled: bool = True
    """Estimate online; off keeps the initial stiffnesses."""
    forgetting_factor: float = 0.98
    """Forgetting factor per update (at the 10 Hz control rate: a ~5 s memory). [code]'s
    1 - 3e-4 per update would remember ~5 minutes at 10 Hz and could not follow a change within
    the paper's 8.6 s run."""
    initial_covariance: float = 1.0e4
    """Initial (and largest) covariance P0 of each scalar filter [1/rad^2]. [code]."""
    slip_dead_zone_rad: float = 0.005
    """No update while |alpha| is below this [rad]."""
    slip_max_rad: float = 0.05
    """No update while |alpha| is above this (saturated tyre) [rad]."""
    stiffness_min_n_rad: float = 10000.0
    """Lower bound of the estimate, per tyre [N/rad]."""
    stiffness_max_n_rad: float = 300000.0
    """Upper bound of the estimate, per tyre [N/rad]."""
    initial_scale: float = 1.0
    """Initial guess as a multiple of the car's nominal stiffness (campaigns sweep it)."""
    grip_share_max: float = 0.5
    """No update while an axle uses more than this share of its grip, ``|F_y| > share mu F_z``
    (with the estimated or assumed mu; ours): there the secant falls with the slip and is no
    cornering stiffness. Measured: without it, an oscillation under sensor noise drives the slips
    up, the estimate follows the falling secant down (c_r 63k -> 46k N/rad) and the loop feeds on it."""

    def __post_init__(self) -> None:
        check_range(self, "forgetting_factor", 0.5, 1.0)
        check_positive(self, "initial_covariance", "slip_max_rad", "stiffness_min_n_rad", "initial_scale")
        check_range(self, "grip_share_max", 0.0, 1.0, lo_open=True)
        check_range(self, "slip_dead_zone_rad", 0.0, self.slip_max_rad)
        if not self.stiffness_max_n_rad > self.stiffness_min_n_rad:
            raise ValueError("stiffness_max_n_rad must exceed stiffness_min_n_rad")


@dataclass(frozen=True)
class FrictionSettings:
    """Settings of the road-friction estimator (ours; the paper assumes a known road)."""

    enabled: bool = True
    """Estimate the road's mu online; off keeps the assumed ``nominal.mu``."""
    sensitivity_min: float = 0.05
    """An observation counts only where the nominal tyre's axle force at the measured slip would
    fall by at least this share if the road had 30 % less friction than assumed: in the linear
    range the force says nothing about the peak [-]."""
    slip_min_rad: float = 0.01
    """Slip angles below this carry no usable evidence (noise) [rad]."""
    gain: float = 0.3
    """Share of the gap to each observation the estimate moves by [-]."""
    recovery_time_s: float = 20.0
    """Without evidence the estimate returns to the assumed mu with this time constant [s]: a road
    that stops showing its limit may have become drier, and only the limit itself can say."""
    mu_min: float = 0.1
    """Lower bound of the estimate [-]."""
    plan_margin: float = 0.15
    """The planner and the MPC take the estimate only once it is this share below the assumed mu
    [-]: the tyre model's own error (measured: the estimate dips 9 % below the truth on the dry
    general run) must not slow a car on a road that is as assumed."""
    longitudinal_accel_max_mps2: float = 4.0
    """Only while |a_x| is below this [m/s^2]: in harder braking the ABS and the brake split make
    the longitudinal share of each axle's grip too uncertain to separate from the road's."""
    planning_memory_s: float = 300.0
    """The friction the speed planner and the MPC plan with keeps the lowest the tyres have shown,
    returning to the assumed mu with this time constant [s] (ours), while the estimate itself
    returns in ``recovery_time_s``: the bends ahead are planned on what the road has shown, not on
    a dry road the estimate drifts back to between them. 0 plans on the estimate as it is.
    Measured on the general run at mu 0.6 untold, with the ``"point"`` observation (after the first
    bend, which comes before its evidence): the pair's largest error 0.014 m with it against
    0.76 m without (``benchmarks/bench_joint.py``)."""

    observation: Literal["point", "curve"] = "curve"
    """How the tyres' evidence becomes an observation of mu (ours). ``"point"``: each sample on
    its own, at the nominal tyre's slip that gives the RLS's linear force, once past the linear
    range (``sensitivity_min``). ``"curve"``: the last ``curve_window_s`` of an axle's samples
    fitted for both the stiffness scale and mu (:func:`~avctl.control.estimation.fit_slip_curve`):
    a softer tyre scales the whole curve, a slippery road bends it earlier, so a bend well inside
    the grip already tells the road, where the RLS would take the bend for a softer tyre. Measured
    on the general run at mu 0.6 untold: the curve reads 0.59 in the first mild bend (40 % of the
    grip, t = 13.5 s) where the point reads nothing until the tyres slide in the first sharp one
    (t = 19 s); the paper's E-MPC's largest error there is 0.030 m with the curve and the planning
    memory, 1.10 m with neither (``"point"`` and ``planning_memory_s = 0``: the paper's pair as it
    was, one ``--set`` each)."""
    curve_window_s: float = 3.0
    """The curve's window [s]: a bend's entry, from the linear range into the one that tells."""
    curve_slip_min_rad: float = 0.002
    """Smaller slips are left out of the curve [rad] (the straight's noise)."""
    curve_model_error_n: float = 15.0
    """The nominal tyre and quasi-static loads' own error, as a noise on each axle force [N];
    measured: the fit's rms residual on the dry general run is 1-17 N. The sensors' noise
    (``plant.noise_force_n``, ``noise_slip_rad``, when ``plant.noise``) adds to it."""
    curve_sd_max: float = 0.05
    """A fit counts where its standard deviation of mu is at most this [-], ..."""
    curve_z_min: float = 3.0
    """... or where it puts mu at least this many standard deviations below the assumed one [-]:
    a mild bend on a road of 0.7-0.8 says that it is not dry before it says how wet it is
    (measured on the general run at 13.6 s: 0.68 +- 0.055 on mu 0.7, 0.78 +- 0.08 on mu 0.8)."""
    curve_evidence_min: float = 16.0
    """A fit below the planning threshold (``1 - plan_margin`` of the assumed mu) counts only
    where the samples fit a road at the threshold worse by at least this chi^2 (a likelihood
    ratio, :func:`~avctl.control.estimation.curve_evidence_below`; 16 is four standard deviations
    of a Gaussian) [-]. Measured on the dry general run under the plant's sensor noise: without
    it, fits of mu 0.34 +- 0.07 count (their ratio is 8-9), and the estimate falls to 0.4; the
    first mild bend on mu 0.6 without noise shows 18-20."""
    estimate_mass: bool = True
    """The loads the tyres' forces are divided by are of the car's mass as its drive shows it
    (:class:`~avctl.control.estimation.MassEstimate`; ours), not of the declared one. Measured on
    ``bench_limits.py``: see ``docs/controllers.md``."""
    curve_longitudinal_share_max: float = 0.05
    """An axle's samples while its longitudinal force takes more than this share of its load are
    left out of the curve [-]: combined slip bends the lateral curve more than the ellipse's
    ``mu_y`` models (measured: the driving front axle reads 0.7 on a dry road)."""

    def __post_init__(self) -> None:
        check_positive(
            self, "curve_window_s", "curve_model_error_n", "curve_sd_max", "curve_z_min", "curve_evidence_min"
        )
        check_nonnegative(self, "curve_slip_min_rad", "curve_longitudinal_share_max")
        check_range(self, "sensitivity_min", 0.0, 1.0)
        check_range(self, "plan_margin", 0.0, 0.9)
        check_positive(self, "slip_min_rad", "gain", "recovery_time_s", "mu_min", "longitudinal_accel_max_mps2")
        if not self.planning_memory_s >= 0:
            raise ValueError(f"planning_memory_s must be >= 0, got {self.planning_memory_s}")


@dataclass(frozen=True)
class FollowSettings:
    """Settings of the following policy."""

    enabled: bool = True
    """Follow the road user ahead (when the scenario has other road users)."""
    time_gap_s: float = 1.8
    """Time gap T kept to the lead [s] (the two-second rule, less a little, as ACC systems offer)."""
    standstill_m: float = 2.0
    """Gap d_0 kept behind a standing lead [m]."""
    gap_time_constant_s: float = 2.0
    """Time tau in which a gap error is closed [s]."""
    comfort_decel_mps2: float = 2.5
    """Deceleration b the stopping bound plans with [m/s^2]."""
    gap_recovery_decel_mps2: float = 1.0
    """Fastest fall of the followed speed that the gap's correction alone asks for [m/s^2]."""
    corridor_margin_m: float = 0.3
    """A road user counts as in the car's way when its footprint comes within half the car's
    width plus this of the path [m]."""
    lookahead_m: float = 150.0
    """Road users farther along the path than this are ignored [m]."""
    preview_s: float = 3.0
    """A pedestrian's or cyclist's trajectory is read this far ahead for a crossing [s]."""

    def __post_init__(self) -> None:
        check_positive(
            self,
            "time_gap_s",
            "standstill_m",
            "gap_time_constant_s",
            "comfort_decel_mps2",
            "gap_recovery_decel_mps2",
            "lookahead_m",
            "preview_s",
        )


@dataclass(frozen=True)
class PlannerSettings:
    """Speed planner settings."""

    enabled: bool = True
    """Apply the curvature limit; off leaves the scenario's reference as it is."""
    friction_utilisation: float = 0.75
    """Share of the assumed mu (``nominal.mu``) that eq. 12 may use [-]. 1 is eq. 12 at the friction
    limit, which leaves the tyres no reserve for steering corrections or braking in the bend
    (measured: the general run leaves the road at 1.0 and at 0.9 of mu 0.95); 0.75 of the assumed
    dry road is the 0.76 g the planner has used since it planned at 0.8 of the scenario's 0.95."""
    accel_max_mps2: float = 1.4
    """Longitudinal acceleration allowed by the forward pass [m/s^2]; a comfort value (ours).
    Measured on the general run against 1.5: jerk RMS 1.010 -> 0.987 m/s^3, speed MSE against the
    plan 0.0187 -> 0.0174, 18 pedal reversals either way; against the paper's raw reference (which
    the curvature limit cuts in any case) 2.17 -> 2.21 (m/s)^2. The lane change does not reach it."""
    decel_max_mps2: float = 2.0
    """Deceleration allowed by the backward pass [m/s^2]; a comfort value (ours). Measured on the
    general run: 3.0 needs brake steps the 0.45 s brake lag turns into a 2x larger speed MSE."""
    preview_s: float = 1.0
    """The cap is read this far ahead of the car (at its speed), so that the pedal lags (0.75 s and
    0.45 s) have the speed down when the bend arrives [s]."""
    lateral_accel_max_mps2: float = 7.5
    """Cap on the planned lateral acceleration ``v^2 |kappa|`` [m/s^2] (ours), whatever the assumed
    friction: 7.5 m/s^2 is the edge of a sporty driver's envelope, just above what eq. 12 plans on
    the assumed dry road (0.75 g), so the paper's runs keep their speeds. Lower it for comfort
    (4 m/s^2 is brisk urban driving): on the general run 6 m/s^2 tracks 14x tighter (0.016 m)
    and follows the paper's speed reference 50 % worse (speed MSE 0.023)."""
    steer_utilisation: float = 0.85
    """Share of the steering bound the steady-state steering of a bend may use [-]; the rest is
    for corrections (ours)."""
    steer_rate_utilisation: float = 0.7
    """Share of the actuator's steering rate that following the path's changing curvature may
    use [-] (ours)."""
    min_speed_mps: float = 1.0
    """The caps never plan below this speed [m/s]; where even this needs more than the car can
    steer, the path is beyond the car (see :func:`avctl.road.path.Path.tighter_than`)."""

    def __post_init__(self) -> None:
        check_range(self, "friction_utilisation", 0.0, 1.0, lo_open=True)
        check_positive(self, "accel_max_mps2", "decel_max_mps2", "lateral_accel_max_mps2", "min_speed_mps")
        check_range(self, "preview_s", 0.0, 10.0)
        check_range(self, "steer_utilisation", 0.0, 1.0, lo_open=True)
        check_range(self, "steer_rate_utilisation", 0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class BaselineSettings:
    """Settings of the classical steering laws.

    Tuned once by ``benchmarks/tune_baselines.py`` (a coarse grid per law, scored on the paper's
    lane change and Falcone's double lane change), then fixed. The pure-pursuit minimum look-ahead
    tied on those runs (their speeds make the time term dominate); 3 m is our pick. The LQR's
    heading weight was still improving slowly at the grid's edge (100) where we stopped.
    """

    pure_pursuit_lookahead_min_m: float = 3.0
    """Shortest look-ahead distance [m]."""
    pure_pursuit_lookahead_time_s: float = 0.45
    """Look-ahead distance per unit speed [s]."""
    stanley_gain: float = 4.0
    """Cross-track gain k [1/s]."""
    stanley_softening_mps: float = 5.0
    """Softening speed in the denominator [m/s]."""
    lqr_q_lateral: float = 5.0
    """Weight on the lateral error [1/m^2]."""
    lqr_q_lateral_rate: float = 0.1
    """Weight on its rate [s^2/m^2]."""
    lqr_q_heading: float = 100.0
    """Weight on the heading error [1/rad^2]."""
    lqr_q_heading_rate: float = 0.1
    """Weight on its rate [s^2/rad^2]."""
    lqr_r: float = 1.0
    """Weight on the steering angle [1/rad^2]."""

    def __post_init__(self) -> None:
        check_positive(self, "pure_pursuit_lookahead_min_m", "stanley_softening_mps", "lqr_r")
        check_nonnegative(
            self,
            "pure_pursuit_lookahead_time_s",
            "stanley_gain",
            "lqr_q_lateral",
            "lqr_q_lateral_rate",
            "lqr_q_heading",
            "lqr_q_heading_rate",
        )
