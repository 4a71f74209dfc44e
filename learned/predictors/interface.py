"""The one interface every goal predictor implements (numpy only, so the simulator, the learned
methods and outside code can all import it; the names are in `learned.predictors.registry`).

A predictor sees what a robot would: the robot camera's first colour and depth frame, its
calibration, and (for the learned methods) the demonstration. Scene truth, which a real robot
would not have, reaches only a predictor that declares it needs it (`needs_privileged_scene`:
the oracle, the random bin, the bin centroid): its query is a `PrivilegedGoalQuery`. Every
other predictor's query is a plain `GoalQuery`, which has no field that holds it.
"""

from __future__ import annotations

import abc
import dataclasses

import numpy as np
from perception.errors import UserError


@dataclasses.dataclass
class Demonstration:
    """One demonstration video: 3 frames (start, middle, object in the bin) and its camera."""

    frames: np.ndarray  # 3 x H x W x 3, uint8
    domain: str  # "human" or "robot"
    K: np.ndarray | None = None
    X_WC: np.ndarray | None = None
    # The place position the demonstrator commanded: robot demos carry their actions (MIL's
    # inner loss clones them); human videos have none.
    place_W: np.ndarray | None = None

    def __post_init__(self):
        if self.frames.ndim != 4 or self.frames.shape[-1] != 3 or self.frames.dtype != np.uint8:
            raise UserError(f"demonstration frames must be T x H x W x 3 uint8, got {self.frames.shape} {self.frames.dtype}")


@dataclasses.dataclass
class GoalQuery:
    rgb: np.ndarray  # H x W x 3, uint8
    depth: np.ndarray  # H x W, float32 metres
    K: np.ndarray  # 3 x 3 intrinsics of the robot camera
    X_WC: np.ndarray  # 4 x 4 pose of the robot camera in the world
    demonstration: Demonstration | None = None

    def __post_init__(self):
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise UserError(f"rgb must be H x W x 3 uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth.shape != self.rgb.shape[:2]:
            raise UserError(f"depth must be {self.rgb.shape[:2]}, got {self.depth.shape}")
        if np.shape(self.K) != (3, 3) or np.shape(self.X_WC) != (4, 4):
            raise UserError("K must be 3 x 3 and X_WC 4 x 4")


@dataclasses.dataclass
class PrivilegedGoalQuery(GoalQuery):
    """A query with scene truth, given only to predictors with `needs_privileged_scene`."""

    privileged_target_W: np.ndarray | None = None
    privileged_bin_centres_W: np.ndarray | None = None


def make_goal_query(predictor: "GoalPredictor", privileged: dict | None = None, **fields) -> GoalQuery:
    """The query `predictor` may see: with `privileged` (privileged_target_W,
    privileged_bin_centres_W) only if it declares `needs_privileged_scene`."""
    if getattr(predictor, "needs_privileged_scene", False):
        return PrivilegedGoalQuery(**fields, **(privileged or {}))
    return GoalQuery(**fields)


@dataclasses.dataclass
class GoalPrediction:
    position_W: np.ndarray  # the place target: centre of the chosen bin's top, world frame
    head: str  # which output produced it ("oracle", "F", "C", ...)
    heatmap: np.ndarray | None = None  # M x M scores over the image grid, if the method has one


class GoalPredictor(abc.ABC):
    name: str = "unnamed"  # set by the registry when it builds one
    needs_demonstration: bool = False
    # True only for baselines that read scene truth (PrivilegedGoalQuery's fields).
    needs_privileged_scene: bool = False

    def adapt(self, demonstration) -> None:
        """Adapts to one demonstration; methods without adaptation ignore it."""

    @abc.abstractmethod
    def predict(self, query: GoalQuery) -> GoalPrediction:
        ...
