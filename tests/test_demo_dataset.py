import collections
import json
import shutil

import h5py
import numpy as np
import pytest

from learned.data.dataset import DatasetError, open_dataset
from learned.training.evaluation import evaluate_offline, evaluation_pairs, spread_pairs
from learned.predictors.registry import make_goal_predictor
from perception.augment import AUGMENTATIONS, augmentation_of_test2_copy
from perception.calibration import CameraCalibration
from perception.grid import world_to_cell
from planner.grasp import grasp_height
from conftest import DEMO_RESOLUTION as RESOLUTION
from stack.cli.make_demos import main as make_demos
from stack.benchmark.demo_dataset import DEFAULT_SPLITS, task_appearance
from stack.benchmark.tasks import hue_distance, is_held_out_hue

def test_tiny_train_split_generates_reloads_and_validates(train_file):
    with open_dataset(train_file) as dataset:
        assert len(dataset) == 2 and dataset.attrs["split"] == "train"
        for index in range(len(dataset)):
            episode = dataset.episode(index)
            assert episode["human_frames"].shape == (3, RESOLUTION, RESOLUTION, 3)
            assert episode["robot_frames"].dtype == np.uint8
            # The query is the robot camera's first frame of the scene.
            np.testing.assert_array_equal(episode["query_frame"], episode["robot_frames"][0])
            # Something moves between the first and the last frame of each demonstration.
            for key in ("human_frames", "robot_frames"):
                assert np.abs(episode[key][2].astype(int) - episode[key][0]).sum() > 0


def test_labels_are_recomputed_from_the_stored_geometry(train_file):
    with open_dataset(train_file) as dataset:
        for index in range(len(dataset)):
            episode = dataset.episode(index)
            target = episode["target_index"]
            x, y, _ = episode["bins_pose"][target]
            height = episode["bins_size"][target][2]
            np.testing.assert_allclose(episode["target_centre_W"], [x, y, height])
            np.testing.assert_allclose(
                episode["place_W"], [x, y, height + 0.025 + grasp_height(0.06)], atol=1e-9
            )
            calibration = CameraCalibration(
                episode["robot_camera_K"], episode["robot_camera_X_WC"], RESOLUTION, RESOLUTION
            )
            assert tuple(episode["grid_cell"]) == world_to_cell(episode["target_centre_W"], calibration)
            appearance = episode["task_appearance"]
            assert episode["bins_shape"][target] == appearance["shape"]


def test_scenes_hold_hard_negatives(train_file):
    with open_dataset(train_file) as dataset:
        for index in range(len(dataset)):
            episode = dataset.episode(index)
            target = episode["target_index"]
            import colorsys

            hues = [colorsys.rgb_to_hsv(*rgba[:3])[0] for rgba in episode["bins_rgba"]]
            shapes = episode["bins_shape"]
            others = [i for i in range(len(hues)) if i != target]
            assert any(hue_distance(hues[i], hues[target]) < 0.08 and shapes[i] != shapes[target] for i in others)
            if len(hues) >= 3:
                assert any(shapes[i] == shapes[target] and hue_distance(hues[i], hues[target]) >= 0.2 for i in others)


def test_test_tasks_are_held_out_of_training():
    for task in range(40):
        assert not is_held_out_hue(task_appearance(DEFAULT_SPLITS["train"], 0, task).hue)
        assert is_held_out_hue(task_appearance(DEFAULT_SPLITS["test1"], 0, task).hue)
        assert is_held_out_hue(task_appearance(DEFAULT_SPLITS["test3"], 0, task).hue)


def test_test2_is_test1_with_twenty_augmented_supports(test2_file, test1_file):
    with open_dataset(test2_file) as dataset:
        assert len(dataset) == 21
        pairs = evaluation_pairs(dataset)
        assert len(pairs) == 20
        augmentations = {dataset.episode(s)["augmentation"] for s, _ in pairs}
        assert len(augmentations) == len(AUGMENTATIONS)
        results = evaluate_offline(make_goal_predictor("oracle"), dataset)
        assert all(r.success for r in results)
    with open_dataset(test1_file) as plain, open_dataset(test2_file) as augmented:
        np.testing.assert_array_equal(plain.episode(0)["bins_pose"], augmented.episode(0)["bins_pose"])
        assert not np.array_equal(plain.episode(0)["human_frames"], augmented.episode(0)["human_frames"])


