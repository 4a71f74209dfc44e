import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


@pytest.fixture(scope="session")
def scenario_seed0():
    from stack.scenario_sampler import sample_scenario

    return sample_scenario(0)


@pytest.fixture(scope="session")
def approach_world(scenario_seed0):
    from stack.planning_worlds import build_planning_world

    return build_planning_world(scenario_seed0)
