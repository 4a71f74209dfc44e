"""Turns a pick-and-place plan into the desired-state trajectories the PD actuators follow:
the arm's optimised segments end to end, with holds while the fingers close and open."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from planner.pick_place import PickPlacePlan
from stack.sim.scene import GRIPPER_OPEN_HALF_GAP

GRIPPER_CLOSE_DURATION = 0.6
GRIPPER_OPEN_DURATION = 0.5
FINAL_SETTLE_DURATION = 1.0
# Finger target when closing: past the object's faces, so the 40 N effort limit sets the squeeze.
GRIPPER_CLOSED_HALF_GAP = 0.0
_SAMPLE_PERIOD = 0.01


@dataclasses.dataclass
class Timeline:
    arm: PiecewisePolynomial
    gripper: PiecewisePolynomial
    end_time: float
    segment_start_times: dict[str, float]


def build_timeline(plan: PickPlacePlan) -> Timeline:
    if not plan.segments:
        raise ValueError("a failed plan has no timeline")
    times, positions, velocities = [], [], []
    gripper_times, gripper_half_gaps = [0.0], [GRIPPER_OPEN_HALF_GAP]
    segment_start_times = {}
    t_offset = 0.0

    def append_hold(q: np.ndarray, duration: float) -> None:
        nonlocal t_offset
        t_offset += duration
        times.append(t_offset)
        positions.append(q)
        velocities.append(np.zeros_like(q))

    for segment in plan.segments:
        trajectory = segment.trajectory
        derivative = trajectory.MakeDerivative(1)
        duration = trajectory.end_time() - trajectory.start_time()
        count = max(int(np.ceil(duration / _SAMPLE_PERIOD)), 2)
        local_times = np.linspace(trajectory.start_time(), trajectory.end_time(), count + 1)
        segment_start_times[segment.name] = t_offset
        first = 1 if times else 0  # the previous piece already ends at this segment's start
        for t in local_times[first:]:
            times.append(t_offset + t - trajectory.start_time())
            positions.append(trajectory.value(t).ravel())
            velocities.append(derivative.value(t).ravel())
        t_offset += duration
        if segment.gripper_after == "close":
            gripper_times += [t_offset, t_offset + GRIPPER_CLOSE_DURATION]
            gripper_half_gaps += [GRIPPER_OPEN_HALF_GAP, GRIPPER_CLOSED_HALF_GAP]
            append_hold(positions[-1], GRIPPER_CLOSE_DURATION)
        elif segment.gripper_after == "open":
            gripper_times += [t_offset, t_offset + GRIPPER_OPEN_DURATION]
            gripper_half_gaps += [GRIPPER_CLOSED_HALF_GAP, GRIPPER_OPEN_HALF_GAP]
            append_hold(positions[-1], GRIPPER_OPEN_DURATION)
    append_hold(positions[-1], FINAL_SETTLE_DURATION)
    arm = PiecewisePolynomial.CubicHermite(
        np.array(times), np.column_stack(positions), np.column_stack(velocities)
    )
    gripper_times.append(t_offset)
    gripper_half_gaps.append(gripper_half_gaps[-1])
    gripper = PiecewisePolynomial.FirstOrderHold(
        np.array(gripper_times), np.vstack([gripper_half_gaps, gripper_half_gaps])
    )
    return Timeline(arm, gripper, t_offset, segment_start_times)
