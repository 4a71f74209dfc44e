"""Perception in the diagram, on rendered scenes: the object to pick found by its description,
its pose from the cloud, named failures, and a perceived episode that does not trust the
scenario's object pose."""

from __future__ import annotations

import colorsys
import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from learned.predictors.registry import make_goal_predictor
from perception.objects import ObjectDescription, chromaticity, yaw_error
from stack.sim.episode import run_episode
from stack.sim.station import build_station, set_initial_state


def _perceive(scenario):
    station = build_station(scenario)
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, scenario)
    return station, station.perception.GetMyContextFromRoot(context)


def _unlike_anything_in(scenario) -> list[float]:
    """An object colour far from every distractor's (so the test does not depend on the draw)."""
    for hue in np.linspace(0.0, 1.0, 24, endpoint=False):
        rgb = colorsys.hsv_to_rgb(hue, 0.85, 0.85)
        if all(np.linalg.norm(chromaticity(rgb) - chromaticity(d.rgba[:3])) > 0.15 for d in scenario.distractors):
            return [*rgb, 1.0]
    raise AssertionError("no free colour")


def test_the_perception_system_finds_the_described_object_and_its_pose(scenario_seed0):
    station, context = _perceive(scenario_seed0)
    perception = station.perception
    found = perception.GetOutputPort("object_to_pick").Eval(context)
    truth = scenario_seed0.object
    assert np.linalg.norm(found.p_WO - [truth.x, truth.y, truth.size[2] / 2]) < 0.005
    # Yaw is read from about 5 x 5 pixels of the block's top: a few degrees (docs/perception.md).
    assert math.degrees(yaw_error(found.yaw, truth.yaw, math.pi / 2)) < 5.0
    assert perception.GetOutputPort("failure").Eval(context) == ""
    objects = perception.GetOutputPort("objects").Eval(context)
    assert len(objects) >= len(scenario_seed0.bins) + 1
    obstacles = perception.GetOutputPort("obstacles").Eval(context)
    assert obstacles and max(b.centre[2] + b.size[2] / 2 for b in obstacles) < 0.1  # the robot is left out
    assert perception.GetOutputPort("point_cloud").Eval(context).size() > 1000


def test_the_colour_to_look_for_comes_from_the_scenario(scenario_seed0):
    recoloured = dataclasses.replace(
        scenario_seed0, object=dataclasses.replace(scenario_seed0.object, rgba=_unlike_anything_in(scenario_seed0))
    )
    station, context = _perceive(recoloured)
    found = station.perception.GetOutputPort("object_to_pick").Eval(context)
    assert found is not None and np.linalg.norm(found.p_WO[:2] - [recoloured.object.x, recoloured.object.y]) < 0.005
    # The old colour, asked for explicitly, is nowhere on the table now.
    station.perception.set_description(context, ObjectDescription(tuple(scenario_seed0.object.rgba[:3]), "box"))
    assert station.perception.GetOutputPort("object_to_pick").Eval(context) is None
    assert station.perception.GetOutputPort("failure").Eval(context).startswith("object_not_found: ")


def test_an_all_nan_depth_image_is_a_named_failure_not_a_crash(scenario_seed0):
    station = build_station(scenario_seed0)
    perception = station.perception
    context = perception.CreateDefaultContext()
    size = (scenario_seed0.camera.width, scenario_seed0.camera.height)
    depth = ImageDepth32F(*size)
    depth.mutable_data[:] = np.nan
    perception.GetInputPort("depth_image").FixValue(context, AbstractValue.Make(depth))
    perception.GetInputPort("color_image").FixValue(context, AbstractValue.Make(ImageRgba8U(*size)))
    assert perception.GetOutputPort("failure").Eval(context).startswith("no_depth: ")
    assert perception.GetOutputPort("object_to_pick").Eval(context) is None


@pytest.mark.parametrize("case", ["absent", "twin"])
def test_an_object_not_found_or_ambiguous_fails_the_episode_before_planning(scenario_seed0, case):
    if case == "absent":
        scenario = dataclasses.replace(scenario_seed0, pick=dataclasses.replace(
            scenario_seed0.pick, rgb=list(_unlike_anything_in(scenario_seed0)[:3])))
    else:  # a distractor painted like the object: two equally good candidates
        distractors = list(scenario_seed0.distractors)
        distractors[0] = dataclasses.replace(distractors[0], rgba=list(scenario_seed0.object.rgba),
                                             size=list(scenario_seed0.object.size), shape="box")
        scenario = dataclasses.replace(scenario_seed0, distractors=distractors)
    result = run_episode(scenario, make_goal_predictor("oracle"))
    assert not result.success and result.planning_time_s == 0.0 and result.simulated_time_s == 0.0
    assert result.failure_reason.startswith("object_not_found: " if case == "absent" else "ambiguous_object: ")
    assert result.state == "perceived" and result.perception_time_s > 0


def test_a_perceived_episode_succeeds_where_the_scenario_is_wrong_about_the_object(scenario_seed0):
    """The plant holds the object where the scenario says; the robot is told it stands 10 cm
    away. Planning from the camera picks it; planning from the scenario grasps air."""
    actual = scenario_seed0
    told = dataclasses.replace(actual, object=dataclasses.replace(actual.object, x=actual.object.x + 0.10))
    oracle = make_goal_predictor("oracle")
    perceived = run_episode(told, oracle, state="perceived", actual=actual)
    assert perceived.success, perceived.failure_reason
    assert perceived.object_position_error_cm < 0.5  # against where the plant has it
    privileged = run_episode(told, oracle, state="privileged", actual=actual)
    assert not privileged.success
    assert privileged.object_position_error_cm is None and privileged.perception_time_s is None


def test_meshcat_shows_the_cloud_the_clusters_and_the_obstacles(scenario_seed0):
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.math import RigidTransform

    from stack.sim.perception_view import PERCEPTION_PATH, draw_perception

    station, context = _perceive(scenario_seed0)
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    draw_perception(meshcat, station.perception.estimate(context), RigidTransform([0.3, 0.0, 0.05]))
    for part in ("point_cloud", "clusters/0", "obstacles/0", "grasp/finger0"):
        assert meshcat.HasPath(f"/drake/{PERCEPTION_PATH}/{part}")
