"""Joint limits the planner enforces, read from a plant and checked before Drake sees them
(infinite velocity bounds abort the process inside KinematicTrajectoryOptimization)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class JointLimits:
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self):
        arrays = (self.position_lower, self.position_upper, self.velocity, self.acceleration)
        sizes = {np.shape(a) for a in arrays}
        if len(sizes) != 1 or len(next(iter(sizes))) != 1:
            raise ValueError(f"joint limit vectors must be 1-D of one length, got {sizes}")
        for name, values in zip(("position_lower", "position_upper", "velocity", "acceleration"), arrays):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"joint limit '{name}' must be finite, got {values}")
        if np.any(self.velocity <= 0) or np.any(self.acceleration <= 0):
            raise ValueError("velocity and acceleration limits must be positive")
        if np.any(self.position_lower >= self.position_upper):
            raise ValueError("position lower limits must be below the upper ones")

    @property
    def num_positions(self) -> int:
        return len(self.velocity)

    def scaled(self, velocity_scale: float, acceleration_scale: float) -> "JointLimits":
        return dataclasses.replace(
            self,
            velocity=self.velocity * velocity_scale,
            acceleration=self.acceleration * acceleration_scale,
        )


def joint_limits_from_plant(plant, acceleration: np.ndarray) -> JointLimits:
    """Position and velocity limits of every position of `plant` (the planner's plant holds
    only the arm), with the given acceleration limits (URDFs carry none)."""
    return JointLimits(
        position_lower=np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        position_upper=np.asarray(plant.GetPositionUpperLimits(), dtype=float),
        velocity=np.asarray(plant.GetVelocityUpperLimits(), dtype=float),
        acceleration=np.asarray(acceleration, dtype=float),
    )
