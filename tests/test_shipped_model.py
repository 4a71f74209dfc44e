"""The shipped model (MLMA-DAML++, learned/checkpoints/mlma_daml_pp, 64 px) chooses the right bin
on real rendered scenes, as `pick-to-bin` renders them: a held-out bin appearance, a human demo
rendered from another scene of the task, the robot camera's colour and depth read by the goal
system in the station diagram. Neither planning nor simulation runs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from learned.predictors.registry import make_goal_predictor
from learned.training.evaluation import SUCCESS_RADIUS  # 8 cm in the table plane
from stack.benchmark.demo_source import demonstration_for
from stack.benchmark.scenario_sampler import sample_scenario
from stack.sim.scenario import CameraSpec
from stack.sim.station import build_station, set_initial_state

# Scene seeds chosen as ones the shipped model gets right, with three different target bins;
# a miss here is a regression of the model, the checkpoint loading or the rendering it sees.
# On the schema-2 scenes below (held-out hues for every bin, an object of any colour, laid out
# for its 64 px camera) it is right on 27 of seeds 0-39, so these three are a check of the
# machinery, not of its rate.
SEEDS = (1, 4, 8)


@pytest.fixture(scope="module")
def shipped():
    return make_goal_predictor("mlma-daml++")


def predicted_goal(predictor, seed: int):
    """The goal the station's goal system outputs for pick-to-bin's scene `seed`."""
    camera = dataclasses.replace(CameraSpec(), width=predictor.resolution, height=predictor.resolution)
    scenario = sample_scenario(seed, camera=camera, held_out=True)
    demonstration = demonstration_for(scenario, "human")
    station = build_station(scenario, None, predictor=predictor)
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, scenario)
    station.goal_system.set_demonstration(demonstration)
    goal_context = station.goal_system.GetMyContextFromRoot(context)
    return scenario, station.goal_system.GetOutputPort("goal_position").Eval(goal_context).copy()


def test_the_shipped_model_is_the_64_px_checkpoint(shipped):
    assert shipped.resolution == 64 and shipped.head == "C"


@pytest.mark.parametrize("seed", SEEDS)
def test_the_shipped_model_picks_the_target_bin(shipped, seed):
    scenario, goal = predicted_goal(shipped, seed)
    assert goal.shape == (3,) and np.all(np.isfinite(goal))
    distances = [float(np.hypot(goal[0] - b.x, goal[1] - b.y)) for b in scenario.bins]
    assert distances[scenario.target_bin] <= SUCCESS_RADIUS, (scenario.target_bin, distances)
    assert int(np.argmin(distances)) == scenario.target_bin, (scenario.target_bin, distances)
