"""Optional outputs never fail a run (issue 30): a renderer that raises leaves exit 0, the run's
data written and ``outputs_failed`` saying what and why; a failing layer of the scenario figure
(commonroad-io's traffic signs, on real files) leaves the figure without it, and says so."""

from __future__ import annotations

import json
import os
import signal
import sys

import pandas as pd
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_route_planner")

from avctl.cli import main  # noqa: E402
from tests.commonroad_files import write_scenario  # noqa: E402

SHORT = ["--set", "scenario.duration_s=2", "--set", "sim.end_at_goal=false"]


def _run(tmp_path, capsys):
    file = write_scenario(tmp_path / "signs.xml", limit="13.9", light=True)  # a MAX_SPEED sign and a light
    out = tmp_path / "out"
    code = main(["run", file, "--out", str(out), *SHORT])
    return code, out, json.loads((out / "metrics.json").read_text()), capsys.readouterr().err


def test_a_renderer_that_fails_leaves_the_run_and_its_data(tmp_path, capsys, monkeypatch):
    import commonroad.visualization.mp_renderer as mp

    def broken(self, *args, **kwargs):
        raise ValueError("The truth value of an array with more than one element is ambiguous")

    monkeypatch.setattr(mp.MPRenderer, "render", broken)
    code, out, m, err = _run(tmp_path, capsys)
    assert code == 0 and m["status"] == "ok"
    assert len(pd.read_parquet(out / "trace.parquet")) > 10 and (out / "config.toml").is_file()
    assert not (out / "scenario.png").exists()
    assert m["outputs_failed"]["scenario.png"].startswith("ValueError: The truth value")
    assert f"warning: {m['scenario']}: scenario.png not written" in err and "Traceback" not in err  # named
    assert "scenario.png not written" in (out / "run.log").read_text()
    assert (out / "xy.png").is_file()  # the other figures are there


def test_a_traffic_sign_layer_that_fails_is_left_out_and_said_so(tmp_path, capsys, monkeypatch):
    import commonroad.visualization.mp_renderer as mp

    draw = mp.draw_traffic_light_signs

    def broken(signs, *args, **kwargs):  # as on real files: only where there are signs to draw
        if signs:
            raise ValueError("The truth value of an array with more than one element is ambiguous")
        return draw(signs, *args, **kwargs)

    monkeypatch.setattr(mp, "draw_traffic_light_signs", broken)
    code, out, m, err = _run(tmp_path, capsys)
    assert code == 0 and (out / "scenario.png").stat().st_size > 10_000
    assert m["outputs_failed"]["scenario.png"].startswith("drawn without traffic signs and lights (ValueError")
    assert f"warning: {m['scenario']}: scenario.png drawn without traffic signs" in err


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the checker is contained by a fork on Linux")
def test_a_checker_that_crashes_leaves_the_run_and_says_so(tmp_path, capsys, monkeypatch):
    # Found by tests/test_fuzz_pipeline.py: the drivability checker's road-boundary construction
    # can die of a segmentation fault; the verdict's child dies, the run does not.
    import commonroad_dc.feasibility.solution_checker as checker

    monkeypatch.setattr(checker, "boundary_collision", lambda *a, **k: os.kill(os.getpid(), signal.SIGSEGV))
    code, out, m, err = _run(tmp_path, capsys)
    assert code == 0 and m["status"] == "ok" and (out / "solution.xml").is_file()
    assert m["solution_unjudgeable"] == "CommonRoad's solution checker crashed with signal 11 (SIGSEGV)"
    assert m["solution_valid"] is None and not m["solution_invalid_reason"]
    assert f"warning: {m['scenario']}: solution not judged (CommonRoad's solution checker crashed" in err


@pytest.mark.parametrize("processes", [1, 2, 3])
def test_work_mapped_over_forked_children_comes_back_in_order(processes):
    from avctl.forking import ForkedMap

    def square_until_seven(items):  # stops early: the rest of its share is None
        out = []
        for x in items:
            if x == 7:
                break
            out.append((x * x, os.getpid()))
        return out

    got = ForkedMap(square_until_seven, list(range(10)), processes).results()
    # Child i takes items i, i + processes, ...: the one that meets 7 leaves the rest of its share.
    after_seven = {1: [None, None], 2: [64, None], 3: [64, 81]}[processes]
    assert [v[0] if v else None for v in got] == [0, 1, 4, 9, 16, 25, 36, None, *after_seven]
    pids = {v[1] for v in got if v}
    assert len(pids) == processes and (os.getpid() in pids) is (processes == 1)


def test_a_forked_map_raises_what_a_child_raised_or_its_crash():
    from avctl.forking import ChildCrashed, ForkedMap

    with pytest.raises(ZeroDivisionError):
        ForkedMap(lambda items: [1 / x for x in items], [1, 0, 2], 2).results()
    if sys.platform.startswith("linux"):
        with pytest.raises(ChildCrashed, match="SIGABRT"):
            ForkedMap(lambda items: [os.abort() if 3 in items else x for x in items], [1, 2, 3, 4], 2).results()
        pending = ForkedMap(lambda items: [__import__("time").sleep(60)], [1, 2], 2)
        pids = [pid for pid, _ in pending.children]
        pending.cancel()  # killed, not waited for a minute
        for pid in pids:
            with pytest.raises(ChildProcessError):
                os.waitpid(pid, os.WNOHANG)  # reaped


def test_contained_work_returns_raises_or_reports_its_crash():
    from avctl.forking import ChildCrashed, contained

    assert contained(lambda: {"valid": True, "why": ""}) == {"valid": True, "why": ""}
    with pytest.raises(KeyError, match="missing"):
        contained(lambda: {}["missing"])
    if sys.platform.startswith("linux"):
        with pytest.raises(ChildCrashed, match="SIGABRT"):
            contained(lambda: os.abort())
