"""The conjunction track: a task is a conjunction of three appearance attributes of the
target bin, its colour (continuous HSV), its shape and the pattern on its floor.

Every scene is the full cube of two values per attribute: the task's colour and one other,
the task's shape and one other, the task's pattern and one other, one bin for each of the
2 x 2 x 2 combinations. So for each attribute there is a decoy equal to the target on the
other two and different on that one, and every bin of a scene stands in the same relation to
the others: the scene alone says nothing about which bin is the target (chance 1/8). A reader
of one attribute is at best at 1/4, of two at 1/2; only the whole conjunction read from the
demo finds the target.

Held-out values: test hues lie in HELD_OUT_HUE_BANDS, at least HUE_MARGIN of the hue circle
from any hue a training scene may hold (bins, held object and distractors alike); test4 holds
out one shape and one pattern that no training scene contains.
"""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

from perception.bin_attributes import PATTERNS, SHAPES  # noqa: F401 (re-exported)
from stack.benchmark.tasks import HELD_OUT_HUE_BANDS, HUE_MARGIN, hue_distance, in_training_hue_range, is_held_out_hue

HELD_OUT_SHAPE = "triangular"
HELD_OUT_PATTERN = "cross"
TRAINING_SHAPES = tuple(s for s in SHAPES if s != HELD_OUT_SHAPE)
TRAINING_PATTERNS = tuple(p for p in PATTERNS if p != HELD_OUT_PATTERN)
# The two colours of a scene differ by at least this much hue.
MIN_COLOUR_SEPARATION = 0.12
NUM_BINS = 8
# Outer size (length, width) per shape: smaller than the paper track's bins so that eight fit
# in the robot camera's view and the arm's reach; across flats for the polygonal shapes.
BIN_SIZES = {
    "rectangular": (0.17, 0.12),
    "square": (0.135, 0.135),
    "round": (0.145, 0.145),
    "hexagonal": (0.14, 0.14),
    "triangular": (0.11, 0.11),
}


@dataclasses.dataclass(frozen=True)
class BinAppearance:
    """One bin's appearance on the conjunction track (also a task: the target's)."""

    hue: float
    saturation: float
    value: float
    shape: str
    pattern: str

    @property
    def rgba(self) -> list[float]:
        return [*colorsys.hsv_to_rgb(self.hue, self.saturation, self.value), 1.0]


@dataclasses.dataclass(frozen=True)
class TrackValues:
    """The attribute values a split draws from."""

    held_out_hues: bool
    task_shapes: tuple[str, ...]
    task_patterns: tuple[str, ...]
    other_shapes: tuple[str, ...] = TRAINING_SHAPES
    other_patterns: tuple[str, ...] = TRAINING_PATTERNS


SPLIT_VALUES = {
    "train": TrackValues(False, TRAINING_SHAPES, TRAINING_PATTERNS),
    "test1": TrackValues(True, TRAINING_SHAPES, TRAINING_PATTERNS),
    "test2": TrackValues(True, TRAINING_SHAPES, TRAINING_PATTERNS),
    "test3": TrackValues(True, TRAINING_SHAPES, TRAINING_PATTERNS),
    # New attribute values: the target has the held-out shape and the held-out pattern.
    "test4": TrackValues(True, (HELD_OUT_SHAPE,), (HELD_OUT_PATTERN,)),
}


def split_hue(rng: np.random.Generator, held_out: bool) -> float:
    """A hue a split may use: inside the held-out bands for a test split, else in the training
    range (outside the bands by at least HUE_MARGIN)."""
    while True:
        hue = float(rng.uniform())
        if (is_held_out_hue(hue) if held_out else in_training_hue_range(hue)):
            return hue


def sample_task(rng: np.random.Generator, values: TrackValues) -> BinAppearance:
    return BinAppearance(
        hue=split_hue(rng, values.held_out_hues),
        saturation=float(rng.uniform(0.55, 0.95)),
        value=float(rng.uniform(0.55, 0.9)),
        shape=str(rng.choice(values.task_shapes)),
        pattern=str(rng.choice(values.task_patterns)),
    )


def scene_bin_appearances(
    rng: np.random.Generator, task: BinAppearance, values: TrackValues
) -> tuple[list[BinAppearance], int]:
    """The eight bins of one scene of `task`, in a random order, and the target's index: the
    cube {task colour, other colour} x {task shape, other shape} x {task pattern, other}."""
    while True:
        other_hue = split_hue(rng, values.held_out_hues)
        if hue_distance(other_hue, task.hue) >= MIN_COLOUR_SEPARATION:
            break
    other_colour = (other_hue, float(rng.uniform(0.55, 0.95)), float(rng.uniform(0.55, 0.9)))
    task_colour = (task.hue, task.saturation, task.value)
    other_shape = str(rng.choice([s for s in values.other_shapes if s != task.shape]))
    other_pattern = str(rng.choice([p for p in values.other_patterns if p != task.pattern]))
    cube = [
        BinAppearance(*colour, shape, pattern)
        for colour in (task_colour, other_colour)
        for shape in (task.shape, other_shape)
        for pattern in (task.pattern, other_pattern)
    ]
    order = rng.permutation(len(cube))
    return [cube[i] for i in order], int(np.flatnonzero(order == 0)[0])


def distractor_rgba(rng: np.random.Generator, held_out: bool) -> list[float]:
    """A loose distractor's colour: any hue in a test scene, a training-range hue in a
    training scene."""
    hue = float(rng.uniform()) if held_out else split_hue(rng, False)
    return [*colorsys.hsv_to_rgb(hue, rng.uniform(0.3, 0.9), rng.uniform(0.4, 0.9)), 1.0]


def describe() -> dict:
    """The track's attribute values, as docs/dataset.md and `make-demos --inspect` print them."""
    return {
        "shapes": list(SHAPES),
        "patterns": list(PATTERNS),
        "held_out_hue_bands": [list(b) for b in HELD_OUT_HUE_BANDS],
        "hue_margin": HUE_MARGIN,
        "held_out_shape": HELD_OUT_SHAPE,
        "held_out_pattern": HELD_OUT_PATTERN,
        "bins_per_scene": NUM_BINS,
    }
