"""Controllers, estimators and planners: PID, LPV-MPC, RLS, speed planner, the coordinator."""
