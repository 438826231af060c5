"""The public API, your own controller (from Python and from the command line), and the
configuration traps of issue 17, each pinned."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import avctl
from avctl.cli import main
from avctl.config import read_toml
from avctl.control.factory import build_controller
from avctl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "custom_steering.py"
SHORT = ["scenario.duration_s=3.0"]


def test_the_public_names_are_listed_and_importable():
    for name in avctl.__all__:
        assert getattr(avctl, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        avctl.nonsense  # noqa: B018


class Bang:
    """A steering law that asks for far more than the limits allow, alternately left and right."""

    def __init__(self) -> None:
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def steer(self, ctx: avctl.LateralContext) -> float:
        self.k += 1
        return 5.0 if self.k % 2 else -5.0


def test_a_steering_law_from_python_runs_under_the_mpc_limits():
    r = avctl.simulate("straight", controller=Bang(), overrides=SHORT)
    assert r.controller == "Bang"
    tr = r.trace
    assert (tr.steer_cmd_rad.abs() <= tr.steer_bound_rad + 1e-12).all()
    steps = tr.steer_cmd_rad.diff().abs().iloc[1:]
    cfg = avctl.load_config()
    limit = min(cfg.mpc.steer_step_max_rad, cfg.nominal.vehicle.steer_rate_max_rad_s * cfg.sim.sample_time_s)
    assert steps.max() == pytest.approx(limit)  # it asked for more every step, and got one step


class Coast:
    """A pedal law that never touches the pedals."""

    name = "coast"

    def reset(self) -> None:
        pass

    def pedals(self, ctx: avctl.LongitudinalContext) -> tuple[float, float]:
        assert math.isfinite(ctx.v_ref_mps) and ctx.meas.vx_mps > 0
        return 0.0, 0.0


def test_a_pedal_law_works_the_pedals_and_the_e_mpc_steers():
    r = avctl.simulate("straight", controller=Coast, overrides=SHORT)
    assert r.controller == "coast" and r.status == "ok"
    assert (r.trace.throttle_cmd == 0).all() and (r.trace.brake_cmd_mpa == 0).all()
    assert r.trace.vx_mps.iloc[-1] < r.trace.vx_mps.iloc[0]  # drag slows a coasting car
    assert (r.trace.qp_status == 1).all()  # the E-MPC solved every step


class Straight:
    """A whole controller: a fixed throttle, wheels straight."""

    def reset(self) -> None:
        pass

    def step(self, measurement: avctl.Measurement, t: float) -> avctl.Command:
        return avctl.Command(throttle=0.2, brake_mpa=0.0, steer_rad=0.0)


def test_a_whole_controller_drives_and_is_named():
    r = avctl.simulate("straight", controller=Straight(), overrides=SHORT)
    assert r.controller == "Straight" and r.status == "ok"
    assert (r.trace.throttle_cmd == 0.2).all() and (r.trace.steer_cmd_rad == 0).all()
    assert r.trace.pid_output.isna().all()  # it keeps no diagnostics: NaN, not a fake zero


def test_something_that_is_no_controller_is_refused():
    with pytest.raises(ConfigError, match="neither steer"):
        avctl.simulate("straight", controller=object(), overrides=SHORT)


def test_the_example_steering_plugs_in_by_file_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "p"
    spec = f"{EXAMPLE}:ProportionalSteering"
    assert main(["run", "paper-lane-change", "--controller", spec, "--out", str(out), "--no-figures"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controller"] == "proportional" and metrics["status"] == "ok"
    assert metrics["lateral_max_abs_m"] < 0.3  # a proportional law tracks the lane change, loosely
    assert "proportional" in capsys.readouterr().out


def test_a_plugin_by_module_and_by_entry_point(tmp_path, monkeypatch):
    (tmp_path / "my_laws.py").write_text(EXAMPLE.read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    r = avctl.simulate("straight", controller="my_laws:ProportionalSteering", overrides=SHORT)
    assert r.controller == "proportional" and r.status == "ok"

    from importlib.metadata import EntryPoint

    import avctl.plugins as plugins

    ep = EntryPoint("p-law", "my_laws:ProportionalSteering", plugins.ENTRY_POINT_GROUP)
    monkeypatch.setattr(plugins, "entry_points", lambda group: [ep] if group == plugins.ENTRY_POINT_GROUP else [])
    cfg = avctl.load_config(controller="p-law")
    assert cfg.run.controller == "p-law"
    assert avctl.simulate("straight", cfg, overrides=SHORT).controller == "proportional"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("no_such_file.py:X", "no such file no_such_file.py"),
        ("no_such_module_xyz:X", "cannot import no_such_module_xyz"),
        (f"{EXAMPLE}:Nope", "defines no 'Nope'"),
        ("bogus", "unknown 'bogus'"),
    ],
)
def test_bad_controller_specs_are_one_line_errors(spec, message, capsys):
    assert main(["run", "straight", "--controller", spec, "--no-figures", "--out", "/tmp/avctl-never"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_plugin_whose_constructor_fails_says_so(tmp_path):
    bad = tmp_path / "bad_law.py"
    bad.write_text("class Law:\n    def __init__(self, setup):\n        raise RuntimeError('no wheelbase')\n")
    with pytest.raises(ConfigError, match="building it failed: RuntimeError: no wheelbase"):
        avctl.simulate("straight", controller=f"{bad}:Law", overrides=SHORT)


# ---- the configuration traps -----------------------------------------------------------------


def test_replacing_the_controller_in_a_config_runs_that_controller():
    cfg = avctl.load_config()
    swapped = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, controller="mpc"))
    sc = avctl.load_scenario("paper-lane-change")
    assert build_controller(sc, swapped).lateral.mpc.settings.cost == "standard"
    assert build_controller(sc, cfg).lateral.mpc.settings.cost == "enhanced"
    assert avctl.simulate(sc, swapped).controller == "mpc"


def test_a_saved_config_replays_with_the_other_mpc(tmp_path):
    first = tmp_path / "first"
    assert main(["run", "straight", "--set", SHORT[0], "--out", str(first), "--no-figures"]) == 0
    assert "cost" not in read_toml(first / "config.toml")["mpc"]
    out = tmp_path / "cmp"
    assert main(["compare", "straight", "--config", str(first / "config.toml"), "--out", str(out)]) == 0
    names = {json.loads((out / c / "metrics.json").read_text())["controller"] for c in ("e-mpc", "mpc")}
    assert names == {"e-mpc", "mpc"}


def test_a_cost_in_the_config_is_refused_with_the_reason():
    with pytest.raises(ConfigError, match="the controller picks it"):
        avctl.load_config(overrides=["mpc.cost=standard"])


def test_paper_gains_follow_the_scenario_and_none_without_one():
    lane = avctl.load_config(overrides=["pid.mode=paper"], scenario="paper-lane-change").pid
    general = avctl.load_config(overrides=["pid.mode=paper"], scenario="paper-general").pid
    bare = avctl.load_config(overrides=["pid.mode=paper"]).pid
    assert (lane.kp, lane.ki, lane.kd) != (general.kp, general.ki, general.kd)
    defaults = avctl.RunConfig().pid
    assert (bare.kp, bare.ki, bare.kd) == (defaults.kp, defaults.ki, defaults.kd)
    # The API's simulate loads the configuration for the scenario it is given.
    r = avctl.simulate("paper-general", overrides=["pid.mode=paper", "scenario.duration_s=1.0"])
    assert r.config["pid"]["kp"] == general.kp


def test_importing_the_figures_leaves_the_matplotlib_backend_alone():
    code = "import matplotlib; matplotlib.use('svg'); import avctl.report.figures; print(matplotlib.get_backend())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "svg"


def test_simulate_builds_one_plant_and_one_controller(monkeypatch):
    import avctl.sim.loop as loop

    built = {"plant": 0, "controller": 0}
    make_plant, build = loop.make_plant, loop.build_controller

    def count(key, fn):
        def wrapped(*a, **k):
            built[key] += 1
            return fn(*a, **k)

        return wrapped

    monkeypatch.setattr(loop, "make_plant", count("plant", make_plant))
    monkeypatch.setattr(loop, "build_controller", count("controller", build))
    r = avctl.simulate("straight", overrides=SHORT)
    assert built == {"plant": 1, "controller": 1}
    assert r.metrics["real_time_factor"] > 0


def test_results_go_where_the_resolved_controller_says(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "straight", "--set", "run.controller=lqr", "--set", SHORT[0], "--no-figures"]) == 0
    assert json.loads(Path("runs/straight-lqr/metrics.json").read_text())["controller"] == "lqr"
    assert not Path("runs/straight-e-mpc").exists()


def test_result_plot_returns_figures_and_writes_them(tmp_path):
    r = avctl.simulate("straight", overrides=SHORT)
    figs = r.plot(tmp_path)
    assert {"speed", "lateral", "xy"} <= set(figs)
    assert all((tmp_path / f"{name}.png").stat().st_size > 10_000 for name in figs)


COMMONROAD_FILE = ROOT.parent / "shared" / "data" / "commonroad" / "ZAM_Tutorial_Urban-3_2.xml"
EXAMPLE_ARGS = {"commonroad_file.py": [str(COMMONROAD_FILE)]}


@pytest.mark.parametrize("script", sorted(p.name for p in (ROOT / "examples").glob("*.py")))
def test_examples_run(script, tmp_path):
    """Every script in examples/ runs to its end, quietly: stderr stays empty."""
    args = EXAMPLE_ARGS.get(script, [])
    if script == "commonroad_file.py":
        pytest.importorskip("commonroad")
        if not COMMONROAD_FILE.exists():
            pytest.skip("the development CommonRoad scenarios are not beside this checkout")
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, f"{script}: {textwrap.shorten(done.stderr, 400)}"
    assert done.stderr == "", done.stderr[:400]
    assert done.stdout.strip()


def test_there_are_the_five_examples():
    names = {p.name for p in (ROOT / "examples").glob("*.py")}
    assert {"run_and_plot.py", "compare_controllers.py", "custom_steering.py", "small_campaign.py",
            "commonroad_file.py"} <= names  # fmt: skip


def test_the_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    readme = (ROOT / "README.md").read_text()
    assert len(readme.split()) <= 1200
    blocks = readme.split("```python\n")[1:]
    assert len(blocks) == 1
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0].split("```")[0], "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert out.startswith("ok 0.01") and "Proportional ok" in out
    assert (tmp_path / "figures" / "lateral.png").exists()


class NoReset:
    """A steering law with no reset(): avctl supplies one."""

    def steer(self, ctx):
        return 0.0


def test_reset_is_optional_for_your_own_law():
    r = avctl.simulate("straight", controller=NoReset, overrides=SHORT)
    assert r.status == "ok" and r.controller == "NoReset"


def test_a_campaign_runs_a_plugin_given_relative_to_its_spec(tmp_path):
    (tmp_path / "laws").mkdir()
    (tmp_path / "laws" / "p.py").write_text(EXAMPLE.read_text())
    spec = tmp_path / "spec.toml"
    spec.write_text(
        '[campaign]\nname = "p"\nscenario = "straight"\ncontroller = "laws/p.py:ProportionalSteering"\n'
        '[base]\n"scenario.duration_s" = 2.0\n'
    )
    rows = avctl.run_campaign(spec, tmp_path / "out", workers=1)
    assert list(rows.status) == ["ok"]
    assert str(tmp_path / "laws" / "p.py") in rows.command[0]


def test_an_installed_packages_entry_point_is_found_by_name(tmp_path, monkeypatch, capsys):
    """A real distribution on the path (its dist-info with an ``avctl.controllers`` entry point),
    as ``pip install`` of a package declaring one leaves it."""
    (tmp_path / "their_laws.py").write_text(EXAMPLE.read_text())
    info = tmp_path / "their_laws-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: their-laws\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[avctl.controllers]\ntheir-p = their_laws:ProportionalSteering\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from avctl.plugins import plugin_names

    assert "their-p" in plugin_names()
    out = tmp_path / "r"
    assert (
        main(["run", "straight", "--set", SHORT[0], "--controller", "their-p", "--out", str(out), "--no-figures"]) == 0
    )
    assert json.loads((out / "metrics.json").read_text())["controller"] == "proportional"
