"""CommonRoad scenario files, written with commonroad-io's own writer and run (skipped without it)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("commonroad")

from avctl.errors import ScenarioError  # noqa: E402
from avctl.road.library import load_scenario  # noqa: E402
from avctl.sim.loop import run  # noqa: E402


def lanelet(centre, width, lid, **kw):
    from commonroad.scenario.lanelet import Lanelet

    d = np.gradient(centre, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], 1)
    n /= np.linalg.norm(n, axis=1)[:, None]
    return Lanelet(centre + n * width / 2, centre, centre - n * width / 2, lid, **kw)


def write_scenario(path, start=(2.0, 0.3), speed=16.0, limit="13.9"):
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat, Interval
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.traffic_sign import TrafficSign, TrafficSignElement, TrafficSignIDGermany

    x = np.linspace(0, 60, 31)
    straight = np.stack([x, 0 * x], 1)
    a = np.linspace(0, np.pi / 3, 31)
    bend = np.stack([60 + 80 * np.sin(a), 80 - 80 * np.cos(a)], 1)  # R = 80 m to the left
    sc = Scenario(dt=0.1, scenario_id=ScenarioID(map_name="Avctl", map_id=1))
    sc.lanelet_network.add_lanelet(lanelet(straight, 3.5, 1, successor=[2]))
    sc.lanelet_network.add_lanelet(lanelet(bend, 3.5, 2, predecessor=[1]))
    sign = TrafficSign(10, [TrafficSignElement(TrafficSignIDGermany.MAX_SPEED, [limit])], {2}, np.array([60.0, -2.0]))
    sc.lanelet_network.add_traffic_sign(sign, {2})
    init = InitialState(
        time_step=0, position=np.array(start), orientation=0.02, velocity=speed, yaw_rate=0.0, slip_angle=0.0
    )
    goal = GoalRegion([CustomState(time_step=Interval(0, 200))])
    problems = PlanningProblemSet([PlanningProblem(1, init, goal)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no lanelet type": the default is fine here
        CommonRoadFileWriter(
            sc, problems, "avctl", "tests", "synthetic", set(), file_format=FileFormat.XML
        ).write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return path


def test_route_speed_and_start_come_from_the_file(tmp_path):
    sc = load_scenario(str(write_scenario(tmp_path / "road.xml")))
    assert sc.name.startswith("ZAM_Avctl")
    assert sc.path.length_m == pytest.approx(58.0 + 80 * np.pi / 3, abs=1.0)  # from x = 2 m to the bend's end
    assert sc.reference_speed(0.0, 10.0) == 16.0 and sc.reference_speed(0.0, 100.0) == pytest.approx(13.9)
    assert sc.initial_lateral_offset_m == pytest.approx(0.3, abs=0.02)  # the path may stray 1 cm RMS (SMOOTHING_M)
    assert sc.initial_heading_offset_rad == pytest.approx(0.02, abs=0.005)
    assert float(np.max(sc.path.curvature)) == pytest.approx(1 / 80.0, rel=0.1)


def test_a_commonroad_file_runs(tmp_path):
    r = run(str(write_scenario(tmp_path / "road.xml")), "mpc")
    assert r.status == "ok" and "end of the path" in r.message
    assert r.trace.lateral_error_m.abs().iloc[-20:].max() < 0.02  # settled from the 0.3 m start
    assert r.trace.vx_mps.iloc[-1] == pytest.approx(13.9, abs=0.3)  # slowed for the sign


def test_bad_commonroad_files(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><nonsense/></commonRoad>")
    with pytest.raises(ScenarioError, match="bad.xml"):
        load_scenario(str(bad))
    off = write_scenario(tmp_path / "off.xml", start=(30.0, 20.0))
    with pytest.raises(ScenarioError, match="on no lanelet"):
        load_scenario(str(off))
