"""Reading a CommonRoad file (commonroad-io; its console messages to the ``avctl.commonroad`` log),
its planning problems' initial states, and the states a solution or a goal test is written in.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from avctl.errors import ConfigError, ScenarioError
from avctl.road.scenario import StartState

LOG = logging.getLogger("avctl.commonroad")


@contextlib.contextmanager
def quietly() -> Iterator[None]:
    """commonroad-io prints and warns about old formats; keep that off the console, in the log."""
    out = io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out):
        warnings.simplefilter("always")
        yield
    for line in out.getvalue().splitlines():
        if line.strip():
            LOG.info(line)
    for w in caught:
        LOG.info("%s: %s", w.category.__name__, w.message)


_PARSED: dict[str, Any] = {}
"""Files read within :func:`read_once`: path -> (its (mtime, size), what the reader returned)."""
_READ_ONCE = [0]


@contextlib.contextmanager
def read_once() -> Iterator[None]:
    """Within it, a file is parsed once however often it is opened (a run's planning problems, its
    scenario, its verdict: parsing is most of a file's loading); the parsed objects are shared, and
    nothing avctl does changes them (SUMO's traffic is written into a copy)."""
    _READ_ONCE[0] += 1
    try:
        yield
    finally:
        _READ_ONCE[0] -= 1
        if not _READ_ONCE[0]:
            _PARSED.clear()


def open_scenario(path: FsPath):  # type: ignore[no-untyped-def]
    """The file's (scenario, planning problem set); parsed once within :func:`read_once`."""
    if not _READ_ONCE[0]:
        return _parse(path)
    key = str(path.resolve())
    stat = path.stat() if path.is_file() else None
    stamp = None if stat is None else (stat.st_mtime_ns, stat.st_size)
    if key not in _PARSED or _PARSED[key][0] != stamp:
        _PARSED[key] = (stamp, _parse(path))
    return _PARSED[key][1]


def _parse(path: FsPath):  # type: ignore[no-untyped-def]
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise ConfigError("CommonRoad scenario files need commonroad-io: pip install 'avctl[commonroad]'") from None
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file")
    try:
        with quietly():
            return CommonRoadFileReader(str(path)).open()
    except Exception as exc:  # noqa: BLE001 - the reader raises many kinds for a bad file
        repaired = _unique_incoming_ids(path) if "is already used" in str(exc) else None
        if repaired is not None:
            with quietly(), tempfile.TemporaryDirectory(prefix="avctl-cr-") as tmp:
                fixed = FsPath(tmp) / path.name
                fixed.write_bytes(repaired)
                LOG.info("%s: its intersections' incoming ids renumbered to be unique (%s)", path, exc)
                with contextlib.suppress(Exception):
                    return CommonRoadFileReader(str(fixed)).open()
        raise ScenarioError(f"{path}: not a readable CommonRoad file ({type(exc).__name__}: {exc})") from None


def _unique_incoming_ids(path: FsPath) -> bytes | None:
    """The file with each intersection's incoming ids made unique in the file (files of the 2020a
    format number them per intersection, 0, 1, ...; commonroad-io wants every id unique), their
    ``isLeftOf`` references renumbered with them; None if it has no such clash."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    numbered = [el for el in root.iter() if el.get("id", "").lstrip("-").isdigit()]
    fresh, changed = max((int(el.get("id", "")) for el in numbered), default=0) + 1, False
    seen = {int(el.get("id", "")) for el in numbered if el.tag != "incoming"}
    for section in root.iter("intersection"):
        renamed: dict[str, str] = {}
        for incoming in section.iter("incoming"):
            old = incoming.get("id", "")
            if old.lstrip("-").isdigit() and int(old) in seen:
                renamed[old], fresh, changed = str(fresh), fresh + 1, True
                incoming.set("id", renamed[old])
            seen.add(int(incoming.get("id", "0")))
        for ref in section.iter("isLeftOf"):
            ref.set("ref", renamed.get(ref.get("ref", ""), ref.get("ref", "")))
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) if changed else None


def start_state_of(file: FsPath, init: Any) -> StartState:
    try:
        position = np.asarray(init.position, dtype=float).reshape(2)
        heading, speed = float(init.orientation), float(init.velocity)
    except (AttributeError, TypeError, ValueError):
        raise ScenarioError(f"{file}: the initial state needs an exact position, orientation and velocity") from None
    if not (np.all(np.isfinite(position)) and math.isfinite(heading) and math.isfinite(speed)):
        raise ScenarioError(f"{file}: the initial state has non-finite values")
    return StartState(
        float(position[0]),
        float(position[1]),
        heading,
        max(speed, 0.0),
        float(getattr(init, "yaw_rate", 0.0) or 0.0),
        float(getattr(init, "slip_angle", 0.0) or 0.0),
    )


def exact_value(value: Any, default: float = 0.0) -> float:
    """A state attribute as a number: an interval's middle, or ``default`` when absent."""
    if value is None:
        return default
    if hasattr(value, "start") and hasattr(value, "end"):
        return 0.5 * (float(value.start) + float(value.end))
    return float(value)


def xy_of(position: Any) -> tuple[float, float]:
    """A state's position: the point, or the centre of an uncertain position's (first) shape."""
    shape = getattr(position, "shapes", [position])[0]
    centre = getattr(shape, "center", shape)
    return float(centre[0]), float(centre[1])


def planning_problem_ids(file: str | FsPath) -> list[int]:
    """The ids of a CommonRoad file's planning problems, in order (each is one run)."""
    _, problems = open_scenario(FsPath(file))
    return sorted(problems.planning_problem_dict)


def solution_state(
    k: int, x: float, y: float, psi: float, v: float, steering_rad: float = 0.0, yaw_rate: float = 0.0,
    slip: float = 0.0, model: str = "ST",
) -> Any:  # fmt: skip
    """The car's state at the scenario's time step ``k`` as the solution writes it and the goal
    judges it: by default a state of CommonRoad's single-track model (ST, the dynamic bicycle: its
    reference point the centre of gravity), position [m], heading [rad], speed [m/s], road-wheel
    angle [rad], yaw rate [rad/s] and side slip [rad]; with ``model="KS"`` one of the kinematic
    model (position, orientation, speed and ``steering_rad``): the checker reads its rear axle
    ``b`` behind the position along the orientation, so a slipping car's motion is first turned
    into the kinematic model's (:func:`avctl.report.commonroad_output.kinematic_states`)."""
    from commonroad.scenario.state import KSState, STState

    if model == "KS":
        return KSState(position=np.array([x, y]), steering_angle=steering_rad, velocity=v, orientation=psi,
                       time_step=int(k))  # fmt: skip
    return STState(
        position=np.array([x, y]), steering_angle=steering_rad, velocity=v, orientation=psi, yaw_rate=yaw_rate,
        slip_angle=slip, time_step=int(k),
    )  # fmt: skip
