"""The factory: the controller and the planner a run asks for, from its configuration.

Everything is designed on the nominal car and the assumed friction (``[nominal]``), never on the
plant's truth. ``run.controller`` (or ``simulate(controller=...)``) names the steering law: a
built-in (``e-mpc``, ``mpc``, ``pure-pursuit``, ``stanley``, ``lqr``) or a plugin
(`avctl.plugins`). A plugin, or an object passed from Python, may be a
`LateralLaw` (steering inside the coordinated controller), a
`LongitudinalLaw` (pedals, with the E-MPC steering), or a whole
`Controller`. ``run.planner`` names the planner (:func:`build_planner`): ``lane``, ``frenet``,
``reactive`` or a plugin `~avctl.planning.interfaces.Planner`.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from avctl.control.baselines import LQRSteering, PurePursuit, Stanley
from avctl.control.coordinator import CoordinatedController
from avctl.control.estimation import FrictionEstimator, StiffnessRLS
from avctl.control.following import Follower
from avctl.control.interfaces import Controller, LateralLaw, LongitudinalLaw
from avctl.control.joint import JointDriving
from avctl.control.lateral import MPCSteering, mpc_settings_for, steering_limits
from avctl.control.longitudinal import SpeedControl
from avctl.control.observer import Observer
from avctl.control.pid import AccelPedals, SpeedPID, drive_accel_max
from avctl.control.pose_filter import PoseFilter
from avctl.control.speed_planner import SpeedPlanner, SteeringDemand
from avctl.control.stability import SteeringLimits, TractionCut, understeer_gradient
from avctl.errors import ConfigError
from avctl.planning.frenet import CarModel, FrenetPlanner, RoadSpeed
from avctl.planning.interfaces import Planner, PlannerSetup
from avctl.planning.lane import LanePlanner
from avctl.plugins import load_plugin
from avctl.road.scenario import Scenario
from avctl.vehicle.params import GRAVITY_MPS2, VehicleParams, axle_grip_share
from avctl.vehicle.tire import nominal_cornering_stiffness

if TYPE_CHECKING:
    from avctl.settings.run import RunConfig


@dataclass(frozen=True)
class ControllerSetup:
    """What a control law is built with (passed to a plugin's constructor when it takes one)."""

    scenario: Scenario
    """The scenario the run drives (its path, goal, road users)."""
    config: RunConfig
    """The run's resolved configuration."""
    car: VehicleParams
    """The nominal car the controller is designed on (``[nominal]``, not the plant's truth)."""
    sample_time_s: float
    """The controller's sample time [s]."""


def _mpc(cost: str) -> Callable[[ControllerSetup], LateralLaw]:
    def build(setup: ControllerSetup) -> LateralLaw:
        cfg, ts = setup.config, setup.sample_time_s
        if abs(cfg.mpc.sample_time_s - ts) > 1e-12:
            raise ConfigError("mpc.sample_time_s must equal sim.sample_time_s")
        return MPCSteering(mpc_settings_for(cfg.mpc, cost, setup.car, ts), setup.car, ts)

    return build


def _joint(setup: ControllerSetup) -> LateralLaw:
    cfg, ts = setup.config, setup.sample_time_s
    if abs(cfg.mpc.sample_time_s - ts) > 1e-12:
        raise ConfigError("mpc.sample_time_s must equal sim.sample_time_s")
    if cfg.pid.mode != "production":
        raise ConfigError("joint-mpc drives the production pedal logic: pid.mode must be 'production'")
    mpc = mpc_settings_for(cfg.mpc, "enhanced", setup.car, ts)
    return JointDriving(mpc, cfg.joint, cfg.pid, setup.car, ts)  # type: ignore[return-value]


def _lqr(setup: ControllerSetup) -> LateralLaw:
    car = setup.car
    lf, lr = car.cg_to_front_axle_m, car.cg_to_rear_axle_m
    return LQRSteering(setup.config.baseline, car.mass_kg, car.yaw_inertia_kgm2, lf, lr, setup.sample_time_s)


LATERAL_LAWS: dict[str, Callable[[ControllerSetup], LateralLaw]] = {
    "e-mpc": _mpc("enhanced"),
    "mpc": _mpc("standard"),
    "joint-mpc": _joint,
    "pure-pursuit": lambda s: PurePursuit(s.config.baseline, s.car.wheelbase_m, s.car.cg_to_rear_axle_m),
    "stanley": lambda s: Stanley(s.config.baseline, s.car.wheelbase_m, s.car.cg_to_front_axle_m),
    "lqr": _lqr,
}
"""The built-in steering laws by name (the LPV-MPC with eq. 25's or eq. 20's cost, and the peers)."""


def configured_limits(cfg: RunConfig) -> SteeringLimits:
    """The steering bound and rate every lateral law of this configuration obeys."""
    return steering_limits(cfg.mpc, cfg.nominal.vehicle, cfg.sim.sample_time_s)


def nominal_planner(
    scenario: Scenario, cfg: RunConfig, rate_capped: bool = True, axle_circles: bool = True
) -> SpeedPlanner:
    """The speed planner on the controller's knowledge: the nominal car's steering and steering
    bound, the assumed friction, the friction circles of its driven and braked axles. The PID
    tuning plans with the same one. ``rate_capped=False`` leaves out the cap of the steering rate
    the route's curvature changes ask for, ``axle_circles=False`` plans on the point mass's
    friction circle: the caps of a planner that checks its own trajectories' curvature rate and
    accelerations (the sampling planner's candidates keep ``planning.friction_share`` of the point
    mass's circle; measured, the axles' circle in its caps cost the competition's interactive
    folders a valid solution, 13 -> 12, and their TR1 median 0.84 -> 3.2)."""
    car = cfg.nominal.vehicle
    lf, lr = car.cg_to_front_axle_m, car.cg_to_rear_axle_m
    steering = SteeringDemand(
        car.wheelbase_m,
        understeer_gradient(car.mass_kg, lf, lr, *nominal_cornering_stiffness(car)),
        configured_limits(cfg).bound,
        car.steer_rate_max_rad_s if rate_capped else math.inf,
    )
    share = axle_grip_share(car) if axle_circles else (1.0, 1.0)
    return SpeedPlanner(scenario, cfg.planner, cfg.nominal.mu, steering, grip_share=share)


def controller_name(obj: object) -> str:
    """The name that labels a law's results: its ``name`` attribute, else its class's name."""
    name = getattr(obj, "name", None)
    return name if isinstance(name, str) and name else type(obj).__name__


def _instantiate(cls: type, setup: object, spec: str, kind: str = "controller") -> object:
    """``cls(setup)`` when its constructor takes a required argument, else ``cls()``."""
    try:
        params = inspect.signature(cls).parameters.values()
        wants = any(p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params)
    except (TypeError, ValueError):
        wants = False
    try:
        return cls(setup) if wants else cls()
    except ConfigError:
        raise
    except Exception as exc:  # the user's constructor: say whose it is
        raise ConfigError(f"{kind} {spec}: building it failed: {type(exc).__name__}: {exc}") from exc


def _resolve(spec: Any, setup: ControllerSetup) -> object:
    """A law or controller object from a name, a plugin spec, a class or an instance."""
    if isinstance(spec, str):
        if spec in LATERAL_LAWS:
            return LATERAL_LAWS[spec](setup)
        spec_obj = load_plugin(spec)
        return _instantiate(spec_obj, setup, spec) if isinstance(spec_obj, type) else spec_obj
    if isinstance(spec, type):
        return _instantiate(spec, setup, spec.__name__)
    return spec


def build_controller(scenario: Scenario, cfg: RunConfig, controller: Any = None) -> Controller:
    """The controller of a run: ``controller`` (a name, a plugin spec, a class or an object), or
    ``cfg.run.controller``. A steering or pedal law is wrapped in the coordinated controller."""
    setup = ControllerSetup(scenario, cfg, cfg.nominal.vehicle, cfg.sim.sample_time_s)
    obj = _resolve(controller if controller is not None else cfg.run.controller, setup)
    kind = _kind(obj)
    if not kind:
        raise ConfigError(
            f"controller {controller_name(obj)}: has neither steer(ctx), pedals(ctx) nor step(measurement, t)"
        )
    if not callable(getattr(obj, "reset", None)):  # reset() is optional for your own objects
        obj = _Resettable(obj)
    if kind == "lateral":
        return coordinated(scenario, cfg, obj, None, controller_name(obj))  # type: ignore[arg-type]
    if kind == "longitudinal":
        default = (
            cfg.run.controller if cfg.run.controller in LATERAL_LAWS and cfg.run.controller != "joint-mpc" else "e-mpc"
        )
        return coordinated(scenario, cfg, LATERAL_LAWS[default](setup), obj, controller_name(obj))  # type: ignore[arg-type]
    if not hasattr(obj, "name"):
        obj.name = controller_name(obj)  # type: ignore[attr-defined]
    return obj  # type: ignore[return-value]


def _kind(obj: object) -> str:
    """Which protocol ``obj`` follows, by its methods (duck typing: no base class needed)."""
    # A law of both axes (``drive(ctx, lon, v_ref, station_error)``, the joint MPC's) sits where a
    # steering law does, in the coordinated controller.
    for method, kind in (
        ("steer", "lateral"),
        ("drive", "lateral"),
        ("pedals", "longitudinal"),
        ("step", "controller"),
    ):
        if callable(getattr(obj, method, None)):
            return kind
    return ""


class _Resettable:
    """A law or controller of yours without ``reset()``: the same object, with a reset that does
    nothing (it has no state to forget, or keeps it on purpose)."""

    def __init__(self, inner: object) -> None:
        self._inner = inner
        self.name = controller_name(inner)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._inner, attr)

    def reset(self) -> None:
        pass


