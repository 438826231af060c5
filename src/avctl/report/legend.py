"""The top views' colours and their legend (``scenario.png`` and ``run.gif``): our car, the road
users by kind, the plans, the goal region, in one place so that both views say the same."""

from __future__ import annotations

from typing import Any

OUR_CAR = "tab:red"
CHOSEN_PLAN, FALLBACK_PLAN, CANDIDATES = "tab:orange", "tab:red", "0.35"
GOAL_REGION, GOAL_EDGE = "#f1b514", "#302404"
"""The goal region's face and edge (commonroad-io's planning problem colours, asked of its renderer)."""
KINDS = {
    "car": "tab:blue", "truck": "tab:cyan", "bus": "tab:cyan", "motorcycle": "tab:purple",
    "bicycle": "tab:green", "pedestrian": "tab:pink", "parkedVehicle": "tab:brown",
}  # fmt: skip
"""A road user's outline colour by its CommonRoad kind; any other kind is grey."""
OTHER_KIND = "tab:gray"
NAMES = {"parkedVehicle": "parked vehicle"}


def kind_colour(kind: str) -> str:
    return KINDS.get(kind, OTHER_KIND)


def add_legend(ax: Any, kinds: list[str], plans: bool, goal: bool, fallback: bool, path: str = "",
               path_colour: str = OUR_CAR) -> None:  # fmt: skip
    """A legend on ``ax`` of what the top view shows: our car (and ``path``, how its path is drawn,
    in ``path_colour``), the road users of ``kinds``, the plans (and a fallback when one was drawn),
    the goal region."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Any] = [Line2D([], [], color=OUR_CAR, lw=2, label="our car")]
    if path:
        handles.append(Line2D([], [], color=path_colour, lw=1.2, marker=".", label=path))
    for kind in dict.fromkeys(kinds):
        handles.append(Line2D([], [], color=kind_colour(kind), lw=1.5, label=NAMES.get(kind, kind)))
    if plans:
        handles += [Line2D([], [], color=CHOSEN_PLAN, lw=1.2, label="chosen plan"),
                    Line2D([], [], color=CANDIDATES, alpha=0.5, lw=0.8, label="candidates")]  # fmt: skip
    if fallback:
        handles.append(Line2D([], [], color=FALLBACK_PLAN, ls="--", lw=1.2, label="fallback plan"))
    if goal:
        handles.append(Patch(facecolor=GOAL_REGION, edgecolor=GOAL_EDGE, alpha=0.6, label="goal region"))
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85).set_zorder(40)


def goal_outlines(scenario: Any) -> list[Any]:
    """The outlines (N x 2 arrays [m]) of a CommonRoad scenario's goal region (its states' shapes),
    or none (a scenario of another kind, a goal of time or speed alone)."""
    import numpy as np

    if scenario.source is None:
        return []
    _, problems, pid = scenario.source
    out = []
    for state in problems.find_planning_problem_by_id(pid).goal.state_list:
        position = getattr(state, "position", None)
        for shape in getattr(position, "shapes", [position]) if position is not None else []:
            polygon = getattr(shape, "shapely_object", None)
            if polygon is not None and hasattr(polygon, "exterior"):
                out.append(np.asarray(polygon.exterior.coords))
    return out
