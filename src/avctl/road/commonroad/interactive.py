"""The CommonRoad competition's interactive scenarios: one folder each, run as shipped.

A folder that holds a ``*.sumo.cfg`` and a ``*.cr.xml`` is one interactive scenario (``avctl run
FOLDER``). The ``.cr.xml`` gives the road, the planning problem and the road users at the start;
SUMO simulates the traffic from the folder's own network, routes and settings, reacting to our car
(:class:`avctl.traffic.sumo.FolderTraffic`). What is read of the folder, and from where:

* **The network, routes and additional files**: the ``.sumo.cfg``'s ``<input>``, relative to it.
  Its ``<processing>`` and ``<time>`` options are kept; its report and output options are not (an
  output file would be written into the folder, which may be read-only).
* **The presimulation** (SUMO's steps before the planning problem's time 0), the random seed, the
  sublane width and the protection margin (SUMO's vehicles that the presimulation left on our car's
  start, or within the margin ahead of or behind it, are taken out as it enters):
  ``simulation_config.p``, a pickle of the older ``sumocr`` package's settings. Loading a pickle runs
  code: :func:`read_simulation_config` maps the classes such files name (sumocr's and
  commonroad-io's, numpy numbers, sets) to plain data, never importing or calling them, and refuses
  any other. Without the file: no presimulation, the run's seed.
* **The benchmark**: the competition's, KS1:TR1 (``interactive_overrides``), unless the user sets
  ``commonroad.benchmark`` or the vehicle and cost themselves.
"""

from __future__ import annotations

import json
import pickle
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from avctl.errors import ScenarioError

BENCHMARK = "KS1:TR1"
"""The competition's benchmark for its interactive scenarios."""

PROTECTION_MARGIN_M = 2.0
"""sumocr's default gap kept clear around our car where it enters the simulation [m]."""

KEPT_SECTIONS = ("input", "time", "processing")
"""The ``.sumo.cfg`` sections passed on to SUMO (not ``report`` or ``output``)."""


class _Plain:
    """A class of :data:`DATA_NAMESPACES` as plain data: its constructor's arguments and its state."""

    def __init__(self, *args: Any) -> None:
        self.args = args
        self.state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def data(self) -> Any:
        if isinstance(self.state, dict):
            return {k: _plain(v) for k, v in self.state.items()}
        return _plain(self.args[0]) if len(self.args) == 1 else [_plain(a) for a in self.args]


def _plain(value: Any) -> Any:
    if isinstance(value, _Plain):
        return value.data()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


DATA_NAMESPACES = ("sumocr.", "commonroad.")
"""Packages whose classes a settings pickle may name (the competition's: sumocr's ``DefaultConfig``,
commonroad-io's ``Interval`` and ``ObstacleType``; a newer sumocr's): read as plain data, never
imported nor called."""

SAFE_BUILTINS = {("builtins", "set"): set, ("builtins", "frozenset"): frozenset,
                 ("__builtin__", "set"): set, ("__builtin__", "frozenset"): frozenset}  # fmt: skip
"""Containers an older protocol pickles by name: the real ones (they run nothing of the file)."""

NUMPY_SCALAR = (("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"))
NUMPY_DTYPE = ("numpy", "dtype")


class _Dtype(_Plain):
    """A pickled numpy dtype, as plain data: its type code and byte order."""

    def numpy(self) -> Any:
        import re

        import numpy as np

        code = str(self.args[0]) if self.args else ""
        order = self.state[1] if isinstance(self.state, tuple) and len(self.state) > 1 else "="
        if not re.fullmatch(r"[biuf]\d{1,2}|\?", code) or order not in ("<", ">", "=", "|"):
            raise pickle.UnpicklingError(f"it holds a numpy value of type {code!r}: settings hold numbers only")
        return np.dtype((order if order != "|" else "=") + code)


def _numpy_scalar(dtype: Any, data: bytes) -> Any:
    """A numpy number of the settings as the Python number it holds (decoded from its bytes)."""
    import numpy as np

    if not isinstance(dtype, _Dtype) or not isinstance(data, bytes):
        raise pickle.UnpicklingError("it holds a numpy value that is not a number")
    return np.frombuffer(data, dtype=dtype.numpy(), count=1)[0].item()