def coordinated(
    scenario: Scenario, cfg: RunConfig, lateral: LateralLaw, longitudinal: LongitudinalLaw | None, name: str
) -> CoordinatedController:
    """The coordinated controller around a steering law (and a pedal law; default the PID)."""
    car, ts = cfg.nominal.vehicle, cfg.sim.sample_time_s
    if longitudinal is None:
        drives = getattr(lateral, "drives", False)
        longitudinal = AccelPedals(cfg.pid, ts, car) if drives else SpeedPID(cfg.pid, ts, car)
    front = car.cg_to_front_axle_m + car.front_overhang_m
    speed = SpeedControl(
        scenario,
        nominal_planner(scenario, cfg),
        Follower(cfg.follow, scenario.traffic, scenario.path, front, car.width_m),
        longitudinal,
        ts,
        cfg.pid.preview_s(car),
        cfg.pid.emergency_decel_mps2,
        cfg.pid.ff_filter_s,
        None if scenario.road_end_s is None else scenario.road_end_s - front - cfg.sim.road_end_margin_m,
    )
    observer = Observer(
        PoseFilter.from_sensors(ts, cfg.plant),
        StiffnessRLS(*nominal_cornering_stiffness(car), cfg.rls),
        friction_estimator(cfg),
        ts,
    )
    traction = TractionCut.of(car) if cfg.pid.traction_cut else None
    return CoordinatedController(scenario.path, observer, speed, lateral, configured_limits(cfg), name, traction)


