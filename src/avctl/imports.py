"""Importing third-party modules without the modules they import but never use.

commonroad-drivability-checker's collision module imports ``matplotlib.pyplot`` and never calls it,
and its cost evaluator imports pyplot and commonroad-io's renderer for a debugging plot;
commonroad-route-planner's reference path planner imports its debugging plots (and with them
matplotlib and commonroad-io's renderer) for a branch avctl never takes. A second of a run that
draws nothing (``--no-figures``). :func:`without` puts stand-ins in their place while such a
module is imported and takes them away after, so that a later import of the real module (a figure)
gets the real one.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import types
from collections.abc import Iterator


class StandIn(types.ModuleType):
    """A module that is not there: each of its names is a function that draws nothing (the
    importers call them, if ever, to plot)."""

    def __getattr__(self, name: str) -> object:
        if name.startswith("__"):
            raise AttributeError(name)
        sub = sys.modules.get(f"{self.__name__}.{name}")  # ``import a.b as c`` of two stand-ins
        return sub if isinstance(sub, StandIn) else _nothing


def _nothing(*args: object, **kwargs: object) -> None:
    return None


@contextlib.contextmanager
def without(*names: str, before: tuple[str, ...] = ()) -> Iterator[None]:
    """Stand-ins for the modules ``names`` that are not imported yet, while the body imports what
    needs them only by name; ``before``: modules imported first, as themselves (the body's other
    imports, so that only the module meant sees a stand-in)."""
    for name in before:
        importlib.import_module(name)
    missing = [name for name in names if name not in sys.modules]
    for name in missing:
        sys.modules[name] = StandIn(name)
    try:
        yield
    finally:
        for name in missing:
            if isinstance(sys.modules.get(name), StandIn):
                del sys.modules[name]


PLOTS = ("matplotlib", "matplotlib.pyplot", "commonroad.visualization.mp_renderer")
"""What the drivability checker's modules import to plot, and never call in avctl's use."""
CHECKER_NEEDS = ("numpy", "shapely", "commonroad.geometry.shape", "commonroad.prediction.prediction",
                 "commonroad.scenario.obstacle", "commonroad.scenario.scenario", "commonroad_dc.pycrcc")  # fmt: skip
"""What they import beside: imported first, as themselves, so that only they see the stand-ins (the
cost evaluator's scipy.signal too: 0.4 s a run that loads a file and judges nothing does not pay)."""


def collision_checker() -> None:
    """Import commonroad-drivability-checker's collision modules without their plotting."""
    with without(*PLOTS, before=CHECKER_NEEDS):
        import commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch  # noqa: F401


def solution_checker() -> None:
    """Import its solution checker and cost evaluator (and the collision modules) without their plotting."""
    with without(*PLOTS, before=(*CHECKER_NEEDS, "scipy.signal")):
        import commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch  # noqa: F401
        import commonroad_dc.costs.evaluation  # noqa: F401
        import commonroad_dc.feasibility.feasibility_checker  # noqa: F401
        import commonroad_dc.feasibility.solution_checker  # noqa: F401
