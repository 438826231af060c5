"""The closed loop end to end: the paper's lane change, statuses, save/load and determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from avctl.errors import DivergenceError
from avctl.road.library import load_scenario
from avctl.settings.run import load_run_config
from avctl.sim.loop import run, simulate
from avctl.sim.result import RunResult
from avctl.vehicle.plant import Plant


@pytest.fixture(scope="module")
def lane_change():
    return run("paper-lane-change", "e-mpc")


def test_lane_change_runs_clean(lane_change):
    """Its figures are held by the golden bands (tests/golden.py); here what must be exact."""
    m = lane_change.metrics
    assert lane_change.status == "ok"
    assert m["qp_failures"] == 0 and m["qp_solves"] == len(lane_change.trace)
    assert m["sim_time_s"] == pytest.approx(8.6, abs=1e-9)


def test_lane_change_trace_is_complete(lane_change):
    tr = lane_change.trace
    assert len(tr) >= 85
    assert tr.isna().sum().drop(["slack", "lead_gap_m", "lead_speed_mps", "plan_us"]).max() == 0  # no lead here
    assert tr.plan_us.notna().sum() == lane_change.metrics["plans"]  # NaN between plans
    # The RLS moved off its initial guess during the manoeuvre and stayed within 25 % of the truth.
    assert tr.cf_hat_n_rad.iloc[-1] != tr.cf_hat_n_rad.iloc[0]
    assert np.all(np.abs(tr.cf_hat_n_rad / tr.cf_true_n_rad - 1) < 0.25)
    # Steering stayed within its bound (eq. 15) and the side slip within eq. 13.
    assert np.all(np.abs(tr.steer_cmd_rad) <= tr.steer_bound_rad + 1e-9)
    assert np.all(np.abs(tr.sideslip_rad) <= tr.sideslip_bound_rad)


def test_save_and_load_round_trip(lane_change, tmp_path):
    lane_change.save(tmp_path / "run")
    back = RunResult.load(tmp_path / "run")
    assert back.status == "ok" and back.scenario == "paper-lane-change"
    pd.testing.assert_frame_equal(back.trace, lane_change.trace)
    assert back.metrics["lateral_mse_m2"] == lane_change.metrics["lateral_mse_m2"]
    assert back.config["vehicle"]["mass_kg"] == 1575.0
    # The saved config replays the run exactly.
    again = run("paper-lane-change", "e-mpc", config_file=str(tmp_path / "run" / "config.toml"))
    np.testing.assert_array_equal(again.trace.y_m.to_numpy(), lane_change.trace.y_m.to_numpy())


def test_same_config_and_seed_give_identical_traces():
    a = run("paper-lane-change", "mpc", overrides=["plant.noise=true", "scenario.duration_s=3.0"], seed=4)
    b = run("paper-lane-change", "mpc", overrides=["plant.noise=true", "scenario.duration_s=3.0"], seed=4)
    cols = [c for c in a.trace.columns if not c.endswith("_us")]
    pd.testing.assert_frame_equal(a.trace[cols], b.trace[cols])
    c = run("paper-lane-change", "mpc", overrides=["plant.noise=true", "scenario.duration_s=3.0"], seed=5)
    assert not np.array_equal(a.trace.y_m.to_numpy(), c.trace.y_m.to_numpy())


def test_divergence_is_recorded_with_the_partial_trace(monkeypatch):
    original = Plant.advance

    def failing(self, command, env, dt):
        if self.t >= 0.95:
            raise DivergenceError("plant diverged at t = 1.000 s (injected)", self.t, self.state.copy())
        original(self, command, env, dt)

    monkeypatch.setattr(Plant, "advance", failing)
    result = run("paper-lane-change", "e-mpc")
    assert result.status == "diverged" and "injected" in result.message
    assert result.trace.t_s.iloc[-1] == pytest.approx(1.0)
    assert result.metrics["status"] == "diverged"


def test_off_path_ends_the_run():
    cfg = load_run_config(scenario_name="straight", overrides=["sim.off_path_m=2.0"])
    sc = dataclasses.replace(load_scenario("straight"), initial_lateral_offset_m=2.5)
    result = simulate(sc, cfg)
    assert result.status == "off-path" and len(result.trace) == 1


def test_cones_hit_counts_the_footprint():
    from avctl.sim.metrics import cones_hit
    from avctl.vehicle.params import load_vehicle

    sc = load_scenario("iso3888-1")
    car = load_vehicle()
    x = np.linspace(0.0, sc.path.length_m, 800)
    # Driving straight along lane 3's right edge (y = 3.5 m, the body spanning 2.575 .. 4.425 m)
    # knocks down that row (25 m of gate at ~3 m spacing: 9 cones) and lane 5's left row at
    # y = 1.3 w + 0.25 = 2.655 m (30 m: 11 cones); lane 1's left row at 2.285 m is just clear.
    straight = pd.DataFrame({"t_s": x / 20.0, "x_m": x, "y_m": np.full_like(x, 3.5), "psi_rad": 0.0 * x})
    assert cones_hit(straight, sc.cones, car) == 9 + 11
    px, py = sc.path.position(x)
    # On the line, the body turned by the kinematic side slip it is laid for: no cone.
    psi = sc.path.heading_at(x) - np.arctan(car.cg_to_rear_axle_m * sc.path.curvature_at(x))
    on_path = pd.DataFrame({"t_s": x / 20.0, "x_m": px, "y_m": py, "psi_rad": psi})
    assert cones_hit(on_path, sc.cones, car) == 0


def test_tuned_gains_file_is_a_run_config(tmp_path):
    from avctl.tuning.command import gains_toml

    f = tmp_path / "gains.toml"
    f.write_text(gains_toml(np.array([2.0, 0.03, 0.4]), "straight", "improved-pso", 0, 0.01, "production", "comfort"))
    cfg = load_run_config(f, scenario_name="straight")
    assert (cfg.pid.kp, cfg.pid.ki, cfg.pid.kd) == (2.0, 0.03, 0.4)


def test_authors_code_mpc_preset_loads():
    from avctl.settings.run import pid_preset_path

    preset = pid_preset_path("paper-lane-change").parent / "mpc_authors_code.toml"
    cfg = load_run_config(preset, scenario_name="paper-lane-change")
    assert (cfg.mpc.horizon, cfg.mpc.beta, cfg.mpc.q_lateral, cfg.mpc.r_steer_rate) == (6, 2.5, 125.0, 15.0)
    assert cfg.pid.kp == load_run_config(scenario_name="paper-lane-change").pid.kp  # the PID preset stays


def test_general_trajectory_solves_every_qp():
    r = run("paper-general", "e-mpc")
    assert r.status == "ok"
    assert r.metrics["qp_failures"] == 0 and r.metrics["qp_solves"] == len(r.trace)


@pytest.mark.slow
def test_shipped_robustness_campaign_end_to_end(tmp_path):
    from avctl.campaign.runner import run_campaign
    from avctl.campaign.spec import load_campaign
    from avctl.settings.run import pid_preset_path

    spec = load_campaign(
        pid_preset_path("paper-lane-change").parent.parent / "campaigns" / "lane_change_robustness.toml"
    )
    df = run_campaign(spec, tmp_path / "c", workers=2, progress=False)
    assert len(df) == 200 and df.run_id.is_unique
    ok = df.status == "ok"
    # Measured: every run with mu >= 0.7 ends ok; the failures sit at low friction.
    assert ok[df["param.scenario.mu"] >= 0.7].all()
    assert ok.mean() > 0.8


@pytest.mark.parametrize("controller", ["e-mpc", "mpc"])
def test_steering_does_not_chatter(controller):
    """Each cost with its steering model (MPCSettings.steering_lag_model, auto): the command does not
    alternate step by step, and the road wheel moves smoothly. The standard cost with the slower
    rate-limited model does alternate (checked below, so this test can tell the two apart)."""

    def chatter(overrides):
        tr = run("paper-lane-change", controller, overrides=overrides).trace
        du = np.diff(tr.steer_cmd_rad.to_numpy())
        return float(np.mean(du[1:] * du[:-1] < 0)), float(np.sqrt(np.mean(np.diff(tr.delta_rad.to_numpy()) ** 2)))

    flips, wheel_rms = chatter([])
    assert flips < 0.3 and wheel_rms < 0.012
    if controller == "mpc":
        flips, wheel_rms = chatter(["mpc.steering_lag_model=rate-limited"])
        assert flips > 0.5 and wheel_rms > 0.02


def test_a_tight_turn_at_walking_pace_is_not_lost_control():
    # 6 m junction turn: the planner brings the car down to the speed its steering allows; the
    # kinematic side slip of that much steering (up to 20 deg) is not a loss of control.
    r = run("junction-turn", "mpc")
    assert r.status == "ok", r.message
    tr = r.trace
    in_turn = tr[tr.s_m.between(35.0, 38.0)]
    assert in_turn.vx_mps.max() < 6.0 and in_turn.steer_cmd_rad.abs().max() > 0.35  # beyond eq. 15's 0.29


def test_energy_per_km_is_the_energy_over_the_distance(lane_change):
    # The figures themselves are golden (tests/golden.py).
    m = lane_change.metrics
    assert m["energy_wh_per_km"] == pytest.approx(m["energy_wh"] / (m["distance_m"] / 1000))


def test_pedal_reversals_ignore_small_commands():
    from avctl.sim.metrics import pedal_reversals

    throttle = np.array([0.5, 0.0, 0.01, 0.0, 0.3, 0.0, 0.0])
    brake = np.array([0.0, 0.3, 0.0, 0.015, 0.0, 0.0, 0.5])
    # throttle -> brake -> (0.01 throttle and 0.015 brake ignored) -> throttle -> brake
    assert pedal_reversals(throttle, brake) == 3
    assert pedal_reversals(np.zeros(5), np.zeros(5)) == 0


def test_paper_mode_keeps_the_papers_pid(lane_change):
    r = run("paper-lane-change", "e-mpc", overrides=["pid.mode=paper"])
    assert r.config["pid"]["kp"] == 6.0  # its own PSO-tuned gains, loaded in that mode only
    assert r.metrics["pedal_reversals"] > 5 * max(lane_change.metrics["pedal_reversals"], 1)


def test_a_run_that_ends_at_a_step_has_not_simulated_past_it():
    # 1 m off a straight road with a 0.5 m off-path bound: it ends at its first step, t = 0.
    r = run("straight", "e-mpc", overrides=["scenario.lateral_offset_m=1.0", "sim.off_path_m=0.5"])
    assert r.status == "off-path" and len(r.trace) == 1
    assert r.metrics["sim_time_s"] == 0.0
    full = run("straight", "e-mpc", overrides=["scenario.duration_s=2.0"])
    assert full.metrics["sim_time_s"] == pytest.approx(2.0) and len(full.trace) == 20


@pytest.mark.parametrize(("gap_steps", "status"), [(3, "ok"), (4, "sensor-fault")])
def test_a_sensor_gap_of_exactly_the_limit_is_bridged(monkeypatch, gap_steps, status):
    """sim.sensor_fault_max_s = 0.3 at 0.1 s steps: a gap of 3 steps is within it (3 x 0.1 is
    0.30000000000000004 in floating point, which must not count as more), 4 steps is not."""
    import math

    original = Plant.measure
    start = 20

    def gappy(self):
        m = original(self)
        k = round(self.t / 0.1)
        return dataclasses.replace(m, vx_mps=math.nan, r_rad_s=math.nan) if start <= k < start + gap_steps else m

    monkeypatch.setattr(Plant, "measure", gappy)
    r = run("paper-lane-change", "e-mpc", overrides=["sim.sensor_fault_max_s=0.3"])
    assert r.status == status
    assert r.metrics["sensor_faults"] == (gap_steps if status == "ok" else 4)


def test_the_goal_is_judged_on_the_scenario_s_own_steps_on_the_solution_s_states():
    """A scenario step of 0.04 s under the controller's 0.1 s: the goal is asked at every one of
    its steps, of the state the solution file holds there (the trace linearly interpolated), and
    the run ends at the first control step past the first step that reaches it."""
    from avctl.road.traffic import Goal

    asked: list[tuple[int, float, float, float, float]] = []

    def reached(k, x, y, psi, v):
        asked.append((k, x, y, psi, v))
        return x >= 40.0

    base = load_scenario("straight", None)
    goal = Goal(reached, has_position=True, dt_s=0.04)
    r = simulate(dataclasses.replace(base, goal=goal), load_run_config(scenario_name="straight"))
    steps = [a[0] for a in asked]
    assert steps == list(range(len(steps)))  # each step once, in order, none skipped
    tr = r.trace
    for k, x, y, psi, v in asked[::7]:
        t = 0.04 * k
        assert x == np.interp(t, tr.t_s, tr.x_m) and y == np.interp(t, tr.t_s, tr.y_m)
        assert psi == np.interp(t, tr.t_s, tr.psi_rad)
        assert v == np.interp(t, tr.t_s, np.hypot(tr.vx_mps, tr.vy_mps))
    first = steps[-1]
    assert asked[-1][1] >= 40.0 and asked[-2][1] < 40.0
    assert r.metrics["goal_reached"] is True and r.metrics["time_to_goal_s"] == pytest.approx(0.04 * first)
    end = 0.1 * np.ceil(0.4 * first - 1e-9)  # the next control step
    assert tr.t_s.iloc[-1] == pytest.approx(end) and r.metrics["sim_time_s"] == pytest.approx(end)
    # The message names both times where they differ, and ends with the run's own.
    assert r.message.startswith(f"reached the goal at t = {0.04 * first:.2f} s") and r.message.endswith(f"{end:.2f} s")
