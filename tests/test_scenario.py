import math

import numpy as np
import pytest

from perception.camera_model import points_in_view
from stack.sim.camera import camera_intrinsics, camera_pose
from stack.sim.scenario import (
    ScenarioError,
    bin_footprint,
    load_scenario,
    object_footprint,
    polygons_overlap,
    scenario_from_yaml_text,
    scenario_to_yaml_text,
)
from stack.benchmark.scenario_sampler import sample_scenario

GOOD_YAML = """
bins:
  - {name: red, x: 0.5, y: 0.25, rgba: [0.8, 0.1, 0.1, 1.0]}
  - {name: blue, x: 0.5, y: -0.2, yaw: 0.3}
target_bin: 1
object: {x: 0.35, y: 0.0}
distractors:
  - {name: d0, shape: cylinder, size: [0.04, 0.04, 0.05], x: 0.3, y: 0.3}
"""


def test_sampler_is_deterministic_and_meets_the_scene_rules():
    for seed in range(12):
        scenario = sample_scenario(seed)
        assert scenario_to_yaml_text(scenario) == scenario_to_yaml_text(sample_scenario(seed))
        assert 3 <= len(scenario.bins) <= 5
        assert 6 <= (len(scenario.bins) - 1) + len(scenario.distractors) <= 10
        footprints = [bin_footprint(b) for b in scenario.bins]
        footprints += [object_footprint(o) for o in [scenario.object, *scenario.distractors]]
        for i in range(len(footprints)):
            for j in range(i + 1, len(footprints)):
                assert not polygons_overlap(footprints[i], footprints[j])
        intrinsics, X_WC = camera_intrinsics(scenario.camera), camera_pose(scenario.camera)
        for bin_spec in scenario.bins:
            rim = np.column_stack([bin_footprint(bin_spec), np.full(4, bin_spec.height)])
            assert points_in_view(intrinsics, X_WC, rim)
            assert math.hypot(bin_spec.x, bin_spec.y) < 0.7


def test_different_seeds_give_different_scenes():
    assert scenario_to_yaml_text(sample_scenario(1)) != scenario_to_yaml_text(sample_scenario(2))


def test_yaml_round_trip(tmp_path):
    scenario = sample_scenario(3)
    path = tmp_path / "scene.yaml"
    path.write_text(scenario_to_yaml_text(scenario))
    assert scenario_to_yaml_text(load_scenario(path)) == scenario_to_yaml_text(scenario)


def test_hand_written_yaml_loads_with_defaults():
    scenario = scenario_from_yaml_text(GOOD_YAML)
    assert scenario.target.name == "blue"
    assert scenario.target.length == pytest.approx(0.25)
    assert scenario.distractors[0].shape == "cylinder"


@pytest.mark.parametrize(
    "broken, field",
    [
        (GOOD_YAML.replace("x: 0.5, y: 0.25", "x: abc, y: 0.25"), "bins[0].x"),
        (GOOD_YAML.replace("yaw: 0.3", "colour: 0.3"), "bins[1].colour"),
        (GOOD_YAML.replace("target_bin: 1", "target_bin: 4"), "target_bin"),
        (GOOD_YAML.replace("[0.8, 0.1, 0.1, 1.0]", "[0.8, 0.1]"), "bins[0].rgba"),
        (GOOD_YAML.replace("shape: cylinder", "shape: sphere"), "distractors[0].shape"),
        (GOOD_YAML.replace("x: 0.3, y: 0.3", "x: 0.5, y: 0.25"), "distractors[0]"),
        (GOOD_YAML.replace("target_bin: 1", "target_bin: [1]"), "target_bin"),
    ],
)
def test_malformed_yaml_names_the_field(broken, field):
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_yaml_text(broken, source="scene.yaml")


def test_missing_scenario_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_shipped_example_scenario_is_valid():
    from pathlib import Path

    import stack

    scenario = load_scenario(Path(stack.__file__).parent / "scenarios/three_bins.yaml")
    assert len(scenario.bins) == 3 and (len(scenario.bins) - 1) + len(scenario.distractors) == 6


def test_the_object_to_pick_is_described_by_appearance_with_the_objects_own_as_default():
    plain = scenario_from_yaml_text(GOOD_YAML)
    described = plain.pick_description()
    assert described.rgb == tuple(plain.object.rgba[:3]) and described.shape == "box"
    red = scenario_from_yaml_text(GOOD_YAML + "pick: {rgb: [0.8, 0.1, 0.1], shape: cylinder}\n")
    assert red.pick_description().rgb == (0.8, 0.1, 0.1) and red.pick_description().words() == "the red cylinder"
    for bad, says in (("pick: {rgb: [0.8, 0.1]}\n", "pick.rgb"), ("pick: {rgb: [0, 0, 0]}\n", "pick.rgb"),
                      ("pick: {shape: sphere}\n", "pick.shape")):
        with pytest.raises(ScenarioError, match=says):
            scenario_from_yaml_text(GOOD_YAML + bad)


def test_an_episode_scene_holds_no_twin_of_the_object_to_pick():
    """pick-to-bin's scenes (episode_scenario): no distractor's colour is within
    TWIN_CHROMATICITY of the held object's, a distance past what perception's colour match
    accepts; only such distractors' colours change."""
    import dataclasses

    from perception.objects import AMBIGUITY_MARGIN, COLOUR_TOLERANCE, chromaticity
    from stack.benchmark.scenario_sampler import TWIN_CHROMATICITY, episode_scenario

    assert TWIN_CHROMATICITY > COLOUR_TOLERANCE + AMBIGUITY_MARGIN
    changed = 0
    for seed in range(1000, 1100):
        laid_out = sample_scenario(seed)
        episode = episode_scenario(seed)
        target = chromaticity(episode.object.rgba[:3])
        for before, after in zip(laid_out.distractors, episode.distractors):
            assert np.linalg.norm(chromaticity(after.rgba[:3]) - target) >= TWIN_CHROMATICITY
            assert dataclasses.replace(after, rgba=before.rgba) == before
            changed += after.rgba != before.rgba
        assert dataclasses.replace(episode, distractors=laid_out.distractors) == laid_out
    assert changed > 0  # seeds 1013, 1074 and 1094 hold twins
    full, small = episode_scenario(1013), episode_scenario(1013, resolution=64)
    assert (small.camera.width, small.camera.height) == (64, 64)
    assert dataclasses.replace(small, camera=full.camera) == full
