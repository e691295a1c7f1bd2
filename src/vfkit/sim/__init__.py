"""Simulation: simulated operators, the fixed-step teleoperation loop, trial metrics."""
