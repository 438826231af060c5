"""Campaigns: specs, local and Dask execution give the same rows, worker deaths and resumes."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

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
    assert (df.status == "ok").all()
    assert df.worker_pid.nunique() == 2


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


def test_a_killed_worker_costs_only_a_retry(full_local, tmp_path):
    spec, local = full_local
    out = tmp_path / "k"
    killed = []

    def killer():
        rows = out / "rows"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            files = sorted(rows.glob("run_*.json")) if rows.exists() else []
            if files:
                pid = json.loads(files[0].read_text())["worker_pid"]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.01)

    t = threading.Thread(target=killer)
    t.start()
    df = run_campaign(spec, out, workers=2, progress=False)
    t.join()
    assert killed
    assert len(df) == spec.n_runs and df.run_id.is_unique and (df.status == "ok").all()
    pd.testing.assert_frame_equal(comparable(df), comparable(local))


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
