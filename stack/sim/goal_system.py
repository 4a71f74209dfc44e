"""LearnedGoalSystem: the goal predictor as a Drake LeafSystem.

Input ports: "robot_camera_rgb" (ImageRgba8U) and "robot_camera_depth" (ImageDepth32F).
Output ports: "goal_position" (3: the place target, world), "goal_pose" (RigidTransform X_WG:
the place target with the world's orientation; the planner chooses the gripper's yaw),
"goal_heatmap" (M * M scores, or zeros when the predictor has none) and "goal_head" (which
head produced the goal, a string).
The demonstration is a setting of the system (`set_demonstration`, before the goal ports are
first evaluated in a context); the predictor adapts once per demonstration and the goal is
computed, and cached, when a port is evaluated, which is when the camera renders. Nothing
downstream knows which predictor it is.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from learned.predictors.interface import Demonstration, GoalPrediction, GoalPredictor, make_goal_query
from perception.grid import GRID_SIZE
from perception.errors import UserError

GRID_CELLS = GRID_SIZE * GRID_SIZE


class LearnedGoalSystem(LeafSystem):
    def __init__(self, predictor: GoalPredictor, K: np.ndarray, X_WC: np.ndarray, privileged=None):
        super().__init__()
        self._predictor = predictor
        self._K, self._X_WC = np.asarray(K), np.asarray(X_WC)
        # Scene truth, passed on only to a predictor that declares needs_privileged_scene.
        self._privileged = privileged or {}
        self._demonstration: Demonstration | None = None
        self._rgb = self.DeclareAbstractInputPort("robot_camera_rgb", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("robot_camera_depth", AbstractValue.Make(ImageDepth32F()))
        self._prediction = self.DeclareCacheEntry(
            "prediction",
            ValueProducer(
                allocate=AbstractValue.Make(GoalPrediction(np.zeros(3), head="")).Clone,
                calc=self._calc_prediction,
            ),
            {self.input_port_ticket(self._rgb.get_index())},
        )
        self.DeclareVectorOutputPort("goal_position", 3, self._calc_position)
        self.DeclareAbstractOutputPort("goal_pose", lambda: Value(RigidTransform()), self._calc_pose)
        self.DeclareVectorOutputPort("goal_heatmap", GRID_CELLS, self._calc_heatmap)
        self.DeclareAbstractOutputPort("goal_head", lambda: Value(""), self._calc_head)

    def set_demonstration(self, demonstration: Demonstration | None) -> None:
        if demonstration is not None and self._predictor.needs_demonstration:
            self._predictor.adapt(demonstration)
        self._demonstration = demonstration

    def _calc_prediction(self, context, value) -> None:
        rgba = self._rgb.Eval(context)
        depth = self._depth.Eval(context)
        query = make_goal_query(
            self._predictor, self._privileged,
            rgb=np.ascontiguousarray(np.array(rgba.data)[:, :, :3], dtype=np.uint8),
            depth=np.array(depth.data)[:, :, 0].astype(np.float32),
            K=self._K, X_WC=self._X_WC, demonstration=self._demonstration,
        )
        if self._predictor.needs_demonstration and self._demonstration is None:
            raise UserError(f"predictor '{self._predictor.name}' needs a demonstration")
        value.set_value(self._predictor.predict(query))

    def _prediction_of(self, context) -> GoalPrediction:
        return self._prediction.Eval(context)

    def _calc_position(self, context, output) -> None:
        position = np.asarray(self._prediction_of(context).position_W, dtype=float)
        # A malformed prediction becomes NaN, which the episode refuses before planning.
        output.SetFromVector(position if position.shape == (3,) else np.full(3, np.nan))

    def _calc_pose(self, context, output) -> None:
        position = np.asarray(self._prediction_of(context).position_W, dtype=float)
        valid = position.shape == (3,) and np.all(np.isfinite(position))
        output.set_value(RigidTransform(position if valid else np.full(3, np.nan)))

    def _calc_heatmap(self, context, output) -> None:
        heatmap = self._prediction_of(context).heatmap
        values = np.zeros(GRID_CELLS) if heatmap is None else np.asarray(heatmap, dtype=float).reshape(-1)
        output.SetFromVector(values if values.size == GRID_CELLS else np.zeros(GRID_CELLS))

    def _calc_head(self, context, output) -> None:
        output.set_value(self._prediction_of(context).head)
