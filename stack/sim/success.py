"""Success judged from the plant's state: the object rests inside the target bin, within its
walls and below its rim."""

from __future__ import annotations

import numpy as np

from stack.sim.scenario import BinSpec, Scenario, point_within_bin_walls_B
from stack.sim.scene import bin_pose

RESTING_SPEED = 0.05  # m/s


def point_inside_bin(p_W: np.ndarray, bin_spec: BinSpec) -> bool:
    p_B = bin_pose(bin_spec).inverse() @ np.asarray(p_W, dtype=float)
    t = bin_spec.wall_thickness
    return bool(point_within_bin_walls_B(p_B, bin_spec) and t * 0.5 < p_B[2] < bin_spec.height)


def judge_placement(scenario: Scenario, p_WO: np.ndarray, speed: float) -> tuple[bool, str | None]:
    """(success, failure reason) for the object's centre p_WO and its speed."""
    if point_inside_bin(p_WO, scenario.target):
        if speed > RESTING_SPEED:
            return False, f"object still moving ({speed:.2f} m/s) in the target bin"
        return True, None
    for index, bin_spec in enumerate(scenario.bins):
        if point_inside_bin(p_WO, bin_spec):
            return False, f"object in bin {index}, not the target bin {scenario.target_bin}"
    return False, f"object outside every bin, at {np.round(p_WO, 3).tolist()}"
