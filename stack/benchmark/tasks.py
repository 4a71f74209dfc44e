"""Tasks of the benchmark: a task is the target bin's appearance, a continuous HSV colour and
a shape. Scenes of a task add hard negatives, bins of a near colour with another shape and
bins of the same shape in another colour, so that neither colour nor shape alone decides.
Test tasks draw their hue from bands held out of training.
"""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

from stack.sim.scenario import BIN_SHAPES

# Hue bands (fractions of the colour circle) reserved for test tasks: 21% of the circle.
HELD_OUT_HUE_BANDS = ((0.05, 0.10), (0.38, 0.46), (0.70, 0.78))
# The object to move is yellow; no bin or distractor takes a hue this close to it.
OBJECT_HUE = 0.14
OBJECT_HUE_EXCLUSION = 0.035
OBJECT_RGBA = [0.95, 0.83, 0.12, 1.0]
NEAR_HUE_RANGE = (0.035, 0.07)
FAR_HUE_MIN = 0.2


@dataclasses.dataclass(frozen=True)
class Appearance:
    hue: float
    saturation: float
    value: float
    shape: str

    @property
    def rgba(self) -> list[float]:
        return [*colorsys.hsv_to_rgb(self.hue, self.saturation, self.value), 1.0]


def hue_distance(a: float, b: float) -> float:
    d = abs(a - b) % 1.0
    return min(d, 1.0 - d)


def is_held_out_hue(hue: float) -> bool:
    return any(low <= hue % 1.0 < high for low, high in HELD_OUT_HUE_BANDS)


def _allowed_for_bins(hue: float) -> bool:
    return hue_distance(hue, OBJECT_HUE) > OBJECT_HUE_EXCLUSION


def sample_hue(rng: np.random.Generator, held_out: bool | None) -> float:
    """A bin hue: inside the held-out bands (True), outside them (False), or anywhere (None)."""
    while True:
        hue = float(rng.uniform())
        if _allowed_for_bins(hue) and (held_out is None or is_held_out_hue(hue) == held_out):
            return hue


def sample_task(rng: np.random.Generator, held_out: bool) -> Appearance:
    return Appearance(
        hue=sample_hue(rng, held_out),
        saturation=float(rng.uniform(0.55, 0.95)),
        value=float(rng.uniform(0.5, 0.9)),
        shape=str(rng.choice(BIN_SHAPES)),
    )


def scene_bin_appearances(
    rng: np.random.Generator, task: Appearance, num_bins: int
) -> tuple[list[Appearance], int]:
    """The bins of one scene of `task` (shuffled) and the target's index among them."""
    bins = [task]
    other_shapes = [s for s in BIN_SHAPES if s != task.shape]
    if num_bins >= 2:  # near colour, another shape
        while True:
            hue = (task.hue + rng.choice([-1, 1]) * rng.uniform(*NEAR_HUE_RANGE)) % 1.0
            if _allowed_for_bins(hue):
                break
        bins.append(Appearance(hue, _jitter(rng, task.saturation), _jitter(rng, task.value), str(rng.choice(other_shapes))))
    if num_bins >= 3:  # same shape, another colour
        bins.append(Appearance(_far_hue(rng, [b.hue for b in bins]), *_random_sv(rng), task.shape))
    while len(bins) < num_bins:
        bins.append(Appearance(_far_hue(rng, [b.hue for b in bins], 0.08), *_random_sv(rng), str(rng.choice(BIN_SHAPES))))
    order = rng.permutation(num_bins)
    shuffled = [bins[i] for i in order]
    return shuffled, int(np.flatnonzero(order == 0)[0])


def _jitter(rng, value: float) -> float:
    return float(np.clip(value + rng.uniform(-0.08, 0.08), 0.35, 1.0))


def _random_sv(rng) -> tuple[float, float]:
    return float(rng.uniform(0.55, 0.95)), float(rng.uniform(0.5, 0.9))


def _far_hue(rng, taken: list[float], minimum: float = FAR_HUE_MIN) -> float:
    for _ in range(1000):
        hue = float(rng.uniform())
        if _allowed_for_bins(hue) and all(hue_distance(hue, t) >= minimum for t in taken[:1]) and all(
            hue_distance(hue, t) >= 0.05 for t in taken
        ):
            return hue
    raise RuntimeError("no free hue left")


def distractor_rgba(rng: np.random.Generator) -> list[float]:
    while True:
        hue = float(rng.uniform())
        if _allowed_for_bins(hue):
            return [*colorsys.hsv_to_rgb(hue, rng.uniform(0.3, 0.9), rng.uniform(0.4, 0.9)), 1.0]
