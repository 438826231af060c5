"""Controllers and planners from outside avctl: a file, a module, or an installed package's entry point.

``run.controller`` (``--controller``) and ``run.planner`` (``--planner``) take, besides the
built-in names:

* ``path/to/file.py:Class``: a class in a Python file (relative to the working directory);
* ``package.module:Class``: a class in an importable module;
* ``NAME``: an entry point in the group ``avctl.controllers`` (``avctl.planners``) of an installed
  package, e.g. in its ``pyproject.toml``:
  ``[project.entry-points."avctl.controllers"] my-law = "my_pkg.law:MyLaw"``.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import zlib
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Literal

from avctl.errors import ConfigError

Kind = Literal["controller", "planner"]
ENTRY_POINT_GROUPS: dict[str, str] = {"controller": "avctl.controllers", "planner": "avctl.planners"}
ENTRY_POINT_GROUP = ENTRY_POINT_GROUPS["controller"]


def plugin_names(kind: Kind = "controller") -> list[str]:
    """What installed packages offer through the entry points of ``kind``'s group."""
    return sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUPS[kind]))


def is_plugin_spec(spec: str, kind: Kind = "controller") -> bool:
    """Whether ``spec`` names a plugin (``file.py:Class``, ``module:Class`` or an entry point)."""
    return ":" in spec or spec in plugin_names(kind)


def load_plugin(spec: str, kind: Kind = "controller") -> Any:
    """The class (or object) a plugin spec names; a ConfigError says what is wrong with it."""
    group = ENTRY_POINT_GROUPS[kind]
    where, sep, attr = spec.rpartition(":")
    if not sep:
        found = [ep for ep in entry_points(group=group) if ep.name == spec]
        if not found:
            raise ConfigError(
                f"{kind} {spec!r}: not a built-in, not FILE.py:CLASS or MODULE:CLASS, "
                f"and no installed entry point {group!r} of that name"
            )
        try:
            return found[0].load()
        except Exception as exc:
            raise ConfigError(f"{kind} {spec!r}: its entry point failed to load: {exc}") from exc
    if not where or not attr:
        raise ConfigError(f"{kind} {spec!r}: expected FILE.py:CLASS or MODULE:CLASS")
    module = _module_from_file(where, spec, kind) if where.endswith(".py") else _module(where, spec, kind)
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ConfigError(f"{kind} {spec!r}: {where} defines no {attr!r}") from None


def _module(name: str, spec: str, kind: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ConfigError(f"{kind} {spec!r}: cannot import {name}: {exc}") from exc


def _module_from_file(file: str, spec: str, kind: str) -> Any:
    path = Path(file)
    if not path.is_file():
        raise ConfigError(f"{kind} {spec!r}: no such file {file}")
    name = f"avctl_plugin_{path.stem}_{zlib.crc32(str(path.resolve()).encode()):08x}"
    if name in sys.modules:
        return sys.modules[name]
    loader_spec = importlib.util.spec_from_file_location(name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise ConfigError(f"{kind} {spec!r}: cannot load {file}")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        loader_spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise ConfigError(f"{kind} {spec!r}: {file} failed to load: {type(exc).__name__}: {exc}") from exc
    return module
