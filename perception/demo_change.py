"""Where a demonstration's object came to rest, read from its frames without knowing the
object's colour: the saturated pixels of the last frame that were not there in the first,
lowest in the image first (the object ends on the table; the demonstrator's arm, also
moved, reaches in from the top of both cameras' views)."""

from __future__ import annotations

import cv2
import numpy as np

CHANGE_THRESHOLD = 40  # max channel difference, 0-255
MIN_SATURATION = 90  # OpenCV HSV
MIN_VALUE = 60  # OpenCV HSV
MIN_AREA_FRACTION = 2e-4


def changed_saturated_mask(first: np.ndarray, last: np.ndarray) -> np.ndarray:
    difference = np.abs(last.astype(np.int16) - first.astype(np.int16)).max(axis=-1)
    hsv = cv2.cvtColor(np.ascontiguousarray(last), cv2.COLOR_RGB2HSV)
    return (difference > CHANGE_THRESHOLD) & (hsv[..., 1] > MIN_SATURATION) & (hsv[..., 2] > MIN_VALUE)


def arrival_pixel(first: np.ndarray, last: np.ndarray) -> np.ndarray | None:
    """(u, v) of the object's resting place in `last`, or None when nothing arrived."""
    mask = changed_saturated_mask(first, last).astype(np.uint8)
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask, 8)
    least = max(2, int(MIN_AREA_FRACTION * mask.size))
    candidates = [k for k in range(1, count) if stats[k, cv2.CC_STAT_AREA] >= least]
    if not candidates:
        return None
    lowest = max(candidates, key=lambda k: stats[k, cv2.CC_STAT_TOP] + stats[k, cv2.CC_STAT_HEIGHT])
    return centroids[lowest]
