"""The scenario library and file format."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from avctl.config import from_dict
from avctl.errors import ConfigError, ScenarioError
from avctl.road.library import (
    BUILTINS,
    CONE_RADIUS_M,
    DESCRIPTIONS,
    GATE_MARGIN_SHARE,
    falcone_reference,
    general_trace_scale,
    iso3888_1_gates,
    iso3888_2_gates,
    load_scenario,
    trace_path,
)
from avctl.road.scenario import ScenarioOptions


def test_paper_lane_change_matches_its_trace():
    sc = load_scenario("paper-lane-change")
    df = pd.read_csv(trace_path("kebbati_ecc2022_dlc_100hz.csv"))
    summary = sc.summary()
    assert summary["length_m"] == pytest.approx(np.sum(np.hypot(np.diff(df.x_m), np.diff(df.y_ref_m))), rel=1e-3)
    assert (summary["speed_min_mps"], summary["speed_max_mps"]) == (14.0, 18.0)
    assert summary["wind_min_mps"] == pytest.approx(19.6 / 3.6)
    assert summary["wind_max_mps"] == pytest.approx(54.6 / 3.6)
    assert sc.duration_s == pytest.approx(8.6)
    # The path passes through the trace's reference points (within the 2 mm smoothing).
    for i in range(0, len(df), 50):
        p = sc.path.project(df.x_m[i], df.y_ref_m[i])
        assert abs(p.lateral_error_m) < 0.01
    # Wind direction is 90 sin(t) deg, from +Y at t = pi/2: the air then moves toward -Y.
    wx, wy = sc.wind.velocity(math.pi / 2)
    assert wx == pytest.approx(0.0, abs=0.05) and wy < 0


def test_paper_general_matches_its_trace_and_turns_more_than_a_circle():
    sc = load_scenario("paper-general")
    raw = pd.read_csv(trace_path("kebbati_ecc2022_general_traj_20hz.csv"))
    df = sc.reference  # positions rescaled by general_trace_scale (see its docstring)
    k = general_trace_scale(raw)
    assert 2.2 < k < 2.4
    np.testing.assert_allclose(df.X_m, raw.X_m * k)
    # After scaling, the path is as long as the distance the reference speed covers.
    assert sc.path.length_m == pytest.approx(np.trapezoid(raw.vx_ref_mps, raw.t_s), rel=0.01)
    summary = sc.summary()
    assert summary["speed_min_mps"] == 5.0 and summary["speed_max_mps"] == pytest.approx(20.4488)
    assert summary["wind_min_mps"] == pytest.approx(27.1 / 3.6) and summary["wind_max_mps"] == pytest.approx(
        54.2908 / 3.6
    )
    assert abs(sc.path.heading[-1] - sc.path.heading[0]) > 2 * math.pi
    s = 0.0
    worst = 0.0
    for i in range(0, len(df), 10):
        p = sc.path.project(df.X_m[i], df.Y_ref_m[i], s_guess=s)
        s = p.s_m
        worst = max(worst, abs(p.lateral_error_m))
    assert worst < 0.1  # the spline may stray 0.023 m RMS from the points (smoothing_m), ~3 sigma at worst


def test_iso_gates_follow_the_standards_tables():
    w = 1.85
    g1 = iso3888_1_gates(w)
    assert [g.x_end_m - g.x_start_m for g in g1] == [15.0, 25.0, 30.0]
    assert [g1[1].x_start_m - g1[0].x_end_m, g1[2].x_start_m - g1[1].x_end_m] == [30.0, 25.0]
    assert [g.width_m for g in g1] == pytest.approx([1.1 * w + 0.25, 1.2 * w + 0.25, 1.3 * w + 0.25])
    assert g1[1].y_right_m - g1[0].y_right_m == 3.5
    assert g1[-1].x_end_m == 125.0
    g2 = iso3888_2_gates(w)
    assert [g.x_end_m - g.x_start_m for g in g2] == [12.0, 11.0, 12.0]
    assert g2[-1].x_end_m == 61.0
    assert [g.width_m for g in g2] == pytest.approx([1.1 * w + 0.25, w + 1.0, 3.0])
    assert g2[1].y_right_m - g2[0].y_left_m == pytest.approx(1.0)
    assert iso3888_2_gates(2.2)[2].width_m == pytest.approx(1.3 * 2.2 + 0.25)


def test_iso_line_takes_a_car_through_its_gates_without_a_cone():
    import pandas as pd

    from avctl.sim.metrics import cones_hit
    from avctl.vehicle.params import load_vehicle

    car = load_vehicle()
    for name, gates in (("iso3888-1", iso3888_1_gates(1.85)), ("iso3888-2", iso3888_2_gates(1.85))):
        sc = load_scenario(name)
        assert sc.cones is not None and len(sc.cones) > 10
        # A car that follows the reference exactly, its body turned from the tangent by the kinematic
        # side slip l_r kappa (a car at low speed), touches no cone ...
        s = np.arange(0.0, sc.path.length_m, 0.1)
        x, y = sc.path.position(s)
        psi = sc.path.heading_at(s) - np.arctan(car.cg_to_rear_axle_m * sc.path.curvature_at(s))
        exact = pd.DataFrame({"t_s": s, "x_m": x, "y_m": y, "psi_rad": psi})
        assert cones_hit(exact, sc.cones, car) == 0
        # ... and the line is smoother than the gates' centre line: it ends 50 m past the exit gate.
        assert sc.path.length_m == pytest.approx(60.0 + gates[-1].x_end_m + 50.0, abs=1.0)
        shifted = exact.assign(y_m=exact.y_m + 0.12)
        assert cones_hit(shifted, sc.cones, car) > 0  # the margins are tight, as the standard's are
        # Each gate's cones keep GATE_MARGIN_SHARE of its spare width from the body: room for the
        # tracking error, more where the gate is wider.
        for gate in gates:
            spare = 0.5 * (gate.width_m - car.width_m) - CONE_RADIUS_M
            clear = _body_clearance(exact, sc.cones[np.abs(sc.cones[:, 0] - 60.0 - gate.x_start_m) < 1e-6], car)
            assert clear >= GATE_MARGIN_SHARE * spare - 0.005, (name, gate)


def _body_clearance(trace, cones, car):
    """Least distance between the body's rectangle and the cones' bases along ``trace`` [m]."""
    front = car.cg_to_front_axle_m + car.front_overhang_m
    rear = front - car.length_m
    c, s = np.cos(trace.psi_rad.to_numpy()), np.sin(trace.psi_rad.to_numpy())
    best = np.inf
    for cx, cy in cones:
        dx, dy = cx - trace.x_m.to_numpy(), cy - trace.y_m.to_numpy()
        lon, lat = dx * c + dy * s, -dx * s + dy * c
        beside = (lon > rear - CONE_RADIUS_M) & (lon < front + CONE_RADIUS_M)
        if beside.any():
            best = min(best, float(np.min(np.abs(lat[beside]))) - 0.5 * car.width_m - CONE_RADIUS_M)
    return best


def test_urban_builtins_have_their_radius():
    for name, r in (("junction-turn", 6.0), ("s-bend", 10.0)):
        sc = load_scenario(name)
        k = np.abs(sc.path.curvature)
        assert 1 / k.max() == pytest.approx(r, rel=0.02)
        assert load_scenario(name, ScenarioOptions(radius_m=2 * r)).path.curvature.max() == pytest.approx(
            1 / (2 * r), rel=0.02
        )
    assert load_scenario("straight", ScenarioOptions(lateral_offset_m=1.0)).initial_pose()[1] == pytest.approx(1.0)


def test_falcone_reference_is_its_closed_form():
    sc = load_scenario("falcone-dlc")
    x = np.linspace(5, 150, 40)
    y_ref, psi_ref = falcone_reference(x)
    # Table interpolation error bound: kappa_max ds^2 / 8 = 0.027 * 0.05^2 / 8 ~ 1e-5 m.
    np.testing.assert_allclose(np.interp(x, sc.path.x, sc.path.y), y_ref, atol=1e-5)
    s = np.array([sc.path.project(xi, yi).s_m for xi, yi in zip(x, y_ref, strict=True)])
    np.testing.assert_allclose(sc.path.heading_at(s), psi_ref, atol=2e-4)


def test_every_builtin_has_a_description_and_loads():
    assert set(BUILTINS) == set(DESCRIPTIONS)
    for name in BUILTINS:
        assert load_scenario(name).path.length_m > 50


def test_options_apply_and_unknown_ones_are_refused():
    sc = load_scenario("iso3888-1", ScenarioOptions(speed_kph=80.0, mu=0.5))
    assert sc.reference_speed(0.0, 0.0) == pytest.approx(80 / 3.6)
    assert sc.environment(0.0, 10.0).mu == 0.5
    with pytest.raises(ConfigError, match="'paper-lane-change' does not take this option"):
        load_scenario("paper-lane-change", ScenarioOptions(speed_kph=80.0))
    with pytest.raises(ConfigError, match=r"mu must be in \(0.0, 1.5\]"):
        from_dict(ScenarioOptions, {"mu": 2.0}, "run.toml: [scenario]")
    assert load_scenario("paper-lane-change", ScenarioOptions(wind_scale=0.0)).wind.velocity(1.0) == (0.0, 0.0)


def test_a_crosswind_blows_from_the_start_headings_left_on_any_road_and_scales():
    assert load_scenario("iso3888-1", ScenarioOptions()).wind.velocity(1.0) == (0.0, 0.0)
    wx, wy = load_scenario("iso3888-1", ScenarioOptions(crosswind_kph=36.0)).wind.velocity(5.0)
    assert wx == pytest.approx(0.0, abs=1e-3) and wy == pytest.approx(-10.0)  # heading +X: air to the right
    circle = load_scenario("circle", ScenarioOptions(crosswind_kph=36.0, wind_scale=2.0))
    assert circle.wind.velocity(0.0) == pytest.approx((0.0, -20.0), abs=1e-2)
    lane = load_scenario("paper-lane-change", ScenarioOptions(crosswind_kph=18.0))
    assert math.hypot(*lane.wind.velocity(3.0)) == pytest.approx(5.0)  # in place of the paper's own
    with pytest.raises(ConfigError, match="crosswind_kph"):
        from_dict(ScenarioOptions, {"crosswind_kph": -1.0}, "run.toml: [scenario]")


def test_scenario_file_round_trip(tmp_path):
    f = tmp_path / "road.toml"
    f.write_text(
        """
