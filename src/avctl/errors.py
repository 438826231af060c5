"""Exceptions for user-facing errors.

A user's mistake (bad config, bad scenario, infeasible setting) is an :class:`AvctlError`; the CLI
prints it on one line and exits with code 2. Numerical failures *inside* a run are recorded in the
run's result instead of being raised out of it (see :mod:`avctl.sim.loop`).
"""


class AvctlError(Exception):
    """Base of every error that `avctl` reports to a user as their input's fault."""


class ConfigError(AvctlError):
    """A configuration file or override is malformed, incomplete or out of range."""


class ScenarioError(AvctlError):
    """A scenario, path or speed profile cannot be used."""


class SolverError(AvctlError):
    """An optimisation problem is malformed or infeasible by construction."""


class DivergenceError(AvctlError):
    """The plant's state became non-finite; carries the time and the last finite state."""

    def __init__(self, message: str, t: float, state: "object | None" = None) -> None:
        super().__init__(message)
        self.t = t
        self.state = state
