"""The closed loop, its results and metrics."""
