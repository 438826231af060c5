"""Offline tuning: the improved PSO (eq. 17-19), a standard PSO, and the PID speed objective."""
