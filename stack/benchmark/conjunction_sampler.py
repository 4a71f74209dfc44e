"""Seeded scenes of the conjunction track: the eight bins of the task's attribute cube on two
rows of four slots (jittered in radius, bearing and yaw), the held object, and up to three
loose distractors, every bin inside the robot camera's view and the arm's reach."""

from __future__ import annotations

import math

import numpy as np

from perception.camera_model import KINECT_V2_SQUARE, points_in_view
from stack.benchmark import conjunction
from stack.benchmark.scenario_sampler import (
    ITEM_CLEARANCE,
    OBJECT_CLEARANCE,
    SamplingError,
    _is_free,
    _place_loose,
    sample_distractor_shape,
    sample_object_shape,
)
from stack.benchmark.tasks import NoFreeHue, object_rgba
from stack.sim.camera import camera_intrinsics, camera_pose
from stack.sim.scenario import BinSpec, CameraSpec, LooseObjectSpec, Scenario, bin_footprint

# The human camera of the conjunction track: the paper track's Kinect V2 lens, nearer the
# table and steeper, so that a bin spans about as many pixels as in the robot camera.
CONJUNCTION_HUMAN_CAMERA = CameraSpec(
    horizontal_fov_deg=math.degrees(KINECT_V2_SQUARE.horizontal_fov()),
    eye=[0.40, -0.62, 1.05],
    target=[0.44, 0.0, 0.0],
)
# (radius, bearing) of the slots' centres, from the UR5's base axis.
SLOT_RADII = (0.40, 0.60)
SLOT_BEARINGS = {0.40: (-48.0, -16.0, 16.0, 48.0), 0.60: (-39.0, -13.0, 13.0, 39.0)}
RADIUS_JITTER = 0.02
BEARING_JITTER_DEG = 3.0
OBJECT_RADIUS = (0.24, 0.72)
DISTRACTORS = (0, 3)  # loose ones; the seven other bins count as distractors too
_SLOT_TRIES = 60
_MAX_LAYOUTS = 40


def sample_conjunction_scenario(
    seed: int,
    task: conjunction.BinAppearance,
    values: conjunction.TrackValues,
    camera: CameraSpec | None = None,
    extra_cameras: tuple[CameraSpec, ...] = (),
) -> Scenario:
    rng = np.random.default_rng(seed)
    camera = camera or CameraSpec()
    views = [(camera_intrinsics(c), camera_pose(c)) for c in (camera, *extra_cameras)]
    appearances, target = conjunction.scene_bin_appearances(rng, task, values)
    num_loose = int(rng.integers(DISTRACTORS[0], DISTRACTORS[1] + 1))
    for _ in range(_MAX_LAYOUTS):
        try:
            return _layout(rng, seed, appearances, target, num_loose, camera, views, values.held_out_hues)
        except (SamplingError, NoFreeHue):
            continue
    raise SamplingError(f"seed {seed}: found no layout for the conjunction scene")


def _layout(rng, seed, appearances, target, num_loose, camera, views, held_out) -> Scenario:
    scenario = Scenario(seed=seed, camera=camera, target_bin=target)
    slots = [(radius, bearing) for radius in SLOT_RADII for bearing in SLOT_BEARINGS[radius]]
    footprints: list[np.ndarray] = []
    for index, (appearance, (radius, bearing)) in enumerate(zip(appearances, slots)):
        length, width = conjunction.BIN_SIZES[appearance.shape]
        for _ in range(_SLOT_TRIES):
            r = radius + rng.uniform(-RADIUS_JITTER, RADIUS_JITTER)
            b = math.radians(bearing + rng.uniform(-BEARING_JITTER_DEG, BEARING_JITTER_DEG))
            candidate = BinSpec(
                name=f"bin{index}", x=float(r * math.cos(b)), y=float(r * math.sin(b)),
                yaw=float(rng.uniform(-math.pi, math.pi)), length=length, width=width,
                rgba=appearance.rgba, shape=appearance.shape, pattern=appearance.pattern,
            )
            corners = bin_footprint(candidate)
            rim = np.column_stack([corners, np.full(len(corners), candidate.height)])
            if _is_free(bin_footprint(candidate, ITEM_CLEARANCE), footprints) and all(
                points_in_view(K, X_WC, rim, margin_px=0.015 * K.width) for K, X_WC in views
            ):
                scenario.bins.append(candidate)
                footprints.append(bin_footprint(candidate, ITEM_CLEARANCE))
                break
        else:
            raise SamplingError(f"seed {seed}: no room for bin {index}")
    shape, size = sample_object_shape(rng)
    scenario.object = _place_loose(
        rng, footprints, "object", shape, size, object_rgba(rng, sorted({a.hue for a in appearances}), held_out),
        OBJECT_RADIUS, OBJECT_CLEARANCE,
    )
    for index in range(num_loose):
        shape, size = sample_distractor_shape(rng, (0.03, 0.05), (0.03, 0.06))
        scenario.distractors.append(
            _place_loose(rng, footprints, f"distractor{index}", shape, size,
                         conjunction.distractor_rgba(rng, held_out), (0.22, 0.75), ITEM_CLEARANCE)
        )
    return scenario
