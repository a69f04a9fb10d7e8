"""Tracking the plan: the sliding-mode (backstepping) law and the online tracker.

``law`` (the pose in a frame, the control law, command limits, inverse kinematics to wheel
speeds), ``config`` (what a tracker is told: filter, replan and step policies, margins),
``state`` (what it stores between measurements and answers to one), ``belief`` (predict, gate
and fuse the measurement), ``replanning`` (when and how it plans again) and ``tracking`` (one
online step: gate the measurement, filter, replan when tracking fails, command, or hold the
machine on a fault).
"""

from planner.control.config import TrackerConfig
from planner.control.law import Command, CommandLimits, ControllerGains
from planner.control.state import TrackerOutput, TrackerState
from planner.control.tracking import step

__all__ = [
    "Command",
    "CommandLimits",
    "ControllerGains",
    "TrackerConfig",
    "TrackerOutput",
    "TrackerState",
    "step",
]
