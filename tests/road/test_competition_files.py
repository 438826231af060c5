"""What the competition's files need of the reader and the verdict: intersections whose incoming
ids are numbered per intersection, and maps in UTM coordinates."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")
pytest.importorskip("commonroad_dc")

from avctl.cli import main  # noqa: E402
from avctl.road.commonroad.reading import open_scenario  # noqa: E402
from tests.commonroad_files import Problem, _write, write_road  # noqa: E402

TWO_INTERSECTIONS = """  <intersection id="900">
    <incoming id="0"><incomingLanelet ref="100"/><isLeftOf ref="0"/></incoming>
  </intersection>
  <intersection id="901">
    <incoming id="0"><incomingLanelet ref="101"/></incoming>
  </intersection>
"""


def test_incoming_ids_numbered_per_intersection_are_read_renumbered(tmp_path):
    from commonroad.common.file_reader import CommonRoadFileReader

    file = tmp_path / "per_intersection.xml"
    write_road(file, lanes=2)
    text = file.read_text()
    file.write_text(re.sub(r"(<planningProblem )", TWO_INTERSECTIONS.replace("\\", "\\\\") + r"  \1", text, count=1))
    with pytest.raises(Exception, match="already used"):  # as commonroad-io reads the file itself
        CommonRoadFileReader(str(file)).open()
    cr, _ = open_scenario(file)
    incomings = [i for section in cr.lanelet_network.intersections for i in section.incomings]
    assert len(incomings) == 2 and len({i.incoming_id for i in incomings}) == 2
    taken = {lanelet.lanelet_id for lanelet in cr.lanelet_network.lanelets} | {900, 901}
    assert not taken & {i.incoming_id for i in incomings}
    first = next(s for s in cr.lanelet_network.intersections if s.intersection_id == 900).incomings[0]
    assert first.left_of == first.incoming_id  # its isLeftOf renumbered with it


def test_a_map_in_utm_coordinates_runs_and_is_judged(tmp_path):
    from commonroad.common.file_reader import CommonRoadFileReader

    near = write_road(tmp_path / "near.xml", lanes=1, problems=[Problem(x=5.0, speed=10.0, goal_x=120.0)])
    cr, problems = CommonRoadFileReader(near).open()
    offset = np.array([468_000.0, 5_544_000.0])  # Frankfurt's UTM zone 32 northing and easting
    cr.translate_rotate(offset, 0.0)
    problems.translate_rotate(offset, 0.0)
    far = _write(tmp_path / "utm.xml", cr, problems)
    out = tmp_path / "out"
    assert main(["run", far, "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["solution_valid"] is True, m.get("solution_invalid_reason")
    # The verdict judged it moved to the start (the checker's boundary triangulation crashes on
    # some UTM maps: DEU_Frankfurt): the map, the problems and the solution moved together, the
    # file's own objects untouched.
    from commonroad.common.solution import CommonRoadSolutionReader

    from avctl.report.commonroad_verdict import near_origin

    solution = CommonRoadSolutionReader.open(str(out / "solution.xml"))
    moved_cr, moved_problems, moved = near_origin(cr, problems, solution)
    start = problems.planning_problem_dict[1].initial_state.position
    assert np.allclose(moved_problems.planning_problem_dict[1].initial_state.position, 0.0)
    assert np.allclose(moved.planning_problem_solutions[0].trajectory.state_list[0].position,
                       solution.planning_problem_solutions[0].trajectory.state_list[0].position - start)  # fmt: skip
    shift = moved_cr.lanelet_network.lanelets[0].center_vertices - cr.lanelet_network.lanelets[0].center_vertices
    assert np.allclose(shift, -start)
    assert np.allclose(problems.planning_problem_dict[1].initial_state.position, start)  # not moved in place
