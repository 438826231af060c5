"""Campaigns: specs, local and Dask execution give the same rows, worker deaths and resumes."""

from __future__ import annotations

import dataclasses
import os

import pandas as pd
import pytest

from avctl.campaign.runner import comparable, execute, run_campaign
from avctl.campaign.spec import load_campaign
from avctl.errors import ConfigError

SPEC = """
[campaign]
name = "t"
scenario = "paper-lane-change"
controller = "e-mpc"
samples = {samples}
seed = 7
[base]
"scenario.duration_s" = 2.0
[grid]
"scenario.wind_scale" = [0.0, 1.5]
[random]
"scenario.mu" = {{ uniform = [0.6, 1.0] }}
"rls.initial_scale" = {{ choice = [0.5, 1.0] }}
"""


def spec_file(tmp_path, samples=3, extra=""):
    f = tmp_path / "spec.toml"
    f.write_text(SPEC.format(samples=samples) + extra)
    return f


def test_spec_expands_grid_times_samples_with_derived_seeds(tmp_path):
    spec = load_campaign(spec_file(tmp_path))
    runs = spec.runs()
    assert spec.n_runs == len(runs) == 6
    assert [r.params["scenario.wind_scale"] for r in runs] == [0.0] * 3 + [1.5] * 3
    assert len({r.seed for r in runs}) == 6
    assert all(0.6 <= r.params["scenario.mu"] <= 1.0 for r in runs)
    assert [r.seed for r in load_campaign(spec_file(tmp_path)).runs()] == [r.seed for r in runs]
    assert "--set scenario.mu=" in runs[0].command() and f"--seed {runs[0].seed}" in runs[0].command()


