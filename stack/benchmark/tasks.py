"""Tasks of the benchmark: a task is the target bin's appearance, a continuous HSV colour and
a shape. Scenes of a task add hard negatives, bins of a near colour with another shape and
bins of the same shape in another colour, so that neither colour nor shape alone decides.
Test tasks draw their hue from bands held out of training; every bin of a test scene has a
hue inside the bands, and every bin and distractor of a training scene a hue at least
HUE_MARGIN outside them, so no hue of a test scene comes near one seen in training.
"""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

# The paper track's four bin shapes (the conjunction track has its own: conjunction.py).
BIN_SHAPES = ("rectangular", "square", "round", "striped")

# Hue bands (fractions of the colour circle) reserved for test tasks: 24% of the circle. Each
# is wide enough (0.08) to hold a task's near-colour decoy (NEAR_HUE_RANGE) inside it.
HELD_OUT_HUE_BANDS = ((0.02, 0.10), (0.38, 0.46), (0.70, 0.78))
# Training hues keep at least this far (fraction of the hue circle) from every band.
HUE_MARGIN = 0.03
# No bin or distractor of the paper track takes a hue this close to yellow, the colour of the
# paper's block (the held object's colour now changes per scene: object_rgba).
OBJECT_HUE = 0.14
OBJECT_HUE_EXCLUSION = 0.035
# The held object's hue keeps at least this far from every bin's hue in its scene.
OBJECT_HUE_SEPARATION = 0.1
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


def in_training_hue_range(hue: float) -> bool:
    """Whether a training scene may hold the hue: outside every band by at least HUE_MARGIN."""
    return all(hue_distance(hue, (low + high) / 2) >= (high - low) / 2 + HUE_MARGIN for low, high in HELD_OUT_HUE_BANDS)


def in_split_hue_range(hue: float, held_out: bool) -> bool:
    return is_held_out_hue(hue) if held_out else in_training_hue_range(hue)


class NoFreeHue(RuntimeError):
    """No hue satisfies a scene's constraints; the scene is drawn again."""


def _allowed_for_bins(hue: float) -> bool:
    return hue_distance(hue, OBJECT_HUE) > OBJECT_HUE_EXCLUSION


def sample_hue(rng: np.random.Generator, held_out: bool | None) -> float:
    """A bin hue: inside the held-out bands (True), outside them (False), or anywhere (None)."""
    while True:
        hue = float(rng.uniform())
        if _allowed_for_bins(hue) and (held_out is None or in_split_hue_range(hue, held_out)):
            return hue


def sample_task(rng: np.random.Generator, held_out: bool) -> Appearance:
    return Appearance(
        hue=sample_hue(rng, held_out),
        saturation=float(rng.uniform(0.55, 0.95)),
        value=float(rng.uniform(0.5, 0.9)),
        shape=str(rng.choice(BIN_SHAPES)),
    )


def scene_bin_appearances(
    rng: np.random.Generator, task: Appearance, num_bins: int, held_out: bool | None = None
) -> tuple[list[Appearance], int]:
    """The bins of one scene of `task` (shuffled) and the target's index among them. With
    `held_out` True every hue lies in the held-out bands, with False in the training range;
    None: anywhere (a hand-made scene)."""
    bins = [task]
    other_shapes = [s for s in BIN_SHAPES if s != task.shape]
    if num_bins >= 2:  # near colour, another shape
        for _ in range(1000):
            hue = (task.hue + rng.choice([-1, 1]) * rng.uniform(*NEAR_HUE_RANGE)) % 1.0
            if _allowed_for_bins(hue) and (held_out is None or in_split_hue_range(hue, held_out)):
                break
        else:
            raise NoFreeHue(f"no near-colour decoy for hue {task.hue:.3f}")
        bins.append(Appearance(hue, _jitter(rng, task.saturation), _jitter(rng, task.value), str(rng.choice(other_shapes))))
    if num_bins >= 3:  # same shape, another colour
        bins.append(Appearance(_far_hue(rng, [b.hue for b in bins], held_out=held_out), *_random_sv(rng), task.shape))
    while len(bins) < num_bins:
        bins.append(Appearance(_far_hue(rng, [b.hue for b in bins], 0.08, held_out), *_random_sv(rng), str(rng.choice(BIN_SHAPES))))
    order = rng.permutation(num_bins)
    shuffled = [bins[i] for i in order]
    return shuffled, int(np.flatnonzero(order == 0)[0])


def _jitter(rng, value: float) -> float:
    return float(np.clip(value + rng.uniform(-0.08, 0.08), 0.35, 1.0))


def _random_sv(rng) -> tuple[float, float]:
    return float(rng.uniform(0.55, 0.95)), float(rng.uniform(0.5, 0.9))


def _far_hue(rng, taken: list[float], minimum: float = FAR_HUE_MIN, held_out: bool | None = None) -> float:
    for _ in range(1000):
        hue = float(rng.uniform())
        if _allowed_for_bins(hue) and all(hue_distance(hue, t) >= minimum for t in taken[:1]) and all(
            hue_distance(hue, t) >= 0.05 for t in taken
        ) and (held_out is None or in_split_hue_range(hue, held_out)):
            return hue
    raise NoFreeHue("no free hue left")


def object_rgba(rng: np.random.Generator, bin_hues: list[float], held_out: bool | None) -> list[float]:
    """The held object's colour for one scene: a saturated colour whose hue keeps
    OBJECT_HUE_SEPARATION from every bin's (and in a training scene lies in the training range)."""
    for _ in range(1000):
        hue = float(rng.uniform())
        if all(hue_distance(hue, h) >= OBJECT_HUE_SEPARATION for h in bin_hues) and (
            held_out is not False or in_training_hue_range(hue)
        ):
            return [*colorsys.hsv_to_rgb(hue, rng.uniform(0.6, 0.95), rng.uniform(0.65, 0.95)), 1.0]
    raise NoFreeHue("no hue left for the held object")


def distractor_rgba(rng: np.random.Generator, held_out: bool | None = None) -> list[float]:
    """A loose distractor's colour; in a training scene (`held_out` False) a training-range hue."""
    while True:
        hue = float(rng.uniform())
        if _allowed_for_bins(hue) and (held_out is not False or in_training_hue_range(hue)):
            return [*colorsys.hsv_to_rgb(hue, rng.uniform(0.3, 0.9), rng.uniform(0.4, 0.9)), 1.0]
