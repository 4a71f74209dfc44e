"""The pick-and-place plan: IK for pregrasp, grasp, lift, pre-place, place and retreat,
then one optimised, densely re-checked trajectory per segment."""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform

from planner.collision import check_trajectory_collision_free, check_trajectory_limits
from planner.grasp import (
    grasp_pose,
    grasp_yaw_candidates,
    gripper_yaw,
    offset_up,
    top_down_rotation,
)
from planner.ik import IkOptions, solve_ik
from planner.limits import JointLimits
from planner.trajopt import SegmentOptions, optimize_segment
from planner.world import PlanFailure, PlanningWorld


@dataclasses.dataclass
class PickPlaceRequest:
    q_start: np.ndarray
    X_WO: RigidTransform  # the object to move, frame at its centre, upright
    object_height: float
    object_yaw: float
    goal_W: np.ndarray  # the place target: centre of the target bin's top (rim plane)
    # Grasps (X_WG) to try in turn, e.g. chosen from the object's points; by default, the box's
    # face pairs from object_yaw.
    grasps: list[RigidTransform] | None = None


@dataclasses.dataclass
class PickPlaceOptions:
    pregrasp_height: float = 0.10
    lift_height: float = 0.12
    preplace_height: float = 0.10
    retreat_height: float = 0.10
    # The held object's bottom is released this far above the goal (rim) plane.
    release_clearance: float = 0.025
    dense_check_clearance: float = 0.002
    dense_check_joint_step: float = 0.01
    ik: IkOptions = dataclasses.field(default_factory=IkOptions)
    transfer: SegmentOptions = dataclasses.field(default_factory=SegmentOptions)
    # Straight, short moves (descend, lift, lower, retreat) need few control points and
    # samples; the dense re-check still covers every instant. Measured on 12 scenes: median
    # IK + optimisation 0.28 s, against 0.45 s with 6 points and 8 samples.
    short: SegmentOptions = dataclasses.field(
        default_factory=lambda: SegmentOptions(num_control_points=5, num_collision_samples=5)
    )


@dataclasses.dataclass
class Segment:
    name: str
    trajectory: object  # BsplineTrajectory of the arm's positions, starting at time 0
    world: str  # "approach" (object on the table) or "carry" (object in the hand)
    gripper_after: str | None = None  # "close" or "open" once the segment ends


@dataclasses.dataclass
class PickPlacePlan:
    segments: list[Segment]
    waypoints: dict[str, np.ndarray]
    X_GO: RigidTransform | None
    failure: PlanFailure | None
    timings_s: dict[str, float]

    @property
    def success(self) -> bool:
        return self.failure is None


