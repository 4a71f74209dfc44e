"""Seeded random scenes: 3-5 bins and 6-10 distractors in all (the bins other than the
target count as distractors), no overlaps, every bin inside the robot camera's view and
inside the arm's top-down reach.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from perception.camera_model import points_in_view
from perception.objects import AMBIGUITY_MARGIN, COLOUR_TOLERANCE, chromaticity
from stack.sim.camera import camera_intrinsics, camera_pose
from stack.sim.scenario import (
    BinSpec,
    CameraSpec,
    LooseObjectSpec,
    Scenario,
    bin_footprint,
    object_footprint,
    polygons_overlap,
)
from stack.benchmark.tasks import Appearance, NoFreeHue, distractor_rgba, object_rgba, sample_task, scene_bin_appearances

# Radial band (from the UR5's base axis) in which the arm reaches top-down over a bin's rim
# with the object in hand, and the bearing band in front of the robot. The band is kept
# narrow enough that the robot camera frames it tightly: with M = 8, the centre of the true
# grid cell then lies within 8 cm of the bin centre for 96% of bins (measured on 80 scenes),
# against 50% with a wider band and view.
REACH_RADIUS = (0.34, 0.64)
OBJECT_RADIUS = (0.30, 0.55)
BEARING = (-math.radians(56), math.radians(56))
# Clear space around the object to move, so open fingers (10 cm gap, 1.6 cm thick) fit.
OBJECT_CLEARANCE = 0.06
ITEM_CLEARANCE = 0.01
# Outer size (length, width) per bin shape: about the paper's 25 x 17 cm bins.
BIN_SIZES = {
    "rectangular": (0.25, 0.17),
    "striped": (0.25, 0.17),
    "square": (0.20, 0.20),
    "round": (0.21, 0.21),
}
_MAX_TRIES = 200
_MAX_LAYOUTS = 80


class SamplingError(RuntimeError):
    pass


def sample_scenario(
    seed: int,
    num_bins: int | None = None,
    num_distractors: int | None = None,
    task: Appearance | None = None,
    camera: CameraSpec | None = None,
    extra_cameras: tuple[CameraSpec, ...] = (),
    held_out: bool = False,
) -> Scenario:
    """A scene for `task` (drawn from the seed if None: from the held-out hue bands of the
    test splits if `held_out`, else from the training distribution), with every bin in view
    of `camera` (the default robot camera if None) and `extra_cameras`. With `held_out` every
    bin's hue lies in the held-out bands; without, every bin's and distractor's hue keeps out
    of them by the margin."""
    rng = np.random.default_rng(seed)
    num_bins = int(rng.integers(3, 6)) if num_bins is None else num_bins
    num_distractors = int(rng.integers(6, 11)) if num_distractors is None else num_distractors
    # A crowded layout can dead-end; start the layout over, from the same generator.
    for _ in range(_MAX_LAYOUTS):
        try:
            return _sample_layout(
                rng, seed, num_bins, num_distractors, task, camera or CameraSpec(), extra_cameras, held_out
            )
        except (SamplingError, NoFreeHue):
            continue
    raise SamplingError(f"seed {seed}: found no layout for {num_bins} bins and {num_distractors} distractors")


def _sample_layout(rng, seed, num_bins, num_distractors, task, camera, extra_cameras, held_out) -> Scenario:
    num_loose = max(num_distractors - (num_bins - 1), 0)
    scenario = Scenario(seed=seed, camera=camera)
    views = [(camera_intrinsics(c), camera_pose(c)) for c in (camera, *extra_cameras)]
    task = task or sample_task(rng, held_out=held_out)
    appearances, scenario.target_bin = scene_bin_appearances(rng, task, num_bins, held_out)
    footprints: list[np.ndarray] = []
    for index, appearance in enumerate(appearances):
        length, width = BIN_SIZES[appearance.shape]
        for _ in range(_MAX_TRIES):
            x, y = _sample_in_band(rng, REACH_RADIUS)
            candidate = BinSpec(
                name=f"bin{index}", x=x, y=y, yaw=float(rng.uniform(-math.pi, math.pi)),
                length=length, width=width, rgba=appearance.rgba, shape=appearance.shape,
            )
            corners = bin_footprint(candidate)
            rim = np.column_stack([corners, np.full(4, candidate.height)])
            if _is_free(bin_footprint(candidate, ITEM_CLEARANCE), footprints) and (
                np.all(np.hypot(corners[:, 0], corners[:, 1]) > 0.22)
                and all(points_in_view(K, X_WC, rim, margin_px=0.015 * K.width) for K, X_WC in views)
            ):
                scenario.bins.append(candidate)
                footprints.append(bin_footprint(candidate, ITEM_CLEARANCE))
                break
        else:
            raise SamplingError(f"seed {seed}: no room for bin {index}")
    shape, size = sample_object_shape(rng)
    scenario.object = _place_loose(
        rng, footprints, "object", shape, size, object_rgba(rng, [a.hue for a in appearances], held_out),
        OBJECT_RADIUS, OBJECT_CLEARANCE,
    )
    for index in range(num_loose):
        shape, size = sample_distractor_shape(rng, (0.03, 0.06), (0.03, 0.07))
        scenario.distractors.append(
            _place_loose(rng, footprints, f"distractor{index}", shape, size, distractor_rgba(rng, held_out),
                         (0.25, 0.75), ITEM_CLEARANCE)
        )
    return scenario


def sample_distractor_shape(rng: np.random.Generator, sides: tuple[float, float],
                            heights: tuple[float, float]) -> tuple[str, list[float]]:
    """A loose distractor's shape and size: a box (six in ten) or a cylinder, its sides drawn
    from `sides` and its height from `heights` (metres)."""
    shape = "box" if rng.uniform() < 0.6 else "cylinder"
    side = float(rng.uniform(*sides))
    return shape, [side, float(rng.uniform(*sides)) if shape == "box" else side, float(rng.uniform(*heights))]


# A distractor whose colour is this close to the held object's (chromaticity, rgb / sum, the
# measure perception.objects matches colours by) is a twin the operator's "the cyan cylinder"
# cannot tell apart: perception's colour tolerance and ambiguity margin, with room for the
# rendered colour to drift from the specified one (shading and the sensor's noise): the margin
# below.
RENDERED_CHROMATICITY_DRIFT = 0.025
TWIN_CHROMATICITY = COLOUR_TOLERANCE + AMBIGUITY_MARGIN + RENDERED_CHROMATICITY_DRIFT


def with_distinct_pick(scenario: Scenario, held_out: bool) -> Scenario:
    """The scene with every distractor that looks like the held object recoloured, so that the
    object to pick, named by its appearance, is the only one of that look (what an episode of
    pick-to-bin asks for). A recoloured distractor draws from its own generator, seeded by the
    scene's seed and its index, so no other part of the scene changes; the demo datasets keep
    their scenes as `sample_scenario` lays them out."""
    target = chromaticity(scenario.object.rgba[:3])

    def twin(rgba) -> bool:
        return float(np.linalg.norm(chromaticity(rgba[:3]) - target)) < TWIN_CHROMATICITY

    distractors = []
    for index, distractor in enumerate(scenario.distractors):
        if twin(distractor.rgba):
            rng = np.random.default_rng([scenario.seed, 1, index])
            rgba = distractor_rgba(rng, held_out)
            for _ in range(_MAX_TRIES):
                if not twin(rgba):
                    break
                rgba = distractor_rgba(rng, held_out)
            else:
                raise SamplingError(f"seed {scenario.seed}: no colour for {distractor.name} unlike the object's")
            distractor = dataclasses.replace(distractor, rgba=rgba)
        distractors.append(distractor)
    return dataclasses.replace(scenario, distractors=distractors)


def episode_scenario(seed: int, task: Appearance | None = None, held_out: bool = False,
                     resolution: int | None = None) -> Scenario:
    """The scene of one pick-to-bin episode: `sample_scenario`'s scene for the seed, laid out for
    the default robot camera (so a seed is the same scene whatever the goal predictor reads),
    with no distractor that looks like the object to pick (`with_distinct_pick`). With
    `resolution`, the camera renders square images of that size (a learned predictor's input)."""
    scenario = with_distinct_pick(sample_scenario(seed, task=task, camera=CameraSpec(), held_out=held_out), held_out)
    return with_camera_resolution(scenario, resolution)


def with_camera_resolution(scenario: Scenario, resolution: int | None) -> Scenario:
    """The scenario with its robot camera rendering resolution x resolution (None: unchanged)."""
    if resolution is None:
        return scenario
    return dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, width=resolution, height=resolution))


