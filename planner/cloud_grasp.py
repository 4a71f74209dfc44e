"""Top-down antipodal grasps chosen from an object's points, and checked against the cloud.

For each closing direction (a yaw, every YAW_STEP over a half turn) the fingers close on the two
extremes of the object's points along it: the grasp centre is the middle of the points' extent
along and across that direction, at the height `grasp_height` gives. A candidate is kept when
the object fits between the open fingers with room, some of its points lie between the finger
pads, and no point of the scene (the object's own included) lies inside the fingers or the palm,
at the grasp or anywhere on the straight descent from the pregrasp above it. Kept candidates are
ranked by the object's width across the fingers (narrowest first: for a box, the closing
direction normal to a pair of faces, where the contacts are antipodal), then by how far the
wrist turns from `preferred_yaw`; both wrist turns of each closing direction are offered.
`spread_grasps` picks the few the planner tries from them, in closing directions apart.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform

from planner.grasp import grasp_height, top_down_rotation

YAW_STEP = math.radians(5)
# The gripper in the grasp-centre frame G (z along the approach, fingers closing along x), open:
# each volume is (lower corner, upper corner), metres (stack/models/wsg50_gripper.sdf).
FINGER_INNER = 0.05  # half the open gap
FINGER_VOLUMES = (
    (np.array([FINGER_INNER, -0.011, -0.055]), np.array([FINGER_INNER + 0.016, 0.011, 0.015])),
    (np.array([-FINGER_INNER - 0.016, -0.011, -0.055]), np.array([-FINGER_INNER, 0.011, 0.015])),
)
PALM_VOLUME = (np.array([-0.073, -0.025, -0.127]), np.array([0.073, 0.025, -0.055]))
# The fingers close on the object with at least this much room on each side when open.
FIT_CLEARANCE = 0.01
COLLISION_MARGIN = 0.005
# Widths this close are one rank; the wrist turn orders them.
WIDTH_RESOLUTION = 0.003
# The grasps the planner tries close in directions at least this far apart (where enough
# directions fit the object): it checks them against the obstacle boxes, coarser than the
# points checked here, so one box beside the object can block every grasp of one direction.
MIN_CLOSING_SPREAD = math.radians(30)


@dataclasses.dataclass
class CloudGrasp:
    X_WG: RigidTransform
    width: float  # the object's extent along the closing direction
    wrist_turn: float  # |yaw - preferred_yaw|, radians
    closing_yaw: float  # the fingers' closing direction, in [0, pi)


def sample_grasps(
    object_W: np.ndarray, scene_W: np.ndarray, table_height: float, preferred_yaw: float,
    pregrasp_height: float = 0.10,
) -> list[CloudGrasp]:
    """Collision-free top-down grasps of the object whose points are object_W (N x 3), best
    first; scene_W holds every point standing on the table (the object's too)."""
    object_W, scene_W = np.asarray(object_W, dtype=float), np.asarray(scene_W, dtype=float)
    if len(object_W) == 0:
        return []
    # Only points within the gripper's reach of the object can touch it.
    reach = np.linalg.norm(scene_W[:, :2] - object_W[:, :2].mean(axis=0), axis=1) < 0.15
    scene_W = scene_W[reach]
    height = float(object_W[:, 2].max()) - table_height
    z = table_height + grasp_height(height)
    grasps = []
    for closing_yaw in np.arange(0.0, math.pi, YAW_STEP):
        closing = np.array([math.cos(closing_yaw), math.sin(closing_yaw)])
        across = np.array([-closing[1], closing[0]])
        along_closing, along_across = object_W[:, :2] @ closing, object_W[:, :2] @ across
        width = float(np.ptp(along_closing))
        if width + 2 * FIT_CLEARANCE > 2 * FINGER_INNER:
            continue
        centre = closing * (along_closing.max() + along_closing.min()) / 2 + across * (
            along_across.max() + along_across.min()) / 2
        X_WG = RigidTransform(top_down_rotation(closing_yaw), [centre[0], centre[1], z])
        # The gripper is symmetric under a half turn about its approach axis: one check serves
        # both wrist turns.
        if not _between_pads(X_WG, object_W) or _in_collision(X_WG, scene_W, pregrasp_height):
            continue
        for yaw in (closing_yaw, closing_yaw - math.pi):
            turn = abs(math.atan2(math.sin(yaw - preferred_yaw), math.cos(yaw - preferred_yaw)))
            grasps.append(CloudGrasp(RigidTransform(top_down_rotation(yaw), X_WG.translation()), width, turn,
                                     float(closing_yaw)))
    grasps.sort(key=lambda g: (round(g.width / WIDTH_RESOLUTION), g.wrist_turn))
    return grasps


def spread_grasps(grasps: list[CloudGrasp], count: int, spread: float = MIN_CLOSING_SPREAD) -> list[CloudGrasp]:
    """At most `count` of the ranked `grasps`: first, in rank order, each grasp whose closing
    direction is at least `spread` from every direction taken before it, with the other wrist
    turn of each direction taken; then, where fewer directions fit, the grasps left over, in
    rank order, to make up the count. A spread grasp comes before a better-ranked one that
    closes near a direction already taken."""
    directions: list[float] = []
    chosen, rest = [], []
    for grasp in grasps:
        apart = [abs(math.remainder(grasp.closing_yaw - d, math.pi)) for d in directions]
        if any(a < 1e-9 for a in apart):  # the other wrist turn of a direction taken
            chosen.append(grasp)
        elif all(a >= spread for a in apart):  # a new direction
            directions.append(grasp.closing_yaw)
            chosen.append(grasp)
        else:
            rest.append(grasp)
    return (chosen + rest)[:count]


def _in_G(X_WG: RigidTransform, p_W: np.ndarray) -> np.ndarray:
    return (p_W - X_WG.translation()) @ X_WG.rotation().matrix()


def _inside(p_G: np.ndarray, lower: np.ndarray, upper: np.ndarray, margin: float) -> np.ndarray:
    return np.all((p_G >= lower - margin) & (p_G <= upper + margin), axis=1)


def _between_pads(X_WG: RigidTransform, object_W: np.ndarray) -> bool:
    p_G = _in_G(X_WG, object_W)
    pad = (np.array([-FINGER_INNER, -0.011, -0.055]), np.array([FINGER_INNER, 0.011, 0.015]))
    return bool(np.any(_inside(p_G, *pad, 0.0)))


def _in_collision(X_WG: RigidTransform, scene_W: np.ndarray, pregrasp_height: float) -> bool:
    """Any scene point in a finger or the palm, from the pregrasp (G's -z) down to the grasp."""
    p_G = _in_G(X_WG, scene_W)
    rise = np.array([0.0, 0.0, pregrasp_height])
    for lower, upper in (*FINGER_VOLUMES, PALM_VOLUME):
        if np.any(_inside(p_G, lower - rise, upper, COLLISION_MARGIN)):
            return True
    return False
