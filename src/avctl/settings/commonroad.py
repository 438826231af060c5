"""The configuration of a CommonRoad run's solution (``[commonroad]``): the car, the vehicle model
and the cost function ``solution.xml`` declares, and how far inside that car's limits the
controller and the planner keep (:func:`avctl.settings.run.within_declared`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from avctl.config import check_range

VEHICLE_TYPES = {1: "FORD_ESCORT", 2: "BMW_320i", 3: "VW_VANAGON"}
"""CommonRoad's cars with parameters for its vehicle models, by id (``VehicleType``)."""
COST_FUNCTIONS = ("JB1", "SA1", "WX1", "SM1", "SM2", "SM3", "MW1", "TR1")
"""CommonRoad's cost functions (``commonroad_dc.costs``; TR1 is the 2023-2024 competition's)."""


@dataclass(frozen=True)
class CommonRoadSettings:
    """What a CommonRoad run's solution declares, and the share of that car's limits it may use."""

    vehicle_type: int = 0
    """The CommonRoad car the solution names: 1 Ford Escort, 2 BMW 320i, 3 VW Vanagon; 0: the car
    the plant drives (``plant.commonroad_vehicle`` on a CommonRoad plant), the BMW 320i on ours,
    whose car CommonRoad does not list."""
    vehicle_model: Literal["ST", "KS"] = "ST"
    """The vehicle model the solution's states are of, which CommonRoad's checker tests each step
    against: ``ST``, the single-track model (positions at the centre of gravity, side slip and yaw
    rate), which a car whose tyres slip drives; ``KS``, the kinematic single-track model (the
    steering angle that gives the yaw rate kinematically)."""
    cost_function: Literal["JB1", "SA1", "WX1", "SM1", "SM2", "SM3", "MW1", "TR1"] = "JB1"
    """The cost function the solution declares, which the benchmark ranks it by and the run reports
    (``solution_cost``; ``cost_tr1`` always)."""
    benchmark: str | None = None
    """The three above at once, as CommonRoad names a benchmark: ``MODEL TYPE : COST``, e.g.
    ``"KS1:TR1"`` (the competition's: the kinematic single-track model of the Ford Escort, ranked
    by TR1) or ``"ST2:JB1"``. A value of the three set apart that disagrees with it is an error."""
    keep_declared_limits: bool = True
    """Keep the controller and the planner within the declared car's limits (``limit_share``). Off:
    the nominal car's own, as on any road (the robustness suite tracks the files' roads so: the
    controller's test, not the solution's)."""
    limit_share: float = 0.95
    """During a CommonRoad run the controller and the planner keep within this share of the declared
    car's limits [-]: its steering angle and rate, its acceleration (falling with speed above its
    switching speed) and deceleration, its top speed. The checker reconstructs every step's inputs
    within those limits: measured, a car that steered at 0.7-0.8 rad/s after a fallback plan had
    its solution rejected by the BMW 320i's 0.4 rad/s. The planner keeps its own share of these
    (``planning.steer_rate_share``)."""

    def __post_init__(self) -> None:
        if self.benchmark is not None:
            self._take_benchmark(self.benchmark)
        if self.vehicle_type not in (0, *VEHICLE_TYPES):
            raise ValueError(f"vehicle_type must be 0 (the plant's), 1, 2 or 3, got {self.vehicle_type}")
        check_range(self, "limit_share", 0.0, 1.0, lo_open=True)

    def _take_benchmark(self, benchmark: str) -> None:
        """Sets the car, the model and the cost from ``benchmark`` (see :attr:`benchmark`)."""
        model, vehicle, cost = parse_benchmark(benchmark)
        defaults = CommonRoadSettings()
        for name, value in (("vehicle_type", vehicle), ("vehicle_model", model), ("cost_function", cost)):
            own = getattr(self, name)
            if own != getattr(defaults, name) and own != value:
                raise ValueError(f"benchmark {benchmark!r} sets {name} to {value!r}, but {name} is {own!r}")
            object.__setattr__(self, name, value)


def parse_benchmark(benchmark: str) -> tuple[str, int, str]:
    """``"KS1:TR1"`` -> ``("KS", 1, "TR1")``: the vehicle model, the car's id and the cost function
    of a CommonRoad benchmark id."""
    vehicle, sep, cost = benchmark.strip().upper().partition(":")
    model, car = vehicle[:2], vehicle[2:]
    if not sep or model not in ("ST", "KS") or not car.isdigit() or int(car) not in VEHICLE_TYPES:
        raise ValueError(
            f"benchmark must be MODEL TYPE:COST with MODEL ST or KS and TYPE 1-3, e.g. 'KS1:TR1', got {benchmark!r}"
        )
    if cost not in COST_FUNCTIONS:
        raise ValueError(f"benchmark {benchmark!r}: cost function must be one of {', '.join(COST_FUNCTIONS)}")
    return model, int(car), cost
