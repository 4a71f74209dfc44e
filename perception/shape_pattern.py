"""The shape-and-pattern matching baseline (OpenCV, no learning): the demonstration's target
bin is the saturated region under where the object came to rest; each bin of the query is a
saturated region; the query bin whose outline (Hu moments, cv2.matchShapes: invariant to
rotation and scale) and floor pattern (how many white pieces, what share of the bin is white)
are nearest the demo's is the goal. It reads no colour, so it is a reader of two of the
conjunction track's three attributes at most."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from perception.demo_change import arrival_pixel

MIN_SATURATION = 120
WHITE_SATURATION = 60
WHITE_VALUE = 170
MIN_BIN_AREA_FRACTION = 0.004


@dataclasses.dataclass
class BinRegion:
    outline: np.ndarray  # uint8 mask of the filled region
    centre: np.ndarray  # (u, v)
    white_pieces: int
    white_share: float


def _hsv(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV).astype(np.int32)


def bin_regions(image: np.ndarray) -> tuple[list[BinRegion], np.ndarray]:
    """The saturated regions large enough to be bins (with their white patterns filled in),
    and the label image."""
    hsv = _hsv(image)
    coloured = (hsv[..., 1] >= MIN_SATURATION) & (hsv[..., 2] > 50)
    white = (hsv[..., 1] < WHITE_SATURATION) & (hsv[..., 2] > WHITE_VALUE)
    kernel = np.ones((3, 3), np.uint8)
    # A pattern's white pieces lie inside the bin's colour: closing the union fills them in.
    body = cv2.morphologyEx((coloured | white).astype(np.uint8), cv2.MORPH_CLOSE, kernel)
    body &= cv2.dilate(coloured.astype(np.uint8), kernel, iterations=2)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(body, 8)
    least = MIN_BIN_AREA_FRACTION * image.shape[0] * image.shape[1]
    regions = []
    for k in range(1, count):
        if stats[k, cv2.CC_STAT_AREA] < least:
            continue
        outline = (labels == k).astype(np.uint8)
        filled = outline.copy()
        contours, _ = cv2.findContours(outline, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(filled, contours, -1, 1, thickness=-1)
        inside_white = (white & filled.astype(bool)).astype(np.uint8)
        pieces = cv2.connectedComponents(inside_white, connectivity=4)[0] - 1
        regions.append(BinRegion(filled, centroids[k], int(pieces), float(inside_white.sum() / max(filled.sum(), 1))))
    return regions, labels


def region_distance(a: BinRegion, b: BinRegion) -> float:
    shape = cv2.matchShapes(a.outline, b.outline, cv2.CONTOURS_MATCH_I2, 0.0)
    pattern = abs(a.white_share - b.white_share) * 4.0 + min(abs(a.white_pieces - b.white_pieces), 4) * 0.5
    return float(shape + pattern)


def demo_target_region(frames: np.ndarray) -> BinRegion | None:
    """The region of the demo's last frame nearest where the object came to rest."""
    arrival = arrival_pixel(frames[0], frames[-1])
    if arrival is None:
        return None
    regions, _ = bin_regions(frames[-1])
    if not regions:
        return None
    return min(regions, key=lambda r: float(np.hypot(*(r.centre - arrival))))


def shape_pattern_pixel(frames: np.ndarray, query: np.ndarray) -> np.ndarray | None:
    """(u, v) in the query of the bin whose shape and pattern match the demo's target best."""
    demo = demo_target_region(frames)
    if demo is None:
        return None
    regions, _ = bin_regions(query)
    if not regions:
        return None
    return min(regions, key=lambda r: region_distance(demo, r)).centre
