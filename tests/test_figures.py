"""The figure set: drawn in two processes where that pays, byte for byte as drawn in one, and all
of it even when the drawing child fails."""

from __future__ import annotations

import os
import sys

import pytest

import avctl.report.figures as figures
from avctl.sim.loop import run

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the forked drawing is Linux's only")


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    return run("straight", "e-mpc", overrides=["scenario.duration_s=2.0"])


def _pngs(directory):  # type: ignore[no-untyped-def]
    return {p.name: p.read_bytes() for p in sorted(directory.glob("*.png"))}


def test_two_processes_draw_what_one_does(result, tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    figures.save_figures([result], tmp_path / "two")
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0})  # one core: no child
    figures.save_figures([result], tmp_path / "one")
    two, one = _pngs(tmp_path / "two"), _pngs(tmp_path / "one")
    assert sorted(two) == sorted(f"{name}.png" for name in figures.FIGURES)
    assert two == one


def test_a_failed_drawing_child_costs_no_figure(result, tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    monkeypatch.setattr(os, "fork", lambda: 4_242_424)  # a "child" that draws nothing...
    monkeypatch.setattr(os, "waitpid", lambda pid, _flags: (pid, 1 << 8))  # ... and exits with 1
    paths = figures.save_figures([result], tmp_path)
    assert [p.name for p in paths] == [f"{name}.png" for name in figures.FIGURES]
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_every_row_of_the_terminal_table_carries_its_unit(result):  # type: ignore[no-untyped-def]
    import io

    from rich.console import Console

    from avctl.report.tables import TABLE_METRICS, print_table

    out = io.StringIO()
    print_table([result], Console(file=out, width=200))
    text = out.getvalue()
    shown = [label for key, label in TABLE_METRICS if key in result.metrics]
    assert len(shown) >= 12
    for label in shown:
        assert label.endswith("]") and label in text, label  # the unit, printed (not eaten as markup)
