"""MLMA checkpoints as goal predictors: adapt once to a demonstration (cached), then predict
the place target on query images with the F (regression) or C (grid) head."""

from __future__ import annotations

from pathlib import Path

import torch

from learned.checkpoint import load_weights
from learned.cli_meta_train import load_run
from learned.goal_predictor import Demonstration, GoalPrediction, GoalPredictor, GoalQuery, register_goal_predictor
from learned.maml import call
from learned.mlma_daml import MlmaDaml
from learned.task_data import to_images
from learned.train import adapt_to_demo, grid_goal
from perception.calibration import CameraCalibration


class MlmaPredictor(GoalPredictor):
    method = "mlma-daml++"
    needs_demonstration = True

    def __init__(self, checkpoint: str | Path, head: str = "C", device: str = "cpu"):
        model_config, train_config, _ = load_run(Path(checkpoint))
        if model_config.method != self.method:
            raise ValueError(f"{checkpoint} holds a '{model_config.method}' model, not '{self.method}'")
        self.model = MlmaDaml(model_config).to(device)
        load_weights(Path(checkpoint), self.model)
        self.model.eval()
        available = (["F"] if model_config.use_fcl else []) + (["C"] if model_config.use_cl else [])
        if head not in available:
            raise ValueError(f"{self.method} has heads {available}, not '{head}'")
        self.head, self.inner, self.device = head, train_config.inner, torch.device(device)
        self._adapted = None
        self._demo_key = None

    def adapt(self, demonstration: Demonstration) -> None:
        resolution = self.model.config.resolution
        if demonstration.frames.shape[1:3] != (resolution, resolution):
            raise ValueError(f"demonstration frames must be {resolution} x {resolution}, got {demonstration.frames.shape[1:3]}")
        with torch.enable_grad():
            self._adapted = adapt_to_demo(self.model, to_images(demonstration.frames, self.device), self.inner, training=False)
        self._demo_key = id(demonstration)

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is not None and id(query.demonstration) != self._demo_key:
            self.adapt(query.demonstration)
        if self._adapted is None:
            raise ValueError(f"{self.method} needs a demonstration before it can predict")
        phi, buffers = self._adapted
        with torch.no_grad():
            outputs = call(self.model, phi, buffers, to_images(query.rgb[None], self.device))
        heatmap = None
        if "grid_logits" in outputs:
            heatmap = torch.softmax(outputs["grid_logits"][0].flatten(), 0).reshape(outputs["grid_logits"].shape[1:]).cpu().numpy()
        if self.head == "F":
            return GoalPrediction(outputs["position"][0].cpu().numpy().astype(float), head="F", heatmap=heatmap)
        height, width = query.rgb.shape[:2]
        position = grid_goal(heatmap, CameraCalibration(query.K, query.X_WC, width, height))
        return GoalPrediction(position, head="C", heatmap=heatmap)


@register_goal_predictor("mlma-daml++")
class MlmaDamlPlusPlusPredictor(MlmaPredictor):
    method = "mlma-daml++"


@register_goal_predictor("mlma-daml")
class MlmaDamlPredictor(MlmaPredictor):
    method = "mlma-daml"

    def __init__(self, checkpoint, head: str = "F", device: str = "cpu"):
        super().__init__(checkpoint, head, device)
