"""The CommonRoad competition's interactive folders, run as shipped (``avctl run FOLDER``): SUMO's
traffic from the folder's own network and routes, the competition's KS1:TR1, bad folders refused
in one line, and the folder's pickled settings read without running their code."""

from __future__ import annotations

import json
import math
import pickle
import shutil
import sys
import types
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")
pytest.importorskip("commonroad_dc")
pytest.importorskip("commonroad_sumo")
pytest.importorskip("sumo")

from avctl.cli import main  # noqa: E402
from avctl.errors import ScenarioError  # noqa: E402
from avctl.road.commonroad.interactive import read_simulation_config  # noqa: E402
from tests.commonroad_files import Problem, car_obstacle, write_road  # noqa: E402

NAME = "ZAM_Generated-1_1_I-1"
INTERACTIVE = Path(__file__).resolve().parents[3] / "shared" / "data" / "commonroad-interactive"


def _settings_pickle(**values: object) -> bytes:
    """A ``simulation_config.p`` as the older sumocr writes it: its DefaultConfig, pickled."""
    module = types.ModuleType("sumocr.sumo_config.default")

    class DefaultConfig:
        pass

    DefaultConfig.__module__, DefaultConfig.__qualname__ = module.__name__, "DefaultConfig"
    module.DefaultConfig = DefaultConfig  # type: ignore[attr-defined]
    saved = {m: sys.modules.get(m) for m in ("sumocr", "sumocr.sumo_config", module.__name__)}
    sys.modules.update({"sumocr": types.ModuleType("sumocr"), "sumocr.sumo_config": types.ModuleType("x"),
                        module.__name__: module})  # fmt: skip
    try:
        conf = DefaultConfig()
        conf.__dict__.update(values)
        return pickle.dumps(conf, protocol=3)
    finally:
        for m, old in saved.items():
            if old is None:
                sys.modules.pop(m, None)
            else:
                sys.modules[m] = old


