"""The Test Set 2 corruptions of a demonstration (OpenCV and numpy), each driven by a seeded
generator so that a (seed, index) pair always gives the same image."""

from __future__ import annotations

import cv2
import numpy as np

from perception.background_repaint import background_colour, to_uint8
from perception.corruption_levels import (
    GAUSSIAN_SIGMA,
    RGB_GAIN,
    RGB_OFFSET,
    SALT_AND_PEPPER_FRACTION,
    UNIFORM_HALF_WIDTH,
)

AUGMENTATIONS = (
    "gaussian_noise",
    "salt_and_pepper",
    "uniform_noise",
    "rgb_transform",
    "cropped_border",
    "background_colour",
)


def gaussian_noise(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    sigma = rng.uniform(*GAUSSIAN_SIGMA)
    return to_uint8(frames.astype(np.float32) + rng.normal(0.0, sigma, frames.shape))


def uniform_noise(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    half_width = rng.uniform(*UNIFORM_HALF_WIDTH)
    return to_uint8(frames.astype(np.float32) + rng.uniform(-half_width, half_width, frames.shape))


def salt_and_pepper(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    amount = rng.uniform(*SALT_AND_PEPPER_FRACTION)
    out = frames.copy()
    mask = rng.uniform(size=frames.shape[:-1]) < amount
    out[mask] = np.where(rng.uniform(size=(int(mask.sum()), 1)) < 0.5, 0, 255).astype(np.uint8)
    return out


def rgb_transform(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random colour cast: per-channel gain and offset, the same for every frame."""
    gain = rng.uniform(*RGB_GAIN, 3)
    offset = rng.uniform(*RGB_OFFSET, 3)
    return to_uint8(frames.astype(np.float32) * gain + offset)


def cropped_border(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Crops a random border (up to 12% a side) and scales back to the original size."""
    height, width = frames.shape[-3:-1]
    top, bottom, left, right = (int(rng.uniform(0.0, 0.12) * s) for s in (height, height, width, width))
    return np.stack(
        [
            cv2.resize(f[top : height - bottom, left : width - right], (width, height), interpolation=cv2.INTER_AREA)
            for f in frames.reshape(-1, height, width, 3)
        ]
    ).reshape(frames.shape)


_FUNCTIONS = {
    "gaussian_noise": gaussian_noise,
    "salt_and_pepper": salt_and_pepper,
    "uniform_noise": uniform_noise,
    "rgb_transform": rgb_transform,
    "cropped_border": cropped_border,
    "background_colour": background_colour,
}


def augment(frames: np.ndarray, name: str, seed: int) -> np.ndarray:
    """Applies augmentation `name` to uint8 frames (..., H, W, 3) with generator `seed`."""
    if name not in _FUNCTIONS:
        raise ValueError(f"unknown augmentation '{name}'; known: {', '.join(AUGMENTATIONS)}")
    if frames.dtype != np.uint8 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (..., H, W, 3), got {frames.dtype} {frames.shape}")
    return _FUNCTIONS[name](frames, np.random.default_rng(seed))


def augmentation_of_test2_copy(index: int) -> str:
    """The augmentation of Test Set 2 copy `index` (0-19): the six kinds in turn."""
    return AUGMENTATIONS[index % len(AUGMENTATIONS)]
