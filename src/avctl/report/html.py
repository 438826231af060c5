"""A self-contained HTML page (figures embedded as base64) for a run, a comparison or a campaign.

The page takes its sections from its callers (a campaign's, :func:`avctl.campaign.report.campaign_section`),
so that this package imports nothing above it."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path

from avctl.errors import AvctlError
from avctl.report.embed import img_tag
from avctl.report.tables import fmt


def _metrics_table(metrics: list[dict]) -> str:
    keys: list[str] = []
    for m in metrics:
        keys += [k for k in m if k not in keys]
    head = "".join(f"<th>{html.escape(str(m.get('controller', '')))}</th>" for m in metrics)
    body = "".join(
        f"<tr><td>{html.escape(k)}</td>"
        + "".join(f"<td>{html.escape(fmt(m.get(k, '')))}</td>" for m in metrics)
        + "</tr>"
        for k in keys
        if k not in ("controller",)
    )
    return f"<table><tr><th>metric</th>{head}</tr>{body}</table>"


def write_report(directory: str | Path, sections: Sequence[str] = ()) -> Path:
    """Write ``report.html`` into a run, comparison or campaign directory and return its path;
    ``sections``: HTML the caller adds before the runs' metrics (a campaign's)."""
    d = Path(directory)
    if not d.is_dir():
        raise AvctlError(f"{d}: no such directory")
    runs = sorted(p.parent for p in d.glob("*/metrics.json")) if not (d / "metrics.json").exists() else [d]
    if not runs and not sections:
        raise AvctlError(f"{d}: neither a run (metrics.json), a comparison nor a campaign (campaign.parquet)")
    parts = [f"<h1>avctl report: {html.escape(d.name)}</h1>", *sections]
    if runs:
        metrics = [json.loads((r / "metrics.json").read_text()) for r in runs]
        parts.append("<h2>Metrics</h2>" + _metrics_table(metrics))
        figs = sorted({p for r in [d, *runs] for p in r.glob("*.png")})
        parts += [img_tag(p) for p in figs]
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}img{max-width:100%}"
    )
    out = d / "report.html"
    out.write_text(
        # An empty inline icon: the page is one file, and a browser asks for /favicon.ico otherwise.
        f"<!doctype html><html><head><meta charset='utf-8'><title>avctl report</title><link rel='icon' href='data:,'>"
        f"<style>{style}</style></head><body>{''.join(parts)}</body></html>"
    )
    return out