def test_a_row_replays_alone(tmp_path):
    spec = load_campaign(spec_file(tmp_path))
    run3 = spec.runs()[3]
    row = execute(run3)
    from avctl.sim.loop import run

    again = run(run3.scenario, run3.controller, run3.config, list(run3.overrides), run3.seed)
    assert row["status"] == again.status == "ok"
    assert row["lateral_mse_m2"] == again.metrics["lateral_mse_m2"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("\n[wheather]\nx = 1", r"unknown table \[wheather\]"),
        ("\n[random2]", r"unknown table"),
    ],
)
def test_bad_specs(tmp_path, extra, message):
    with pytest.raises(ConfigError, match=message):
        load_campaign(spec_file(tmp_path, extra=extra))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[campaign]\nname="x"\nscenario="straight"\nsamples=0', "samples"),
        ('[campaign]\nname="x"\nscenario="straight"\n[random]\n"scenario.mu" = { gauss = [1, 2] }', "expected one of"),
        ('[campaign]\nname="x"\nscenario="straight"\n[random]\n"scenario.mu" = { uniform = [1.0, 0.5] }', "low < high"),
        ('[campaign]\nname="x"\nscenario="straight"\n[grid]\n"mu" = [1.0]', "section.key"),
        ('[campaign]\nscenario="straight"', r"\[campaign\].name"),
    ],
)
def test_bad_spec_fields(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_campaign(f)


def test_unknown_override_key_fails_before_any_worker(tmp_path):
    f = spec_file(tmp_path, extra="\n[base.x]\n")  # nothing, then a bad key through [base]
    f.write_text(SPEC.format(samples=1).replace('"scenario.duration_s" = 2.0', '"mpc.horizn" = 3'))
    with pytest.raises(ConfigError, match="unknown key 'horizn'"):
        run_campaign(load_campaign(f), tmp_path / "out", workers=1, progress=False)
    assert not (tmp_path / "out" / "rows").exists() or not list((tmp_path / "out" / "rows").iterdir())


def test_invalid_and_failing_runs_are_rows(tmp_path):
    f = tmp_path / "spec.toml"
    f.write_text(
        '[campaign]\nname="x"\nscenario="paper-lane-change"\n[base]\n"scenario.duration_s"=1.0\n'
        '[grid]\n"scenario.mu" = [0.9, 2.0]\n'
    )
    df = run_campaign(load_campaign(f), tmp_path / "out", workers=1, progress=False)
    assert list(df.status) == ["ok", "invalid"]
    assert "mu must be in" in df.error[1]


@pytest.fixture(scope="module")
def full_local(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("full")
    spec = load_campaign(spec_file(tmp))
    return spec, run_campaign(spec, tmp / "out", workers=2, progress=False)


def test_local_pool_runs_everything(full_local):
    spec, df = full_local
    assert sorted(df.run_id) == list(range(spec.n_runs))
    assert (df.status == "ok").all() and (df.attempts == 1).all()
    assert (df.worker_pid != os.getpid()).all()  # in worker processes, not here


def test_dask_local_cluster_gives_the_same_rows(full_local, tmp_path):
    distributed = pytest.importorskip("distributed")
    spec, local = full_local
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            df = run_campaign(spec, tmp_path / "dask", scheduler=client, progress=False)
    pd.testing.assert_frame_equal(comparable(df), comparable(local))


def test_interrupt_and_resume_gives_the_uninterrupted_set(full_local, tmp_path):
    spec, local = full_local
    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, tmp_path / "r", workers=2, progress=False, stop_after=2)
    partial = pd.read_parquet(tmp_path / "r" / "campaign.parquet")
    assert 2 <= len(partial) < spec.n_runs
    df = run_campaign(spec, tmp_path / "r", workers=2, progress=False)
    assert len(df) == spec.n_runs and df.run_id.is_unique
    pd.testing.assert_frame_equal(comparable(df), comparable(local))


CRASH_ONCE = """
import os
from pathlib import Path


class CrashOnce:
    \"\"\"Steers straight; the first time it is built in run {run_id}, it kills its worker process.\"\"\"

    def __init__(self, setup):
        marker = Path({marker!r})
        if setup.config.run.seed == {seed} and not marker.exists():
            marker.write_text("crashed")
            os._exit(9)  # as a segfault or the OOM killer would: no exception, no row

    def reset(self):
        pass

    def steer(self, ctx):
        return 0.0
"""


def test_a_worker_that_dies_once_costs_one_retry_of_its_run(tmp_path):
    """A run whose worker dies (once, injected) is run again and its row says it took 2 attempts;
    the other runs are unaffected, and every row is there once."""
    spec = load_campaign(spec_file(tmp_path, samples=2))
    victim = spec.runs()[1]
    law = tmp_path / "crash_once.py"
    law.write_text(CRASH_ONCE.format(run_id=victim.run_id, marker=str(tmp_path / "crashed"), seed=victim.seed))
    spec = dataclasses.replace(spec, controller=f"{law}:CrashOnce")
    df = run_campaign(spec, tmp_path / "out", workers=2, progress=False)
    assert (tmp_path / "crashed").exists()
    assert len(df) == spec.n_runs and df.run_id.is_unique and (df.status == "ok").all()
    by_id = df.set_index("run_id").attempts
    assert by_id[victim.run_id] == 2
    # The run that shared the dead pool may be retried too; none of the rest.
    assert (by_id <= 2).all() and (by_id == 1).sum() >= spec.n_runs - 2


def test_a_run_that_always_kills_its_worker_is_a_row_after_three_attempts(tmp_path):
    spec = load_campaign(spec_file(tmp_path, samples=1))
    law = tmp_path / "crash_always.py"
    law.write_text("import os\nclass Crash:\n    def __init__(self, setup):\n        os._exit(9)\n")
    spec = dataclasses.replace(spec, controller=f"{law}:Crash")
    df = run_campaign(spec, tmp_path / "out", workers=1, progress=False)
    assert list(df.status) == ["worker-died"] * spec.n_runs
    assert (df.attempts == 3).all() and df.error.str.contains("died 3 times").all()


def test_resuming_after_the_spec_changed_reruns_the_rows_it_no_longer_asks_for(tmp_path, capsys):
    out = tmp_path / "out"
    wide = load_campaign(spec_file(tmp_path, samples=1))
    first = run_campaign(wide, out, workers=1, progress=False)
    assert first["param.scenario.mu"].min() < 0.95
    # The friction range narrowed: the same run ids now mean other parameters.
    narrow = load_campaign(spec_file(tmp_path, samples=1).parent / "spec.toml")
    narrow = dataclasses.replace(narrow, random={**narrow.random, "scenario.mu": ("uniform", [0.95, 1.0])})
    df = run_campaign(narrow, out, workers=1, progress=False)
    assert "2 stored rows ran other parameters" in capsys.readouterr().err
    assert df["param.scenario.mu"].between(0.95, 1.0).all() and len(df) == narrow.n_runs
    assert len(list((out / "rows" / "stale").glob("run_*.json"))) == 2  # kept, not lost
    # Resuming the unchanged spec again runs nothing more.
    again = run_campaign(narrow, out, workers=1, progress=False)
    assert "ran other parameters" not in capsys.readouterr().err
    pd.testing.assert_frame_equal(comparable(again), comparable(df))


def test_the_replay_command_is_quoted_typed_and_replays_the_row(tmp_path):
    """A configuration file in a folder with a space, and a string value that reads as a number:
    the command quotes the one and keeps the other a string, and replays the row exactly."""
    import json
    import shlex

    from avctl.cli import main

    folder = tmp_path / "my runs"
    folder.mkdir()
    (folder / "base config.toml").write_text("[sim]\noff_path_m = 6.0\n")
    spec = load_campaign(spec_file(tmp_path, samples=1))
    spec = dataclasses.replace(
        spec, config=str(folder / "base config.toml"), base={**spec.base, "nominal.preset": "paper_sedan"}
    )
    run0 = spec.runs()[0]
    argv = shlex.split(run0.command())
    assert argv == ["avctl", *run0.argv()]
    assert str(folder / "base config.toml") in argv and 'nominal.preset="paper_sedan"' in argv
    assert "'" in run0.command()  # quoted for the shell
    row = execute(run0)
    out = tmp_path / "replay"
    assert main([*argv[1:], "--out", str(out), "--no-figures"]) == 0
    replay = json.loads((out / "metrics.json").read_text())
    assert replay["lateral_mse_m2"] == row["lateral_mse_m2"] and replay["status"] == row["status"] == "ok"


def test_the_campaign_report_shows_its_runs(full_local, tmp_path):
    import shutil

    from avctl.cli import main

    spec, df = full_local
    d = tmp_path / "c"
    d.mkdir()
    df.to_parquet(d / "campaign.parquet")
    assert main(["report", str(d)]) == 0
    html = (d / "report.html").read_text()
    assert f"Campaign: {spec.n_runs} runs" in html and "ok: 6" in html
    assert html.count("<img") >= 2 and "Worst runs" in html
    assert all(f"--seed {seed}" in html for seed in df.seed)  # each row's replay command
    shutil.rmtree(d)


def test_traces_are_kept_when_asked(tmp_path):
    f = tmp_path / "spec.toml"
    f.write_text(
        '[campaign]\nname="x"\nscenario="straight"\ntraces=true\n[base]\n"scenario.duration_s"=1.0\n'
        '[grid]\n"scenario.speed_kph" = [40.0, 60.0]\n'
    )
    df = run_campaign(load_campaign(f), tmp_path / "out", workers=1, progress=False)
    assert list(df.status) == ["ok", "ok"]
    for run_id in (0, 1):
        trace = pd.read_parquet(tmp_path / "out" / "runs" / f"run_{run_id:06d}" / "trace.parquet")
        assert len(trace) == 10


def test_a_scenario_glob_is_an_axis_and_the_report_shows_each(tmp_path):
    from avctl.campaign.report import by_scenario

    roads = tmp_path / "roads"
    roads.mkdir()
    for name, y_end in (("flat", 0.0), ("shift", 3.5)):
        (roads / f"{name}.toml").write_text(
            f'[scenario]\nname = "{name}"\nduration_s = 3.0\n[path]\nx_m = [0.0, 40.0, 80.0, 120.0]\n'
            f"y_m = [0.0, 0.0, {y_end}, {y_end}]\n[speed]\nspeed_kph = 36.0\n"
        )
    spec = tmp_path / "spec.toml"
    spec.write_text('[campaign]\nname = "g"\nscenario = "roads/*.toml"\ncontroller = "mpc"\nsamples = 2\nseed = 3\n')
    loaded = load_campaign(spec)
    assert [p.rsplit("/", 1)[-1] for p in loaded.scenarios] == ["flat.toml", "shift.toml"] and loaded.n_runs == 4
    runs = loaded.runs()
    assert [r.params["scenario"] for r in runs] == ["flat", "flat", "shift", "shift"]
    assert runs[0].scenario.endswith("flat.toml") and "roads/flat.toml" in runs[0].command()
    df = run_campaign(loaded, tmp_path / "out", workers=1, progress=False)
    table = by_scenario(df)
    assert list(table.index) == ["flat", "shift"] and table["runs"].tolist() == [2, 2]
    assert table["ok"].tolist() == [2, 2]
    with pytest.raises(ConfigError, match="no file matches"):
        spec.write_text('[campaign]\nname = "g"\nscenario = "nowhere/*.xml"\n')
        load_campaign(spec)


def test_a_local_campaign_first_fills_the_kernel_cache_with_its_first_run(tmp_path, monkeypatch):
    import avctl.sim.warmup as warmup

    calls = []
    monkeypatch.setattr(warmup, "compile_first_run", lambda name, cfg: calls.append((name, cfg.run.controller)))
    spec = load_campaign(spec_file(tmp_path, samples=1))
    run_campaign(spec, tmp_path / "out", workers=1, progress=False)
    assert calls == [("paper-lane-change", "e-mpc")]  # once, before the workers, with the first run's settings


@dataclasses.dataclass(frozen=True)
class _Job:
    run_id: int
    die: bool = False


def _pid_row(job: _Job) -> dict:
    """A worker's task: its process id, or the death of its process."""
    if job.die:
        os._exit(9)
    return {"run_id": job.run_id, "pid": os.getpid()}


def test_a_shared_pool_keeps_its_workers_across_calls_and_replaces_a_broken_one():
    """The tuner's generations are run_local calls on one LocalPool: the second call runs in the
    first's worker processes; after a worker dies the pool is replaced and every job still ends."""
    from avctl.campaign.runner import LocalPool, run_local

    def pids(jobs, pool):  # type: ignore[no-untyped-def]
        rows: list[dict] = []
        run_local(jobs, 2, rows.append, task=_pid_row, pool=pool, max_attempts=1,
                  died=lambda job, error: {"run_id": job.run_id, "status": "worker-died"})  # fmt: skip
        return rows

    with LocalPool(2) as pool:
        first = {r["pid"] for r in pids([_Job(i) for i in range(6)], pool)}
        second = {r["pid"] for r in pids([_Job(i) for i in range(6, 12)], pool)}
        assert second <= first and os.getpid() not in first
        broken = pids([_Job(12, die=True), _Job(13)], pool)
        assert {r["run_id"]: r.get("status") for r in broken}[12] == "worker-died"
        after = pids([_Job(i) for i in range(14, 18)], pool)
        assert sorted(r["run_id"] for r in after) == [14, 15, 16, 17]
        assert not {r["pid"] for r in after} & first  # new workers
