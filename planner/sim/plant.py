"""The simulated machine: exact arc motion with random track slip, and a noisy UWB measurement.

Per step the true machine turns its wheels by the commanded angles [rad/step]; each track's slip
ratio is drawn from U[slip_low, slip_high], or held at one draw for the whole run
(``slip_mode="bias"``), or fixed (``"nominal"``). The UWB pose has Gaussian noise. The defaults
are the paper's Table 2 (U[0.1, 0.35]; sigma 3 cm on x and y, 1.5 deg on the heading), the same
constants the filter assumes (planner/estimation/model.py). Everything is seeded: the same seed
gives the same run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from planner.estimation import model as em
from planner.model._checks import in_range
from planner.model.errors import InvalidParameter
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import NOMINAL_SLIP, Slip, Vehicle, arc_step, forward_kinematics

SlipMode = Literal["random", "bias", "nominal"]


@dataclass(frozen=True)
class NoiseModel:
    """Process (slip) and measurement (UWB) noise of a simulated run."""

    slip_mode: SlipMode = "random"
    """"random": drawn every step; "bias": drawn once per run and held; "nominal": fixed."""
    slip_low: float = em.SLIP_LOW
    """Lower end of the uniform slip distribution [1]."""
    slip_high: float = em.SLIP_HIGH
    """Upper end of the uniform slip distribution [1]."""
    nominal_slip: float = NOMINAL_SLIP
    """Slip of both tracks when slip_mode is "nominal" [1]."""
    measurement_noise: bool = True
    """Whether the UWB pose is noisy."""
    position_sigma_m: float = em.UWB_POSITION_SIGMA_M
    heading_sigma_rad: float = em.UWB_HEADING_SIGMA_RAD

    def __post_init__(self) -> None:
        if self.slip_mode not in ("random", "bias", "nominal"):
            raise InvalidParameter("noise.slip_mode", f"unknown mode {self.slip_mode!r}")
        in_range("noise.slip_low", self.slip_low, 0.0, 0.95)
        in_range("noise.slip_high", self.slip_high, self.slip_low, 0.95)
        in_range("noise.nominal_slip", self.nominal_slip, 0.0, 0.95)
        in_range("noise.position_sigma_m", self.position_sigma_m, 0.0, 10.0)
        in_range("noise.heading_sigma_deg", self.heading_sigma_rad, 0.0, 1.0)


CLEAN = NoiseModel(slip_mode="nominal", measurement_noise=False)
"""No noise: nominal slip on both tracks, exact measurements."""


class Plant:
    """The true machine of one simulated run."""

    def __init__(self, pose: ArrayLike, vehicle: Vehicle, noise: NoiseModel, seed: int) -> None:
        self.pose: FloatArray = np.asarray(pose, dtype=float).copy()
        self.vehicle = vehicle
        self.noise = noise
        self._rng = np.random.default_rng(seed)
        self._bias = Slip(*self._draw()) if noise.slip_mode == "bias" else None
        self.last_slip = self.mean_slip

    def _draw(self) -> tuple[float, float]:
        lo, hi = self.noise.slip_low, self.noise.slip_high
        left, right = self._rng.uniform(lo, hi, size=2)
        return float(left), float(right)

    @property
    def mean_slip(self) -> Slip:
        """The slip a perfect estimator would converge to (the run's bias, or the mean)."""
        n = self.noise
        if n.slip_mode == "bias" and self._bias is not None:
            return self._bias
        if n.slip_mode == "nominal":
            return Slip(n.nominal_slip, n.nominal_slip)
        mid = (n.slip_low + n.slip_high) / 2.0
        return Slip(mid, mid)

    def step(self, wheel_left_rad_per_step: float, wheel_right_rad_per_step: float) -> FloatArray:
        """Drive one step; returns the true pose after it (x, y, theta)."""
        slip = Slip(*self._draw()) if self.noise.slip_mode == "random" else self.mean_slip
        self.last_slip = slip
        v, omega = forward_kinematics(
            wheel_left_rad_per_step, wheel_right_rad_per_step, self.vehicle, slip
        )
        self.pose = arc_step(self.pose, v, omega)
        self.pose[2] = float(wrap_angle(self.pose[2]))
        return self.pose.copy()

    def measure(self) -> FloatArray:
        """The UWB pose of the current true pose."""
        if not self.noise.measurement_noise:
            return self.pose.copy()
        n = self.noise
        noise = self._rng.normal(0.0, [n.position_sigma_m, n.position_sigma_m, n.heading_sigma_rad])
        z = self.pose + noise
        z[2] = float(wrap_angle(z[2]))
        return z
