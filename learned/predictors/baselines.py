"""Reference predictors that learn nothing: the ground truth, the ground truth as the CL head
would have to give it (the centre of the target's grid cell), and a uniformly random bin."""

from __future__ import annotations

import numpy as np

from learned.predictors.interface import (
    GoalPrediction,
    GoalPredictor,
    GoalQuery,
)
from perception.calibration import CameraCalibration
from perception.grid import BIN_TOP_HEIGHT, cell_to_world, world_to_cell
from perception.errors import UserError


class OraclePredictor(GoalPredictor):
    """Returns the true target: the upper bound the learned predictors are measured against."""

    needs_privileged_scene = True

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if getattr(query, "privileged_target_W", None) is None:
            raise UserError("the oracle needs the privileged target; this query has none")
        return GoalPrediction(np.asarray(query.privileged_target_W, dtype=float), head="oracle")


class OracleCellPredictor(GoalPredictor):
    """T(cell of the true target): the best a grid head read by Eq. 11 (P = T(argmax cell)) can
    do, since a cell's centre may lie more than 8 cm from a bin centre inside it. A head read at
    its peak centroid (C-peak) is not bound by it."""

    needs_privileged_scene = True

    def __init__(self, grid_size: int = 8):
        self.grid_size = grid_size

    def predict(self, query: GoalQuery) -> GoalPrediction:
        target = OraclePredictor().predict(query).position_W
        height, width = query.rgb.shape[:2]
        calibration = CameraCalibration(query.K, query.X_WC, width, height)
        cell = world_to_cell(target, calibration, self.grid_size)
        return GoalPrediction(cell_to_world(cell, calibration, BIN_TOP_HEIGHT, self.grid_size), head="oracle-cell")


class RandomBinPredictor(GoalPredictor):
    """Picks one of the scene's bins uniformly: chance level (1 / number of bins)."""

    needs_privileged_scene = True

    def __init__(self, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if getattr(query, "privileged_bin_centres_W", None) is None or len(query.privileged_bin_centres_W) == 0:
            raise UserError("the random baseline needs the bin centres; this query has none")
        index = int(self._rng.integers(len(query.privileged_bin_centres_W)))
        return GoalPrediction(np.asarray(query.privileged_bin_centres_W[index], dtype=float), head="random")
