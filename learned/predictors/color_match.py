"""color-match as a goal predictor: perception's OpenCV colour-matching baseline behind the
GoalPredictor interface (OpenCV is imported only when this predictor is built)."""

from __future__ import annotations

from learned.predictors.pixel_reader import DemoPixelReader
from perception.color_match import color_match_pixel


class ColorMatchPredictor(DemoPixelReader):
    """Finds the demonstrated bin's colour in the query image."""

    head = "color-match"

    def pixel(self, demo_frames, rgb):
        return color_match_pixel(demo_frames, rgb)
