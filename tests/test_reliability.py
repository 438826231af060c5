"""Numerical faults inside a run: sensor NaNs, failing QPs, a car that cannot hold the road."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import avctl.control.mpc as mpc_module
from avctl.cli import main
from avctl.control.qp import QPResult, QPStatus
from avctl.sim.loop import run
from avctl.vehicle.plant import Plant


def nan_sensor(monkeypatch, t_from: float, t_to: float) -> None:
    original = Plant.measure

    def measure(self):
        m = original(self)
        if t_from - 1e-9 <= self.t < t_to - 1e-9:
            return dataclasses.replace(m, y_m=math.nan, psi_rad=math.nan)
        return m

    monkeypatch.setattr(Plant, "measure", measure)


@pytest.mark.parametrize("controller", ["e-mpc", "mpc", "lqr"])
def test_a_short_pose_dropout_is_dead_reckoned_through(monkeypatch, controller):
    nan_sensor(monkeypatch, 2.0, 2.5)
    r = run("paper-lane-change", controller)
    assert r.status == "ok"
    assert r.metrics["sensor_faults"] == 5
    assert r.metrics["lateral_max_abs_m"] < 0.15


def test_without_motion_sensors_the_command_is_held(monkeypatch):
    original = Plant.measure

    def measure(self):
        m = original(self)
        return dataclasses.replace(m, vx_mps=math.nan) if 2.0 - 1e-9 <= self.t < 2.3 - 1e-9 else m

    monkeypatch.setattr(Plant, "measure", measure)
    r = run("paper-lane-change", "mpc")
    held = r.trace[r.trace.sensor_fault]
    assert len(held) == 3 and r.status == "ok"
    assert held.steer_cmd_rad.nunique() == 1 and held.throttle_cmd.nunique() == 1


def test_a_long_sensor_dropout_ends_the_run_with_its_status(monkeypatch, tmp_path):
    original = Plant.measure
    monkeypatch.setattr(
        Plant,
        "measure",
        lambda self: dataclasses.replace(original(self), vx_mps=math.nan) if self.t >= 2.0 - 1e-9 else original(self),
    )
    out = tmp_path / "r"
    assert main(["run", "paper-lane-change", "--out", str(out), "--no-figures"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "sensor-fault" and "at t = 3.0" in metrics["message"]
    assert (out / "trace.parquet").exists()


def test_a_qp_that_fails_for_a_second_falls_back_and_recovers(monkeypatch):
    original = mpc_module.solve_qp
    calls = {"n": 0}

    def failing(*args):
        calls["n"] += 1
        # Steps 30-39 (t = 2.9 .. 3.8 s, mid-manoeuvre): each failing step tries twice (the QP,
        # then the recovery QP without state constraints), so calls 30-49 fail.
        if 30 <= calls["n"] < 50:
            return QPResult(np.zeros(args[0].shape[0]), QPStatus.ITERATION_LIMIT, 0, 0.0)
        return original(*args)

    monkeypatch.setattr(mpc_module, "solve_qp", failing)
    r = run("paper-lane-change", "e-mpc")
    assert r.status == "ok"
    assert r.metrics["qp_failures"] == 10
    assert r.trace.qp_fallback.sum() == 10
    # A second of fallbacks mid-manoeuvre costs tracking (0.0099 m without them); measured 0.042 m
    # (0.059 m before the disturbance estimate), held within the golden band (tests/golden.py's 25 %).
    assert r.metrics["lateral_max_abs_m"] == pytest.approx(0.0420, rel=0.25)


def test_a_car_that_cannot_hold_the_road_is_a_status_not_a_crash(tmp_path):
    out = tmp_path / "ice"
    argv = [
        "run",
        "circle",
        "--set",
        "scenario.speed_kph=108",
        "--set",
        "scenario.mu=0.05",
        "--set",
        "planner.enabled=false",
        "--out",
        str(out),
        "--no-figures",
    ]
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] in ("off-path", "lost-control")
    assert "at t = " in metrics["message"]


def test_saved_metrics_are_valid_json_even_with_nan(tmp_path):
    r = run("straight", "lqr", overrides=["scenario.duration_s=1.0"])
    assert math.isnan(r.metrics["mpc_step_median_us"])
    r.save(tmp_path / "r")
    text = (tmp_path / "r" / "metrics.json").read_text()
    assert "NaN" not in text and json.loads(text)["mpc_step_median_us"] is None


@pytest.mark.parametrize("controller", ["e-mpc", "lqr"])
def test_same_command_twice_gives_identical_traces(tmp_path, controller):
    for name in ("a", "b"):
        assert (
            main(
                [
                    "run",
                    "paper-lane-change",
                    "--controller",
                    controller,
                    "--seed",
                    "3",
                    "--set",
                    "plant.noise=true",
                    "--out",
                    str(tmp_path / name),
                    "--no-figures",
                ]
            )
            == 0
        )
    import pandas as pd

    a, b = (pd.read_parquet(tmp_path / n / "trace.parquet") for n in ("a", "b"))
    cols = [c for c in a.columns if not c.endswith("_us")]  # step timings are the machine's
    pd.testing.assert_frame_equal(a[cols], b[cols], check_exact=True)
