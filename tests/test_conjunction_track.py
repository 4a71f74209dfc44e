"""The benchmark's tracks: the conjunction track's attribute cube, held-out hygiene on both
tracks, the targetness and structure checks, schema 2, and make-demos' bad input."""

from __future__ import annotations

import colorsys
import subprocess
import sys

import h5py
import numpy as np
import pytest

from learned.data.dataset import DatasetError, open_dataset
from stack.benchmark import conjunction
from stack.benchmark.conjunction_sampler import sample_conjunction_scenario
from stack.benchmark.demo_dataset import CONJUNCTION_SPLITS, cameras, split_spec, task_appearance
from stack.benchmark.inspection import structure_reader, targetness_check
from stack.benchmark.scenario_sampler import sample_scenario
from stack.benchmark.tasks import HUE_MARGIN, hue_distance, in_training_hue_range, is_held_out_hue


def _hue(rgba) -> float:
    return colorsys.rgb_to_hsv(*rgba[:3])[0]


def _attributes(bin_spec) -> tuple:
    return (round(_hue(bin_spec.rgba), 9), bin_spec.shape, bin_spec.pattern)


def _scenes(split: str, count: int):
    robot, human = cameras(64, "conjunction")
    values = conjunction.SPLIT_VALUES[split]
    spec = CONJUNCTION_SPLITS[split]
    for task_id in range(count):
        task = task_appearance(spec, 0, task_id)
        yield task, sample_conjunction_scenario(1000 + task_id, task, values, robot, (human,))


def test_every_conjunction_scene_is_the_whole_attribute_cube():
    for task, scenario in _scenes("train", 4):
        bins = [_attributes(b) for b in scenario.bins]
        assert len(bins) == conjunction.NUM_BINS == len(set(bins))
        target = bins[scenario.target_bin]
        assert target == (round(task.hue, 9), task.shape, task.pattern)
        for attribute in range(3):  # one decoy equal on the other two attributes, different on this one
            decoys = [b for b in bins if b[attribute] != target[attribute]
                      and all(b[k] == target[k] for k in range(3) if k != attribute)]
            assert len(decoys) == 1
        for attribute in range(3):  # two values of each attribute, four bins each
            assert sorted(np.unique([b[attribute] for b in bins], return_counts=True)[1]) == [4, 4]


def test_held_out_values_never_reach_a_training_scene():
    for _, scenario in _scenes("train", 6):
        for spec in scenario.bins:
            assert in_training_hue_range(_hue(spec.rgba))
            assert spec.shape != conjunction.HELD_OUT_SHAPE and spec.pattern != conjunction.HELD_OUT_PATTERN
        for spec in [scenario.object, *scenario.distractors]:
            assert in_training_hue_range(_hue(spec.rgba))
    for split in ("test1", "test4"):
        for task, scenario in _scenes(split, 4):
            assert all(is_held_out_hue(_hue(b.rgba)) for b in scenario.bins)
            if split == "test4":
                assert (task.shape, task.pattern) == (conjunction.HELD_OUT_SHAPE, conjunction.HELD_OUT_PATTERN)


def test_training_and_held_out_hues_keep_the_margin():
    hues = np.linspace(0.0, 1.0, 20001, endpoint=False)
    training = hues[[in_training_hue_range(h) for h in hues]]
    held_out = hues[[is_held_out_hue(h) for h in hues]]
    gap = min(min(hue_distance(h, t) for t in training[::5]) for h in held_out[::5])
    assert gap >= HUE_MARGIN - 1e-3


def test_paper_track_scenes_keep_held_out_hues_apart():
    for seed in range(6):
        test_scene = sample_scenario(seed, held_out=True)
        assert all(is_held_out_hue(_hue(b.rgba)) for b in test_scene.bins)
        train_scene = sample_scenario(seed, held_out=False)
        assert all(in_training_hue_range(_hue(b.rgba)) for b in train_scene.bins)
        assert all(in_training_hue_range(_hue(d.rgba)) for d in train_scene.distractors)


