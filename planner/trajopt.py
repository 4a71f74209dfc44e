"""One segment of motion: KinematicTrajectoryOptimization between two joint configurations,
with position, velocity and acceleration limits and a minimum distance to obstacles."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
from pydrake.planning import KinematicTrajectoryOptimization
from pydrake.solvers import SnoptSolver, Solve, SolverOptions
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.trajectories import BsplineTrajectory

from planner.collision import check_trajectory_collision_free
from planner.limits import JointLimits
from planner.world import PlanFailure, PlanningWorld


@dataclasses.dataclass
class SegmentOptions:
    num_control_points: int = 10
    spline_order: int = 4
    min_distance: float = 0.01
    influence_distance: float = 0.03
    num_collision_samples: int = 20
    min_duration: float = 0.2
    max_duration: float = 8.0
    duration_cost: float = 1.0
    path_length_cost: float = 1.0
    # SNOPT tolerances: 1e-3 optimality is plenty for a path that is re-checked densely.
    major_optimality_tolerance: float = 1e-3
    major_feasibility_tolerance: float = 1e-5
    # Solve first without the collision constraints and keep that trajectory when a dense
    # check (no joint moving more than free_space_check_step between samples) finds it at
    # least min_distance from every obstacle: a feasible point of the constrained problem
    # that costs no more than its optimum. Otherwise the constrained problem is solved.
    free_space_first: bool = True
    free_space_check_step: float = 0.01


def optimize_segment(
    world: PlanningWorld,
    q_start: np.ndarray,
    q_end: np.ndarray,
    limits: JointLimits,
    options: SegmentOptions = SegmentOptions(),
) -> tuple[BsplineTrajectory | None, PlanFailure | None]:
    """A time-parameterised B-spline from q_start to q_end, at rest at both ends."""
    n = world.plant.num_positions()
    q_start, q_end = np.asarray(q_start, dtype=float), np.asarray(q_end, dtype=float)
    for name, q in (("start", q_start), ("end", q_end)):
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            return None, PlanFailure("invalid_goal", f"segment {name} must be {n} finite numbers")
    if limits.num_positions != n:
        return None, PlanFailure("invalid_goal", f"limits are for {limits.num_positions} joints, plant has {n}")
    if np.any(q_start < limits.position_lower) or np.any(q_start > limits.position_upper) or np.any(
        q_end < limits.position_lower
    ) or np.any(q_end > limits.position_upper):
        return None, PlanFailure("unreachable", "segment end point outside joint limits")
    if options.num_control_points < options.spline_order:
        raise ValueError("num_control_points must be at least spline_order")

    # A straight line in joint space, at a duration the velocity limits allow.
    duration = np.clip(
        2.0 * np.max(np.abs(q_end - q_start) / limits.velocity), options.min_duration, options.max_duration
    )
    straight = BsplineTrajectory(
        BsplineBasis(options.spline_order, options.num_control_points, KnotVectorType.kClampedUniform, 0.0, duration),
        list(np.linspace(q_start, q_end, options.num_control_points)[:, :, None]),
    )
    with_collision = options.min_distance > 0 and options.num_collision_samples > 0
    free = None
    if with_collision and options.free_space_first:
        free, _ = _solve(world, q_start, q_end, limits, options, straight, False)
        if free is not None and check_trajectory_collision_free(
            world, free, options.free_space_check_step, options.min_distance
        ) is None:
            return free, None
    trajectory, result = _solve(world, q_start, q_end, limits, options, straight, with_collision)
    if trajectory is None and with_collision:
        # The straight guess can sit deep in an obstacle; the collision-free solve then starts
        # from the unconstrained optimum instead (the manipulation course's two-step recipe).
        if free is None:
            free, _ = _solve(world, q_start, q_end, limits, options, straight, False)
        if free is not None:
            trajectory, result = _solve(world, q_start, q_end, limits, options, free, True)
    if trajectory is None:
        return None, PlanFailure(
            "solver_failed", f"trajectory optimisation failed ({result.get_solution_result().name})"
        )
    return trajectory, None


def _solve(world, q_start, q_end, limits, options, initial_guess, with_collision):
    n = len(q_start)
    trajopt = KinematicTrajectoryOptimization(n, options.num_control_points, options.spline_order)
    program = trajopt.get_mutable_prog()
    trajopt.AddDurationCost(options.duration_cost)
    trajopt.AddPathLengthCost(options.path_length_cost)
    trajopt.AddPositionBounds(limits.position_lower, limits.position_upper)
    trajopt.AddVelocityBounds(-limits.velocity, limits.velocity)
    trajopt.AddAccelerationBounds(-limits.acceleration, limits.acceleration)
    trajopt.AddDurationConstraint(options.min_duration, options.max_duration)
    trajopt.AddPathPositionConstraint(q_start, q_start, 0.0)
    trajopt.AddPathPositionConstraint(q_end, q_end, 1.0)
    zeros = np.zeros(n)
    trajopt.AddPathVelocityConstraint(zeros, zeros, 0.0)
    trajopt.AddPathVelocityConstraint(zeros, zeros, 1.0)
    if with_collision:
        constraint = MinimumDistanceLowerBoundConstraint(
            world.plant, options.min_distance, world.plant_context, None,
            options.influence_distance,
        )
        # The end points are fixed (and were checked by IK): constrain the inside only.
        for s in np.linspace(0.0, 1.0, options.num_collision_samples + 2)[1:-1]:
            trajopt.AddPathPositionConstraint(constraint, s)
    trajopt.SetInitialGuess(initial_guess)
    result = Solve(program, solver_options=_solver_options(options))
    if not result.is_success():
        return None, result
    return trajopt.ReconstructTrajectory(result), result

def _solver_options(options: SegmentOptions) -> SolverOptions:
    solver_options = SolverOptions()
    solver_options.SetOption(SnoptSolver.id(), "Major optimality tolerance", options.major_optimality_tolerance)
    solver_options.SetOption(SnoptSolver.id(), "Major feasibility tolerance", options.major_feasibility_tolerance)
    return solver_options
