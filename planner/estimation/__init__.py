"""State estimation: the SVD-based unscented Kalman filter against track slip and UWB noise.

``ukf`` (the filter as pure functions, state in and state out, with a pluggable square root),
``model`` (the process and measurement model: pose and the two track slips), ``gating`` (the
physical and chi-square innovation gates every measurement passes before it is fused).
"""

from planner.estimation.gating import GateConfig, MeasurementCheck
from planner.estimation.ukf import UKFParams, UKFState, predict, update

__all__ = ["GateConfig", "MeasurementCheck", "UKFParams", "UKFState", "predict", "update"]
