"""The configuration of one run: every section's dataclass, loaded from TOML with overrides.

Sections (each a table in a ``--config`` file, each key settable by ``--set section.key=value``)::

    [run]      controller, seed
    [vehicle]  preset = "paper_sedan", then any VehicleParams field to override it
    [plant]    PlantSettings: integration step, sensor noise
    [scenario] ScenarioOptions: speed_kph, mu, wind_scale, duration_s, radius_m
    [pid]      PIDSettings
    [mpc]      MPCSettings
    [rls]      RLSSettings
    [planner]  PlannerSettings
    [sim]      SimSettings: controller sample time and the run's failure bounds
    [baseline] settings of the classical peers (pure pursuit, Stanley, LQR)

Defaults: the dataclasses' defaults, then the PID preset tuned for the scenario (if one is
shipped), then the user's file, then ``--set``. The resolved configuration is saved with each run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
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
from avctl.control.baselines import BaselineSettings
from avctl.control.estimation import RLSSettings
from avctl.control.mpc import MPCSettings
from avctl.control.pid import PIDSettings
from avctl.control.speed_planner import PlannerSettings
from avctl.errors import ConfigError
from avctl.road.scenario import ScenarioOptions
from avctl.vehicle.params import VehicleParams, load_vehicle, preset_path
from avctl.vehicle.plant import PlantSettings

CONTROLLERS = ("e-mpc", "mpc", "pure-pursuit", "stanley", "lqr")
ControllerName = Literal["e-mpc", "mpc", "pure-pursuit", "stanley", "lqr"]


@dataclass(frozen=True)
class RunSettings:
    """Which controller drives, and the seed every random draw of the run derives from."""

    controller: ControllerName = "e-mpc"
    seed: int = 0
    plant: Literal["avctl", "commonroad-mb", "commonroad-std"] = "avctl"
    """The plant that stands in for the car: ours, or CommonRoad's multibody or single-track drift
    model (``pip install avctl[commonroad]``)."""


@dataclass(frozen=True)
class SimSettings:
    """The closed loop's rate and the bounds past which a run is stopped as failed."""

    sample_time_s: float = 0.1
    """Controller sample time T_s [s]. Table II."""
    off_path_m: float = 5.0
    """A cross-track error beyond this ends the run with status ``off-path`` [m]."""
    lost_control_sideslip_deg: float = 15.0
    """A body side slip beyond this ends the run with status ``lost-control`` [deg]."""
    min_speed_mps: float = -0.5
    """A speed below this (rolling backwards) ends the run with status ``lost-control`` [m/s]."""
    sensor_fault_max_s: float = 1.0
    """Non-finite measurements for longer than this end the run with status ``sensor-fault``; until
    then the controller holds its last command [s]."""

    def __post_init__(self) -> None:
        check_positive(self, "sample_time_s", "off_path_m", "lost_control_sideslip_deg")
        check_range(self, "sample_time_s", 0.001, 1.0)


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
    rls: RLSSettings = field(default_factory=RLSSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    sim: SimSettings = field(default_factory=SimSettings)
    baseline: BaselineSettings = field(default_factory=BaselineSettings)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as TOML-writable tables (the vehicle with its preset name)."""
        d = to_dict(self)
        d["vehicle"] = {"preset": d.pop("vehicle_preset"), **d["vehicle"]}
        return d


SECTIONS: dict[str, type] = {
    "run": RunSettings,
    "plant": PlantSettings,
    "scenario": ScenarioOptions,
    "pid": PIDSettings,
    "mpc": MPCSettings,
    "rls": RLSSettings,
    "planner": PlannerSettings,
    "sim": SimSettings,
    "baseline": BaselineSettings,
}


def pid_preset_path(scenario_name: str) -> Path | None:
    """The shipped PSO-tuned gains for a built-in scenario, if any (``data/controllers``)."""
    path = Path(str(resources.files("avctl") / "data" / "controllers" / f"pid_{scenario_name}.toml"))
    return path if path.is_file() else None


def build_config(data: dict[str, Any], where: str) -> RunConfig:
    """A :class:`RunConfig` from nested tables; ``where`` names the source in errors."""
    unknown = sorted(set(data) - set(SECTIONS) - {"vehicle"})
    if unknown:
        raise ConfigError(f"{where}: unknown section [{unknown[0]}] (known: vehicle, {', '.join(SECTIONS)})")
    kwargs: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        kwargs[name] = from_dict(cls, data.get(name, {}), f"{where}: [{name}]")
    if not isinstance(data.get("vehicle", {}), dict):
        raise ConfigError(f"{where}: [vehicle] must be a table")
    vehicle = dict(data.get("vehicle", {}))
    preset = vehicle.pop("preset", "paper_sedan")
    if not isinstance(preset, str):
        raise ConfigError(f"{where}: [vehicle].preset must be a preset name or a .toml path")
    base = read_toml(preset_path(preset) if not preset.endswith(".toml") else Path(preset))
    table = {**base.get("vehicle", base), **vehicle}
    kwargs["vehicle"] = from_dict(VehicleParams, table, f"{where}: [vehicle]")
    kwargs["vehicle_preset"] = preset
    return RunConfig(**kwargs)


def load_run_config(
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
    scenario_name: str | None = None,
    controller: str | None = None,
    seed: int | None = None,
) -> RunConfig:
    """Resolve defaults, the scenario's PID preset, the user's file and the overrides."""
    data: dict[str, Any] = {}
    sources = []
    if scenario_name is not None and (preset := pid_preset_path(scenario_name)) is not None:
        data = merge(data, read_toml(preset))
        sources.append(preset.name)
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
    cfg = build_config(data, " + ".join(sources) or "defaults")
    # The MPC's cost follows the controller's name: "mpc" is eq. 20, "e-mpc" eq. 25.
    if cfg.run.controller in ("e-mpc", "mpc"):
        cost = "enhanced" if cfg.run.controller == "e-mpc" else "standard"
        asked = data.get("mpc", {}).get("cost")
        if asked is not None and asked != cost:
            raise ConfigError(
                f"mpc.cost = {asked!r} contradicts --controller {cfg.run.controller} (which means {cost!r})"
            )
        cfg = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, cost=cost))
    return cfg
