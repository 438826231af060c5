"""The campaign part of ``avctl report``: metric distributions, failure rates per axis, worst runs."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import pandas as pd

from avctl.report.canvas import subplots
from avctl.report.embed import img_tag

METRICS = (
    ("lateral_mse_m2", True),
    ("lateral_max_abs_m", True),
    ("heading_mse_rad2", True),
    ("speed_mse_mps2", True),
    ("max_sideslip_deg", False),
    ("max_lateral_accel_mps2", False),
)
"""(column, log scale) of the box plots."""


def _params(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c.startswith("param.")]


def metrics_figure(df: pd.DataFrame, path: Path) -> Path:
    """Box plots of each metric over the runs that ran to the end (status ok)."""
    ok = df[df.status == "ok"]
    cols = [(c, log) for c, log in METRICS if c in ok]
    fig, axes = subplots(1, max(len(cols), 1), figsize=(3.0 * max(len(cols), 1), 4.0), squeeze=False)
    for ax, (c, log) in zip(axes[0], cols, strict=False):
        values = ok[c].dropna().to_numpy()
        if values.size:
            ax.boxplot(values, showfliers=True)
        ax.set_title(c, fontsize=9)
        ax.set_xticks([])
        if log and values.size and np.all(values > 0):
            ax.set_yscale("log")
    fig.suptitle(f"metric distributions over {len(ok)} ok runs of {len(df)}")
    fig.savefig(path, dpi=100)
    return path


def failures_figure(df: pd.DataFrame, path: Path, bins: int = 5) -> Path:
    """Failure rate (status other than ok) over each swept axis, numeric axes in equal-count bins."""
    params = _params(df)
    fig, axes = subplots(1, max(len(params), 1), figsize=(3.5 * max(len(params), 1), 3.5), squeeze=False)
    failed = (df.status != "ok").astype(float)
    for ax, p in zip(axes[0], params, strict=False):
        x = df[p]
        if pd.api.types.is_numeric_dtype(x) and x.nunique() > bins:
            groups = pd.qcut(x, bins, duplicates="drop")
            labels = [f"{iv.left:.3g}-{iv.right:.3g}" for iv in groups.cat.categories]
        else:
            groups = x.astype(str)
            labels = sorted(groups.unique())
        rate = failed.groupby(groups, observed=False).mean()
        ax.bar(range(len(rate)), rate.to_numpy())
        ax.set_xticks(range(len(rate)))
        ax.set_xticklabels(
            labels if len(labels) == len(rate) else [str(i) for i in rate.index], rotation=45, fontsize=7
        )
        ax.set_ylim(0, 1)
        ax.set_title(p.removeprefix("param."), fontsize=9)
        ax.set_ylabel("failure rate")
    fig.savefig(path, dpi=100)
    return path


def worst_runs(df: pd.DataFrame, n: int = 10) -> pd.DataFrame:
    """Failed runs first, then the largest lateral errors; with the command that replays each."""
    key = df["lateral_max_abs_m"].fillna(np.inf) if "lateral_max_abs_m" in df else pd.Series(0.0, index=df.index)
    order = df.assign(_failed=df.status != "ok", _key=key).sort_values(["_failed", "_key"], ascending=False)
    cols = ["run_id", "status", *_params(df)] + [c for c in ("lateral_max_abs_m", "lateral_mse_m2") if c in df]
    return order[cols + ["command"]].head(n)


def campaign_section(directory: Path) -> str:
    """HTML for a campaign directory (figures written next to campaign.parquet)."""
    df = pd.read_parquet(directory / "campaign.parquet")
    counts = df.status.value_counts().to_dict()
    parts = [
        f"<h2>Campaign: {len(df)} runs</h2><p>"
        + ", ".join(f"{html.escape(str(k))}: {v}" for k, v in counts.items())
        + "</p>"
    ]
    parts.append(img_tag(metrics_figure(df, directory / "campaign_metrics.png")))
    if _params(df):
        parts.append(img_tag(failures_figure(df, directory / "campaign_failures.png")))
    if "param.scenario" in df:
        parts.append("<h3>By scenario</h3>" + by_scenario(df).to_html(escape=True))
    worst = worst_runs(df)
    parts.append("<h3>Worst runs (replay each with its command)</h3>" + worst.to_html(index=False, escape=True))
    return "".join(parts)


def by_scenario(df: pd.DataFrame) -> pd.DataFrame:
    """Per scenario of a scenario axis: runs, ok, goals reached, collisions (and how many with the
    ego at fault), the median of the runs' maximum cross-track error, and for CommonRoad files the
    valid solutions and the median cost of those (the file's cost function, and TR1)."""
    g = df.groupby("param.scenario")
    out = pd.DataFrame({"runs": g.size(), "ok": g.apply(lambda d: int((d.status == "ok").sum()))})
    if "goal_reached" in df:
        out["goals reached"] = g["goal_reached"].apply(lambda x: int(np.nansum(x)))
    out["collisions"] = g.apply(lambda d: int((d.status == "collision").sum()))
    if "ego_at_fault" in df:
        out["ego at fault"] = g["ego_at_fault"].apply(lambda x: int(np.nansum(x)))
    if "lateral_max_abs_m" in df:
        out["median max |cross-track| [m]"] = g["lateral_max_abs_m"].median().round(4)
    if "solution_valid" in df:  # CommonRoad files' solutions, as the checker judged them
        out["valid solutions"] = g["solution_valid"].apply(lambda x: int(np.nansum(x)))
        valid = df[df["solution_valid"] == 1.0].groupby("param.scenario")
        if "solution_cost" in df:
            out["median cost (valid)"] = valid["solution_cost"].median().round(3)
        if "cost_tr1" in df:
            out["median TR1 (valid)"] = valid["cost_tr1"].median().round(3)
    return out