class _Restricted(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module.startswith(DATA_NAMESPACES):
            return _Plain
        if (module, name) in SAFE_BUILTINS:
            return SAFE_BUILTINS[(module, name)]
        if (module, name) in NUMPY_SCALAR:
            return _numpy_scalar
        if (module, name) == NUMPY_DTYPE:
            return _Dtype
        raise pickle.UnpicklingError(f"it names the class {module}.{name}, which a simulation's settings never hold")


def read_simulation_config(path: str | Path) -> dict[str, Any]:
    """A ``simulation_config.p`` as a plain dict (see the module doc); a pickle that names a class
    outside :data:`DATA_NAMESPACES`, other than numpy's numbers and the sets, is refused with
    :class:`ScenarioError`."""
    try:
        with open(path, "rb") as f:
            obj = _Restricted(f).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as exc:
        raise ScenarioError(f"{path}: not read as a simulation's settings: {exc}") from None
    data = _plain(obj)
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: not read as a simulation's settings: it holds no settings")
    return data


@dataclass(frozen=True)
class InteractiveFolder:
    """One competition folder: its files, and the SUMO options and settings they give."""

    folder: Path
    scenario_file: Path
    sumo_cfg: Path
    options: tuple[str, ...]
    """SUMO's command-line options from the ``.sumo.cfg`` (paths absolute)."""
    route_files: tuple[Path, ...]
    additional_files: tuple[Path, ...]
    presimulation_steps: int
    seed: int | None
    """SUMO's random seed from the settings (None: the run's)."""
    lateral_resolution_m: float = 0.0
    """SUMO's sublane width from the settings [m] (0: none, or the ``.sumo.cfg``'s)."""
    protection_margin_m: float = PROTECTION_MARGIN_M
    """The gap kept clear ahead of and behind our car where it enters SUMO [m] (the settings')."""

    def fingerprint_files(self) -> list[Path]:
        """The files a run of the folder depends on."""
        return sorted(f for f in self.folder.iterdir() if f.is_file())


def is_interactive(path: str | Path) -> bool:
    """Whether ``path`` is a competition folder: it holds a ``*.sumo.cfg`` and a ``*.cr.xml``."""
    p = Path(path)
    return p.is_dir() and any(p.glob("*.sumo.cfg")) and any(p.glob("*.cr.xml"))


def interactive_folder(path: str | Path) -> InteractiveFolder:
    """The folder's files and settings; a missing or unreadable one is a one-line
    :class:`ScenarioError` that names it."""
    folder = Path(path)
    cfgs, scenarios = sorted(folder.glob("*.sumo.cfg")), sorted(folder.glob("*.cr.xml"))
    if len(cfgs) != 1 or len(scenarios) != 1:
        raise ScenarioError(f"{folder}: an interactive folder holds one *.sumo.cfg and one *.cr.xml "
                            f"(found {len(cfgs)} and {len(scenarios)})")  # fmt: skip
    options, files = _sumo_options(cfgs[0])
    if "net-file" not in files:
        raise ScenarioError(f"{cfgs[0]}: names no net-file")
    settings = folder / "simulation_config.p"
    sim = read_simulation_config(settings) if settings.is_file() else {}
    presim = sim.get("presimulation_steps", 0)
    seed = sim.get("random_seed")
    return InteractiveFolder(
        folder, scenarios[0], cfgs[0], options, tuple(files.get("route-files", ())),
        tuple(files.get("additional-files", ())), int(presim) if isinstance(presim, int | float) else 0,
        int(seed) if isinstance(seed, int) else None, _number(sim.get("lateral_resolution")),
        _number(sim.get("protection_margin", PROTECTION_MARGIN_M)),
    )  # fmt: skip


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else 0.0


def _sumo_options(cfg: Path) -> tuple[tuple[str, ...], dict[str, list[Path]]]:
    """The ``.sumo.cfg``'s options of :data:`KEPT_SECTIONS` as SUMO's command line, and its input
    files by option, each checked to exist."""
    try:
        root = ET.parse(cfg).getroot()
    except ET.ParseError as exc:
        raise ScenarioError(f"{cfg}: not a SUMO configuration ({exc})") from None
    options: list[str] = []
    files: dict[str, list[Path]] = {}
    for section in root:
        if _local(section.tag) not in KEPT_SECTIONS:
            continue
        for opt in section:
            name, value = _local(opt.tag), opt.get("value", "")
            if name.endswith("-output") or name.endswith("output-file"):
                continue
            if name.endswith("-files") or name.endswith("-file"):
                paths = [cfg.parent / v.strip() for v in value.split(",") if v.strip()]
                for p in paths:
                    if not p.is_file():
                        raise ScenarioError(f"{cfg}: its {name} {p.name} is missing")
                files[name] = paths
                value = ",".join(str(p.resolve()) for p in paths)
            options += [f"--{name}", value]
    return tuple(options), files


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def scenario_in(folder: str | Path) -> Path:
    """The ``.cr.xml`` of a competition folder (the first, should it hold several: reading the
    folder says so)."""
    found = sorted(Path(folder).glob("*.cr.xml"))
    if not found:
        raise ScenarioError(f"{folder}: no *.cr.xml in this folder")
    return found[0]


def folder_of(scenario_file: str | Path) -> Path | None:
    """The competition folder a scenario file is the ``.cr.xml`` of, or None."""
    p = Path(scenario_file)
    return p.parent if p.name.endswith(".cr.xml") and is_interactive(p.parent) else None


def interactive_overrides(folder: str | Path, user_overrides: list[str] | tuple[str, ...] = ()) -> list[str]:
    """The overrides a folder runs with: its own (SUMO's traffic from the folder, the competition's
    benchmark unless the user names the vehicle, model, cost or benchmark), then the user's."""
    out = ["traffic.mode=sumo", f"traffic.sumo_folder={json.dumps(str(Path(folder).resolve()))}"]
    declared = ("commonroad.benchmark", "commonroad.vehicle_type", "commonroad.vehicle_model",
                "commonroad.cost_function")  # fmt: skip
    if not any(o.split("=", 1)[0].strip() in declared for o in user_overrides):
        out.append(f"commonroad.benchmark={BENCHMARK}")
    return [*out, *user_overrides]


KINDS = {"passenger": "car", "private": "car", "taxi": "taxi", "truck": "truck", "trailer": "truck",
         "delivery": "truck", "bus": "bus", "coach": "bus", "motorcycle": "motorcycle", "moped": "motorcycle",
         "bicycle": "bicycle", "pedestrian": "pedestrian", "emergency": "priorityVehicle",
         "authority": "priorityVehicle"}  # fmt: skip
"""SUMO's vehicle classes -> CommonRoad's obstacle types."""

SUMO_DEFAULT_SIZE = {"vehicle": (5.0, 1.8), "person": (0.215, 0.478)}
"""SUMO's default vehicle and pedestrian footprints [m] (length, width)."""


@dataclass(frozen=True)
class RouteUser:
    """A road user a folder's routes insert: SUMO's id, its kind and footprint [m]."""

    sumo_id: str
    person: bool
    kind: str
    length_m: float
    width_m: float


def route_users(folder: InteractiveFolder) -> list[RouteUser]:
    """Every vehicle and pedestrian the folder's route files insert, with its type's footprint
    (a type distribution: its largest member's). Flows (vehicles SUMO numbers as it goes) are
    refused with a one-line :class:`ScenarioError`."""
    types: dict[str, tuple[str, float, float]] = {}
    users: list[tuple[str, bool, str | None]] = []
    for f in (*folder.additional_files, *folder.route_files):
        try:
            root = ET.parse(f).getroot()
        except ET.ParseError as exc:
            raise ScenarioError(f"{f}: not a SUMO route file ({exc})") from None
        for el in root.iter():
            tag = _local(el.tag)
            if tag == "vType":
                types[el.get("id", "")] = _vtype(el)
            elif tag == "vTypeDistribution":
                members = [_vtype(t) for t in el if _local(t.tag) == "vType"]
                for t in el:
                    if _local(t.tag) == "vType":
                        types[t.get("id", "")] = _vtype(t)
                if members:
                    types[el.get("id", "")] = max(members, key=lambda m: m[1] * m[2])
            elif tag in ("flow", "personFlow"):
                why = f"its {tag} {el.get('id')!r} is not supported (give each vehicle as <vehicle>)"
                raise ScenarioError(f"{f}: {why}")
            elif tag in ("vehicle", "trip", "person"):
                users.append((el.get("id", ""), tag == "person", el.get("type")))
    out = []
    for sid, person, vtype in users:
        default = ("pedestrian", *SUMO_DEFAULT_SIZE["person"]) if person else ("car", *SUMO_DEFAULT_SIZE["vehicle"])
        kind, length, width = types.get(vtype or "", default)
        out.append(RouteUser(sid, person, "pedestrian" if person else kind, length, width))
    return out


def _vtype(el: ET.Element) -> tuple[str, float, float]:
    vclass = el.get("vClass", "passenger")
    length, width = SUMO_DEFAULT_SIZE["person" if vclass == "pedestrian" else "vehicle"]
    return KINDS.get(vclass, "car"), float(el.get("length", length)), float(el.get("width", width))
