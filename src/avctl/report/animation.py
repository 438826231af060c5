"""An animated top view of a run (``avctl run ... --animate``): ``run.gif`` in the run directory.

The reference path, the car's footprint and its trail, the other road users' footprints (coloured by
kind), the goal region, and the latest plan (the chosen trajectory solid, its fan of candidates
faint; a fallback dashed red), at ``fps`` frames a second of simulated time (at most
``max_frames``; longer runs are sampled more sparsely), written with matplotlib's Pillow writer (no
external binaries). The view follows the car, 60 m wide; a legend (:mod:`avctl.report.legend`)
names what is drawn.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from avctl.report.legend import (
    CHOSEN_PLAN,
    FALLBACK_PLAN,
    GOAL_EDGE,
    GOAL_REGION,
    OUR_CAR,
    add_legend,
    goal_outlines,
    kind_colour,
)
from avctl.road.traffic import footprint
from avctl.sim.result import RunResult


def animate(result: RunResult, path: Path, fps: int = 10, max_frames: int = 300, view_m: float = 60.0) -> Path:
    """Write the run as an animated GIF at ``path``; returns it."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    tr = result.trace
    scenario = result.extras["scenario"]
    car = result.config["vehicle"]
    ahead = car["cg_to_front_axle_m"] + car["front_overhang_m"] - 0.5 * car["length_m"]
    t = tr.t_s.to_numpy()
    frames = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    if frames.size > max_frames:
        frames = np.linspace(0.0, t[-1], max_frames)
    idx = np.minimum(np.searchsorted(t, frames), len(t) - 1)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(scenario.path.x, scenario.path.y, color="0.6", lw=1, ls="--")
    if scenario.cones is not None:
        ax.plot(scenario.cones[:, 0], scenario.cones[:, 1], "^", color="tab:orange", ms=4)
    records = result.extras.get("plans") or []
    made = np.array([r.t_s for r in records])
    widest = max((len(r.candidates) for r in records), default=0)
    fan = [ax.plot([], [], color="0.35", alpha=0.15, lw=0.6)[0] for _ in range(widest)]
    (chosen,) = ax.plot([], [], color=CHOSEN_PLAN, lw=1.2)
    (trail,) = ax.plot([], [], color=OUR_CAR, lw=1.2)
    (body,) = ax.plot([], [], color=OUR_CAR, lw=2)
    others = [ax.plot([], [], color=kind_colour(u.kind), lw=1.5)[0] for u in scenario.traffic.users]
    goals = goal_outlines(scenario)
    for outline in goals:
        ax.fill(outline[:, 0], outline[:, 1], facecolor=GOAL_REGION, edgecolor=GOAL_EDGE, alpha=0.6, zorder=1)
    kinds = [u.kind for u in scenario.traffic.users]
    add_legend(ax, kinds, bool(records), bool(goals), any(r.note for r in records), path="its trail")
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    who = ", traffic simulated in SUMO" if result.metrics.get("traffic") == "sumo" else ""
    ax.set_title(f"{result.scenario}, {result.controller}: {result.status}{who}", fontsize=9)

    def draw(k: int):  # type: ignore[no-untyped-def]
        i = idx[k]
        x, y, psi = float(tr.x_m.iloc[i]), float(tr.y_m.iloc[i]), float(tr.psi_rad.iloc[i])
        trail.set_data(tr.x_m.iloc[: i + 1], tr.y_m.iloc[: i + 1])
        box = footprint(x + ahead * math.cos(psi), y + ahead * math.sin(psi), psi, car["length_m"], car["width_m"])
        body.set_data(box[:, 0], box[:, 1])
        for line, user in zip(others, scenario.traffic.users, strict=True):
            state = user.state(float(t[i]))
            if state is None:
                line.set_data([], [])
                continue
            c = footprint(state[0], state[1], state[2], user.length_m, user.width_m)
            line.set_data(c[:, 0], c[:, 1])
        if records:
            rec = records[max(int(np.searchsorted(made, t[i], side="right")) - 1, 0)]
            chosen.set_data(rec.x_m, rec.y_m)
            chosen.set_color(FALLBACK_PLAN if rec.note else CHOSEN_PLAN)
            chosen.set_linestyle("--" if rec.note else "-")
            for n, line in enumerate(fan):
                line.set_data(*(rec.candidates[n] if n < len(rec.candidates) else ([], [])))
        ax.set_xlim(x - view_m / 2, x + view_m / 2)
        ax.set_ylim(y - view_m / 2, y + view_m / 2)
        label.set_text(f"t = {t[i]:.1f} s, v = {tr.vx_mps.iloc[i]:.1f} m/s, e = {tr.lateral_error_m.iloc[i]:+.2f} m")
        return [trail, body, label, chosen, *fan, *others]

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
