"""Shared fixtures. The tests import the installed package (`make install`), never the checkout
through sys.path; tests/test_installed_package.py checks it."""

import pytest


@pytest.fixture(scope="session")
def scenario_seed0():
    from stack.benchmark.scenario_sampler import sample_scenario

    return sample_scenario(0)


@pytest.fixture(scope="session")
def approach_world(scenario_seed0):
    from stack.sim.planning_worlds import build_planning_world

    return build_planning_world(scenario_seed0)


DEMO_RESOLUTION = 48


def _make_split(tmp_path_factory, split, tasks, scenes=None):
    from stack.cli.make_demos import main as make_demos

    out = tmp_path_factory.mktemp(split) / f"{split}.h5"
    argv = ["--split", split, "--tasks", str(tasks), "--resolution", str(DEMO_RESOLUTION), "--out", str(out),
            "--workers", "1", "--chunk", "1"]
    if scenes:
        argv += ["--scenes-per-task", str(scenes)]
    assert make_demos(argv) == 0
    return out


@pytest.fixture(scope="session")
def train_file(tmp_path_factory):
    """A rendered train split: 1 task, 2 scenes, 48 px."""
    return _make_split(tmp_path_factory, "train", 1, 2)


@pytest.fixture(scope="session")
def test1_file(tmp_path_factory):
    return _make_split(tmp_path_factory, "test1", 1)


@pytest.fixture(scope="session")
def test2_file(tmp_path_factory):
    """test1_file's task with its support demo in 20 corrupted copies."""
    return _make_split(tmp_path_factory, "test2", 1)


@pytest.fixture(scope="session")
def tiny_train(tmp_path_factory):
    """A rendered train split for meta-training: 3 tasks, 2 scenes, 32 px."""
    from stack.cli.make_demos import main as make_demos

    out = tmp_path_factory.mktemp("meta") / "train.h5"
    assert make_demos(["--split", "train", "--tasks", "3", "--scenes-per-task", "2", "--resolution", "32",
                       "--out", str(out), "--workers", "1"]) == 0
    return out
