"""Matplotlib figures of an executed episode: the arm's joint positions and velocities
against time, with the limits the planner enforced and the URDF's."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stack.sim.ur5_description import UR5_JOINT_NAMES  # noqa: E402


def plot_joint_trajectories(times: np.ndarray, states: np.ndarray, planner_limits, urdf_velocity: np.ndarray, path: Path) -> None:
    """states: 12 x N (positions, then velocities) sampled at `times`."""
    n = len(UR5_JOINT_NAMES)
    figure, axes = plt.subplots(n, 2, figsize=(11, 2.0 * n), sharex=True)
    for j, name in enumerate(UR5_JOINT_NAMES):
        position_axis, velocity_axis = axes[j]
        position_axis.plot(times, states[j], color="tab:blue")
        for bound in (planner_limits.position_lower[j], planner_limits.position_upper[j]):
            position_axis.axhline(bound, color="tab:red", linestyle="--", linewidth=0.8)
        position_axis.set_ylabel(f"{name}\n[rad]", fontsize=8)
        velocity_axis.plot(times, states[n + j], color="tab:green")
        for sign in (-1, 1):
            velocity_axis.axhline(sign * planner_limits.velocity[j], color="tab:orange", linestyle="--", linewidth=0.8)
            velocity_axis.axhline(sign * urdf_velocity[j], color="tab:red", linestyle=":", linewidth=0.8)
        velocity_axis.set_ylabel("[rad/s]", fontsize=8)
    axes[0, 0].set_title("joint positions (dashed: planner limits)")
    axes[0, 1].set_title("joint velocities (dashed: planner, dotted: URDF)")
    for axis in axes[-1]:
        axis.set_xlabel("time [s]")
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
