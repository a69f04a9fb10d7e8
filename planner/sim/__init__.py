"""Simulation: the simulated machine, closed-loop runs of the tracker on it, gain tuning.

``plant`` (the true machine with slip and measurement noise), ``simulation`` (closed-loop runs,
their metrics, seeds and summaries), ``scenarios`` (the paper's named scenarios and their
parameters, as data), ``tuning`` (a search over the control gains).
"""

from planner.sim.simulation import SimulationConfig, SimulationResult, simulate

__all__ = ["SimulationConfig", "SimulationResult", "simulate"]
