"""Campaigns: Monte Carlo and sweeps over any setting, on a local pool or a Dask cluster."""
