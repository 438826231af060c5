"""``avctl run`` of several files or a folder: a process pool (or Dask), each file's outputs as a
single run writes them, ``summary.json`` and the table, resuming, and SUMO's one thread a worker."""

from __future__ import annotations

import json
import shutil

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
