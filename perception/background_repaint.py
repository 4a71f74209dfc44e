"""Test Set 2's new table colour, in numpy alone: the dataset's augmentation (perception.augment)
and the colour corrector's training (learned, which does not import OpenCV) share it."""

from __future__ import annotations

import numpy as np


def background_colour(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Repaints the background (the most common colour of the first frame, i.e. the table)
    with a random new colour, keeping its shading."""
    first = frames.reshape(-1, *frames.shape[-3:])[0]
    quantised = (first // 16).reshape(-1, 3)
    values, counts = np.unique(quantised, axis=0, return_counts=True)
    background = values[np.argmax(counts)].astype(np.float32) * 16 + 8
    new_colour = rng.uniform(30.0, 225.0, 3)
    pixels = frames.astype(np.float32)
    distance = np.linalg.norm(pixels - background, axis=-1, keepdims=True)
    mask = distance < 28.0
    shading = pixels.mean(axis=-1, keepdims=True) / max(float(background.mean()), 1.0)
    return to_uint8(np.where(mask, new_colour * shading, pixels))


def to_uint8(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values), 0, 255).astype(np.uint8)
