"""The simulated car: a planar two-track plant standing in for CarSim."""

from avctl.vehicle.params import VehicleParams, load_vehicle
from avctl.vehicle.plant import Command, Environment, Measurement, Plant

__all__ = ["Command", "Environment", "Measurement", "Plant", "VehicleParams", "load_vehicle"]