def sample_object_shape(rng: np.random.Generator) -> tuple[str, list[float]]:
    """The held object's shape and size for one scene: a box or a cylinder, 4-5 cm across and
    5-7 cm tall (a size the gripper's 10 cm opening takes)."""
    shape = "box" if rng.uniform() < 0.5 else "cylinder"
    side = float(rng.uniform(0.04, 0.05))
    return shape, [side, float(rng.uniform(0.04, 0.05)) if shape == "box" else side, float(rng.uniform(0.05, 0.07))]


def _sample_in_band(rng, radius_band) -> tuple[float, float]:
    radius = rng.uniform(*radius_band)
    bearing = rng.uniform(*BEARING)
    return float(radius * math.cos(bearing)), float(radius * math.sin(bearing))


def _is_free(footprint: np.ndarray, footprints: list[np.ndarray]) -> bool:
    return not any(polygons_overlap(footprint, other) for other in footprints)


def _place_loose(rng, footprints, name, shape, size, rgba, radius_band, clearance) -> LooseObjectSpec:
    for _ in range(_MAX_TRIES):
        x, y = _sample_in_band(rng, radius_band)
        spec = LooseObjectSpec(
            name=name, shape=shape, size=size, x=x, y=y,
            yaw=float(rng.uniform(-math.pi, math.pi)), rgba=rgba,
        )
        if _is_free(object_footprint(spec, clearance), footprints):
            footprints.append(object_footprint(spec, max(clearance, ITEM_CLEARANCE)))
            return spec
    raise SamplingError(f"no room for {name}")
