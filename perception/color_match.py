"""The colour-matching baseline (OpenCV, no learning): read the target bin's colour around
where the object lies in the demonstration's last frame, then find the largest region of that
colour in the query image. It knows the object's colour and nothing about shapes, so the
benchmark's hard negatives (near colours) are meant to defeat it part of the time."""

from __future__ import annotations

import cv2
import numpy as np

from perception.calibration import CameraCalibration
from perception.demo_change import arrival_pixel

# OpenCV HSV: hue in [0, 180), saturation and value in [0, 255].
OBJECT_HUE_CV = 25
OBJECT_HUE_TOLERANCE = 7
MIN_SATURATION = 90


def _hsv(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV).astype(np.int32)


def _largest_component(mask: np.ndarray) -> tuple[np.ndarray | None, int]:
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
    if count <= 1:
        return None, 0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return centroids[best], int(stats[best, cv2.CC_STAT_AREA])


def hue_difference(hue: np.ndarray, reference: float) -> np.ndarray:
    difference = np.abs(hue - reference) % 180
    return np.minimum(difference, 180 - difference)


def object_mask(hsv: np.ndarray) -> np.ndarray:
    return (hue_difference(hsv[..., 0], OBJECT_HUE_CV) <= OBJECT_HUE_TOLERANCE) & (hsv[..., 1] > 120) & (hsv[..., 2] > 120)


def target_colour_from_demo(last_frame: np.ndarray, first_frame: np.ndarray | None = None) -> np.ndarray | None:
    """Median HSV of the saturated pixels around the dropped object, or None if unseen. The
    object is the known yellow block when one is in view; otherwise (an object of any colour)
    where something saturated arrived between `first_frame` and the last."""
    hsv = _hsv(last_frame)
    centre, area = _largest_component(object_mask(hsv))
    if centre is None and first_frame is not None:
        centre = arrival_pixel(first_frame, last_frame)
        area = 0.002 * hsv.shape[0] * hsv.shape[1]
    if centre is None:
        return None
    radius = max(3.0, 2.5 * np.sqrt(area / np.pi))
    rows, columns = np.indices(hsv.shape[:2])
    distance = np.hypot(columns - centre[0], rows - centre[1])
    ring = (distance > radius * 0.6) & (distance < radius * 2.2) & ~object_mask(hsv) & (hsv[..., 1] >= MIN_SATURATION)
    if ring.sum() < 3:
        return None
    return np.median(hsv[ring], axis=0)


def locate_colour(query: np.ndarray, colour_hsv: np.ndarray, hue_tolerance: float = 8.0) -> np.ndarray | None:
    """Pixel (u, v) of the largest query region of the colour, or None."""
    hsv = _hsv(query)
    mask = (
        (hue_difference(hsv[..., 0], colour_hsv[0]) <= hue_tolerance)
        & (hsv[..., 1] >= MIN_SATURATION)
        & (np.abs(hsv[..., 1] - colour_hsv[1]) < 90)
        & ~object_mask(hsv)
    )
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
    centre, _ = _largest_component(mask)
    return centre


def color_match_pixel(demo_frames: np.ndarray, query: np.ndarray) -> np.ndarray | None:
    """(u, v) in the query of the largest region of the demonstrated bin's colour, or None."""
    colour = target_colour_from_demo(demo_frames[-1], demo_frames[0])
    return None if colour is None else locate_colour(query, colour)


def color_match_goal(demo_frames: np.ndarray, query: np.ndarray, calibration: CameraCalibration, plane_z: float):
    """World goal on the bin-top plane, or None when the colour is not found."""
    pixel = color_match_pixel(demo_frames, query)
    return None if pixel is None else calibration.pixel_to_plane(pixel, plane_z)
