"""Dense re-checks of a planned trajectory before it is executed: collisions between the
optimiser's samples, and every joint limit."""

from __future__ import annotations

import numpy as np

from planner.limits import JointLimits
from planner.world import PlanFailure, PlanningWorld


def sample_times(trajectory, max_joint_step: float) -> np.ndarray:
    """Times close enough that no joint moves more than max_joint_step between two."""
    coarse = np.linspace(trajectory.start_time(), trajectory.end_time(), 50)
    positions = trajectory.vector_values(coarse)
    travel = np.abs(np.diff(positions, axis=1)).max()
    count = int(np.ceil(49 * travel / max_joint_step)) + 2
    return np.linspace(trajectory.start_time(), trajectory.end_time(), max(count, 2))


def check_trajectory_collision_free(
    world: PlanningWorld, trajectory, max_joint_step: float = 0.01, clearance: float = 0.0
) -> PlanFailure | None:
    """The first sample where two geometries are closer than `clearance`, as a failure."""
    plant, context = world.plant, world.plant_context
    for t in sample_times(trajectory, max_joint_step):
        plant.SetPositions(context, trajectory.value(t).ravel())
        query_object = plant.get_geometry_query_input_port().Eval(context)
        for pair in query_object.ComputeSignedDistancePairwiseClosestPoints(clearance):
            if pair.distance < clearance:
                return PlanFailure(
                    "in_collision",
                    f"{world.geometry_name(pair.id_A)} and {world.geometry_name(pair.id_B)} "
                    f"{pair.distance * 100:.1f} cm apart at t = {t:.2f} s",
                )
    return None


def check_trajectory_limits(trajectory, limits: JointLimits, tolerance: float = 1e-6) -> PlanFailure | None:
    times = np.linspace(trajectory.start_time(), trajectory.end_time(), 200)
    q, v, a = (
        f.vector_values(times).T for f in (trajectory, trajectory.MakeDerivative(1), trajectory.MakeDerivative(2))
    )
    exceeded = (
        ("position", np.any((q < limits.position_lower - tolerance) | (q > limits.position_upper + tolerance), axis=1)),
        ("velocity", np.any(np.abs(v) > limits.velocity * (1 + 1e-3) + tolerance, axis=1)),
        ("acceleration", np.any(np.abs(a) > limits.acceleration * (1 + 1e-3) + tolerance, axis=1)),
    )
    # The first sample over any limit, and at it the first limit in the order above.
    first = min((int(np.argmax(over)) for _, over in exceeded if over.any()), default=None)
    if first is None:
        return None
    name = next(name for name, over in exceeded if over[first])
    return PlanFailure("solver_failed", f"{name} limit exceeded at t = {times[first]:.2f} s")
