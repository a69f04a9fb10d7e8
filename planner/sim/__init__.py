"""Simulation: the simulated machine, closed-loop runs of the tracker on it, gain tuning.

``plant`` (the true machine with slip and measurement noise), ``simulation`` (closed-loop runs,
scenarios, seeds and their summaries), ``tuning`` (a search over the control gains).
"""

from planner.sim.simulation import SimulationConfig, SimulationResult, simulate

__all__ = ["SimulationConfig", "SimulationResult", "simulate"]
