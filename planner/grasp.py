"""Top-down grasps and place poses for the grasp-centre frame G (z along the approach,
fingers closing along x)."""

from __future__ import annotations

import math

from pydrake.math import RigidTransform, RotationMatrix

# Fingertips stay this far above the table at the grasp (the planner keeps 1 cm clearance).
FINGERTIP_TABLE_CLEARANCE = 0.02
# The grasp centre is this far inside the finger tips (see the gripper's "tcp" frame).
TCP_INSIDE_FINGERTIPS = 0.015


def top_down_rotation(yaw: float) -> RotationMatrix:
    """R_WG with G's z pointing down and G's x (the closing direction) at `yaw` in the table plane."""
    return RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeXRotation(math.pi)


def gripper_yaw(R_WG: RotationMatrix) -> float:
    x_axis = R_WG.col(0)
    return math.atan2(x_axis[1], x_axis[0])


def grasp_yaw_candidates(object_yaw: float, preferred_yaw: float) -> list[float]:
    """Yaws closing on a pair of faces of a box (every quarter turn), nearest the preferred
    one first, so the wrist turns as little as possible."""
    candidates = [object_yaw + k * math.pi / 2 for k in range(4)]
    wrapped = [math.atan2(math.sin(y), math.cos(y)) for y in candidates]
    return sorted(wrapped, key=lambda y: abs(math.atan2(math.sin(y - preferred_yaw), math.cos(y - preferred_yaw))))


def grasp_height(object_height: float) -> float:
    """Height of G above the object's base: the middle, or higher for short objects."""
    return max(object_height / 2.0, FINGERTIP_TABLE_CLEARANCE + TCP_INSIDE_FINGERTIPS)


def grasp_pose(X_WO: RigidTransform, object_height: float, yaw: float) -> RigidTransform:
    """X_WG grasping an upright object whose frame O is at its centre."""
    p_WO = X_WO.translation()
    base_z = p_WO[2] - object_height / 2.0
    return RigidTransform(top_down_rotation(yaw), [p_WO[0], p_WO[1], base_z + grasp_height(object_height)])


def offset_up(X_WG: RigidTransform, height: float) -> RigidTransform:
    return RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, 0.0, height])
