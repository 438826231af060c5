"""``avctl run`` of several files or a folder: a process pool (or Dask), each file's outputs as a
single run writes them, ``summary.json`` and the table, resuming, and SUMO's one thread a worker."""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("commonroad_dc")

from avctl.cli import main  # noqa: E402
from avctl.errors import ConfigError  # noqa: E402
from tests.commonroad_files import Problem, write_road  # noqa: E402


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "files"
    d.mkdir()
    write_road(d / "short.xml", length=150.0, problems=[Problem(speed=10.0, goal_steps=(20, 20))])
    write_road(d / "two.xml", length=200.0, lanes=2,
               problems=[Problem(speed=10.0, goal_steps=(20, 20)),
                         Problem(speed=8.0, lane=1, goal_steps=(15, 15), problem_id=2)])  # fmt: skip
    return d


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def test_a_folder_runs_as_a_batch_each_file_as_a_single_run_writes_it(folder, tmp_path, capsys):
    out = tmp_path / "batch"
    assert main(["run", str(folder), "--no-figures", "--workers", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "total: 2 files" in printed and "short" in printed and f"wrote {out}/" in printed
    s = _summary(out)
    assert [r["directory"] for r in s["files"]] == ["short", "two"]  # in the order given, not run
    short, two = s["files"]
    assert short["status"] == "ok" and short["solution_valid"] is True and short["goals_reached"] == 1
    assert two["planning_problems"] == 2 and two["goals_reached"] == 2 and two["solution_valid"] is True
    assert short["sim_time_s"] == pytest.approx(2.0) and 0.0 < short["loop_wall_s"] < short["wall_s"]
    assert short["verdict_s"] > 0.0 and short["resumed"] is False
    t = s["total"]
    assert (t["files"], t["solutions_valid"], t["goals_reached"], t["planning_problems"]) == (2, 2, 3, 3)
    assert t["failed"] == [] and t["workers"] == 2
    # Each file's directory holds what `avctl run FILE` writes, and the same results.
    for name in ("metrics.json", "trace.parquet", "config.toml", "solution.xml", "done.json"):
        assert (out / "short" / name).is_file(), name
    assert (out / "two" / "problem-1" / "trace.parquet").is_file() and (out / "two" / "metrics.json").is_file()
    single = tmp_path / "single"
    assert main(["run", str(folder / "short.xml"), "--no-figures", "--out", str(single)]) == 0
    one = json.loads((single / "metrics.json").read_text())
    batch = json.loads((out / "short" / "metrics.json").read_text())
    for key in ("status", "lateral_mse_m2", "time_to_goal_s", "solution_valid", "solution_cost", "cost_tr1"):
        assert batch[key] == one[key], key


def test_a_batch_resumes_skipping_complete_files_and_runs_again_what_changed(folder, tmp_path, capsys):
    out = tmp_path / "batch"
    args = ["run", str(folder / "short.xml"), str(folder / "two.xml"), "--no-figures", "--out", str(out)]
    assert main([*args, "--workers", "1"]) == 0
    first = _summary(out)["files"]
    shutil.rmtree(out / "two")  # lost: run again; short is complete: skipped
    assert main([*args, "--workers", "1"]) == 0
    again = _summary(out)["files"]
    assert [r["resumed"] for r in again] == [True, False]
    assert again[0]["wall_s"] == first[0]["wall_s"] and _summary(out)["total"]["resumed"] == 1
    assert "(resumed)" in capsys.readouterr().out
    assert main([*args, "--workers", "1", "--force"]) == 0  # everything again
    assert [r["resumed"] for r in _summary(out)["files"]] == [False, False]
    assert main([*args, "--workers", "1", "--set", "scenario.speed_kph=30"]) == 0  # other settings: again
    assert [r["resumed"] for r in _summary(out)["files"]] == [False, False]


def test_a_bad_file_in_a_batch_is_its_row_and_one_line_the_others_are_kept(folder, tmp_path, capsys):
    (folder / "broken.xml").write_text("<commonRoad>not a scenario")
    out = tmp_path / "batch"
    assert main(["run", str(folder), "--no-figures", "--workers", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("avctl: error:")]
    assert len(lines) == 1 and "broken.xml" in lines[0] and "not a readable CommonRoad file" in lines[0]
    assert lines[0].count("broken.xml") == 1, lines[0]  # the file named once
    s = _summary(out)
    assert s["total"]["failed"] == [str(folder / "broken.xml")]
    assert [r["status"] for r in s["files"]] == ["invalid", "ok", "ok"]
    assert not (out / "broken" / "done.json").exists()  # tried again on the next run


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "nowhere/", "nowhere.xml"], "nowhere: no such file or folder"),
        (["run", "EMPTY", "--workers", "1"], "no scenario files"),
        (["run", "FOLDER", "--workers", "0"], "--workers must be >= 1"),
        (["run", "FOLDER", "--set", "vehicle.mass_kg=-3"], "mass_kg"),
    ],
)
def test_bad_batch_input_is_one_line_and_exit_2(argv, message, folder, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    argv = [{"EMPTY": str(tmp_path / "empty"), "FOLDER": str(folder)}.get(a, a) for a in argv]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_dask_cluster_runs_the_batch_and_sumo_needs_one_thread_a_worker(folder, tmp_path):
    distributed = pytest.importorskip("distributed")
    pytest.importorskip("commonroad_sumo")
    from avctl.campaign.batch import plan_batch, run_batch, settings_of

    settings = settings_of(None, ["traffic.mode=sumo"], None, None, False, False)
    jobs = plan_batch([str(folder)], tmp_path / "dask", settings, 1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client, pytest.raises(ConfigError, match="one thread"):
            run_batch(jobs, tmp_path / "dask", 1, scheduler=client, sumo=True)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            summary = run_batch(jobs, tmp_path / "dask", 2, scheduler=client, sumo=True)
    assert [r["status"] for r in summary["files"]] == ["ok", "ok"]
    assert summary["total"]["solutions_valid"] == 2
    metrics = json.loads((tmp_path / "dask" / "short" / "metrics.json").read_text())
    assert metrics["traffic"] == "sumo" and metrics["traffic_xml"] == "simulated"
    assert (tmp_path / "dask" / "short" / "traffic.xml").is_file()


def test_a_campaign_over_commonroad_files_judges_their_solutions_and_its_report_shows_validity_and_cost(
    folder, tmp_path
):
    from avctl.campaign.runner import run_campaign
    from avctl.campaign.spec import load_campaign

    spec_file = tmp_path / "cr.toml"
    spec_file.write_text(
        f'[campaign]\nname="cr"\nscenario="{folder}/*.xml"\n[grid]\n"scenario.speed_kph"=[25.0, 35.0]\n'
    )
    spec = load_campaign(spec_file)
    assert spec.verdict is True and all(run.verdict for run in spec.runs())
    df = run_campaign(spec, tmp_path / "c", workers=2, progress=False)
    assert len(df) == 4 and (df.status == "ok").all()
    assert (df.solution_valid == 1.0).all() and (df.solution_cost > 0).all() and (df.cost_tr1 > 0).all()
    assert (df.solution_invalid_reason == "").all()
    # The same verdict as the batch's for the same file and settings.
    out = tmp_path / "batch"
    assert main(["run", str(folder / "short.xml"), str(folder / "two.xml"), "--no-figures", "--workers", "1",
                 "--set", "scenario.speed_kph=25.0", "--out", str(out)]) == 0  # fmt: skip
    batch = {r["directory"]: r for r in _summary(out)["files"]}
    first = df[df["param.scenario.speed_kph"] == 25.0].set_index("param.scenario")
    assert first.loc["short", "solution_cost"] == pytest.approx(batch["short"]["solution_cost"])
    assert first.loc["two", "cost_tr1"] == pytest.approx(batch["two"]["cost_tr1"])
    assert main(["report", str(tmp_path / "c")]) == 0
    html = (tmp_path / "c" / "report.html").read_text()
    assert "valid solutions" in html and "median cost (valid)" in html and "median TR1 (valid)" in html
    off = tmp_path / "off.toml"
    off.write_text(f'[campaign]\nname="off"\nscenario="{folder}/*.xml"\nverdict=false\n')
    assert not any(run.verdict for run in load_campaign(off).runs())


def _forked_workers(monkeypatch):
    """The pool's workers forked from this process, so that they see what the test patched (the
    batch's own start method, forkserver, starts them clean)."""
    import multiprocessing

    from avctl.campaign import runner

    monkeypatch.setattr(runner, "_mp_context", lambda preload=(): multiprocessing.get_context("fork"))


def _strict(text):
    """``text`` parsed as JSON that every reader takes: NaN, Infinity and -Infinity refused."""

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the verdict is stopped as a forked child")
def test_a_verdict_that_hangs_stops_no_batch_and_its_row_says_timeout(folder, tmp_path, monkeypatch):
    import commonroad_dc.feasibility.solution_checker as checker

    boundary = checker.boundary_collision

    def hangs_on_two_lanes(cr, problems, solution, *args, **kwargs):  # as one real map's test did, for ever
        if cr.scenario_id.map_id == 2:
            time.sleep(3600)
        return boundary(cr, problems, solution, *args, **kwargs)

    monkeypatch.setattr(checker, "boundary_collision", hangs_on_two_lanes)
    _forked_workers(monkeypatch)
    out = tmp_path / "batch"
    t0 = time.monotonic()
    argv = ["run", str(folder), "--no-figures", "--workers", "2", "--out", str(out), "--file-timeout", "25"]
    assert main(argv) == 0
    assert time.monotonic() - t0 < 100  # the limit and a margin, not the hour
    s = _summary(out)
    short, two = s["files"]
    assert short["status"] == "ok" and short["solution_valid"] is True and short["solution_unjudgeable"] is None
    assert two["status"] == "timeout" and two["solution_valid"] is None
    assert "ran past its time limit" in two["solution_unjudgeable"]
    assert s["total"]["timeouts"] == [two["file"]] and s["total"]["solutions_unjudgeable"] == 1
    assert s["total"]["solutions_judged"] == 1 and s["total"]["failed"] == []
    assert (out / "two" / "problem-2" / "trace.parquet").is_file()  # the runs' own data kept
    # Done for this limit: a run with the same one resumes it, a longer one tries it again.
    assert main(argv) == 0 and [r["resumed"] for r in _summary(out)["files"]] == [True, True]
    monkeypatch.setattr(checker, "boundary_collision", boundary)
    assert main([*argv[:-1], "60"]) == 0
    assert [r["resumed"] for r in _summary(out)["files"]] == [True, False]
    assert _summary(out)["files"][1]["solution_valid"] is True


def test_a_run_past_its_time_limit_ends_timeout_its_trace_kept(tmp_path, capsys):
    file = write_road(tmp_path / "long.xml", length=300.0, problems=[Problem(speed=10.0, goal_steps=(250, 250))])
    out = tmp_path / "out"
    assert main(["run", str(file), "--no-figures", "--out", str(out), "--file-timeout", "0.05"]) == 0
    m = _strict((out / "metrics.json").read_text())
    assert m["status"] == "timeout" and "ran past its time limit" in m["message"]
    assert m["sim_time_s"] < 25.0 and (out / "trace.parquet").is_file()
    assert m["solution_valid"] is None and "time limit" in m["solution_unjudgeable"]  # none left for it
    assert "status: timeout" in capsys.readouterr().out


def test_bad_file_timeout_is_one_line_and_exit_2(folder, tmp_path, capsys):
    assert main(["run", str(folder), "--file-timeout", "0", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--file-timeout must be > 0" in err[0]


def test_a_batch_summary_with_a_nan_is_strict_json(tmp_path):
    # The car starts touching a parked car: its run ends at its first step, which has no loop time
    # (NaN before this issue wrote "loop_wall_s": NaN, which strict readers reject).
    from tests.commonroad_files import car_obstacle

    d = tmp_path / "files"
    d.mkdir()
    write_road(d / "touching.xml", obstacles=[car_obstacle(50, 12.0, 0.0, static=True)],
               problems=[Problem(x=10.0, speed=5.0, goal_steps=(20, 20))])  # fmt: skip
    write_road(d / "free.xml", problems=[Problem(speed=10.0, goal_steps=(20, 20))])
    out = tmp_path / "batch"
    assert main(["run", str(d), "--no-figures", "--workers", "1", "--out", str(out)]) == 0
    text = (out / "summary.json").read_text()
    s = _strict(text)
    touching = next(r for r in s["files"] if r["directory"] == "touching")
    assert touching["status"] == "collision" and touching["loop_wall_s"] == 0.0
    assert "NaN" not in text and "Infinity" not in text
    m = _strict((out / "touching" / "metrics.json").read_text())
    assert m["wall_time_s"] is None and m["real_time_factor"] is None


def _dies_on_one(job):
    """A worker's task that kills its worker on run 1 (a native crash's stand-in), else a row."""
    import os

    marker = Path(job.out).parent / "run-0-started"
    if job.run_id == 1:  # dies while run 0 is in flight on the other worker: 0 must not be blamed
        t0 = time.monotonic()
        while not marker.exists() and time.monotonic() - t0 < 10.0:
            time.sleep(0.02)
        os._exit(1)
    if job.run_id == 0:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
        time.sleep(1.5)
    return {"run_id": job.run_id, "status": "ok"}


def _hangs_on_one(job):
    """A worker's task that never returns on run 1 (a native hang's stand-in), else a row."""
    if job.run_id == 1:
        time.sleep(3600)
    time.sleep(0.5)
    return {"run_id": job.run_id, "status": "ok"}


def _jobs(n, tmp_path):
    from avctl.campaign.batch import plan_batch, settings_of

    for i in range(n):
        write_road(tmp_path / f"f{i}.xml", problems=[Problem(speed=10.0, goal_steps=(20, 20))])
    return plan_batch([str(tmp_path / f"f{i}.xml") for i in range(n)], tmp_path / "out",
                      settings_of(None, [], None, None, False, False), 1, 5.0)  # fmt: skip


@pytest.mark.parametrize("max_attempts", [2, 1])
def test_a_file_whose_worker_dies_is_tried_again_then_its_row_says_worker_died(tmp_path, max_attempts):
    """The file that kills its worker ends worker-died; the one in flight beside it at a death is
    never given up for it (with one attempt allowed, a neighbour lost once would be)."""
    from avctl.campaign import batch
    from avctl.campaign.runner import run_local

    rows = []
    run_local(_jobs(3, tmp_path), 2, rows.append, task=_dies_on_one, died=batch._died, max_attempts=max_attempts)
    by_id = {r["run_id"]: r for r in rows}
    assert sorted(by_id) == [0, 1, 2] and len(rows) == 3  # every file a row, once
    assert by_id[1]["status"] == "worker-died" and max_attempts <= by_id[1]["attempts"] <= max_attempts + 1
    assert f"died {by_id[1]['attempts']} times" in by_id[1]["error"]
    assert by_id[0]["status"] == by_id[2]["status"] == "ok"


def test_a_file_that_hangs_its_worker_is_stopped_and_the_batch_goes_on(tmp_path):
    from avctl.campaign import batch
    from avctl.campaign.runner import run_local

    rows = []
    t0 = time.monotonic()
    run_local(_jobs(4, tmp_path), 2, rows.append, task=_hangs_on_one, died=batch._died, hang_after_s=4.0,
              hung=batch._hung)  # fmt: skip
    assert time.monotonic() - t0 < 40
    by_id = {r["run_id"]: r for r in rows}
    assert sorted(by_id) == [0, 1, 2, 3] and len(rows) == 4
    assert by_id[1]["status"] == "timeout" and "stopped with its worker" in by_id[1]["error"]
    assert all(by_id[i]["status"] == "ok" for i in (0, 2, 3))
    assert all(by_id[i]["attempts"] == 1 for i in (0, 2, 3))  # a stopped neighbour's try is not counted


def test_valid_solutions_are_ranked_by_their_declared_cost_as_the_competition_ranks_them():
    from avctl.campaign.batch import ROW_KEYS, summarise, table_rows

    def row(name, valid, cost):  # type: ignore[no-untyped-def]
        return {**dict.fromkeys(ROW_KEYS), "file": f"{name}.xml", "directory": name, "status": "ok",
                "solution_valid": valid, "solution_cost": cost, "solution_cost_function": "TR1",
                "resumed": False}  # fmt: skip

    rows = [row("a", True, 3.0), row("b", False, 1.0), row("c", True, 2.0), row("d", True, None), row("e", True, 2.0)]
    s = summarise(rows, 1, 1.0)
    assert [r["directory"] for r in s["files"]] == ["a", "b", "c", "d", "e"]  # the rows stay in the order given
    assert s["ranking"] == ["c", "e", "a"]  # an invalid or uncosted solution is not ranked; ties keep the order
    assert [r["rank"] for r in s["files"]] == [3, None, 1, None, 2]
    header, body = table_rows(s)
    assert header[0] == "rank" and [b[1] for b in body[:-1]] == ["c", "e", "a", "b", "d"]
    assert body[0][0] == "1" and body[0][header.index("cost")].endswith("TR1")
