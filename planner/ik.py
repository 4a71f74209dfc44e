"""Collision-aware inverse kinematics for the grasp-centre frame."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from planner.world import PlanFailure, PlanningWorld


@dataclasses.dataclass
class IkOptions:
    position_tolerance: float = 1e-3
    orientation_tolerance: float = 1e-3
    min_distance: float = 0.01
    influence_distance: float = 0.03
    # Weight of staying near the seed: keeps consecutive solutions on one IK branch.
    seed_cost_weight: float = 1.0
    # Solve first without the minimum-distance constraint and keep that solution when it is
    # clear of every obstacle by min_distance anyway: a feasible point of the constrained
    # problem, found without the distance queries of every solver iteration (most waypoints
    # lie in free space). Otherwise the constrained problem is solved from the same seed.
    free_space_first: bool = True


def solve_ik(
    world: PlanningWorld,
    X_WG_desired: RigidTransform,
    q_seed: np.ndarray,
    options: IkOptions = IkOptions(),
    free_yaw: bool = False,
    check_collision: bool = True,
    extra_seeds: tuple[np.ndarray, ...] = (),
) -> tuple[np.ndarray | None, PlanFailure | None]:
    """Joint positions putting the grasp centre at X_WG_desired (its z axis only, with
    `free_yaw`), at least options.min_distance from every obstacle.

    The solution stays near q_seed; `extra_seeds` are tried in turn when SNOPT finds no
    solution from it (a local failure, common when the target is far from the seed).
    """
    plant = world.plant
    seeds = [np.asarray(q, dtype=float) for q in (q_seed, *extra_seeds)]
    for q in seeds:
        if q.shape != (plant.num_positions(),) or not np.all(np.isfinite(q)):
            return None, PlanFailure("invalid_goal", f"IK seed must be {plant.num_positions()} finite numbers")
    if not np.all(np.isfinite(X_WG_desired.GetAsMatrix4())):
        return None, PlanFailure("invalid_goal", "target pose is not finite")
    p_WG = X_WG_desired.translation()
    free_space_first = check_collision and options.free_space_first
    reachable = False  # an unconstrained solution exists from some seed (free space first)
    for q in seeds:
        if free_space_first:
            free = _solve_from_seed(world, X_WG_desired, q, options, free_yaw, False)
            if free is not None:
                reachable = True
                if world.clearance(free, options.influence_distance) >= options.min_distance:
                    return free, None
        solution = _solve_from_seed(world, X_WG_desired, q, options, free_yaw, check_collision)
        if solution is not None:
            return solution, None
    # Why it failed: in collision if the target is reachable without the distance constraint
    # (known already when the free-space solves ran).
    if check_collision and (reachable if free_space_first else any(
        _solve_from_seed(world, X_WG_desired, q, options, free_yaw, False) is not None for q in seeds
    )):
        return None, PlanFailure("in_collision", f"no collision-free IK solution for target {np.round(p_WG, 3)}")
    return None, PlanFailure("unreachable", f"no IK solution for target {np.round(p_WG, 3)}")


def _solve_from_seed(world, X_WG_desired, q_seed, options, free_yaw, check_collision):
    plant = world.plant
    ik = InverseKinematics(plant, world.plant_context, with_joint_limits=True)
    p_WG = X_WG_desired.translation()
    tolerance = np.full(3, options.position_tolerance)
    ik.AddPositionConstraint(
        world.tcp_frame, np.zeros(3), plant.world_frame(), p_WG - tolerance, p_WG + tolerance
    )
    if free_yaw:
        ik.AddAngleBetweenVectorsConstraint(
            plant.world_frame(), X_WG_desired.rotation().col(2), world.tcp_frame, [0.0, 0.0, 1.0],
            0.0, options.orientation_tolerance,
        )
    else:
        ik.AddOrientationConstraint(
            plant.world_frame(), X_WG_desired.rotation(), world.tcp_frame,
            RigidTransform().rotation(), options.orientation_tolerance,
        )
    if check_collision:
        ik.AddMinimumDistanceLowerBoundConstraint(options.min_distance, options.influence_distance)
    program = ik.get_mutable_prog()
    program.AddQuadraticErrorCost(
        options.seed_cost_weight * np.eye(len(q_seed)), q_seed, ik.q()
    )
    program.SetInitialGuess(ik.q(), q_seed)
    result = Solve(program)
    return result.GetSolution(ik.q()) if result.is_success() else None
