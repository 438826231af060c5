"""`avctl tune`: the search space, the objective, the split by location, the optimisers on a toy
objective, a failing run scored worst, and real tunings through the campaign runner (resume from
the cache, pool against Dask, the CLI and its errors)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from avctl.campaign.spec import RunSpec
from avctl.cli import main
from avctl.errors import ConfigError
from avctl.tuning.cases import Case, load_cases, location_of, split_by_location
from avctl.tuning.objective import FAIL_FACTOR, parse_objective
from avctl.tuning.space import Param, Space, as_toml, parse_param
from avctl.tuning.tune_command import TIMING, TuneRequest, convergence_figure, pareto_figure, run_tuning
from avctl.tuning.tuner import INFEASIBLE, Tuning, tune

# --- the search space and the objective ---------------------------------------------------------


def test_param_scales_map_the_unit_interval_onto_the_range():
    p = parse_param("mpc.q_lateral=1e-2:1e2:log")
    assert (p.low, p.high, p.scale) == (0.01, 100.0, "log")
    assert p.value(0.0) == pytest.approx(0.01) and p.value(0.5) == pytest.approx(1.0) and p.value(1.0) == 100.0
    assert p.unit(p.value(0.3)) == pytest.approx(0.3)
    n = parse_param("mpc.horizon=5:30:int")
    assert n.value(0.5) == 18 and isinstance(n.value(0.5), int)
    assert parse_param("pid.kp=0:2").value(0.25) == 0.5


@pytest.mark.parametrize(
    "text,says",
    [("mpc.q_lateral", "expected"), ("mpc.q_lateral=1:1", "LOW < HIGH"), ("mpc.q_lateral=0:1:log", "LOW > 0"),
     ("mpc.q_lateral=1:2:cubic", "scale"), ("q_lateral=1:2", "expected"), ("mpc.q_lateral=a:2", "numbers")],
)  # fmt: skip
def test_a_bad_param_is_a_one_line_error(text, says):
    with pytest.raises(ConfigError, match=says):
        parse_param(text)


def test_candidate_overrides_and_best_toml_round_trip():
    space = Space((Param("mpc.q_lateral", 1.0, 10.0), Param("planning.weight_speed", 0.1, 10.0, "log")))
    values = space.values([0.5, 0.5])
    assert space.overrides(values) == (
        "mpc.q_lateral=5.5",
        f"planning.weight_speed={values['planning.weight_speed']!r}",
    )
    import tomllib

    assert tomllib.loads(as_toml(values)) == {
        "mpc": {"q_lateral": 5.5},
        "planning": {"weight_speed": pytest.approx(1.0)},
    }
    with pytest.raises(ConfigError, match="given twice"):
        Space((Param("a.b", 0, 1), Param("a.b", 0, 2)))


def test_objective_terms_weights_and_aggregates():
    g = parse_objective("x@gmean")
    assert g.score([{"status": "ok", "x": v} for v in (0.1, 10.0)]) == pytest.approx(1.0)
    o = parse_objective("lateral_max_abs_m@worst + 0.5*speed_mse_mps2 + 2e+1*failed@mean + x@q75")
    assert [(t.weight, t.metric, t.agg) for t in o.terms] == [
        (1.0, "lateral_max_abs_m", "worst"), (0.5, "speed_mse_mps2", "mean"), (20.0, "failed", "mean"),
        (1.0, "x", "q75")]  # fmt: skip
    rows = [{"status": "ok", "lateral_max_abs_m": v, "speed_mse_mps2": 1.0, "x": v} for v in (1.0, 2.0, 3.0, 4.0)]
    o.calibrate(rows)
    assert o.score(rows) == pytest.approx(4.0 + 0.5 + 0.0 + 3.25)
    for bad in ("", "2*", "-1*a", "a@best", "a b"):
        with pytest.raises(ConfigError):
            parse_objective(bad)


def test_a_failed_run_scores_the_metrics_worst_value():
    o = parse_objective("lateral_max_abs_m@worst + failed@mean")
    defaults = [{"status": "ok", "lateral_max_abs_m": 0.2}, {"status": "ok", "lateral_max_abs_m": 0.4}]
    o.calibrate(defaults)
    lost = [{"status": "ok", "lateral_max_abs_m": 0.1}, {"status": "lost-control", "lateral_max_abs_m": 0.01}]
    assert o.score(lost) == pytest.approx(FAIL_FACTOR * 0.4 + 0.5)
    crashed = [{"status": "error", "error": "RuntimeError"}]  # no metric at all
    assert o.score(crashed) == pytest.approx(FAIL_FACTOR * 0.4 + 1.0)
    assert o.score(lost) > o.score(defaults) and math.isfinite(o.score(crashed))


def test_a_ratio_term_is_the_largest_change_against_the_defaults_case_by_case():
    o = parse_objective("lateral_max_abs_m@worst + lateral_mse_m2@ratio")
    defaults = [{"status": "ok", "lateral_max_abs_m": 1.0, "lateral_mse_m2": m} for m in (0.1, 0.001)]
    o.calibrate(defaults)
    assert o.score(defaults, defaults) == pytest.approx(1.0 + 1.0)
    # The worst case halved, the gentle one's error tripled: the guard sees the gentle case.
    traded = [{"status": "ok", "lateral_max_abs_m": 0.5, "lateral_mse_m2": m} for m in (0.05, 0.003)]
    assert o.breakdown(traded, defaults) == pytest.approx({"lateral_max_abs_m@worst": 0.5, "lateral_mse_m2@ratio": 3.0})
    with pytest.raises(ValueError, match="defaults"):
        o.score(traded)


def test_tr1_counts_a_valid_solution_and_an_invalid_one_as_worst():
    o = parse_objective("tr1@median + 10*invalid")
    defaults = [{"status": "ok", "solution_valid": 1.0, "cost_tr1": c} for c in (0.4, 0.6)]
    o.calibrate(defaults)
    assert o.score(defaults) == pytest.approx(0.5)
    one_invalid = [defaults[0], {"status": "ok", "solution_valid": 0.0, "cost_tr1": 0.1}]
    assert o.score(one_invalid) == pytest.approx((0.4 + FAIL_FACTOR * 0.6) / 2 + 5.0)


# --- the split by location ----------------------------------------------------------------------


def test_location_is_the_map_whatever_its_number():
    assert location_of("DEU_Ffb-1_3_T-1.xml") == "DEU_Ffb"
    assert location_of("/x/C-DEU_MONAEast-2_1280_T-1359.xml") == "DEU_MONAEast"
    assert location_of("USA_US101-5_1_T-1") == "USA_US"  # the map's name ends at its digits
    assert location_of("DEU_Ffb-1_3_I-1-1") == location_of("DEU_Ffb-2_2_T-1")
    assert location_of("paper-general") == "paper-general"


def _case(name: str) -> Case:
    return Case(name, location_of(name), RunSpec(0, 0, name, "e-mpc", None, ()))


@pytest.mark.parametrize("seed", range(6))
def test_the_split_keeps_every_location_on_one_side(seed):
    corpus = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "commonroad-corpus"
    names = sorted(p.stem for p in corpus.glob("*.xml")) or [
        f"{c}_{m}-{i}_{j}_T-1" for c, m in (("DEU", "Ffb"), ("BEL", "Putte"), ("ITA", "Empoli"), ("ESP", "Toledo"),
                                            ("CHN", "Sha"), ("USA", "Lanker")) for i in range(1, 4) for j in (1, 2)
    ]  # fmt: skip
    cases = [_case(n) for n in names]
    train, test = split_by_location(cases, seed)
    assert train and test and len(train) + len(test) == len(cases)
    assert not {c.location for c in train} & {c.location for c in test}
    assert abs(len(test) / len(cases) - 0.5) < 0.25
    assert [c.name for c in split_by_location(cases, seed)[1]] == [c.name for c in test]  # seeded


def test_one_location_cannot_be_split():
    with pytest.raises(ConfigError, match="give a test set"):
        split_by_location([_case("DEU_Ffb-1_1_T-1"), _case("DEU_Ffb-2_1_T-1")], 0)


# --- the optimisers on a toy objective ----------------------------------------------------------


class ToyEvaluator:
    """Rows computed from a candidate's overrides: metric f = (a - 3)^2 + (b + 1)^2 (and g, a
    second, conflicting one); a run fails where a > 8."""

    def __init__(self) -> None:
        self.batches = 0

    def specs(self, overrides, cases):
        return [dict(o.split("=", 1) for o in overrides) | {"case": c.name} for c in cases]

    def rows(self, batch):
        self.batches += 1
        out = []
        for specs in batch:
            rows = []
            for s in specs:
                a, b = float(s.get("toy.a", 0.0)), float(s.get("toy.b", 0.0))
                shift = 0.1 if s["case"] == "two" else 0.0
                status = "lost-control" if a > 5 else "ok"
                rows.append({"status": status, "f": (a - 3 - shift) ** 2 + (b + 1) ** 2, "g": (a + 2) ** 2 + b**2})
            out.append(rows)
        return out


def _toy(optimizer: str, objectives: list[str], budget: int = 320, population: int = 16) -> Tuning:
    space = Space((Param("toy.a", -10.0, 10.0), Param("toy.b", -10.0, 10.0)))
    cases = [_case("one"), _case("two")]
    t = Tuning(space, [parse_objective(o) for o in objectives], cases, optimizer, budget, population, seed=3,
               defaults={"toy.a": 0.0, "toy.b": 0.0})  # fmt: skip
    return tune(t, ToyEvaluator())  # type: ignore[arg-type]


@pytest.mark.parametrize("optimizer", ["improved-pso", "pso", "cma"])
def test_a_two_parameter_toy_converges(optimizer):
    t = _toy(optimizer, ["f@mean"])
    best = t.best()
    assert best.values["toy.a"] == pytest.approx(3.05, abs=0.15) and best.values["toy.b"] == pytest.approx(-1, abs=0.15)
    assert best.scores[0] < 0.03 < t.candidates[0].scores[0]
    assert len(t.candidates) - 1 <= 320
    again = _toy(optimizer, ["f@mean"])
    assert [c.values for c in again.candidates] == [c.values for c in t.candidates]  # the seed decides


def test_nsga2_finds_the_front_between_two_objectives(tmp_path):
    t = _toy("nsga2", ["f@mean", "g@mean"], budget=240, population=24)
    pareto_figure(t, tmp_path / "pareto.png")
    convergence_figure(t, tmp_path / "convergence.png")
    assert (tmp_path / "pareto.png").stat().st_size > 10_000 and (tmp_path / "convergence.png").stat().st_size > 10_000
    front = t.front()
    assert len(front) >= 5
    a = np.array([c.values["toy.a"] for c in front])
    assert a.min() < -1.0 and a.max() > 2.0  # it spans the two optima (a = -2 and a = 3)
    with pytest.raises(ConfigError, match="nsga2"):
        _toy("cma", ["f", "g"])


def test_failing_runs_score_worst_and_do_not_stop_the_tuning():
    t = _toy("improved-pso", ["f@worst"], budget=64)
    failed = [c for c in t.candidates if c.values["toy.a"] > 5]
    assert failed, "the swarm never went where runs fail"
    worst = t.objectives[0].worst["f"]
    assert all(c.scores[0] == pytest.approx(worst) for c in failed)
    assert worst == pytest.approx(FAIL_FACTOR * (3.1**2 + 1))  # the defaults' worse case
    assert t.best().values["toy.a"] < 5 and len(t.candidates) > len(failed) + 1


def test_a_candidate_that_breaks_the_constraint_is_not_run():
    space = Space((Param("toy.a", -10.0, 10.0), Param("toy.b", -10.0, 10.0)))
    ev = ToyEvaluator()
    t = Tuning(space, [parse_objective("f")], [_case("one")], "cma", 32, 8, seed=1,
               constraint=lambda v: 0.6 if v["toy.a"] < 2.0 else 0.3, min_damping=0.5,
               defaults={"toy.a": 0.0, "toy.b": 0.0})  # fmt: skip
    tune(t, ev)  # type: ignore[arg-type]
    bad = [c for c in t.candidates if not c.feasible]
    assert bad and all(c.index not in t.rows and c.scores[0] >= INFEASIBLE for c in bad)
    assert t.best().feasible and t.best().values["toy.a"] < 2.0


# --- real tunings through the campaign runner ---------------------------------------------------


def _spec(tmp_path: Path, name: str, seed: int) -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'[campaign]\nname = "{name}"\nscenario = "falcone-dlc"\nsamples = 2\nseed = {seed}\n'
        '[base]\n"scenario.duration_s" = 3.0\n[random]\n"scenario.mu" = { uniform = [0.6, 1.0] }\n'
    )
    return str(path)


def _request(tmp_path: Path, **kw: Any) -> TuneRequest:
    base = dict(train=_spec(tmp_path, "train", 1), tests=[_spec(tmp_path, "wet", 2)],
                params=["mpc.q_lateral=5:80:log"], objectives=["lateral_max_abs_m@worst"], budget=4, population=2,
                seed=7, workers=2)  # fmt: skip
    return TuneRequest(**{**base, **kw})  # type: ignore[arg-type]


def _history(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "history.parquet")
    return df.drop(columns=[c for c in TIMING if c in df.columns]).reset_index(drop=True)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune")
    out = tmp / "out"
    return tmp, out, run_tuning(_request(tmp), out, progress=False)


def test_a_tuning_writes_what_a_user_needs(tuned):
    tmp, out, summary = tuned
    for name in ("best.toml", "history.parquet", "report.md", "summary.json", "convergence.png", "worst_test.png"):
        assert (out / name).stat().st_size > 0, name
    assert summary["candidates"] == 4 and summary["train_cases"] == 2 and summary["test_cases"] == {"wet": 2}
    assert summary["defaults"] == {"mpc.q_lateral": 35.0} and summary["min_damping"] == 0.5
    assert summary["best_damping"] >= 0.5
    sets = summary["sets"]
    assert set(sets) == {"train", "test: wet"}
    best = sets["train"]["best"]["objective: lateral_max_abs_m@worst"]
    assert best <= sets["train"]["defaults"]["objective: lateral_max_abs_m@worst"]
    history = pd.read_parquet(out / "history.parquet")
    assert len(history) == 5 * 2 + 2 * 2  # five candidates on the training set, two on the test set
    assert set(history["set"]) == {"train", "test: wet"}
    # best.toml runs as a config, and its weight is the tuned one
    run_out = tmp / "run"
    assert main(["run", "falcone-dlc", "--config", str(out / "best.toml"), "--set", "scenario.duration_s=2",
                 "--out", str(run_out), "--no-figures"]) == 0  # fmt: skip
    cfg = (run_out / "config.toml").read_text()
    assert f"q_lateral = {summary['best']['mpc.q_lateral']!r}" in cfg


def test_a_stopped_tuning_resumes_from_its_cache_to_the_same_result(tuned, tmp_path):
    _, out, summary = tuned
    req = _request(tmp_path)
    from avctl.tuning import tuner

    original = tuner.Evaluator.__init__

    def stopping(self, *a, **kw):
        original(self, *a, **kw)
        self.stop_after = 3

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tuner.Evaluator, "__init__", stopping)
        with pytest.raises(KeyboardInterrupt):
            run_tuning(req, tmp_path / "r", progress=False)
    cached = len(list((tmp_path / "r" / "cache").glob("*.json")))
    assert 3 <= cached < summary["runs"]
    again = run_tuning(req, tmp_path / "r", progress=False)
    assert again["runs"] == summary["runs"] - cached and again["best"] == summary["best"]
    pd.testing.assert_frame_equal(_history(tmp_path / "r"), _history(out))
    third = run_tuning(req, tmp_path / "r", progress=False)
    assert third["runs"] == 0  # everything from the cache


def test_pool_and_dask_give_identical_histories(tuned, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, out, summary = tuned
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            dask = run_tuning(_request(tmp_path, scheduler=client, workers=None), tmp_path / "d", progress=False)
    assert dask["best"] == summary["best"]
    pd.testing.assert_frame_equal(_history(tmp_path / "d"), _history(out))


def test_cli_tune_and_its_one_line_errors(tmp_path, capsys):
    train, test = _spec(tmp_path, "train", 1), _spec(tmp_path, "wet", 2)
    common = [
        "tune",
        "--train",
        train,
        "--test",
        test,
        "--budget",
        "4",
        "--population",
        "2",
        "--out",
        str(tmp_path / "o"),
    ]
    for args, says in [
        (["--param", "mpc.q_lateral=1:2:cubic"], "scale"),
        (["--param", "mpc.no_such=1:2"], "no_such"),
        (["--param", "vehicle.mass_kg=-10:2000"], "vehicle.mass_kg"),
        (["--param", "mpc.q_lateral=1:2", "--objective", "lateral_maxx_m@worst"], "lateral_maxx_m"),
        (["--param", "mpc.q_lateral=1:2", "--min-damping", "0.5", "--controller", "stanley"], "damping"),
    ]:
        assert main(common + args) == 2, args
        err = capsys.readouterr().err.strip()
        assert says in err and len(err.splitlines()) == 1, err
    assert main(["tune", "--param", "mpc.q_lateral=1:2"]) == 2  # no training set
    assert main([*common[:5], "--budget", "3", "--population", "2", "--param", "mpc.q_lateral=1:2"]) == 2
    assert "the swarm and one move" in capsys.readouterr().err
    assert main(common + ["--param", "mpc.q_lateral=20:40:log", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "train: defaults" in out and "lateral_max_abs_m@worst [m]" in out
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["candidates"] == 4


def test_the_shipped_example_sets_load_and_hold_out_other_draws():
    root = Path(__file__).resolve().parents[2] / "examples" / "tuning"
    train = load_cases(str(root / "empc_wet_heavy_train.toml"), None, [], 0)
    test = load_cases(str(root / "empc_wet_heavy_test.toml"), None, [], 0)
    dry = load_cases(str(root / "paper_dry.toml"), None, [], 0)
    assert (len(train), len(test), len(dry)) == (8, 12, 2)
    assert {c.spec.scenario for c in train} < {c.spec.scenario for c in test}  # and two it never sees
    assert not {c.spec.fingerprint for c in train} & {c.spec.fingerprint for c in test}
    assert all(c.spec.controller == "e-mpc" and not c.spec.overrides for c in dry)
