"""Paths, scenarios, wind and road profiles, and the built-in scenario library."""
