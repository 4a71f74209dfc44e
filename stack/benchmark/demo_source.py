"""Demonstrations for a closed-loop episode: rendered on the fly from another scene of the
same task (the target bin's appearance), in the human or the robot domain, or read from a
dataset file (`FILE.h5:INDEX`), whose task then sets the scenes' target bin."""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

from learned.data.dataset import open_dataset
from learned.predictors.interface import Demonstration
from perception.augment import AUGMENTATIONS, augment
from stack.sim.camera import camera_intrinsics, camera_pose
from stack.benchmark.demos import (
    HUMAN_CAMERA,
    DemoFailure,
    HumanLook,
    place_position,
    render_human_demo,
    render_robot_demo_and_query,
)
from stack.sim.scenario import Scenario
from stack.benchmark.scenario_sampler import SamplingError, sample_scenario
from stack.benchmark.tasks import Appearance, is_held_out_hue
from perception.errors import UserError

DEMO_SEED_OFFSET = 7_919_000


def task_of(scenario: Scenario) -> Appearance:
    """The task a scene shows: its target bin's colour (HSV) and shape."""
    target = scenario.target
    hue, saturation, value = colorsys.rgb_to_hsv(*target.rgba[:3])
    return Appearance(hue, saturation, value, target.shape)


def demonstration_for(scenario: Scenario, domain: str, noise: str | None = None, attempts: int = 6) -> Demonstration:
    """A 3-frame demo of the scenario's task in a different scene, seeded by the scenario."""
    if domain not in ("human", "robot"):
        raise UserError(f"demo domain must be 'human' or 'robot', got '{domain}'")
    if noise is not None and noise not in AUGMENTATIONS:
        raise UserError(f"unknown noise '{noise}'; known: {', '.join(AUGMENTATIONS)}")
    camera = scenario.camera
    human_camera = dataclasses.replace(HUMAN_CAMERA, width=camera.width, height=camera.height)
    for attempt in range(attempts):
        seed = DEMO_SEED_OFFSET + 1000 * scenario.seed + attempt
        try:
            task = task_of(scenario)
            scene = sample_scenario(seed, task=task, camera=camera, extra_cameras=(human_camera,),
                                    held_out=is_held_out_hue(task.hue))
            if domain == "human":
                frames = render_human_demo(scene, HumanLook.sample(np.random.default_rng(seed)), human_camera)
                demo_camera = human_camera
            else:
                frames, _ = render_robot_demo_and_query(scene)
                demo_camera = camera
        except (SamplingError, DemoFailure):
            continue
        if noise is not None:
            frames = augment(frames, noise, seed)
        # A robot demo carries its commanded place position (its action); a human video none.
        place_W = place_position(scene) if domain == "robot" else None
        return Demonstration(frames, domain, camera_intrinsics(demo_camera).K, camera_pose(demo_camera), place_W)
    raise UserError(f"no demonstration scene found for seed {scenario.seed}")


def demonstration_from_file(spec: str, domain: str | None = None) -> tuple[Demonstration, Appearance]:
    """The demo of episode INDEX of a dataset file given as 'FILE.h5:INDEX', and its task.
    `domain` picks human or robot frames when the episode holds both (human first otherwise)."""
    path, separator, index_text = spec.rpartition(":")
    if not separator or not index_text.isdigit():
        raise UserError(f"--demo expects FILE.h5:INDEX, got '{spec}'")
    with open_dataset(path) as dataset:
        index = int(index_text)
        if index >= len(dataset):
            raise UserError(f"{path} has {len(dataset)} episodes; there is no index {index}")
        episode = dataset.episode(index)
    stored = [d for d in ("human", "robot") if f"{d}_frames" in episode]
    if domain is not None and domain not in stored or not stored:
        raise UserError(f"episode {index} of {path} holds no {domain or 'human or robot'} demo (it has {stored or 'none'})")
    domain = domain or stored[0]
    task = episode["task_appearance"]
    appearance = Appearance(task["hue"], task["saturation"], task["value"], task["shape"])
    demonstration = Demonstration(
        episode[f"{domain}_frames"], domain, episode[f"{domain}_camera_K"], episode[f"{domain}_camera_X_WC"],
        episode["place_W"] if domain == "robot" else None,
    )
    return demonstration, appearance
