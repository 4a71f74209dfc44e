"""Floors that learn nothing and read no demonstration: what a method must beat before its
success means it used the demo.

- constant: one place position for every query, the mean target of a split (the floor of a
  regression head, which falls back to the mean when it cannot tell the bins apart);
- bin-centroid: the centroid of the scene's bin centres (privileged bin centres);
- random-cell: a uniformly random cell of the M x M image grid, read by Eq. 11's T.
`random` (a random bin, told the bin centres) is in `learned.predictors.baselines`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learned.predictors.interface import GoalPrediction, GoalPredictor, GoalQuery
from perception.calibration import CameraCalibration
from perception.grid import BIN_TOP_HEIGHT, cell_to_world
from perception.errors import UserError


def mean_target(data: str | Path) -> np.ndarray:
    """The mean target bin centre over a split's episodes (world frame, metres)."""
    from learned.data.dataset import open_dataset

    with open_dataset(data) as dataset:
        return np.mean(dataset.field("target_centre_W").astype(float), axis=0)


class ConstantPredictor(GoalPredictor):
    """The same place position for every query: `position` (x, y, z), or the mean target of the
    split in `data` (give the training split: the floor a regression head falls back to)."""

    def __init__(self, position=None, data: str | Path | None = None):
        if (position is None) == (data is None):
            raise UserError("constant needs exactly one of position=(x, y, z) or data=SPLIT.h5")
        self.position_W = np.asarray(position, dtype=float) if position is not None else mean_target(data)
        if self.position_W.shape != (3,) or not np.all(np.isfinite(self.position_W)):
            raise UserError(f"constant: position must be 3 finite numbers, got {position!r}")

    def predict(self, query: GoalQuery) -> GoalPrediction:
        return GoalPrediction(self.position_W.copy(), head="constant")


class BinCentroidPredictor(GoalPredictor):
    """The centroid of the scene's bin centres (privileged): inside no bin, as a rule."""

    needs_privileged_scene = True

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if getattr(query, "privileged_bin_centres_W", None) is None or len(query.privileged_bin_centres_W) == 0:
            raise UserError("bin-centroid needs the bin centres; this query has none")
        return GoalPrediction(np.mean(np.asarray(query.privileged_bin_centres_W, dtype=float), axis=0),
                              head="bin-centroid")


class RandomCellPredictor(GoalPredictor):
    """A uniformly random cell of the grid, at its centre on the bin-top plane (a CL head's
    chance level, which knows nothing of where the bins are)."""

    def __init__(self, seed: int = 0, grid_size: int = 8):
        self._rng = np.random.default_rng(seed)
        self.grid_size = grid_size

    def predict(self, query: GoalQuery) -> GoalPrediction:
        height, width = query.rgb.shape[:2]
        calibration = CameraCalibration(query.K, query.X_WC, width, height)
        cell = tuple(int(v) for v in self._rng.integers(self.grid_size, size=2))
        heatmap = np.zeros((self.grid_size, self.grid_size))
        heatmap[cell] = 1.0
        return GoalPrediction(cell_to_world(cell, calibration, BIN_TOP_HEIGHT, self.grid_size), head="random-cell",
                              heatmap=heatmap)
