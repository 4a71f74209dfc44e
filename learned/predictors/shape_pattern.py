"""shape-pattern as a goal predictor: perception's OpenCV shape-and-pattern matcher behind the
GoalPredictor interface. It reads no colour."""

from __future__ import annotations

import numpy as np

from learned.predictors.interface import GoalPrediction, GoalPredictor, GoalQuery
from perception.calibration import CameraCalibration
from perception.errors import UserError
from perception.grid import BIN_TOP_HEIGHT
from perception.shape_pattern import shape_pattern_pixel


class ShapePatternPredictor(GoalPredictor):
    """Finds the query bin of the demonstrated bin's outline and floor pattern; falls back to
    the image centre's ray when the demo's target or the query's bins are not found."""

    needs_demonstration = True

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is None:
            raise UserError("shape-pattern needs a demonstration")
        height, width = query.rgb.shape[:2]
        calibration = CameraCalibration(query.K, query.X_WC, width, height)
        pixel = shape_pattern_pixel(query.demonstration.frames, query.rgb)
        if pixel is None:
            pixel = np.array([(width - 1) / 2, (height - 1) / 2])
        return GoalPrediction(np.asarray(calibration.pixel_to_plane(pixel, BIN_TOP_HEIGHT), dtype=float), head="shape-pattern")
