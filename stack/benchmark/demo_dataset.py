"""The benchmark's splits as jobs: which tasks and scenes each split holds, the seeds of each
(derived per episode, no shared generator), and the rendering of one job into episodes."""

from __future__ import annotations

import dataclasses

import numpy as np

from perception.augment import augment, augmentation_of_test2_copy
from perception.errors import UserError
from perception.grid import GRID_SIZE, world_to_cell
from stack.sim.camera import camera_calibration, camera_intrinsics, camera_pose
from stack.benchmark.demos import (
    HUMAN_CAMERA,
    DemoFailure,
    HumanLook,
    place_position,
    render_human_demo,
    render_query_only,
    render_robot_demo_and_query,
)
from stack.sim.scenario import CameraSpec, Scenario
from stack.benchmark import conjunction
from stack.benchmark.conjunction_sampler import CONJUNCTION_HUMAN_CAMERA, sample_conjunction_scenario
from stack.benchmark.scenario_sampler import SamplingError, sample_scenario
from stack.benchmark.tasks import sample_task

TEST2_COPIES = 20
_MAX_ATTEMPTS = 6
# Seeds of test1 and test2 are the same tasks and scenes; test3 and test4 have their own; the
# conjunction track's streams are apart from the paper track's.
_SPLIT_SEED_STREAM = {
    ("paper", "train"): 0, ("paper", "test1"): 1, ("paper", "test2"): 1, ("paper", "test3"): 3,
    ("conjunction", "train"): 10, ("conjunction", "test1"): 11, ("conjunction", "test2"): 11,
    ("conjunction", "test3"): 13, ("conjunction", "test4"): 14,
}


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    name: str
    num_tasks: int
    scenes_per_task: int
    held_out: bool
    support_domain: str | None  # the domain of scene 0's demo in a test split; None: train
    track: str = "paper"

    def demo_domains(self, scene_index: int) -> tuple[str, ...]:
        if self.support_domain is None:
            return ("human", "robot")
        return (self.support_domain,) if scene_index == 0 else ()


DEFAULT_SPLITS = {
    "train": SplitSpec("train", 1920, 5, False, None),
    "test1": SplitSpec("test1", 160, 2, True, "human"),
    "test2": SplitSpec("test2", 160, 2, True, "human"),
    "test3": SplitSpec("test3", 160, 2, True, "robot"),
}
CONJUNCTION_SPLITS = {
    "train": SplitSpec("train", 1920, 5, False, None, "conjunction"),
    "test1": SplitSpec("test1", 160, 2, True, "human", "conjunction"),
    "test2": SplitSpec("test2", 160, 2, True, "human", "conjunction"),
    "test3": SplitSpec("test3", 160, 2, True, "robot", "conjunction"),
    "test4": SplitSpec("test4", 160, 2, True, "human", "conjunction"),
}
TRACK_SPLITS = {"paper": DEFAULT_SPLITS, "conjunction": CONJUNCTION_SPLITS}


def split_spec(track: str, split: str) -> SplitSpec:
    """The split of a track; ValueError naming the option when the pair does not exist."""
    if track not in TRACK_SPLITS:
        raise UserError(f"--track must be one of {', '.join(TRACK_SPLITS)}, got '{track}'")
    splits = TRACK_SPLITS[track]
    if split not in splits:
        raise UserError(f"--split {split} does not exist on the {track} track (its splits: {', '.join(splits)})")
    return splits[split]


@dataclasses.dataclass(frozen=True)
class Job:
    split: SplitSpec
    task_id: int
    scene_index: int
    seed: int
    resolution: int

    @property
    def index(self) -> int:
        return self.task_id * self.split.scenes_per_task + self.scene_index


def jobs_for(split: SplitSpec, seed: int, resolution: int) -> list[Job]:
    return [
        Job(split, task, scene, seed, resolution)
        for task in range(split.num_tasks)
        for scene in range(split.scenes_per_task)
    ]


def episode_id(job: Job, copy: int = 0) -> int:
    return job.index * 32 + copy


def cameras(resolution: int, track: str = "paper") -> tuple[CameraSpec, CameraSpec]:
    """The robot and human cameras of a track at `resolution`. The conjunction track's human
    camera stands closer, so that its smaller bins' patterns read in the demo."""
    robot = dataclasses.replace(CameraSpec(), width=resolution, height=resolution)
    human = CONJUNCTION_HUMAN_CAMERA if track == "conjunction" else HUMAN_CAMERA
    return robot, dataclasses.replace(human, width=resolution, height=resolution)


