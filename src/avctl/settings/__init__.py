"""The schema of a run's configuration: every section's frozen dataclass, documented field by
field (:mod:`avctl.settings.control`, the vehicle's and the road's from their own packages), and
:class:`~avctl.settings.run.RunConfig` that holds them, loaded from TOML with overrides
(:mod:`avctl.settings.run`). It sits below the packages that read it (control, planning, the
loop): none of them imports another's to know its settings."""
