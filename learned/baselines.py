"""Reference predictors that learn nothing: the ground truth, and a uniformly random bin."""

from __future__ import annotations

import numpy as np

from learned.goal_predictor import (
    GoalPrediction,
    GoalPredictor,
    GoalQuery,
    register_goal_predictor,
)


@register_goal_predictor("oracle")
class OraclePredictor(GoalPredictor):
    """Returns the true target: the upper bound the learned predictors are measured against."""

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.privileged_target_W is None:
            raise ValueError("the oracle needs the privileged target; this query has none")
        return GoalPrediction(np.asarray(query.privileged_target_W, dtype=float), head="oracle")


@register_goal_predictor("random")
class RandomBinPredictor(GoalPredictor):
    """Picks one of the scene's bins uniformly: chance level (1 / number of bins)."""

    def __init__(self, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def predict(self, query: GoalQuery) -> GoalPrediction:
        if query.privileged_bin_centres_W is None or len(query.privileged_bin_centres_W) == 0:
            raise ValueError("the random baseline needs the bin centres; this query has none")
        index = int(self._rng.integers(len(query.privileged_bin_centres_W)))
        return GoalPrediction(np.asarray(query.privileged_bin_centres_W[index], dtype=float), head="random")
