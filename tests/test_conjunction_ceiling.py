"""The conjunction track defeats the nothing-learned readers of one or two attributes: on a
40-task test1 split (64 px), hue-histogram, color-match and shape-pattern each succeed at most
50% (the issue's bound; the pre-registered ceiling random bin + 20 points is checked over the
recorded seeds in results/battery_64px.jsonl). Slow: it renders 80 scenes."""

from __future__ import annotations

import pytest

from learned.data.dataset import open_dataset
from learned.predictors.registry import make_goal_predictor
from learned.training.evaluation import evaluate_offline

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def conjunction_test1(tmp_path_factory):
    from stack.cli.make_demos import main as make_demos

    out = tmp_path_factory.mktemp("conjunction") / "test1.h5"
    assert make_demos(["--track", "conjunction", "--split", "test1", "--tasks", "40", "--resolution", "64",
                       "--seed", "7", "--out", str(out), "--workers", "2"]) == 0
    return out


@pytest.mark.parametrize("name", ["hue-histogram", "color-match", "shape-pattern"])
def test_a_reader_of_one_or_two_attributes_stays_at_most_at_half(conjunction_test1, name):
    with open_dataset(conjunction_test1) as dataset:
        results = evaluate_offline(make_goal_predictor(name), dataset)
    assert len(results) == 40
    assert sum(r.success for r in results) <= 20