def plan_pick_and_place(
    approach_world: PlanningWorld,
    make_carry_world: Callable[[RigidTransform], PlanningWorld],
    request: PickPlaceRequest,
    limits: JointLimits,
    options: PickPlaceOptions = PickPlaceOptions(),
) -> PickPlacePlan:
    """`make_carry_world(X_GO)` gives a world with the object welded in the hand at X_GO."""
    timings = {"ik": 0.0, "trajopt": 0.0, "check": 0.0, "carry_world": 0.0}
    waypoints: dict[str, np.ndarray] = {}

    def failed(failure: PlanFailure, X_GO=None) -> PickPlacePlan:
        return PickPlacePlan([], waypoints, X_GO, failure, timings)

    goal_W = np.asarray(request.goal_W, dtype=float)
    if goal_W.shape != (3,) or not np.all(np.isfinite(goal_W)):
        return failed(PlanFailure("invalid_goal", f"goal must be 3 finite numbers, got {request.goal_W}"))
    q_start = np.asarray(request.q_start, dtype=float)

    # Grasp: the request's grasps in turn, or the box's face pairs, least wrist turn first.
    start = time.perf_counter()
    preferred_yaw = gripper_yaw(approach_world.tcp_pose(q_start).rotation())
    grasp_failure = PlanFailure("unreachable", "no grasp to try")
    if request.grasps is not None:
        candidates = list(request.grasps)
    else:
        candidates = [grasp_pose(request.X_WO, request.object_height, yaw)
                      for yaw in grasp_yaw_candidates(request.object_yaw, preferred_yaw)]
    for X_WGrasp in candidates:
        yaw = gripper_yaw(X_WGrasp.rotation())
        X_WPregrasp = offset_up(X_WGrasp, options.pregrasp_height)
        q_pregrasp, grasp_failure = solve_ik(
            approach_world, X_WPregrasp, q_start, options.ik,
            extra_seeds=(turned_towards(q_start, approach_world, X_WPregrasp),),
        )
        if grasp_failure:
            continue
        q_grasp, grasp_failure = solve_ik(approach_world, X_WGrasp, q_pregrasp, options.ik)
        if grasp_failure is None:
            break
    timings["ik"] += time.perf_counter() - start
    if grasp_failure:
        return failed(PlanFailure(grasp_failure.reason, "grasp: " + grasp_failure.detail))
    waypoints.update(start=q_start, pregrasp=q_pregrasp, grasp=q_grasp)
    X_GO = X_WGrasp.inverse() @ request.X_WO

    start = time.perf_counter()
    carry_world = make_carry_world(X_GO)
    timings["carry_world"] += time.perf_counter() - start

    # Place: the held object's bottom release_clearance above the goal plane, yaw free.
    object_bottom_below_tcp = X_WGrasp.translation()[2] - (request.X_WO.translation()[2] - request.object_height / 2)
    X_WPlace = RigidTransform(
        top_down_rotation(yaw),
        goal_W + [0.0, 0.0, options.release_clearance + object_bottom_below_tcp],
    )
    start = time.perf_counter()
    chain = (
        ("lift", carry_world, offset_up(X_WGrasp, options.lift_height), False),
        ("preplace", carry_world, offset_up(X_WPlace, options.preplace_height), True),
        ("place", carry_world, X_WPlace, True),
        ("retreat", approach_world, offset_up(X_WPlace, options.retreat_height), True),
    )
    q_previous = q_grasp
    for name, world, X_WG, free_yaw in chain:
        q, failure = solve_ik(
            world, X_WG, q_previous, options.ik, free_yaw=free_yaw,
            extra_seeds=(turned_towards(q_previous, world, X_WG), q_start),
        )
        if failure:
            timings["ik"] += time.perf_counter() - start
            return failed(PlanFailure(failure.reason, f"{name}: {failure.detail}"), X_GO)
        waypoints[name] = q
        q_previous = q
    timings["ik"] += time.perf_counter() - start

    segment_specs = (
        ("approach", "start", "pregrasp", "approach", options.transfer, None),
        ("descend", "pregrasp", "grasp", "approach", options.short, "close"),
        ("lift", "grasp", "lift", "carry", options.short, None),
        ("transfer", "lift", "preplace", "carry", options.transfer, None),
        ("lower", "preplace", "place", "carry", options.short, "open"),
        ("retreat", "place", "retreat", "approach", options.short, None),
    )
    worlds = {"approach": approach_world, "carry": carry_world}
    segments = []
    for name, begin, end, world_name, segment_options, gripper_after in segment_specs:
        world = worlds[world_name]
        start = time.perf_counter()
        trajectory, failure = optimize_segment(
            world, waypoints[begin], waypoints[end], limits, segment_options
        )
        timings["trajopt"] += time.perf_counter() - start
        if failure:
            return failed(PlanFailure(failure.reason, f"{name}: {failure.detail}"), X_GO)
        start = time.perf_counter()
        failure = check_trajectory_limits(trajectory, limits) or check_trajectory_collision_free(
            world, trajectory, options.dense_check_joint_step, options.dense_check_clearance
        )
        timings["check"] += time.perf_counter() - start
        if failure:
            return failed(PlanFailure(failure.reason, f"{name}: {failure.detail}"), X_GO)
        segments.append(Segment(name, trajectory, world_name, gripper_after))
    return PickPlacePlan(segments, waypoints, X_GO, None, timings)


def turned_towards(q: np.ndarray, world: PlanningWorld, X_WG_target: RigidTransform) -> np.ndarray:
    """q with the base joint turned by the bearing from the current grasp centre to the
    target's: a good IK seed for a target on the other side of the table."""
    p_now = world.tcp_pose(q).translation()
    p_target = X_WG_target.translation()
    turn = np.arctan2(p_target[1], p_target[0]) - np.arctan2(p_now[1], p_now[0])
    q_turned = np.array(q, dtype=float)
    q_turned[0] += np.arctan2(np.sin(turn), np.cos(turn))
    return q_turned
