"""The command line: outputs, exit codes and one-line errors."""

from __future__ import annotations

import json

import pytest

from avctl.cli import main


def test_run_writes_results(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["run", "straight", "--set", "scenario.duration_s=3.0", "--out", str(out), "--no-figures"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["sim_time_s"] == pytest.approx(3.0)
    assert (out / "trace.parquet").exists() and (out / "config.toml").exists()
    table = capsys.readouterr().out
    assert "speed MSE" in table and "pedal reversals" in table and "battery energy [Wh/km]" in table
    for key in ("longitudinal_jerk_rms_mps3", "longitudinal_jerk_max_mps3", "pedal_reversals", "energy_wh"):
        assert key in metrics


def test_scenarios_lists_the_builtins(capsys):
    assert main(["scenarios"]) == 0
    assert "paper-lane-change" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "nowhere"], "unknown scenario 'nowhere'"),
        (["run", "straight", "--set", "vehicle.mass_kg=-1"], "mass_kg must be > 0"),
        (["run", "straight", "--set", "mpc.horizn=3"], "unknown key 'horizn'"),
        (["run", "straight", "--set", "scenario.mu=0"], "mu must be in"),
        (["run", "straight", "--plant", "carsim"], "[run].plant: must be one of"),
        (["run", "straight", "--set", "plant.commonroad_vehicle=4"], "4, their truck, has no multibody"),
        (["run", "paper-lane-change", "--set", "scenario.speed_kph=80"], "does not take this option"),
        (["compare", "straight", "--controllers", "e-mpc,bogus"], "unknown 'bogus'"),
        (["report", "/nonexistent/dir"], "no such directory"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_a_missing_commonroad_file_is_one_line_and_exit_2_and_makes_no_output_directory(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "nowhere.xml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "nowhere.xml: no such file" in err and err.count("\n") == 1
    assert not out.exists()


def test_malformed_config_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[pid\nkp = 1")
    assert main(["run", "straight", "--config", str(bad)]) == 2
    assert "malformed TOML" in capsys.readouterr().err


def test_internal_errors_say_they_are_bugs(monkeypatch, capsys):
    import avctl.cli as cli

    monkeypatch.setitem(cli.COMMANDS, "scenarios", lambda args: 1 / 0)
    assert main(["scenarios"]) == 1
    err = capsys.readouterr().err
    assert "internal error" in err and "bug" in err


def test_compare_and_report(tmp_path):
    out = tmp_path / "c"
    assert (
        main(
            ["compare", "straight", "--controllers", "e-mpc,lqr", "--set", "scenario.duration_s=2.0", "--out", str(out)]
        )
        == 0
    )
    assert (out / "e-mpc" / "metrics.json").exists() and (out / "lqr" / "metrics.json").exists()
    assert (out / "speed.png").exists() and (out / "compare.md").exists()
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "data:image/png;base64" in page and "lqr" in page


def test_compare_on_another_plant_writes_beside_ours(tmp_path, monkeypatch, capsys):
    pytest.importorskip("vehiclemodels")
    monkeypatch.chdir(tmp_path)
    argv = ["compare", "straight", "--controllers", "mpc", "--set", "scenario.duration_s=2.0"]
    assert main([*argv, "--plant", "commonroad-std"]) == 0
    assert main(argv) == 0
    theirs = tmp_path / "runs/straight-compare-commonroad-std/mpc/metrics.json"
    assert json.loads(theirs.read_text())["status"] == "ok"
    assert (tmp_path / "runs/straight-compare/mpc/metrics.json").exists()
    # A scenario file's results are named by its stem, not its path.
    scenario = tmp_path / "roads" / "bend.toml"
    scenario.parent.mkdir()
    scenario.write_text(
        '[scenario]\nname = "bend"\nduration_s = 2.0\n[path]\nx_m = [0.0, 50.0, 100.0]\ny_m = [0.0, 2.0, 8.0]\n'
        "[speed]\nspeed_kph = 50.0\n"
    )
    assert main(["run", str(scenario), "--no-figures"]) == 0
    assert (tmp_path / "runs/bend-e-mpc/metrics.json").exists()


def test_animate_writes_a_gif_of_the_run(tmp_path):
    from PIL import Image

    from avctl.cli import main

    out = tmp_path / "run"
    args = ["run", "straight", "--controller", "mpc", "--set", "scenario.duration_s=2.0", "--no-figures"]
    assert main([*args, "--animate", "--out", str(out)]) == 0
    gif = Image.open(out / "run.gif")
    assert gif.n_frames == 20  # 10 frames a second of the 2 s run


def test_tune_pid_with_pareto_front_end_to_end(tmp_path, capsys):
    import numpy as np
    import pandas as pd

    from avctl.settings.run import load_run_config

    out = tmp_path / "tune"
    assert main(["tune-pid", "straight", "--pareto", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[: text.rindex("}") + 1])
    for name in ("gains.toml", "history.parquet", "convergence.png", "speed.png", "pareto.csv", "pareto.png"):
        assert (out / name).stat().st_size > 0, name
    # The gains replay as a run config, in the mode they were tuned for.
    cfg = load_run_config(out / "gains.toml", scenario_name="straight")
    assert (cfg.pid.mode, cfg.pid.kp) == ("production", pytest.approx(summary["kp"], abs=1e-6))
    # The front is non-dominated: no point is at least as good on all three and better on one.
    f = pd.read_csv(out / "pareto.csv")[["speed_mse_mps2", "comfort", "energy_wh_per_km"]].to_numpy()
    for i in range(len(f)):
        others = np.delete(f, i, axis=0)
        assert not np.any(np.all(others <= f[i], axis=1) & np.any(others < f[i], axis=1))
    assert summary["full_plant_status"] == "ok" and summary["pareto_points"] == len(f)


def test_tune_pid_on_several_scenarios_at_once(tmp_path, capsys):
    import numpy as np

    from avctl.settings.run import load_run_config
    from avctl.sim.loop import scenario_for
    from avctl.tuning.command import _objective
    from avctl.tuning.pid_tuning import SummedObjective

    out = tmp_path / "both"
    assert main(["tune-pid", "straight", "s-bend", "--out", str(out), "--set", "scenario.duration_s=6"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[: text.rindex("}") + 1])
    assert summary["scenario"] == "straight s-bend"
    for name in ("straight", "s-bend"):
        assert summary[name]["full_plant_status"] == "ok"
        assert (out / f"speed-{name}.png").stat().st_size > 0
    assert "avctl tune-pid straight s-bend" in (out / "gains.toml").read_text()
    # One set of gains for both: the swarm minimised the sum of the two scenarios' objectives.
    parts = []
    for name in ("straight", "s-bend"):
        cfg = load_run_config(None, ["scenario.duration_s=6"], name)
        parts.append(_objective(scenario_for(name, cfg), cfg, "comfort"))
    gains = np.array([[summary["kp"], summary["ki"], summary["kd"]], [0.3, 0.06, 0.0]])
    total = SummedObjective(parts)(gains)
    assert total == pytest.approx(parts[0](gains) + parts[1](gains))
    assert total[0] == pytest.approx(summary["tuning_model_cost"]) and total[0] < total[1]
    assert main(["tune-pid", "straight", "s-bend", "--pareto", "--out", str(tmp_path / "p")]) == 2
    assert "--pareto takes one scenario" in capsys.readouterr().err


def test_the_console_script_flushes_writes_and_exits_with_mains_code(tmp_path):
    """``avctl`` leaves without the interpreter's teardown: its output, files and exit code must
    survive that, through a pipe (block-buffered) as well."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # stdout block-buffered
    out = tmp_path / "r"
    good = [sys.executable, "-m", "avctl.cli", "run", "straight", "--set", "scenario.duration_s=2.0"]
    done = subprocess.run([*good, "--out", str(out)], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert "speed MSE" in done.stdout and done.stdout.rstrip().endswith("figures)")
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"
    assert (out / "speed.png").read_bytes().startswith(b"\x89PNG") and (out / "trace.parquet").stat().st_size > 0
    bad = subprocess.run([*good, "--set", "vehicle.mass_kg=-1"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and bad.stderr.startswith("avctl: error:") and "mass" in bad.stderr
