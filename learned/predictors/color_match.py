"""color-match as a goal predictor: perception's OpenCV colour-matching baseline behind the
GoalPredictor interface (OpenCV is imported only when this predictor is built)."""

from __future__ import annotations

import numpy as np

from learned.predictors.interface import GoalPrediction, GoalPredictor, GoalQuery
from perception.calibration import CameraCalibration
from perception.color_match import color_match_goal
from perception.grid import BIN_TOP_HEIGHT
from perception.errors import UserError


class ColorMatchPredictor(GoalPredictor):
    """Finds the demonstrated bin's colour in the query image; falls back to the image
    centre's ray when the colour is not found (which usually fails, as it should)."""

    needs_demonstration = True

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.demonstration is None:
            raise UserError("color-match needs a demonstration")
        height, width = query.rgb.shape[:2]
        calibration = CameraCalibration(query.K, query.X_WC, width, height)
        goal = color_match_goal(query.demonstration.frames, query.rgb, calibration, BIN_TOP_HEIGHT)
        if goal is None:
            goal = calibration.pixel_to_plane(np.array([(width - 1) / 2, (height - 1) / 2]), BIN_TOP_HEIGHT)
        return GoalPrediction(np.asarray(goal, dtype=float), head="color-match")
