"""Tracking the plan: the sliding-mode (backstepping) law and the online tracker.

``law`` (pose error, the control law, command limits, inverse kinematics to wheel speeds) and
``tracking`` (one online step: gate the measurement, filter, replan when tracking fails,
command, or hold the machine on a fault).
"""

from planner.control.law import Command, CommandLimits, ControllerGains
from planner.control.tracking import TrackerConfig, TrackerOutput, TrackerState, step

__all__ = [
    "Command",
    "CommandLimits",
    "ControllerGains",
    "TrackerConfig",
    "TrackerOutput",
    "TrackerState",
    "step",
]