def friction_estimator(cfg: RunConfig) -> FrictionEstimator:
    """The road-friction estimate of a run (``[friction]``, the same for every controller); the
    slip curve weighs its evidence by the sensors' noise when the plant adds it."""
    ts, plant, st = cfg.sim.sample_time_s, cfg.plant, cfg.friction
    curve_steps = round(st.curve_window_s / ts) if st.observation == "curve" else 0
    noise = (plant.noise_force_n, plant.noise_slip_rad) if plant.noise else (0.0, 0.0)
    return FrictionEstimator(cfg.nominal.mu, cfg.nominal.vehicle, st, st.planning_memory_s, curve_steps, noise)


def default_planner(scenario: Scenario) -> str:
    """The planner a run without ``run.planner`` gets: ``frenet`` on a CommonRoad file (its lanes,
    traffic and goal), ``lane`` elsewhere."""
    return "frenet" if scenario.source is not None else "lane"


def build_planner(scenario: Scenario, cfg: RunConfig, planner: Any = None) -> Planner:
    """The planner of a run: ``planner`` (a name, a plugin spec, a class or an object), or
    ``cfg.run.planner`` (unset: :func:`default_planner`)."""
    spec = planner if planner is not None else (cfg.run.planner or default_planner(scenario))
    if isinstance(spec, str) and spec in PLANNERS:
        return PLANNERS[spec](scenario, cfg)
    setup = PlannerSetup(scenario, cfg, cfg.nominal.vehicle, cfg.sim.sample_time_s)
    obj = load_plugin(spec, "planner") if isinstance(spec, str) else spec
    if isinstance(obj, type):
        obj = _instantiate(obj, setup, spec if isinstance(spec, str) else obj.__name__, "planner")
    if not callable(getattr(obj, "plan", None)):
        raise ConfigError(f"planner {controller_name(obj)}: has no plan(observation) method")
    if not callable(getattr(obj, "reset", None)):
        obj = _Resettable(obj)
    return obj


def _lane(scenario: Scenario, cfg: RunConfig) -> Planner:
    return LanePlanner(scenario, cfg.planning.horizon_s, cfg.planning.step_s)


