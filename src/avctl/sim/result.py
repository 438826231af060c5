"""The result of one run: its trace, metrics and resolved configuration; saved to and loaded from
a directory (``metrics.json``, ``trace.parquet``, ``config.toml``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from avctl import strict_json
from avctl.config import dumps_toml, read_toml

STATUSES = ("ok", "diverged", "off-path", "lost-control", "sensor-fault", "collision", "road-end", "timeout")
"""``ok``: ran to the end (of its time or its path, or to its goal), possibly through recovered QP
failures or short sensor faults (counted in the metrics); ``road-end``: stopped before the end of
the mapped road without reaching its goal; ``timeout``: ran past its wall-clock time limit (a
batch's ``--file-timeout``); the others end the run early, at the time in the message."""


@dataclass
class RunResult:
    """One closed-loop run."""

    scenario: str
    controller: str
    status: str
    trace: pd.DataFrame
    metrics: dict[str, Any]
    config: dict[str, Any]
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict)
    """In-memory only (not saved): e.g. the scenario object for plots."""

    def to_dataframe(self) -> pd.DataFrame:
        return self.trace

    def plot(self, directory: str | Path | None = None) -> dict[str, Any]:
        """The run's figures (speed, lateral, path, stiffness, side slip, timing) as matplotlib
        Figures by name; with ``directory``, also written there as ``NAME.png``."""
        from avctl.report.figures import FIGURES

        figures = {name: make([self]) for name, make in FIGURES.items()}
        if directory is not None:
            d = Path(directory)
            d.mkdir(parents=True, exist_ok=True)
            for name, fig in figures.items():
                fig.savefig(d / f"{name}.png", dpi=110)
        return figures

    @property
    def title(self) -> str:
        """The scenario's name, with the plant when it is not ours (for tables and figures)."""
        plant = self.config.get("run", {}).get("plant", "avctl")
        return self.scenario if plant == "avctl" else f"{self.scenario} on {plant}"

    def save(self, directory: str | Path) -> Path:
        """Write metrics.json, trace.parquet and config.toml into ``directory`` (created)."""
        d = self.write_metrics(directory)
        self.trace.to_parquet(d / "trace.parquet", index=False)
        (d / "config.toml").write_text(dumps_toml(self.config))
        return d

    def write_metrics(self, directory: str | Path) -> Path:
        """Write (or rewrite) metrics.json into ``directory`` (created)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        payload = {
            "scenario": self.scenario,
            "controller": self.controller,
            "status": self.status,
            "message": self.message,
            **self.metrics,
        }
        (d / "metrics.json").write_text(strict_json.dumps(payload, indent=2) + "\n")
        return d

    @staticmethod
    def load(directory: str | Path) -> RunResult:
        d = Path(directory)
        payload = json.loads((d / "metrics.json").read_text())
        head = {k: payload.pop(k) for k in ("scenario", "controller", "status", "message")}
        metrics = {k: (float("nan") if v is None else v) for k, v in payload.items()}
        return RunResult(
            head["scenario"],
            head["controller"],
            head["status"],
            pd.read_parquet(d / "trace.parquet"),
            metrics,
            read_toml(d / "config.toml"),
            head["message"],
        )
