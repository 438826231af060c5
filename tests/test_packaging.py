"""The CommonRoad extra's packages import together (their pins in pyproject.toml)."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize(
    "module",
    [
        "commonroad.common.file_reader",
        "commonroad.geometry.shape",
        "vehiclemodels.vehicle_dynamics_mb",
        "commonroad_route_planner.route_planner",
        "commonroad_route_planner.reference_path_planner",
        "commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch",
    ],
)
def test_the_commonroad_extra_imports_together(module):
    importlib.import_module(module)
