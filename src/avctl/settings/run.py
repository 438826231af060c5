"""The configuration of one run: every section's dataclass, loaded from TOML with overrides.

Sections (each a table in a ``--config`` file, each key settable by ``--set section.key=value``)::

    [run]      controller, planner, seed
    [vehicle]  the plant's car: preset = "paper_sedan", then any VehicleParams field to override it
    [nominal]  the controllers' car: preset (default: the [vehicle] preset, or the CommonRoad car's
               data sheet on a CommonRoad plant), any VehicleParams field, and mu, the friction the
               controllers assume (default 1.0)
    [plant]    PlantSettings: integration step, sensor noise
    [scenario] ScenarioOptions: speed_kph, mu, wind_scale, crosswind_kph, duration_s, radius_m
    [pid]      PIDSettings
    [mpc]      MPCSettings
    [joint]    JointSettings: the joint MPC's longitudinal half (--controller joint-mpc)
    [rls]      RLSSettings
    [friction] FrictionSettings: the online road-friction estimate
    [follow]   FollowSettings: the time gap to the road user ahead
    [planner]  PlannerSettings: the speed planner (eq. 12)
    [planning] PlanningSettings: the re-planning and the sampling planner
    [traffic]  TrafficSettings: the other road users, recorded or co-simulated in SUMO
    [commonroad] CommonRoadSettings: the car, vehicle model and cost function a solution declares
    [sim]      SimSettings: controller sample time and the run's failure bounds
    [baseline] settings of the classical peers (pure pursuit, Stanley, LQR)

Defaults: the dataclasses' defaults, then the PID preset tuned for the scenario (if one is
shipped), then the user's file, then ``--set``. The resolved configuration is saved with each run.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from avctl.config import (
    apply_overrides,
    check_positive,
    check_range,
    from_dict,
    merge,
    read_toml,
    to_dict,
)
from avctl.errors import ConfigError
from avctl.plugins import is_plugin_spec
from avctl.road.scenario import ScenarioOptions
from avctl.settings.commonroad import VEHICLE_TYPES, CommonRoadSettings
from avctl.settings.control import (
    BaselineSettings,
    FollowSettings,
    FrictionSettings,
    JointSettings,
    MPCSettings,
    PIDSettings,
    PlannerSettings,
    RLSSettings,
)
from avctl.settings.planning import PlanningSettings
from avctl.settings.traffic import TrafficSettings
from avctl.vehicle.params import VehicleParams, load_vehicle, preset_path
from avctl.vehicle.plant import PlantSettings

CONTROLLERS = ("e-mpc", "mpc", "joint-mpc", "pure-pursuit", "stanley", "lqr")
"""The built-in steering laws: the LPV-MPC with eq. 25's cost (``e-mpc``) or eq. 20's (``mpc``),
and the classical peers."""
PLANNERS = ("lane", "frenet", "reactive")
"""The built-in planners: the route's lane at the controller's own speed (``lane``), the sampling
planner in the route's Frenet frame (``frenet``), and CommonRoad's reactive planner (``reactive``,
``pip install 'avctl[reactive]'``)."""


@dataclass(frozen=True)
class RunSettings:
    """Which controller drives, and the seed every random draw of the run derives from."""

    controller: str = "e-mpc"
    """A built-in (``CONTROLLERS``) or a plugin: ``FILE.py:CLASS``, ``MODULE:CLASS`` or an entry
    point of the group ``avctl.controllers`` (:mod:`avctl.plugins`)."""
    seed: int = 0
    plant: Literal["avctl", "commonroad-mb", "commonroad-std"] = "avctl"
    """The plant that stands in for the car: ours, or CommonRoad's multibody or single-track drift
    model (``pip install avctl[commonroad]``)."""
    planner: str = ""
    """What plans the car's way: a built-in (``PLANNERS``) or a plugin (``FILE.py:CLASS``,
    ``MODULE:CLASS``, an entry point of the group ``avctl.planners``). Unset: ``frenet`` for
    CommonRoad files (their lanes, traffic and goals), ``lane`` for everything else (so that the
    paper's runs and the robustness suite drive as the paper does)."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS and not is_plugin_spec(self.controller):
            raise ConfigError(
                f"run.controller: unknown {self.controller!r} (built-in: {', '.join(CONTROLLERS)}; "
                "or FILE.py:CLASS, MODULE:CLASS, an avctl.controllers entry point)"
            )
        if self.planner and self.planner not in PLANNERS and not is_plugin_spec(self.planner, "planner"):
            raise ConfigError(
                f"run.planner: unknown {self.planner!r} (built-in: {', '.join(PLANNERS)}; "
                "or FILE.py:CLASS, MODULE:CLASS, an avctl.planners entry point)"
            )


@dataclass(frozen=True)
class SimSettings:
    """The closed loop's rate and the bounds past which a run is stopped as failed."""

    sample_time_s: float = 0.1
    """Controller sample time T_s [s]. Table II."""
    off_path_m: float = 5.0
    """A cross-track error beyond this ends the run with status ``off-path`` [m]."""
    lost_control_sideslip_deg: float = 15.0
    """A body side slip beyond the kinematic side slip of the road-wheel angle (eq. 14) by more than
    this ends the run with status ``lost-control`` [deg]."""
    min_speed_mps: float = -0.5
    """A speed below this (rolling backwards) ends the run with status ``lost-control`` [m/s]."""
    judge_collisions: bool = True
    """End a run that touches another road user with status ``collision``; off drives through them
    (to judge tracking alone on a scenario's roads)."""
    standstill_end_s: float = 10.0
    """A run whose car has stood still this long, with nothing asking it to move, ends (held behind
    a standing road user, or stopped where its reference stops) [s]."""
    sensor_fault_max_s: float = 1.0
    """Non-finite measurements for longer than this end the run with status ``sensor-fault``; until
    then the controller holds its last command [s]."""
    end_at_goal: bool = True
    """End the run at the first time step of the scenario at which its goal holds (as CommonRoad
    judges a solution: driving on past it only risks leaving the map); off drives on to the end of
    the path (to judge tracking along the whole road)."""
    road_end_margin_m: float = 1.0
    """The car's front stops this far before the end of the mapped road (a CommonRoad route's end;
    the run then ends with status ``road-end``) [m]."""

    def __post_init__(self) -> None:
        check_positive(self, "sample_time_s", "off_path_m", "lost_control_sideslip_deg")
        check_range(self, "sample_time_s", 0.001, 1.0)
        check_range(self, "road_end_margin_m", 0.0, 50.0)


@dataclass(frozen=True)
class NominalModel:
    """What the controllers are designed on: a nominal car and the road friction they assume.

    The plant's truth (``[vehicle]``, ``scenario.mu``) is never handed to the controllers: the MPC,
    the LQR, the RLS's prior, the PID tuning model and the speed planner all read this instead.
    """

    vehicle: VehicleParams = field(default_factory=lambda: load_vehicle("paper_sedan"))
    preset: str = "paper_sedan"
    """The preset the nominal car starts from (``[nominal].preset``), before its field overrides."""
    mu: float = 1.0
    """Road friction the speed planner and the MPC's friction bound assume [-] (a dry road)."""

    def __post_init__(self) -> None:
        check_range(self, "mu", 0.0, 1.5, lo_open=True)


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs besides the scenario itself."""

    run: RunSettings = field(default_factory=RunSettings)
    vehicle: VehicleParams = field(default_factory=lambda: load_vehicle("paper_sedan"))
    vehicle_preset: str = "paper_sedan"
    plant: PlantSettings = field(default_factory=PlantSettings)
    scenario: ScenarioOptions = field(default_factory=ScenarioOptions)
    pid: PIDSettings = field(default_factory=PIDSettings)
    mpc: MPCSettings = field(default_factory=MPCSettings)
    joint: JointSettings = field(default_factory=JointSettings)
    rls: RLSSettings = field(default_factory=RLSSettings)
    friction: FrictionSettings = field(default_factory=FrictionSettings)
    follow: FollowSettings = field(default_factory=FollowSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    planning: PlanningSettings = field(default_factory=PlanningSettings)
    traffic: TrafficSettings = field(default_factory=TrafficSettings)
    commonroad: CommonRoadSettings = field(default_factory=CommonRoadSettings)
    sim: SimSettings = field(default_factory=SimSettings)
    baseline: BaselineSettings = field(default_factory=BaselineSettings)
    nominal: NominalModel = field(default_factory=NominalModel)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as TOML-writable tables (each car with its preset name)."""
        d = to_dict(self)
        d["mpc"].pop("cost")  # follows run.controller
        d["vehicle"] = {"preset": d.pop("vehicle_preset"), **d["vehicle"]}
        nominal = d.pop("nominal")
        d["nominal"] = {"preset": nominal["preset"], "mu": nominal["mu"], **nominal["vehicle"]}
        return d


SECTIONS: dict[str, type] = {
    "run": RunSettings,
    "plant": PlantSettings,
    "scenario": ScenarioOptions,
    "pid": PIDSettings,
    "mpc": MPCSettings,
    "joint": JointSettings,
    "rls": RLSSettings,
    "friction": FrictionSettings,
    "follow": FollowSettings,
    "planner": PlannerSettings,
    "planning": PlanningSettings,
    "traffic": TrafficSettings,
    "commonroad": CommonRoadSettings,
    "sim": SimSettings,
    "baseline": BaselineSettings,
}


def pid_preset_path(scenario_name: str) -> Path | None:
    """The shipped PSO-tuned gains of the paper-mode PID for a built-in scenario, if any
    (``data/controllers``); other scenarios run the paper mode on the lane change's."""
    path = Path(str(resources.files("avctl") / "data" / "controllers" / f"pid_{scenario_name}.toml"))
    return path if path.is_file() else None


def build_config(data: dict[str, Any], where: str, scenario_name: str | None = None) -> RunConfig:
    """A :class:`RunConfig` from nested tables; ``where`` names the source in errors; the planner,
    unless set, is the scenario's (``scenario_name``: ``frenet`` for a CommonRoad file)."""
    unknown = sorted(set(data) - set(SECTIONS) - {"vehicle", "nominal"})
    if unknown:
        raise ConfigError(f"{where}: unknown section [{unknown[0]}] (known: vehicle, nominal, {', '.join(SECTIONS)})")
    if isinstance(data.get("mpc"), dict) and "cost" in data["mpc"]:
        raise ConfigError(
            f"{where}: [mpc] cost is not a setting: the controller picks it (run.controller = "
            "'mpc' is eq. 20's cost, 'e-mpc' eq. 25's)"
        )
    kwargs: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        kwargs[name] = from_dict(cls, data.get(name, {}), f"{where}: [{name}]")
    base, own, preset = _vehicle_table(data, "vehicle", "paper_sedan", where)
    kwargs["vehicle"] = from_dict(VehicleParams, {**base, **own}, f"{where}: [vehicle]")
    kwargs["vehicle_preset"] = preset
    kwargs["nominal"] = _nominal(data, preset, kwargs["run"], kwargs["plant"], where)
    commonroad = scenario_name is not None and scenario_name.endswith((".xml", ".pb"))
    if not kwargs["run"].planner and scenario_name is not None:
        kwargs["run"] = replace(kwargs["run"], planner="frenet" if commonroad else "lane")
    return RunConfig(**kwargs)


def _vehicle_table(
    data: dict[str, Any], section: str, default_preset: str, where: str, extra: tuple[str, ...] = ()
) -> tuple[dict[str, Any], dict[str, Any], str]:
    """A car section's preset fields, its own field overrides (the keys but ``preset`` and
    ``extra``) and the preset's name."""
    if not isinstance(data.get(section, {}), dict):
        raise ConfigError(f"{where}: [{section}] must be a table")
    own = {k: v for k, v in data.get(section, {}).items() if k not in ("preset", *extra)}
    preset = data.get(section, {}).get("preset", default_preset)
    if not isinstance(preset, str):
        raise ConfigError(f"{where}: [{section}].preset must be a preset name or a .toml path")
    try:
        base = read_toml(preset_path(preset) if not preset.endswith(".toml") else Path(preset))
    except ConfigError as exc:
        raise ConfigError(f"{where}: [{section}].preset: {exc}") from None
    return dict(base.get("vehicle", base)), own, preset


def _nominal(
    data: dict[str, Any], plant_preset: str, run: RunSettings, plant: PlantSettings, where: str
) -> NominalModel:
    """The controllers' car: ``[nominal]``'s fields over its preset. The preset defaults to the
    plant's; on a CommonRoad plant, to that preset with the CommonRoad car's data sheet (mass,
    inertia, geometry, steering limits). Never the plant's own ``[vehicle]`` overrides."""
    base, own, preset = _vehicle_table(data, "nominal", plant_preset, where, extra=("mu",))
    if run.plant != "avctl" and "preset" not in data.get("nominal", {}):
        from avctl.vehicle.commonroad import controller_view

        base = to_dict(controller_view(from_dict(VehicleParams, base, where), plant.commonroad_vehicle))
    car = from_dict(VehicleParams, {**base, **own}, f"{where}: [nominal]")
    mu = data.get("nominal", {}).get("mu", NominalModel.mu)
    return from_dict(NominalModel, {"preset": preset, "mu": mu}, f"{where}: [nominal]", NominalModel(vehicle=car))


def load_run_config(
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
    scenario_name: str | None = None,
    controller: str | None = None,
    seed: int | None = None,
) -> RunConfig:
    """Resolve defaults, the user's file and the overrides; in the PID's paper mode, under the
    preset tuned for ``scenario_name`` (the lane change's for a scenario without one)."""
    data: dict[str, Any] = {}
    sources = []
    if config_file is not None:
        data = merge(data, read_toml(config_file))
        sources.append(str(config_file))
    if controller is not None:
        data = merge(data, {"run": {"controller": controller}})
    if seed is not None:
        data = merge(data, {"run": {"seed": seed}})
    if overrides:
        data = apply_overrides(data, overrides)
        sources.append("--set")
    # The paper's PID has gains per scenario (its PSO tuned each run); ours has one set for all.
    # Without a scenario's name no preset applies: the gains are the file's, or the defaults.
    pid = data.get("pid", {})
    if isinstance(pid, dict) and pid.get("mode") == "paper" and scenario_name is not None:
        preset = pid_preset_path(scenario_name) or pid_preset_path("paper-lane-change")
        if preset is not None:
            data = merge(read_toml(preset), data)
            sources.insert(0, preset.name)
    return build_config(data, " + ".join(sources) or "defaults", scenario_name)


def declared_vehicle(cfg: RunConfig) -> int:
    """The id of the car a run's solution names (``commonroad.vehicle_type``, 0 resolved)."""
    if cfg.commonroad.vehicle_type:
        return cfg.commonroad.vehicle_type
    return cfg.plant.commonroad_vehicle if cfg.run.plant != "avctl" else 2


def within_declared(cfg: RunConfig) -> RunConfig:
    """``cfg`` for a CommonRoad run: the declared car resolved, and the controller's car (steering
    angle and rate), the planner's and the pedal logic's accelerations and decelerations at most
    ``commonroad.limit_share`` of that car's (unless ``commonroad.keep_declared_limits`` is off).
    The planner also keeps to its top speed and to its acceleration bound falling with speed
    (:func:`avctl.control.factory.car_model`)."""
    from avctl.vehicle.commonroad import declared_limits

    vehicle = declared_vehicle(cfg)
    if not cfg.commonroad.keep_declared_limits:
        return replace(cfg, commonroad=replace(cfg.commonroad, vehicle_type=vehicle))
    lim = declared_limits(vehicle).scaled(cfg.commonroad.limit_share)
    car = cfg.nominal.vehicle
    car = replace(
        car,
        steer_max_rad=min(car.steer_max_rad, lim.steer_max_rad),
        steer_rate_max_rad_s=min(car.steer_rate_max_rad_s, lim.steer_rate_max_rad_s),
    )
    pl, pid = cfg.planning, cfg.pid
    return replace(
        cfg,
        commonroad=replace(cfg.commonroad, vehicle_type=vehicle),
        nominal=replace(cfg.nominal, vehicle=car),
        planning=replace(
            pl,
            accel_max_mps2=min(pl.accel_max_mps2, lim.accel_max_mps2),
            decel_max_mps2=min(pl.decel_max_mps2, lim.accel_max_mps2),
            emergency_decel_mps2=min(pl.emergency_decel_mps2, lim.accel_max_mps2),
        ),
        pid=replace(
            pid,
            accel_max_mps2=min(pid.accel_max_mps2, lim.accel_max_mps2),
            decel_max_mps2=min(pid.decel_max_mps2, lim.accel_max_mps2),
            emergency_decel_mps2=min(pid.emergency_decel_mps2, lim.accel_max_mps2),
        ),
    )


def declared_metrics(cfg: RunConfig) -> dict[str, str]:
    """What a CommonRoad run's solution declares, as its metrics say it (``solution_vehicle``,
    ``solution_vehicle_model``, ``solution_cost_function``)."""
    return {"solution_vehicle": VEHICLE_TYPES[declared_vehicle(cfg)],
            "solution_vehicle_model": cfg.commonroad.vehicle_model,
            "solution_cost_function": cfg.commonroad.cost_function}  # fmt: skip
