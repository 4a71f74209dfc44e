"""The shared shape of the OpenCV readers of a demo (color-match, shape-pattern): each finds one
pixel of the query image, and the goal is that pixel's ray on the bin-top plane; the image
centre's ray when the reader finds nothing (which usually fails, as it should)."""

from __future__ import annotations

import abc

import numpy as np

from learned.predictors.interface import GoalPrediction, GoalPredictor, GoalQuery
from perception.calibration import CameraCalibration
from perception.errors import UserError
from perception.grid import BIN_TOP_HEIGHT


class DemoPixelReader(GoalPredictor):
    needs_demonstration = True
    head = ""  # the GoalPrediction's head name, the predictor's registry name

    @abc.abstractmethod
    def pixel(self, demo_frames: np.ndarray, rgb: np.ndarray) -> np.ndarray | None:
        """(u, v) of the target in the query image `rgb`, or None when not found."""

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is None:
            raise UserError(f"{self.head} needs a demonstration")
        height, width = query.rgb.shape[:2]
        calibration = CameraCalibration(query.K, query.X_WC, width, height)
        pixel = self.pixel(query.demonstration.frames, query.rgb)
        if pixel is None:
            pixel = np.array([(width - 1) / 2, (height - 1) / 2])
        goal = calibration.pixel_to_plane(np.asarray(pixel, dtype=float), BIN_TOP_HEIGHT)
        return GoalPrediction(np.asarray(goal, dtype=float), head=self.head)