class _Scenes:
    """A stand-in for a DemoDataset holding only the scene geometry the checks read."""

    path = "<scenes>"

    def __init__(self, scenarios):
        self._scenarios = scenarios
        self.episode_names = [f"{k:06d}" for k in range(len(scenarios))]

    def __len__(self):
        return len(self._scenarios)

    def attribute(self, name):
        return {"task_id": list(range(len(self._scenarios))), "target_index": [s.target_bin for s in self._scenarios],
                "augmentation": [""] * len(self._scenarios)}[name]

    def fields_of(self, index, names):
        scenario = self._scenarios[index]
        return {"bins_rgba": np.array([b.rgba for b in scenario.bins]), "bins_shape": [b.shape for b in scenario.bins],
                "bins_pattern": [b.pattern for b in scenario.bins]}


def test_targetness_and_structure_at_chance_on_the_conjunction_track():
    scenes = _Scenes([scenario for _, scenario in _scenes("train", 24)])
    check = targetness_check(scenes)
    assert check["chance"] == pytest.approx(1 / 8)
    # Every bin of a cube scene relates to the others alike: the structure reader ties all 8.
    assert check["structure_reader_accuracy"] == pytest.approx(1 / 8)
    assert check["best_accuracy"] <= 0.3  # 12 scored scenes: chance 12.5%, allowing sampling noise


def test_the_paper_track_gives_its_target_away_to_the_structure_reader():
    """Documented, not fixed: the paper track's scenes are built around their target."""
    scenes = [sample_scenario(seed, held_out=False) for seed in range(12)]
    accuracy = structure_reader([(k, s.target_bin, [
        {"hue": _hue(b.rgba), "shape": b.shape, "pattern": b.pattern} for b in s.bins]) for k, s in enumerate(scenes)])
    chance = np.mean([1 / len(s.bins) for s in scenes])
    assert accuracy > chance


def test_split_spec_names_the_option_on_bad_input():
    with pytest.raises(ValueError, match="--track"):
        split_spec("colour", "train")
    with pytest.raises(ValueError, match="test4 does not exist on the paper track"):
        split_spec("paper", "test4")
    assert split_spec("conjunction", "test4").name == "test4"


@pytest.mark.parametrize("arguments, words", [
    (["--track", "colour", "--split", "train"], "--track"),
    (["--track", "paper", "--split", "test4"], "test4"),
    (["--track", "conjunction", "--split", "test9"], "--split test9"),
])
def test_make_demos_refuses_bad_track_or_split_in_one_line(tmp_path, arguments, words):
    out = tmp_path / "split.h5"
    result = subprocess.run([sys.executable, "-m", "stack.cli.make_demos", *arguments, "--out", str(out)],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2
    assert words in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_version_1_files_read_as_plain_paper_bins_and_unknown_versions_refused(tmp_path, test1_file):
    old = tmp_path / "v1.h5"
    old.write_bytes(test1_file.read_bytes())
    with h5py.File(old, "a") as file:
        file.attrs["schema_version"] = 1
        del file.attrs["track"]
        for group in file["episodes"].values():
            for name in ("bins_pattern", "object_pose", "object_size", "object_rgba", "object_shape"):
                del group[name]
    with open_dataset(old) as dataset:
        assert dataset.attrs["track"] == "paper"
        episode = dataset.episode(0)
        assert episode["bins_pattern"] == ["plain"] * len(episode["bins_shape"])
    with h5py.File(old, "a") as file:
        file.attrs["schema_version"] = 3
    with pytest.raises(DatasetError, match="schema_version 3; this code reads versions 1, 2"):
        open_dataset(old)


def test_test2_holds_corruptions_nothing_in_training_was_fitted_on():
    import inspect as source

    import learned.data.task_data
    import learned.training.colour_corrector
    import perception.corruption_levels
    from perception.augment import UNSEEN_IN_TRAINING, augment, augmentation_of_test2_copy

    assert set(UNSEEN_IN_TRAINING) <= {augmentation_of_test2_copy(i) for i in range(20)}
    for module in (learned.data.task_data, learned.training.colour_corrector, perception.corruption_levels):
        text = source.getsource(module)
        assert not any(name in text for name in UNSEEN_IN_TRAINING + ("JPEG_QUALITY", "MOTION_BLUR"))
    frames = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    for name in UNSEEN_IN_TRAINING:
        out = augment(frames, name, seed=3)
        assert out.shape == frames.shape and out.dtype == np.uint8 and not np.array_equal(out, frames)
        assert np.array_equal(out, augment(frames, name, seed=3))
