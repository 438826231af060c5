"""Config loading: strict keys, types, ranges, overrides."""

from __future__ import annotations

import pytest

from avctl.config import apply_overrides, dumps_toml, parse_override, read_toml
from avctl.errors import ConfigError
from avctl.vehicle.params import load_vehicle, preset_path


def write(tmp_path, text: str):
    path = tmp_path / "car.toml"
    path.write_text(text)
    return path


def preset_text() -> str:
    return preset_path("paper_sedan").read_text()


def test_preset_loads_table_one():
    car = load_vehicle("paper_sedan")
    assert (car.mass_kg, car.yaw_inertia_kgm2, car.gear_ratio, car.wheel_radius_m) == (1575.0, 2875.0, 3.4, 0.329)
    assert (car.cg_to_front_axle_m, car.cg_to_rear_axle_m) == (1.2, 1.6)


def test_unknown_key_names_file_and_key(tmp_path):
    path = write(tmp_path, preset_text().replace("mass_kg = 1575.0", "mass_kg = 1575.0\nmas_kg = 1.0"))
    with pytest.raises(ConfigError, match=r"car.toml.*unknown key 'mas_kg'"):
        load_vehicle(path)


def test_missing_key_names_it(tmp_path):
    path = write(tmp_path, preset_text().replace("mass_kg = 1575.0", ""))
    with pytest.raises(ConfigError, match=r"car.toml.*mass_kg: missing key"):
        load_vehicle(path)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("mass_kg = -5.0", "mass_kg must be > 0"),
        ("mass_kg = nan", "mass_kg: must be finite"),
        ('mass_kg = "heavy"', "mass_kg: expected a number"),
        ("mass_kg = true", "mass_kg: expected a number"),
    ],
)
def test_bad_values_are_clear(tmp_path, line, message):
    path = write(tmp_path, preset_text().replace("mass_kg = 1575.0", line))
    with pytest.raises(ConfigError, match=message):
        load_vehicle(path)


def test_malformed_toml(tmp_path):
    path = write(tmp_path, "[vehicle\nmass_kg = 3")
    with pytest.raises(ConfigError, match="malformed TOML"):
        read_toml(path)


def test_literal_choices_are_checked(tmp_path):
    path = write(tmp_path, preset_text().replace('driven_axle = "front"', 'driven_axle = "middle"'))
    with pytest.raises(ConfigError, match="driven_axle: must be one of"):
        load_vehicle(path)


def test_overrides_are_typed():
    assert parse_override("vehicle.mass_kg=1700") == (["vehicle", "mass_kg"], 1700)
    assert parse_override("vehicle.driven_axle=rear") == (["vehicle", "driven_axle"], "rear")
    data = apply_overrides({"vehicle": {"mass_kg": 1.0}}, ["vehicle.mass_kg=1700", "sim.seed=3"])
    assert data == {"vehicle": {"mass_kg": 1700}, "sim": {"seed": 3}}
    assert load_vehicle("paper_sedan", {"mass_kg": 1700}).mass_kg == 1700.0
    with pytest.raises(ConfigError, match="mass_kg: expected a number"):
        load_vehicle("paper_sedan", {"mass_kg": "x"})
    with pytest.raises(ConfigError, match="section.key"):
        parse_override("mass_kg=3")


def test_unknown_preset():
    with pytest.raises(ConfigError, match="unknown vehicle preset 'tank'"):
        load_vehicle("tank")


def test_the_plant_truth_is_not_told_to_the_controllers(tmp_path):
    from avctl.control.factory import build_controller
    from avctl.road.library import load_scenario
    from avctl.settings.run import load_run_config

    cfg = load_run_config(None, ["vehicle.mass_kg=2048", "scenario.mu=0.5"], "paper-lane-change")
    assert cfg.vehicle.mass_kg == 2048.0  # the plant's car
    assert cfg.nominal.vehicle.mass_kg == 1575.0 and cfg.nominal.mu == 1.0  # what the controllers know
    ctl = build_controller(load_scenario("paper-lane-change", cfg.scenario), cfg)
    assert ctl.lateral.mpc.car.mass_kg == 1575.0 and ctl.longitudinal.planner.mu == 1.0
    # Telling them is a setting of its own, and the saved configuration shows both cars.
    told = load_run_config(None, ["nominal.mass_kg=2048", "nominal.mu=0.5"], "paper-lane-change")
    assert told.nominal.vehicle.mass_kg == 2048.0 and told.nominal.mu == 0.5 and told.vehicle.mass_kg == 1575.0
    d = told.to_dict()
    assert d["nominal"]["mass_kg"] == 2048.0 and d["nominal"]["mu"] == 0.5 and d["vehicle"]["mass_kg"] == 1575.0
    path = tmp_path / "config.toml"
    path.write_text(dumps_toml(d))
    again = load_run_config(path)
    assert again.nominal == told.nominal and again.vehicle == told.vehicle
    with pytest.raises(ConfigError, match=r"\[nominal\].*nonsense"):
        load_run_config(None, ["nominal.nonsense=1"])