[scenario]
name = "s-bend"
[path]
x_m = [0.0, 40.0, 80.0, 120.0, 160.0]
y_m = [0.0, 0.0, 4.0, 4.0, 4.0]
[speed]
along = "s"
at = [0.0, 160.0]
speed_kph = [40.0, 60.0]
[wind]
speed_kph = 36.0
from_deg = 90.0
[road]
mu = 0.6
bank_deg = 2.0
"""
    )
    sc = load_scenario(str(f))
    assert sc.name == "s-bend" and sc.speed_along == "s"
    assert sc.reference_speed(0.0, 80.0) == pytest.approx(50 / 3.6)
    env = sc.environment(0.0, 10.0)
    assert env.mu == 0.6 and env.bank_rad == pytest.approx(math.radians(2.0))
    assert env.wind_y_mps == pytest.approx(-10.0)


@pytest.mark.parametrize(
    ("body", "error", "message"),
    [
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0]\ny_m=[0.0,0.0]\n[speed]\nspeed_kph=30.0",
            ScenarioError,
            "at least 3 points",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nspeed_kph=[30.0,40.0]",
            ScenarioError,
            "needs its knots",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nspeed_kph=-3.0",
            ScenarioError,
            "negative",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nspeed_kph=30.0\nat=[0.0]\n"
            "along='s'\n[road]\nmu=3.0",
            ScenarioError,
            "mu must be in",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nalong='s'\nat=[0.0,900.0]\n"
            "speed_kph=[30.0,40.0]",
            ScenarioError,
            "only 2.0 m long",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nspeed_kph=30.0\n[wheather]",
            ConfigError,
            r"unknown table \[wheather\]",
        ),
        (
            "[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]\n[speed]\nspeed_kph=30.0\nalong='x'",
            ConfigError,
            "along: must be one of",
        ),
        ("[scenario]\nname='x'\n[path]\nx_m=[0.0,1.0,2.0]\ny_m=[0.0,0.0,0.0]", ConfigError, r"missing table \[speed\]"),
    ],
)
def test_bad_scenario_files(tmp_path, body, error, message):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(error, match=message):
        load_scenario(str(f))
    # The command line reports it as bad input: one line, exit code 2.
    from avctl.cli import main

    assert main(["run", str(f), "--no-figures", "--out", str(tmp_path / "out")]) == 2


def test_shipped_example_files_load():
    from pathlib import Path as FsPath

    import avctl

    folder = FsPath(avctl.__file__).parent / "data" / "scenarios"
    files = sorted(folder.glob("*.toml"))
    assert len(files) >= 2
    for f in files:
        sc = load_scenario(str(f))
        assert sc.path.length_m > 100 and sc.description
