"""A first run's compilation on two processes: only where it pays, at the argument types the run
uses, harmless when the child fails, and with the run's results unchanged."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import avctl.control.mpc as mpc
import avctl.sim.warmup as warmup
from avctl.campaign.runner import TIMING_COLUMNS
from avctl.cli import main
from avctl.settings.run import load_run_config

linux = pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")


def test_no_split_where_it_does_not_pay(monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(warmup, "_cached", lambda _d: False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    assert warmup._pays(load_run_config(controller="e-mpc")) == (sys.platform == "linux")
    assert not warmup._pays(load_run_config(controller="pure-pursuit"))  # no MPC to compile
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0})
    assert not warmup._pays(load_run_config(controller="e-mpc"))  # one core
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    monkeypatch.setattr(warmup, "_cached", lambda _d: True)
    assert not warmup._pays(load_run_config(controller="mpc"))  # compiled already


def test_the_cache_check_reads_numbas_index():  # type: ignore[no-untyped-def]
    warmup.compile_mpc()  # loads the kernel from the cache, or compiles and caches it
    assert warmup._cached(mpc.assemble_qp)
    assert warmup._cached(object())  # no cache to read: say cached, so that nothing is split


@linux
def test_a_failed_child_leaves_the_run_intact(tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(warmup, "_pays", lambda _cfg: True)
    monkeypatch.setattr(os, "fork", lambda: 4_242_424)  # a "child" that compiles nothing...
    waited = []
    monkeypatch.setattr(os, "waitpid", lambda pid, _f: waited.append(pid) or (pid, 1 << 8))  # ... and fails
    out = tmp_path / "r"
    assert main(["run", "straight", "--set", "scenario.duration_s=1.0", "--out", str(out), "--no-figures"]) == 0
    assert waited == [4_242_424]
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


@pytest.mark.slow
def test_the_parts_compile_at_the_assemblys_argument_types(tmp_path):  # type: ignore[no-untyped-def]
    """On an empty cache the parts compile first; the assembly must then call them at the same
    argument types (a second signature would be a compile the split did not save)."""
    code = (
        "import avctl.control.mpc as m, avctl.sim.warmup as w\n"
        "w.compile_mpc_parts(); w.compile_mpc()\n"
        "print([len(k.signatures) for k in (m.steady_states, m.riccati_cost_to_go, m.cost_terms,"
        " m.constraint_rows, m.assemble_qp)])"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[1, 1, 1, 1, 1]"


@linux
@pytest.mark.slow
def test_a_first_run_split_over_two_processes_computes_what_one_does(tmp_path):  # type: ignore[no-untyped-def]
    """On an empty cache: after the split nothing compiles during the run (the friction estimate's
    kernel, which runs only once the tyres slide, included), and the run's results are those of a
    run in one process."""
    args = ["run", "paper-lane-change", "--set", "scenario.duration_s=3.0", "--no-figures"]
    code = f"""
import sys
from numba.core import event
import avctl.sim.warmup as w
from avctl.campaign.runner import TIMING_COLUMNS
from avctl.cli import main
split, late = w.compile_first_run, []
def watched(*a):
    done = split(*a)
    class Late(event.Listener):
        def on_start(self, e):
            late.append(e.data["dispatcher"].py_func.__qualname__)
        def on_end(self, e):
            pass
    event.register("numba:compile", Late())
    return done
w.compile_first_run = watched
code = main({[*args, "--out", str(tmp_path / "cold")]!r})
print("compiled during the run:", sorted(set(late)))
raise SystemExit(code)
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}  # empty: everything compiles
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "compiled during the run: []" in done.stdout
    assert main([*args, "--out", str(tmp_path / "here")]) == 0
    cold, here = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("cold", "here"))
    timing = set(TIMING_COLUMNS)  # the campaign's list of what a clock measures, not the run
    assert {k: v for k, v in cold.items() if k not in timing} == {k: v for k, v in here.items() if k not in timing}


@linux
def test_the_childs_brief_run_says_nothing_to_the_user(tmp_path):  # type: ignore[no-untyped-def]
    """The child's run is not the user's: its messages reach neither the console nor the run's log
    (in a process of its own: pytest would capture the child's messages itself)."""
    code = f"""
import logging, warnings
import avctl.sim.warmup as w
from avctl.campaign.runner import TIMING_COLUMNS
from avctl.cli import main
brief = w._simulate_briefly
def chatty(scenario, cfg):
    logging.getLogger("avctl").warning("the child's brief run")
    warnings.warn("the child's brief run")
    brief(scenario, cfg)
w._pays, w._simulate_briefly = (lambda cfg: True), chatty
args = ["run", "straight", "--set", "scenario.duration_s=1.0", "--no-figures"]
raise SystemExit(main([*args, "--out", {str(tmp_path)!r}]))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "brief run" not in done.stdout + done.stderr
    assert "brief run" not in (tmp_path / "run.log").read_text()
