"""avctl: coordinated PSO-PID longitudinal and LPV-MPC lateral control of automated cars.

Implements Kebbati et al., "Coordinated PSO-PID based longitudinal control with LPV-MPC based
lateral control for autonomous vehicles" (ECC 2022), around a nonlinear two-track vehicle plant.
"""

__version__ = "0.1.0"
