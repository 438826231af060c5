"""avctl: coordinated PSO-PID longitudinal and LPV-MPC lateral control of automated cars.

Implements Kebbati et al., "Coordinated PSO-PID based longitudinal control with LPV-MPC based
lateral control for autonomous vehicles" (ECC 2022), around a nonlinear two-track vehicle plant.

The public API (:mod:`avctl.api`) is importable from here: ``avctl.simulate``, ``avctl.compare``,
``avctl.load_config``, ``avctl.load_scenario``, ``avctl.tune``, ``avctl.tune_pid``,
``avctl.run_campaign``, and the
protocols of your own controller (``avctl.LateralLaw``, ``avctl.LongitudinalLaw``,
``avctl.Controller``). It loads on first use, so that ``avctl --help`` stays quick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from avctl.api import (
        CONTROLLERS,
        Command,
        Controller,
        ControllerSetup,
        LateralContext,
        LateralLaw,
        LongitudinalContext,
        LongitudinalLaw,
        Measurement,
        RunConfig,
        RunResult,
        Scenario,
        StepInfo,
        compare,
        load_config,
        load_scenario,
        run_campaign,
        scenarios,
        simulate,
        solve,
        tune,
        tune_pid,
    )

__all__ = [
    "CONTROLLERS",
    "Command",
    "Controller",
    "ControllerSetup",
    "LateralContext",
    "LateralLaw",
    "LongitudinalContext",
    "LongitudinalLaw",
    "Measurement",
    "RunConfig",
    "RunResult",
    "Scenario",
    "StepInfo",
    "__version__",
    "compare",
    "load_config",
    "load_scenario",
    "run_campaign",
    "scenarios",
    "simulate",
    "solve",
    "tune",
    "tune_pid",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from avctl import api

        return getattr(api, name)
    raise AttributeError(f"module 'avctl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
