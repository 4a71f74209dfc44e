"""The Test Set 2 corruptions of a demonstration (OpenCV and numpy), each driven by a seeded
generator so that a (seed, index) pair always gives the same image.

The first six are the paper's families; their levels (perception.corruption_levels) are shared
with the training-time enhancement and the colour corrector's training. The last two,
UNSEEN_IN_TRAINING, have levels of their own defined here and nowhere else: nothing in
training, the colour corrector or the noise reader is fitted on them."""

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
    "jpeg_compression",
    "motion_blur",
)
UNSEEN_IN_TRAINING = ("jpeg_compression", "motion_blur")
JPEG_QUALITY = (8, 25)
MOTION_BLUR_LENGTH_PX = (3, 7)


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


def jpeg_compression(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each frame JPEG-encoded at one low quality and decoded: block artefacts, smeared colour."""
    quality = int(rng.integers(JPEG_QUALITY[0], JPEG_QUALITY[1] + 1))
    height, width = frames.shape[-3:-1]
    out = []
    for frame in frames.reshape(-1, height, width, 3):
        ok, encoded = cv2.imencode(".jpg", np.ascontiguousarray(frame[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
        out.append(cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1])
    return np.stack(out).reshape(frames.shape)


def motion_blur(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A camera shake: every frame smeared along one random direction by a few pixels."""
    length = int(rng.integers(MOTION_BLUR_LENGTH_PX[0], MOTION_BLUR_LENGTH_PX[1] + 1))
    angle = rng.uniform(0.0, 180.0)
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0
    rotation = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), angle, 1.0)
    kernel = cv2.warpAffine(kernel, rotation, (length, length))
    kernel /= kernel.sum()
    height, width = frames.shape[-3:-1]
    return np.stack(
        [cv2.filter2D(f, -1, kernel, borderType=cv2.BORDER_REFLECT) for f in frames.reshape(-1, height, width, 3)]
    ).reshape(frames.shape)


_FUNCTIONS = {
    "gaussian_noise": gaussian_noise,
    "salt_and_pepper": salt_and_pepper,
    "uniform_noise": uniform_noise,
    "rgb_transform": rgb_transform,
    "cropped_border": cropped_border,
    "background_colour": background_colour,
    "jpeg_compression": jpeg_compression,
    "motion_blur": motion_blur,
}


def augment(frames: np.ndarray, name: str, seed: int) -> np.ndarray:
    """Applies augmentation `name` to uint8 frames (..., H, W, 3) with generator `seed`."""
    if name not in _FUNCTIONS:
        raise ValueError(f"unknown augmentation '{name}'; known: {', '.join(AUGMENTATIONS)}")
    if frames.dtype != np.uint8 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (..., H, W, 3), got {frames.dtype} {frames.shape}")
    return _FUNCTIONS[name](frames, np.random.default_rng(seed))


def augmentation_of_test2_copy(index: int) -> str:
    """The augmentation of Test Set 2 copy `index` (0-19): the eight kinds in turn."""
    return AUGMENTATIONS[index % len(AUGMENTATIONS)]