def task_appearance(split: SplitSpec, seed: int, task_id: int):
    stream = np.random.SeedSequence([seed, _SPLIT_SEED_STREAM[split.track, split.name], task_id])
    rng = np.random.default_rng(stream)
    if split.track == "conjunction":
        return conjunction.sample_task(rng, conjunction.SPLIT_VALUES[split.name])
    return sample_task(rng, held_out=split.held_out)


def scene_seed(job: Job, attempt: int) -> int:
    stream = np.random.SeedSequence(
        [job.seed, _SPLIT_SEED_STREAM[job.split.track, job.split.name], job.task_id, 1000 + job.scene_index, attempt]
    )
    return int(stream.generate_state(1)[0] & 0x7FFFFFFF)


def render_job(job: Job) -> list[dict]:
    """The episodes of one scene: one, or TEST2_COPIES augmented copies of a test2 support."""
    appearance = task_appearance(job.split, job.seed, job.task_id)
    robot_camera, human_camera = cameras(job.resolution, job.split.track)
    domains = job.split.demo_domains(job.scene_index)
    for attempt in range(_MAX_ATTEMPTS):
        seed = scene_seed(job, attempt)
        try:
            scenario = scene_for(job.split, seed, appearance, robot_camera, human_camera)
            episode = _render_scene(job, scenario, appearance, domains, human_camera, seed)
            break
        except (DemoFailure, SamplingError):
            continue
    else:
        raise RuntimeError(f"task {job.task_id} scene {job.scene_index}: no usable scene in {_MAX_ATTEMPTS} tries")
    if job.split.name != "test2" or job.scene_index != 0:
        return [episode]
    copies = []
    for copy in range(TEST2_COPIES):
        name = augmentation_of_test2_copy(copy)
        augmented = dict(episode, id=episode_id(job, copy), augmentation=name)
        augmented["human_frames"] = augment(episode["human_frames"], name, seed=episode["scene_seed"] * 31 + copy)
        copies.append(augmented)
    return copies


def scene_for(split: SplitSpec, seed: int, appearance, robot_camera: CameraSpec, human_camera: CameraSpec) -> Scenario:
    """The scene of a job's seed on the split's track, every bin in view of both cameras."""
    if split.track == "conjunction":
        return sample_conjunction_scenario(
            seed, appearance, conjunction.SPLIT_VALUES[split.name], robot_camera, (human_camera,)
        )
    return sample_scenario(seed, task=appearance, camera=robot_camera, extra_cameras=(human_camera,), held_out=split.held_out)


def _render_scene(job, scenario: Scenario, appearance, domains, human_camera, seed) -> dict:
    episode = {
        "id": episode_id(job),
        "task_id": job.task_id,
        "scene_index": job.scene_index,
        "scene_seed": seed,
        "target_index": scenario.target_bin,
        "augmentation": "",
        "task_appearance": dataclasses.asdict(appearance),
    }
    if "robot" in domains:
        episode["robot_frames"], episode["query_frame"] = render_robot_demo_and_query(scenario)
    else:
        episode["query_frame"] = render_query_only(scenario)
    if "human" in domains:
        look = HumanLook.sample(np.random.default_rng(seed + 1))
        episode["human_frames"] = render_human_demo(scenario, look, human_camera)
        episode["human_camera_K"] = camera_intrinsics(human_camera).K
        episode["human_camera_X_WC"] = camera_pose(human_camera)
    episode.update(scene_labels(scenario))
    return episode


def scene_labels(scenario: Scenario) -> dict:
    """The stored geometry and the labels computed from it."""
    target = scenario.target
    target_centre_W = np.array([target.x, target.y, target.height])
    calibration = camera_calibration(scenario.camera)
    return {
        "bins_pose": np.array([[b.x, b.y, b.yaw] for b in scenario.bins]),
        "bins_size": np.array([[b.length, b.width, b.height] for b in scenario.bins]),
        "bins_rgba": np.array([b.rgba for b in scenario.bins]),
        "bins_shape": [b.shape for b in scenario.bins],
        "bins_pattern": [b.pattern for b in scenario.bins],
        "object_pose": np.array([scenario.object.x, scenario.object.y, scenario.object.yaw]),
        "object_size": np.array(scenario.object.size, dtype=float),
        "object_rgba": np.array(scenario.object.rgba, dtype=float),
        "object_shape": [scenario.object.shape],
        "target_centre_W": target_centre_W,
        "place_W": place_position(scenario),
        "grid_cell": np.array(world_to_cell(target_centre_W, calibration, GRID_SIZE)),
        "robot_camera_K": calibration.K,
        "robot_camera_X_WC": calibration.X_WC,
    }