def car_model(scenario: Scenario, cfg: RunConfig) -> CarModel:
    """What the sampling planner knows of the car: the nominal car's steering and drive, the
    friction the controller assumes, and the footprint to keep clear of road users: the nominal
    car's, and on a CommonRoad file also the rectangle CommonRoad's checker collides for the car
    its solution names (centred on the reference point the solution writes), which alone is judged
    against the road's boundary."""
    car = cfg.nominal.vehicle
    front = car.cg_to_front_axle_m + car.front_overhang_m
    rear, half_width = car.length_m - front, 0.5 * car.width_m
    judged = (front, rear, half_width)
    speed_max, accel_max, accel_switch = math.inf, math.inf, math.inf
    if scenario.source is not None:
        from avctl.settings.run import declared_vehicle
        from avctl.vehicle.commonroad import declared_limits, outline

        vehicle = declared_vehicle(cfg)
        length, width = outline(vehicle)
        judged = (0.5 * length, 0.5 * length, 0.5 * width)
        front, rear, half_width = max(front, 0.5 * length), max(rear, 0.5 * length), max(half_width, 0.5 * width)
    if scenario.source is not None and cfg.commonroad.keep_declared_limits:
        declared = declared_limits(vehicle).scaled(cfg.commonroad.limit_share)
        speed_max, accel_max, accel_switch = declared.speed_max_mps, declared.accel_max_mps2, declared.accel_switch_mps
    lock = math.tan(car.steer_max_rad) / car.wheelbase_m
    drive = DRIVE_SHARE * drive_accel_max(car, np.arange(0.0, 81.0))
    return CarModel(car.wheelbase_m, lock, car.steer_rate_max_rad_s / car.wheelbase_m, front, rear, half_width,
                    cfg.nominal.mu, car.throttle_time_constant_s, speed_max, accel_max, accel_switch,
                    tuple(float(a) for a in drive), judged)  # fmt: skip


DRIVE_SHARE = 0.9
"""The share of what its drive gives that the planner may ask of the car: the rest is the speed
controller's, to correct its tracking."""


def _frenet(scenario: Scenario, cfg: RunConfig) -> Planner:
    gap = (cfg.follow.standstill_m, cfg.follow.time_gap_s)
    car = car_model(scenario, cfg)
    road, wide = _road_speeds(scenario, cfg)
    others = tuple((alt, *_road_speeds(alt, cfg)) for alt in scenario.alternatives)
    return FrenetPlanner(scenario, cfg.planning, car, road, gap, cfg.sim.end_at_goal, cfg.sim.road_end_margin_m, wide,
                         others)  # fmt: skip


def _road_speeds(scenario: Scenario, cfg: RunConfig) -> tuple[RoadSpeed, RoadSpeed]:
    """The road's speed caps along the scenario's route for the sampling planner: within the
    comfort caps (the speed planner's, without its cap of the steering rate the route's curvature
    changes ask for: the candidates' own rate is checked, for a candidate may ease a sharp turn's
    entry and exit within its lane), and within the car's own (:func:`widened_planner`)."""
    speeds, wide = nominal_planner(scenario, cfg, rate_capped=False, axle_circles=False), widened_planner(scenario, cfg)
    return RoadSpeed(speeds.s, speeds.v_corner, speeds.v_limit), RoadSpeed(wide.s, wide.v_corner, wide.v_limit)


def widened_planner(scenario: Scenario, cfg: RunConfig) -> SpeedPlanner:
    """The speed planner at the car's own limits (the sampling planner's widened pass,
    ``planning.widen``; and the quickest drive :mod:`avctl.sim.goal_miss` calls reachable):
    ``planning.widened_friction_share`` of the assumed friction for eq. 12, the lateral acceleration
    and the friction circle, the whole steering bound, bends braked into at the planner's
    deceleration, and ``WIDENED_RATE_SHARE`` of the steering rate the route's curvature changes ask
    for (the candidates' own rate is checked at the whole of it: measured on DEU_Meckenheim-5, a
    launch to a tight bend's friction cap entered it 6 % faster than the car can steer)."""
    share = cfg.planning.widened_friction_share
    wide = replace(cfg.planner, friction_utilisation=share, steer_utilisation=1.0,
                   lateral_accel_max_mps2=share * cfg.nominal.mu * GRAVITY_MPS2,
                   steer_rate_utilisation=WIDENED_RATE_SHARE,
                   decel_max_mps2=max(cfg.planner.decel_max_mps2, cfg.planning.decel_max_mps2))  # fmt: skip
    return nominal_planner(scenario, replace(cfg, planner=wide), axle_circles=False)


WIDENED_RATE_SHARE = 0.9
"""The share of the steering rate the road's widened caps leave the route's curvature changes."""


def _reactive(scenario: Scenario, cfg: RunConfig) -> Planner:
    from avctl.planning.reactive import ReactivePeer

    return ReactivePeer(PlannerSetup(scenario, cfg, cfg.nominal.vehicle, cfg.sim.sample_time_s))


PLANNERS: dict[str, Callable[[Scenario, RunConfig], Planner]] = {
    "lane": _lane,
    "frenet": _frenet,
    "reactive": _reactive,
}
"""The built-in planners by name (``reactive`` needs its extra: ``pip install 'avctl[reactive]'``)."""