def test_a_strided_test2_scores_every_corruption_in_its_share():
    # test2's layout: per task, 20 support copies (kinds in turn) paired with one query.
    tasks, copies = 8, 20
    task_ids = np.repeat(np.arange(tasks), copies + 1)
    pairs = [(t * (copies + 1) + c, t * (copies + 1) + copies) for t in range(tasks) for c in range(copies)]
    kind = {s: augmentation_of_test2_copy(s % (copies + 1)) for s, _ in pairs}
    subset = spread_pairs(pairs, task_ids, 4)
    assert len(subset) == len(pairs) // 4
    assert {task_ids[s] for s, _ in subset} == set(range(tasks))
    full_counts = collections.Counter(kind[s] for s, _ in pairs)
    assert collections.Counter(kind[s] for s, _ in subset) == {k: n // 4 for k, n in full_counts.items()}
    assert spread_pairs(pairs, task_ids, 1) == pairs


def test_interrupted_run_resumes_without_redoing_parts(tmp_path, monkeypatch):
    import stack.benchmark.generate
    from stack.benchmark.generate import _render_chunk
    from stack.benchmark.demo_dataset import jobs_for

    out = tmp_path / "test3.h5"
    argv = ["--split", "test3", "--tasks", "1", "--resolution", "32", "--out", str(out), "--workers", "1", "--chunk", "1"]
    # Simulate a run that finished its first part and then died.
    parts = tmp_path / "test3.h5.parts"
    parts.mkdir()
    split = DEFAULT_SPLITS["test3"].__class__(**{**DEFAULT_SPLITS["test3"].__dict__, "num_tasks": 1})
    attrs = {"schema_version": 1, "split": "test3", "resolution": 32, "grid_size": 8, "seed": 0,
             "num_tasks": 1, "scenes_per_task": 2}
    first_part = parts / "part_000000.h5"
    _render_chunk((jobs_for(split, 0, 32)[:1], first_part, attrs))
    (parts / "part_000001.h5.tmp").write_bytes(b"half-written")  # a crash mid-write
    with h5py.File(first_part, "r") as part:
        first_frames = part["episodes/000000/robot_frames"][()]
    rendered = []
    real_render_job = stack.benchmark.generate.render_job
    monkeypatch.setattr(stack.benchmark.generate, "render_job", lambda job: rendered.append(job.index) or real_render_job(job))
    assert make_demos(argv) == 0
    assert rendered == [1]  # only the scene whose part was missing
    with open_dataset(out) as dataset:
        assert len(dataset) == 2
        np.testing.assert_array_equal(dataset.episode(0)["robot_frames"], first_frames)
    assert not parts.exists()
    assert make_demos(argv) == 0  # already complete: nothing to do
    assert rendered == [1]


def test_inspect_writes_a_contact_sheet(train_file, tmp_path, capsys):
    sheet = tmp_path / "sheet.png"
    assert make_demos(["--inspect", str(train_file), "--sheet", str(sheet), "--json"]) == 0
    assert sheet.stat().st_size > 1000
    document = json.loads(capsys.readouterr().out)
    assert document["schema"] == "mlma-pick-to-bin/results" and document["kind"] == "inspect-split"
    assert document["metrics"]["demos_by_domain"] == {"human": 2, "robot": 2}
    solved = document["summary"]["nearest_hue_bin_is_target"]
    assert solved["trials"] == 2 and solved["successes"] == document["metrics"]["scenes_solved_by_nearest_hue"]


def test_corrupted_files_are_rejected_with_a_clear_message(train_file, tmp_path):
    with pytest.raises(DatasetError, match="no such dataset file"):
        open_dataset(tmp_path / "missing.h5")
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(train_file.read_bytes()[:5000])
    with pytest.raises(DatasetError, match="truncated.h5"):
        open_dataset(truncated)
    wrong_version = tmp_path / "version.h5"
    shutil.copy(train_file, wrong_version)
    with h5py.File(wrong_version, "a") as file:
        file.attrs["schema_version"] = 99
    with pytest.raises(DatasetError, match="schema_version 99"):
        open_dataset(wrong_version)
    with pytest.raises(DatasetError, match="field 'grid_cell' has dtype float64"):
        open_dataset(_with_field_replaced(train_file, tmp_path / "dtype.h5", "grid_cell", np.array([1.5, 2.5])))
    with pytest.raises(DatasetError, match="field 'query_frame' has shape"):
        open_dataset(_with_field_replaced(train_file, tmp_path / "shape.h5", "query_frame", np.zeros((10, 10, 3), np.uint8)))


def _with_field_replaced(source, path, field, value):
    """A copy of `source` whose first episode's `field` holds `value`."""
    shutil.copy(source, path)
    with h5py.File(path, "a") as file:
        group = file["episodes"][sorted(file["episodes"])[0]]
        del group[field]
        group[field] = value
    return path


def test_make_demos_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    assert make_demos(["--inspect", str(bad)]) == 2
    assert "bad.h5" in capsys.readouterr().err
    assert make_demos(["--split", "train"]) == 2
