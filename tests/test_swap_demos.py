"""The swapped-demo control: each query shown another task's demo."""

from __future__ import annotations

import numpy as np
import pytest

from learned.data.dataset import open_dataset
from learned.predictors.registry import make_goal_predictor
from learned.training.evaluation import evaluate_offline, swapped_pairs


def test_swapped_pairs_keep_the_query_and_take_another_tasks_demo():
    pairs = [(0, 1), (2, 3), (4, 5), (6, 7)]
    task_ids = [0, 0, 1, 1, 2, 2, 3, 3]
    swapped = swapped_pairs(pairs, task_ids, seed=0)
    assert [q for _, q in swapped] == [q for _, q in pairs]
    assert all(task_ids[s] != task_ids[q] for s, q in swapped)
    assert {s for s, _ in swapped} <= {s for s, _ in pairs}
    assert swapped == swapped_pairs(pairs, task_ids, seed=0)
    with pytest.raises(ValueError, match="two tasks"):
        swapped_pairs([(0, 1)], task_ids)


@pytest.fixture(scope="module")
def two_task_split(tmp_path_factory):
    from stack.cli.make_demos import main as make_demos

    out = tmp_path_factory.mktemp("swap") / "test1.h5"
    assert make_demos(["--split", "test1", "--tasks", "2", "--resolution", "32", "--out", str(out),
                       "--workers", "1", "--chunk", "1"]) == 0
    return out


def test_demo_free_predictors_show_no_swap_gap(two_task_split):
    with open_dataset(two_task_split) as dataset:
        for name, options in (("oracle", {}), ("constant", {"position": (0.42, 0.0, 0.08)})):
            own = evaluate_offline(make_goal_predictor(name, **options), dataset)
            swapped = evaluate_offline(make_goal_predictor(name, **options), dataset, swap_demos=True)
            assert [r.success for r in own] == [r.success for r in swapped]
            assert all(r.task_id != r.query_task_id for r in swapped)
            assert all(r.task_id == r.query_task_id for r in own)
        assert all(r.success for r in evaluate_offline(make_goal_predictor("oracle"), dataset, swap_demos=True))


def test_eval_offline_swaps_demos_and_passes_predictor_options(two_task_split, tmp_path, capsys):
    import json

    from stack.cli.eval_offline import main as eval_offline

    out = tmp_path / "constant.json"
    assert eval_offline(["--predictor", "constant", "--predictor-option", "position=[0.42, 0.0, 0.08]",
                         "--data", str(two_task_split), "--swap-demos", "--json", str(out)]) == 0
    assert "with swapped demos" in capsys.readouterr().out
    document = json.loads(out.read_text())
    assert document["settings"]["swap_demos"] is True
    assert document["settings"]["predictor_options"] == {"position": [0.42, 0.0, 0.08]}
    assert all(r["task_id"] != r["query_task_id"] for r in document["records"])
    assert eval_offline(["--predictor", "constant", "--predictor-option", "position=[0.4",
                         "--data", str(two_task_split)]) == 2
    assert capsys.readouterr().err.strip().endswith("VALUE is not YAML")
    assert eval_offline(["--predictor", "oracle", "--predictor-option", "bogus=1", "--data", str(two_task_split)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "takes no option bogus" in error[0]


def test_every_battery_predictor_runs_swapped(two_task_split):
    from learned.reporting.battery import BATTERY

    with open_dataset(two_task_split) as dataset:
        for name in (*BATTERY, "oracle-cell"):
            options = {"position": (0.42, 0.0, 0.08)} if name == "constant" else {}
            results = evaluate_offline(make_goal_predictor(name, **options), dataset, swap_demos=True)
            assert len(results) == 2 and all(r.task_id != r.query_task_id for r in results)


def test_floor_battery_records_own_and_swapped_and_writes_its_tables(two_task_split, tmp_path, capsys):
    import json

    from learned.cli.floor_battery import MARKERS, main as floor_battery

    record, page = tmp_path / "battery.jsonl", tmp_path / "page.md"
    page.write_text("# Results\n")
    assert floor_battery(["--data", str(two_task_split), "--train", f"paper={two_task_split}",
                          "--predictors", "constant", "oracle", "random", "--record", str(record),
                          "--markdown", str(page)]) == 0
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    assert [r["predictor"] for r in rows] == ["constant", "random", "oracle"]
    oracle = rows[-1]
    assert oracle["own"] == oracle["swapped"] == [2, 2] and oracle["track"] == "paper"
    assert rows[0]["own"] == rows[0]["swapped"]  # the constant reads no demo
    text = page.read_text()
    assert text.startswith("# Results") and MARKERS[0] in text and "| oracle | 100.0" in text
    assert floor_battery(["--data", str(two_task_split), "--train", "colour=x.h5"]) == 2
    assert "--train expects TRACK=TRAIN.h5" in capsys.readouterr().err