def _edge(net: Path) -> str:
    """The (one) road edge of a generated straight road's SUMO network."""
    import xml.etree.ElementTree as ET

    edges = [e.get("id") for e in ET.parse(net).getroot().iter("edge") if e.get("function") != "internal"]
    assert len(edges) == 1, edges
    return str(edges[0])


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A competition folder: a straight two-lane road, a car ahead of ours (in the .cr.xml as the
    competition writes it, its first two states, and in SUMO's routes), and a car SUMO inserts 3 s
    in, behind ours in the other lane (its route's one road listed twice, which SUMO 1.28 refuses),
    and a pedestrian walking beside the road."""
    from commonroad.common.file_reader import CommonRoadFileReader

    from avctl.traffic.sumo import sumo_network

    d = tmp_path_factory.mktemp("interactive") / NAME
    d.mkdir()
    cr_file = d / f"{NAME}.cr.xml"
    write_road(cr_file, lanes=2, length=300.0, obstacles=[car_obstacle(51, 60.0, 8.0, steps=2)],
               problems=[Problem(x=5.0, speed=8.0, goal_steps=(0, 200), goal_x=120.0)])  # fmt: skip
    cr, _ = CommonRoadFileReader(str(cr_file)).open()
    net = d / f"{NAME}.net.xml"
    shutil.copy(sumo_network(cr), net)  # commonroad-sumo's conversion, as the competition made its networks
    edge = _edge(net)
    (d / f"{NAME}.vehicles.rou.xml").write_text(f"""<routes>
  <vType id="passenger" vClass="passenger" length="4.5" width="1.8" accel="2.6" decel="4.5" sigma="0"/>
  <route id="along" edges="{edge}"/>
  <vehicle id="51" type="passenger" route="along" depart="0.0" departLane="0" departPos="62.05" departSpeed="8"/>
  <person id="p1" depart="0"><walk edges="{edge}" arrivalPos="250"/></person>
  <vehicle id="90" type="passenger" depart="3.2" departLane="1" departPos="5" departSpeed="12">
    <route edges="{edge} {edge}"/>
  </vehicle>
</routes>
""")
    (d / f"{NAME}.sumo.cfg").write_text(f"""<?xml version="1.0" ?>
<configuration>
  <input>
    <net-file value="{NAME}.net.xml"/>
    <route-files value="{NAME}.vehicles.rou.xml"/>
  </input>
  <time><begin value="0"/><step-length value="0.1"/></time>
  <report><verbose value="true"/></report>
  <processing>
    <time-to-teleport value="-1"/>
    <lanechange-output value="output_lanechange.txt"/>
  </processing>
</configuration>
""")
    (d / "simulation_config.p").write_bytes(_settings_pickle(presimulation_steps=2, random_seed=1234, dt=0.1))
    return d


def test_a_competition_folder_runs_with_its_own_sumo_traffic_in_ks1_tr1(folder, tmp_path):
    from commonroad.common.file_reader import CommonRoadFileReader

    out = tmp_path / "out"
    assert main(["run", str(folder), "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["traffic"] == "sumo" and m["traffic_sumo_vehicles"] == 2 and m["traffic_xml"] == "simulated"
    assert m["traffic_routes_repaired"] == 1  # car 90's road listed twice in a row, as the competition's routes do
    assert (m["solution_vehicle"], m["solution_vehicle_model"], m["solution_cost_function"]) == ("FORD_ESCORT", "KS",
                                                                                                 "TR1")  # fmt: skip
    assert m["status"] == "ok" and m["solution_valid"] is True, m.get("solution_invalid_reason")
    assert 'benchmark_id="KS1:TR1:' in (out / "solution.xml").read_text()
    assert not (folder / "output_lanechange.txt").exists()  # the folder's output options are not run
    sc, _ = CommonRoadFileReader(str(out / "traffic.xml")).open()
    ahead = sc.obstacle_by_id(51)  # the .cr.xml's car, as SUMO drove it (its recording: 2 states)
    xs = [s.position[0] for s in ahead.prediction.trajectory.state_list]
    assert len(xs) > 50 and xs[-1] - xs[0] > 0.8 * 8.0 * 0.1 * (len(xs) - 1)
    assert abs(ahead.initial_state.position[0] - 60.0) < 1.0  # where the .cr.xml has it at time 0
    new = [o for o in sc.dynamic_obstacles if o.obstacle_id != 51 and o.obstacle_type.value == "car"]
    assert len(new) == 1 and new[0].initial_state.time_step >= 30  # the car SUMO inserted at 3.2 s
    assert m["traffic_sumo_pedestrians"] == 1  # the pedestrian SUMO walked, at a walker's pace
    walker = next(o for o in sc.dynamic_obstacles if o.obstacle_type.value == "pedestrian")
    steps = walker.prediction.trajectory.state_list
    pace = abs(steps[-1].position[0] - walker.initial_state.position[0]) / (0.1 * len(steps))  # [m/s]
    assert len(steps) > 50 and 0.5 < pace < 2.0


def test_a_folder_whose_network_is_missing_is_one_line_and_exit_2_and_a_batch_goes_on(folder, tmp_path, capsys):
    broken = tmp_path / "cases" / "ZAM_Broken-1_1_I-1"
    shutil.copytree(folder, broken)
    (broken / f"{NAME}.net.xml").unlink()
    assert main(["run", str(broken), "--out", str(tmp_path / "one"), "--no-figures"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "net-file" in err[0] and f"{NAME}.net.xml is missing" in err[0], err
    shutil.copytree(folder, tmp_path / "cases" / NAME)
    assert main(["run", str(tmp_path / "cases"), "--out", str(tmp_path / "batch"), "--no-figures"]) == 2
    rows = {r["directory"]: r for r in json.loads((tmp_path / "batch" / "summary.json").read_text())["files"]}
    assert rows[NAME]["status"] == "ok" and rows[NAME]["solution_valid"] is True
    broken_row = rows["ZAM_Broken-1_1_I-1"]
    assert broken_row["status"] == "invalid" and "net.xml is missing" in broken_row["error"]


def test_a_folder_whose_scenario_has_no_planning_problem_is_one_line_and_exit_2(folder, tmp_path, capsys):
    bare = tmp_path / NAME
    shutil.copytree(folder, bare)
    write_road(bare / f"{NAME}.cr.xml", lanes=2, length=300.0, problems=())
    assert main(["run", str(bare), "--out", str(tmp_path / "out"), "--no-figures"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "planning problem" in err[0], err


def test_the_settings_pickle_is_read_as_plain_data_and_any_other_class_refused(folder, tmp_path):
    assert read_simulation_config(folder / "simulation_config.p")["presimulation_steps"] == 2
    for shipped in sorted(INTERACTIVE.glob("*/simulation_config.p")):  # the competition's own, where present
        conf = read_simulation_config(shipped)
        assert isinstance(conf["presimulation_steps"], int) and conf["dt"] == pytest.approx(0.1)
    numbers = tmp_path / "numbers.p"  # numpy numbers and a set, as an older protocol pickles them
    numbers.write_bytes(_settings_pickle(dt=np.float64(0.1), presimulation_steps=np.int64(3), kinds={"car", "bus"}))
    conf = read_simulation_config(numbers)
    assert conf["dt"] == 0.1 and conf["presimulation_steps"] == 3 and conf["kinds"] == {"car", "bus"}
    assert type(conf["dt"]) is float and type(conf["presimulation_steps"]) is int
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (Path.touch, (marker,))

    bad = tmp_path / "simulation_config.p"
    bad.write_bytes(pickle.dumps(Payload()))
    with pytest.raises(ScenarioError, match=r"names the class pathlib\.Path\.touch"):
        read_simulation_config(bad)
    assert not marker.exists()  # refused before anything of it ran


def test_our_car_across_two_lanes_is_seen_on_both(folder):
    """Without SUMO's sublane model a vehicle holds one lane: where our car's footprint reaches
    over its lane's edge, its shadow goes onto the lane beside (left +1, right -1, none: 0)."""
    from avctl.traffic.sumo import SumoTraffic, _sumo

    ls = _sumo()
    ls.start(["sumo", "-n", str(folder / f"{NAME}.net.xml"), "--no-step-log", "true", "--no-warnings", "true"])
    try:
        edge = _edge(folder / f"{NAME}.net.xml")
        probe = types.SimpleNamespace(ls=ls, car=(4.5, 1.8, 2.0))
        width = ls.lane.getWidth(f"{edge}_0")
        spare = 0.5 * width - 0.5 * 1.8  # how far off its lane's centre the car still fits in it [m]
        ahead = math.radians(90.0 - ls.lane.getAngle(f"{edge}_0", 100.0))
        left = (-math.sin(ahead), math.cos(ahead))

        def reaches(offset: float, index: int = 0) -> int:  # our front at offset [m] left of lane index's centre
            cx, cy = ls.simulation.convert2D(edge, 100.0, index)
            fx, fy = cx + offset * left[0], cy + offset * left[1]
            return SumoTraffic._reaches_into(probe, edge, 100.0, index, fx, fy)  # type: ignore[arg-type]

        assert reaches(0.0) == 0 and reaches(spare) == 0  # within its lane
        assert reaches(spare + 0.3) == 1  # over its left edge: into lane 1
        assert reaches(-(spare + 0.3)) == 0  # over its right edge: no lane there
        assert reaches(-(spare + 0.3), index=1) == -1  # from lane 1, over its right edge: lane 0
    finally:
        ls.close()
