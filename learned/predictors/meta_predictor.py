"""Every meta-trained method as a goal predictor: adapt once to a demonstration (cached), then
predict the place target on query images with the F (regression) or C (grid) head; C-peak reads
the C head at its heatmap's peak centroid instead of Eq. 11's argmax cell centre.

Every method of `meta-train --list-methods` is a goal predictor of the same name
(`predictor_class`). The methods of SHIPPED load their shipped checkpoint
(`learned/checkpoints/<name>/`, with its `evaluation.json`) when none is named; the others
need `checkpoint=RUN_DIR` from `meta-train`.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import torch

from learned.training.checkpoint import SHIPPED_CHECKPOINTS, CheckpointError, load_weights
from learned.training.runs import load_run
from learned.predictors.interface import Demonstration, GoalPrediction, GoalPredictor, GoalQuery
from learned.methods.base import SupportLabels
from learned.methods.registry import method_names
from learned.data.task_data import to_images
from learned.training.train import GRID_READINGS, PEAK_HEAD, adapt_to_demo, grid_softmax, pick_device, predict_adapted
from perception.calibration import CameraCalibration
from perception.errors import UserError

SHIPPED = {"mlma-daml++": SHIPPED_CHECKPOINTS / "mlma_daml_pp", "tar-mil": SHIPPED_CHECKPOINTS / "tar_mil",
           "daml": SHIPPED_CHECKPOINTS / "daml", "mil": SHIPPED_CHECKPOINTS / "mil",
           "mlma-daml": SHIPPED_CHECKPOINTS / "mlma_daml",
           "mlma-daml++-faithful": SHIPPED_CHECKPOINTS / "mlma_daml_pp_faithful"}


class MetaPredictor(GoalPredictor):
    method = ""
    needs_demonstration = True

    def __init__(self, checkpoint: str | Path | None = None, head: str | None = None, device: str = "cpu"):
        if checkpoint is None:
            if self.method not in SHIPPED:
                raise UserError(f"{self.method} ships no checkpoint: train one with `meta-train --method "
                                 f"{self.method}` and pass --checkpoint RUN_DIR")
            checkpoint = SHIPPED[self.method]
        model, train_config, _ = load_run(Path(checkpoint))
        if model.config.method != self.method:
            raise CheckpointError(f"{checkpoint} holds a '{model.config.method}' model, not '{self.method}'")
        self.device = pick_device(device)
        self.model = model.to(self.device)
        manifest = load_weights(Path(checkpoint), self.model)
        self.model.eval()
        # Which weights these are, for a results document (None: a checkpoint without a manifest).
        self.weights_sha256 = manifest["files"].get("model.safetensors") if manifest else None
        head = head or ("C" if "C" in model.output_heads else "F")
        heads = model.output_heads + ((PEAK_HEAD,) if "C" in model.output_heads else ())
        if head not in heads:
            raise UserError(f"{self.method} has heads {list(heads)}, not '{head}'")
        self.head, self.inner = head, train_config.inner
        self._adapted = None
        self._adapted_to = None
        self._demo = None

    @property
    def resolution(self) -> int:
        return self.model.config.resolution

    def adapt(self, demonstration: Demonstration) -> None:
        resolution = self.resolution
        if demonstration.frames.shape[1:3] != (resolution, resolution):
            raise UserError(f"demonstration frames must be {resolution} x {resolution}, got {demonstration.frames.shape[1:3]}")
        if self.model.needs_demo_actions and demonstration.place_W is None:
            raise UserError(f"{self.method} adapts by cloning a demo's actions; a {demonstration.domain} demo has none")
        place = demonstration.place_W if demonstration.place_W is not None else np.full(3, np.nan)
        labels = SupportLabels(torch.tensor(place, dtype=torch.float32, device=self.device),
                               torch.tensor(-1, device=self.device))
        self._demo = to_images(demonstration.frames, self.device)
        self._adapted, _ = adapt_to_demo(self.model, self._demo, labels, self.inner, training=False)
        # The demo itself, not its id(): a freed demo's id can be reused by the next one.
        self._adapted_to = demonstration

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is not None and query.demonstration is not self._adapted_to:
            self.adapt(query.demonstration)
        if self._adapted is None:
            raise UserError(f"{self.method} needs a demonstration before it can predict")
        if query.rgb.shape[:2] != (self.resolution, self.resolution):
            raise UserError(f"query image must be {self.resolution} x {self.resolution}, got {query.rgb.shape[:2]}")
        outputs = predict_adapted(self.model, self._adapted, to_images(query.rgb[None], self.device), self._demo)
        heatmap = None
        if "grid_logits" in outputs:
            heatmap = grid_softmax(outputs["grid_logits"][0]).cpu().numpy()
        if not all(bool(torch.isfinite(value).all()) for value in outputs.values() if torch.is_tensor(value)):
            raise UserError(f"{self.method} predicted non-finite values (NaN or inf): no goal to act on")
        if self.head == "F":
            return GoalPrediction(outputs["position"][0].cpu().numpy().astype(float), head="F", heatmap=heatmap)
        height, width = query.rgb.shape[:2]
        goal = GRID_READINGS[self.head](heatmap, CameraCalibration(query.K, query.X_WC, width, height))
        return GoalPrediction(goal, head=self.head, heatmap=heatmap)


@functools.cache
def predictor_class(method: str) -> type[MetaPredictor]:
    """The goal predictor of one meta-learning method (a MetaPredictor subclass)."""
    if method not in method_names():
        raise UserError(f"unknown method '{method}'; known: {', '.join(method_names())}")
    return type(f"MetaPredictor[{method}]", (MetaPredictor,), {"method": method, "name": method})
