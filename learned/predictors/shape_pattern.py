"""shape-pattern as a goal predictor: perception's OpenCV shape-and-pattern matcher behind the
GoalPredictor interface. It reads no colour."""

from __future__ import annotations

from learned.predictors.pixel_reader import DemoPixelReader
from perception.shape_pattern import shape_pattern_pixel


class ShapePatternPredictor(DemoPixelReader):
    """Finds the query bin of the demonstrated bin's outline and floor pattern."""

    head = "shape-pattern"

    def pixel(self, demo_frames, rgb):
        return shape_pattern_pixel(demo_frames, rgb)
