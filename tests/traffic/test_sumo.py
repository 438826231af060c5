"""Traffic that reacts (``--traffic sumo``): the road users co-simulated in SUMO, on synthetic roads
judged as CommonRoad judges, against the traffic as it was simulated (``traffic.xml``)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")
pytest.importorskip("commonroad_dc")
pytest.importorskip("commonroad_sumo")
pytest.importorskip("sumo")

from avctl.cli import main  # noqa: E402
from avctl.planning.prediction import PresentFutures  # noqa: E402
from avctl.road.traffic import RoadUser, Traffic  # noqa: E402
from tests.commonroad_files import Problem, car_obstacle, write_road  # noqa: E402


def _run(tmp_path, file, *args, name="out"):
    out = tmp_path / name
    assert main(["run", str(file), "--out", str(out), "--no-figures", *args]) == 0
    return json.loads((out / "metrics.json").read_text()), pd.read_parquet(out / "trace.parquet"), out


def _boxed_in(tmp_path, speed=15.0):
    # Ours stands at x = 100 on one lane, a parked car ahead of it, until the goal's time step 60
    # (a goal of time alone); a car 80 m behind closes at 15 m/s and would reach ours at about 5 s.
    return write_road(tmp_path / "behind.xml", lanes=1, obstacles=[car_obstacle(51, 20.0, speed),
                      car_obstacle(52, 110.0, 0.0, static=True)],
                      problems=[Problem(x=100.0, speed=0.0, goal_steps=(60, 60))])  # fmt: skip


def test_a_car_closing_from_behind_brakes_for_ours_in_sumo_and_not_recorded(tmp_path):
    file = _boxed_in(tmp_path)
    m, _, _ = _run(tmp_path, file, name="recorded")
    assert m["traffic"] == "recorded"
    assert m["status"] == "collision" and m["collision_obstacle_id"] == 51 and m["ego_at_fault"] is False
    m, tr, out = _run(tmp_path, file, "--traffic", "sumo", name="sumo")
    assert m["traffic"] == "sumo" and m["traffic_sumo_vehicles"] == 1 and m["traffic_recorded_users"] == 1
    assert m["status"] == "ok" and m["goal_reached"] is True
    assert m["solution_valid"] is True, m["solution_invalid_reason"]
    # traffic.xml holds car 51 as SUMO drove it: braking behind ours, not through it.
    from commonroad.common.file_reader import CommonRoadFileReader

    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    states = sc.obstacle_by_id(51).prediction.trajectory.state_list
    x = np.array([s.position[0] for s in states])
    car_rear = tr.x_m.min() - 1.5  # our CG is 1.2-1.5 m ahead of our rear
    assert x.max() + 2.25 < car_rear and states[-1].velocity < 0.5 * 15.0
    assert x.max() > 80.0  # it came close, and braked: it was not simply slow


def test_sumo_vehicles_enter_where_their_recording_is_and_drive_on_past_its_end(tmp_path):
    # A car ahead of ours recorded for 3 s only: SUMO places it by its front bumper where the
    # recording has its centre (fault 3) and drives it on beyond (fault 6), at its recorded speed.
    file = write_road(tmp_path / "short.xml", lanes=1, obstacles=[car_obstacle(51, 60.0, 10.0, steps=30)],
                      problems=[Problem(x=5.0, speed=10.0, goal_steps=(0, 120), goal_x=150.0)])  # fmt: skip
    m, _, out = _run(tmp_path, file, "--traffic", "sumo")
    assert m["traffic"] == "sumo" and m["status"] == "ok"
    from commonroad.common.file_reader import CommonRoadFileReader

    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    states = sc.obstacle_by_id(51).prediction.trajectory.state_list
    xs = {s.time_step: float(s.position[0]) for s in states}
    assert all(abs(xs[k] - (60.0 + 1.0 * k)) < 0.3 for k in range(1, 30))  # on its recording
    assert max(xs) > 60 and xs[max(xs)] > 60.0 + 10.0 * 3.0 + 20.0  # on past the recording's 3 s


def test_sumo_runs_are_deterministic_for_a_seed(tmp_path):
    file = _boxed_in(tmp_path)
    a, ta, _ = _run(
        tmp_path, file, "--traffic", "sumo", "--set", "traffic.sigma=0.5", "--set", "traffic.seed=3", name="a"
    )
    b, tb, _ = _run(
        tmp_path, file, "--traffic", "sumo", "--set", "traffic.sigma=0.5", "--set", "traffic.seed=3", name="b"
    )
    assert a["status"] == b["status"]
    pd.testing.assert_frame_equal(ta[["x_m", "y_m", "vx_mps"]], tb[["x_m", "y_m", "vx_mps"]])
    assert (tmp_path / "a" / "traffic.xml").read_bytes() == (tmp_path / "b" / "traffic.xml").read_bytes()


def test_a_map_that_does_not_convert_runs_on_recorded_traffic_and_says_so(tmp_path, monkeypatch, capsys):
    from commonroad_sumo.cr2sumo.map_converter import map_converter

    def fail(self, *args, **kwargs):
        raise RuntimeError("netconvert failed")

    monkeypatch.setattr(map_converter.CR2SumoMapConverter, "create_sumo_files", fail)
    monkeypatch.setattr("avctl.traffic.sumo._NETWORKS", {})
    ahead = car_obstacle(51, 80.0, 12.0)  # faster, ahead: no one to meet
    file = write_road(tmp_path / "road.xml", obstacles=[ahead],
                      problems=[Problem(speed=10.0, goal_steps=(0, 100), goal_x=60.0)])  # fmt: skip
    m, _, out = _run(tmp_path, file, "--traffic", "sumo")
    assert m["traffic"] == "recorded" and "does not convert" in m["traffic_fallback"]
    assert "recorded traffic instead" in (out / "run.log").read_text()
    # traffic.xml is written all the same, with the road users as recorded, and says so.
    assert m["status"] == "ok" and m["traffic_xml"] == "recorded" and m["solution_valid"] is True
    from commonroad.common.file_reader import CommonRoadFileReader

    written, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    original, _ = CommonRoadFileReader(file).open()
    assert [o.obstacle_id for o in written.obstacles] == [o.obstacle_id for o in original.obstacles] == [51]


@pytest.mark.parametrize("setting", ["traffic.mode=bogus", "traffic.sigma=2", "traffic.tau_s=-1", "traffic.nope=1"])
def test_bad_traffic_settings_are_one_line_errors(tmp_path, capsys, setting):
    file = write_road(tmp_path / "road.xml")
    assert main(["run", str(file), "--out", str(tmp_path / "o"), "--no-figures", "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "traffic" in err


def _user(t, x, v, psi=0.0):
    t = np.asarray(t, dtype=float)
    return RoadUser(
        7, "car", 4.5, 1.8, t, np.asarray(x, float), np.zeros_like(t), np.full_like(t, psi), np.asarray(v, float)
    )


def test_the_reactive_prediction_reads_the_present_not_the_future():
    t = np.arange(0, 3.01, 0.1)
    v = np.maximum(10.0 - 4.0 * t, 0.0)  # braking at 4 m/s^2 from 10 m/s: stands at 2.5 s
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    known = _user(t, x, v)
    fut = PresentFutures(Traffic((known,)), 0.1).over(1.0, 31, 0.1)
    # Constant acceleration from the present (x, v and the last step's deceleration), to a stop.
    i = 10
    stop = x[i] + v[i] ** 2 / (2 * 4.0)
    assert fut.x_m[0, 0] == pytest.approx(x[i]) and fut.x_m[0, -1] == pytest.approx(stop, abs=0.05)
    assert fut.v_mps[0, -1] == 0.0 and np.all(np.diff(fut.x_m[0]) >= -1e-12)  # it never reverses
    # A different future (it speeds up again) changes nothing: the prediction never saw it.
    other = _user(t, np.where(t > 1.0, x + (t - 1.0) ** 2, x), np.where(t > 1.0, v + 2 * (t - 1.0), v))
    again = PresentFutures(Traffic((other,)), 0.1).over(1.0, 31, 0.1)
    np.testing.assert_allclose(again.x_m, fut.x_m)


def test_a_road_user_behind_ours_is_not_extrapolated_into_it():
    t = np.arange(0, 2.01, 0.1)
    v = 5.0 + 2.0 * t  # speeding up at 2 m/s^2, 20 m behind ours
    x = -20.0 + 5.0 * t + t**2
    pred = PresentFutures(Traffic((_user(t, x, v),)), 0.1)
    ahead = pred.over(1.0, 21, 0.1)
    pred.ego = (10.0, 0.0, 0.0)  # ours ahead of it, the same way: it will not speed up into ours
    behind = pred.over(1.0, 21, 0.1)
    assert behind.x_m[0, -1] == pytest.approx(x[10] + v[10] * 2.0)  # its present speed, held
    assert ahead.x_m[0, -1] == pytest.approx(x[10] + v[10] * 2.0 + 0.5 * 2.0 * 2.0**2, abs=1e-6)


def test_the_intent_prediction_is_the_recording_where_the_traffic_is_as_recorded():
    from avctl.planning.prediction import IntentFutures, RecordedFutures

    t = np.arange(0, 6.01, 0.1)
    v = np.where(t < 2.0, 0.0, np.minimum(2.0 * (t - 2.0), 8.0))  # stands 2 s, then drives off
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    traffic = Traffic((_user(t, x, v),))
    for t0 in (0.0, 1.0, 2.5, 4.0):
        a, b = IntentFutures(traffic, traffic, 0.1).over(t0, 40, 0.1), RecordedFutures(traffic).over(t0, 40, 0.1)
        np.testing.assert_allclose(a.x_m, b.x_m, atol=1e-9)


def test_the_intent_prediction_follows_the_recording_from_where_a_delayed_car_is():
    from avctl.planning.prediction import IntentFutures

    t = np.arange(0, 8.01, 0.1)
    v = np.where(t < 2.0, 0.0, np.minimum(2.0 * (t - 2.0), 8.0))  # recorded: stands 2 s, drives off
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    recorded = Traffic((_user(t, x, v),))
    # Simulated: it still stands at 0 at t = 4 s (it waited for our car), 0.3 m to the side.
    live = Traffic((_user(t, np.where(t <= 4.0, 0.0, np.nan), np.where(t <= 4.0, 0.0, np.nan)),))
    live.users[0].y_m[:] = 0.3
    fut = IntentFutures(live, recorded, 0.1).over(4.0, 30, 0.1)

    # From where it stands: the recording from where it drove off (2 s, or within the 5 cm that
    # count as one place: 2.2 s), not from now (4 s, when the recording was 4 m on), 0.3 m aside.
    def off(t_star):  # the recording from t_star on, moved to where the car is (x = 0)
        return np.max(np.abs(fut.x_m[0] - (np.interp(t_star + 0.1 * np.arange(30), t, x) - np.interp(t_star, t, x))))

    errors = {t_star: off(t_star) for t_star in (2.0, 2.1, 2.2, 4.0)}
    assert min(errors[2.0], errors[2.1], errors[2.2]) < 1e-9 and errors[4.0] > 3.0
    np.testing.assert_allclose(fut.y_m[0], 0.3)


def test_a_road_user_ahead_of_ours_is_predicted_no_quicker_than_it_goes_now():
    from avctl.planning.prediction import IntentFutures

    # Recorded: it drives at 8 m/s. Simulated: at 3 s it has slowed to 1 m/s, 0.2 m short of the
    # place the recording passed at 2.9 s (it brakes for something ours cannot see).
    t = np.arange(0, 8.01, 0.1)
    recorded = Traffic((_user(t, 8.0 * t, np.full_like(t, 8.0)),))
    x_live = np.where(t <= 3.0, 23.0 + 1.0 * (t - 3.0), np.nan)
    live = Traffic((_user(t, x_live, np.where(t <= 3.0, 1.0, np.nan)),))
    pred = IntentFutures(live, recorded, 0.1)
    as_recorded = pred.over(3.0, 30, 0.1)
    pred.ego = (10.0, 0.0, 0.0)  # ours 13 m behind it, in its lane: it is ahead of ours
    ahead = pred.over(3.0, 30, 0.1)
    # Its intention gives the path, its present the pace: 1 m/s held, not the recording's 8.
    np.testing.assert_allclose(ahead.x_m[0], 23.0 + 1.0 * 0.1 * np.arange(30), atol=1e-9)
    assert np.all(ahead.v_mps[0] <= 1.0 + 1e-9)
    assert as_recorded.x_m[0, -1] == pytest.approx(23.0 + 8.0 * 2.9, abs=0.01)  # the recording's pace
    pred.ego = (10.0, 4.0, 0.0)  # ours in the next lane: the recording's pace again
    np.testing.assert_allclose(pred.over(3.0, 30, 0.1).x_m, as_recorded.x_m)


def test_the_intent_prediction_never_reads_the_simulated_future():
    from avctl.planning.prediction import IntentFutures

    t = np.arange(0, 6.01, 0.1)
    v = np.full_like(t, 5.0)
    recorded = Traffic((_user(t, 5.0 * t, v),))
    known = _user(t, np.where(t <= 2.0, 5.0 * t, np.nan), np.where(t <= 2.0, v, np.nan))
    filled = _user(t, np.where(t <= 2.0, 5.0 * t, 10.0 + 9.0 * (t - 2.0)), np.where(t <= 2.0, v, 9.0))
    a = IntentFutures(Traffic((known,)), recorded, 0.1).over(2.0, 30, 0.1)
    b = IntentFutures(Traffic((filled,)), recorded, 0.1).over(2.0, 30, 0.1)
    np.testing.assert_array_equal(a.x_m, b.x_m)
    np.testing.assert_allclose(a.x_m[0], 10.0 + 5.0 * 0.1 * np.arange(30))  # the recording, not 9 m/s


def test_a_campaign_sweeps_sumo_seeds_and_driver_parameters(tmp_path):
    from avctl.api import run_campaign

    _boxed_in(tmp_path)
    (tmp_path / "spec.toml").write_text(
        '[campaign]\nname = "sumo-seeds"\nscenario = "behind.xml"\ncontroller = "e-mpc"\nseed = 7\n'
        '[base]\n"traffic.mode" = "sumo"\n"traffic.sigma" = 0.5\n'
        '[grid]\n"traffic.seed" = [-1, 2]\n"traffic.tau_s" = [0.5, 1.0]\n'
    )
    rows = run_campaign(tmp_path / "spec.toml", tmp_path / "out", workers=2)
    assert len(rows) == 4 and set(rows.status) == {"ok"}  # -1: the run's own 63-bit seed, reduced
    assert set(rows.traffic) == {"sumo"} and rows.goal_reached.all() and (rows.traffic_sumo_vehicles == 1).all()


def test_the_figures_and_the_animation_draw_the_traffic_as_simulated(tmp_path):
    from avctl.report.animation import animate
    from avctl.report.commonroad_output import scenario_figure
    from avctl.settings.run import load_run_config
    from avctl.sim.loop import scenario_for, simulate

    file = _boxed_in(tmp_path)
    cfg = load_run_config(None, ["traffic.mode=sumo"], file)
    result = simulate(scenario_for(file, cfg), cfg)
    drawn = result.extras["scenario"].traffic  # what both draw
    t_end = float(result.trace.t_s.iloc[-1])
    (car, (x, _, _, v)), *_ = [(u, s) for u, s in drawn.at(t_end) if u.id == 51]
    assert x + 2.25 < float(result.trace.x_m.iloc[-1]) - 1.5 and v < 7.5  # braked behind ours
    recorded = next(u for u in scenario_for(file, cfg).traffic.users if u.id == 51)
    assert recorded.state(t_end)[0] > x + 5.0  # the recording had driven on, through ours
    assert scenario_figure(result, tmp_path / "scenario.png") == [] and (tmp_path / "scenario.png").stat().st_size
    animate(result, tmp_path / "run.gif")
    assert (tmp_path / "run.gif").stat().st_size > 0


def test_a_vehicle_that_leaves_sumos_map_is_gone_and_the_run_goes_on(tmp_path):
    # A car 40 m from the road's end at 15 m/s leaves SUMO's map after about 3 s; libsumo crashes
    # the process if asked about a vehicle that has left (fault 8): the run must not ask.
    file = write_road(tmp_path / "leave.xml", lanes=1, obstacles=[car_obstacle(51, 260.0, 15.0, steps=80)],
                      problems=[Problem(x=5.0, speed=10.0, goal_steps=(0, 150), goal_x=120.0)])  # fmt: skip
    m, tr, out = _run(tmp_path, file, "--traffic", "sumo")
    assert m["status"] == "ok" and m["goal_reached"] is True and tr.t_s.iloc[-1] > 6.0
    from commonroad.common.file_reader import CommonRoadFileReader

    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    last = sc.obstacle_by_id(51).prediction.trajectory.state_list[-1]
    assert last.position[0] > 290.0 and last.time_step < 40  # it drove to the map's end, and left


DEV = __import__("pathlib").Path(__file__).resolve().parents[3] / "shared" / "data" / "commonroad"


def test_a_file_of_the_2018b_format_is_co_simulated(tmp_path):
    # Fault 1: commonroad-sumo's traffic generator fails on positions given as shapes (2018b).
    file = DEV / "DEU_A9-3_1_T-1.xml"
    if not file.is_file():
        pytest.skip("the dev files are not beside the checkout")
    m, tr, _ = _run(
        tmp_path, file, "--traffic", "sumo", "--set", "sim.end_at_goal=false", "--set", "scenario.duration_s=6"
    )
    assert m["traffic"] == "sumo" and m["traffic_sumo_vehicles"] >= 5 and m["status"] == "ok"
    assert tr.t_s.iloc[-1] > 5.0


def test_a_vehicle_past_its_recording_speeds_up_again_but_not_past_its_top_speed(tmp_path):
    # Fault 4: a speed set at t = 0 stays in force (cars never speed up again); fault 5: every lane
    # at 130 km/h. Recorded: 15 m/s braking to 5 m/s in 2.5 s, and the recording ends there.
    obstacle = car_obstacle(51, 40.0, 15.0, steps=26, brake_at_s=0.0, decel=4.0)
    file = write_road(tmp_path / "slow.xml", lanes=1, length=400.0, obstacles=[obstacle],
                      problems=[Problem(x=5.0, speed=5.0, goal_steps=(0, 150), goal_x=140.0)])  # fmt: skip
    m, _, out = _run(tmp_path, file, "--traffic", "sumo")
    assert m["traffic"] == "sumo" and m["status"] == "ok"
    from commonroad.common.file_reader import CommonRoadFileReader

    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    speed = {s.time_step: s.velocity for s in sc.obstacle_by_id(51).prediction.trajectory.state_list}
    assert speed[25] < 6.0  # as recorded
    assert max(speed.values()) <= 15.0 + 1e-6 and speed[max(speed)] > 12.0  # then SUMO's own, capped


def test_sumo_failing_mid_run_leaves_the_traffic_recorded_from_then_on_and_says_so(tmp_path, monkeypatch):
    from avctl.traffic import sumo

    real = sumo.SumoTraffic._step

    def failing(self, k, *args):
        if k == 20:
            raise RuntimeError("libsumo lost its simulation")
        real(self, k, *args)

    monkeypatch.setattr(sumo.SumoTraffic, "_step", failing)
    file = write_road(tmp_path / "short.xml", lanes=1, obstacles=[car_obstacle(51, 60.0, 10.0, steps=60)],
                      problems=[Problem(x=5.0, speed=10.0, goal_steps=(0, 120), goal_x=150.0)])  # fmt: skip
    m, _, out = _run(tmp_path, file, "--traffic", "sumo")
    assert m["status"] == "ok" and m["traffic"] == "sumo"
    assert m["traffic_failure"].startswith("at t = 2.10 s: RuntimeError: libsumo lost its simulation")
    assert "drive as recorded from then on" in (out / "run.log").read_text()
    from commonroad.common.file_reader import CommonRoadFileReader

    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    xs = {s.time_step: float(s.position[0]) for s in sc.obstacle_by_id(51).prediction.trajectory.state_list}
    assert all(abs(xs[k] - (60.0 + 1.0 * k)) < 0.3 for k in range(21, 60))  # its recording, from then on


def test_sumo_that_does_not_start_leaves_the_run_on_recorded_traffic(tmp_path, monkeypatch):
    from avctl.traffic import sumo

    def broken(self, net, seed):
        raise RuntimeError("Error: could not load the network")

    monkeypatch.setattr(sumo.SumoTraffic, "_start", broken)
    file = write_road(tmp_path / "road.xml", problems=[Problem(speed=10.0, goal_steps=(0, 100), goal_x=60.0)])
    m, _, _ = _run(tmp_path, file, "--traffic", "sumo")
    assert m["status"] == "ok" and m["traffic"] == "recorded"
    assert m["traffic_fallback"] == "SUMO did not start (RuntimeError: Error: could not load the network)"
