"""A baseline that learns nothing: MLMA-DAML++'s colour pathway with fixed weights. It reads
the hue histogram of the demo's first frame where the object appeared (the known yellow
block, or, when none is in view, where a saturated object arrived), and scores each query
location by the overlap of its hue histogram with it. It measures how much of the learned
model's success its colour encoding and attention prior give without any training."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from learned.predictors.interface import Demonstration, GoalPrediction, GoalPredictor, GoalQuery
from learned.methods.layers import colour_appeared, demo_noise_sigma, descriptor_frames, hue_histogram
from learned.methods.mlma_daml import FEATURE_STRIDE, MlmaConfig
from learned.data.task_data import to_images
from learned.training.train import GRID_READINGS, PEAK_HEAD, grid_softmax
from perception.calibration import CameraCalibration
from perception.errors import UserError


class HueHistogramMatch(GoalPredictor):
    needs_demonstration = True

    def __init__(self, bins: int = MlmaConfig.hue_bins, prior_weight: float = 10.0, grid_size: int = 8,
                 resolution: int = MlmaConfig.resolution, saturation_floor: float = MlmaConfig.hue_saturation_floor,
                 head: str = "C"):
        if head not in GRID_READINGS:
            raise UserError(f"hue-histogram reads its grid as C (Eq. 11's argmax cell) or {PEAK_HEAD}, not '{head}'")
        self.bins, self.prior_weight, self.grid_size = bins, prior_weight, grid_size
        # C-peak: the peak centroid of the overlaps themselves (non-negative), as MLMA-DAML++'s
        # C-peak reads its softmax.
        self.head = head
        self.saturation_floor = saturation_floor
        # pick-to-bin renders the robot camera at this size: the shipped model's input size.
        self.resolution = resolution
        self._target: torch.Tensor | None = None
        self._adapted_to: Demonstration | None = None

    @torch.no_grad()
    def adapt(self, demonstration: Demonstration) -> None:
        frames = to_images(demonstration.frames, "cpu")
        noise = demo_noise_sigma(frames[0], frames[-1])
        appeared = colour_appeared(frames[0], frames[-1], MlmaConfig.object_hue, FEATURE_STRIDE, noise).flatten()
        attention = torch.softmax(self.prior_weight * appeared, dim=0)
        first = descriptor_frames(frames, noise)[0]
        histogram = nn.functional.avg_pool2d(hue_histogram(first, self.bins, self.saturation_floor), FEATURE_STRIDE).flatten(1)
        target = (histogram * attention).sum(dim=1)
        self._target = target / (target.norm() + 1e-6)
        # The demo itself, not its id(): a freed demo's id can be reused by the next one.
        self._adapted_to = demonstration

    @torch.no_grad()
    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is not None and query.demonstration is not self._adapted_to:
            self.adapt(query.demonstration)
        if self._target is None:
            raise UserError("hue-histogram needs a demonstration: call adapt() first")
        image = to_images(query.rgb, "cpu")
        histogram = nn.functional.avg_pool2d(hue_histogram(image, self.bins, self.saturation_floor), FEATURE_STRIDE)
        overlap = (histogram * self._target[:, None, None]).sum(dim=0)
        scores = nn.functional.adaptive_avg_pool2d(overlap[None, None], self.grid_size)[0, 0]
        height, width = query.rgb.shape[:2]
        position = GRID_READINGS[self.head](scores, CameraCalibration(query.K, query.X_WC, width, height))
        heatmap = grid_softmax(scores).numpy()
        return GoalPrediction(np.asarray(position, dtype=float), head="hue-histogram", heatmap=heatmap)
