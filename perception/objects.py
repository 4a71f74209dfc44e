"""Objects estimated from point-cloud clusters, and the one to pick found by its appearance.

Each cluster of points standing on the table becomes an EstimatedObject: an upright box (its
footprint the smallest rectangle around the cluster's points seen from above, its height the
cluster's top above the table), its mean colour and a roundness cue. The object to pick is named
by appearance, as an operator would ("the yellow block"): a colour, and optionally a shape and a
size. It is found by colour among the clusters small enough to grasp; the colour is compared as
chromaticity, rgb / (r + g + b), which does not change with how brightly a face is lit.
"""

from __future__ import annotations

import colorsys
import dataclasses
import math

import cv2
import numpy as np

from perception.errors import UserError
from perception.point_cloud.cloud import PointCloud

# A cluster is a candidate to pick only if it fits between the open fingers (10 cm) with room.
MAX_GRASP_WIDTH = 0.085
MIN_PICK_WIDTH = 0.015
MAX_PICK_LENGTH = 0.12
PICK_HEIGHT_RANGE = (0.015, 0.15)
# Chromaticity distance within which a cluster matches the described colour, and the margin by
# which the best match must beat the second for the choice not to be a guess.
COLOUR_TOLERANCE = 0.06
AMBIGUITY_MARGIN = 0.015
SIZE_TOLERANCE = 0.02
# The cluster's points this close below its top are its top face (its colour, its roundness).
TOP_FACE_DEPTH = 0.01
# The top face's hull area over its smallest rectangle's: 1 for a box, pi / 4 for a cylinder;
# from a few dozen pixels, boxes measure 0.82-0.98 and cylinders 0.55-0.91 (12 rendered scenes),
# so only values clear of the overlap count as a cue.
ROUND_BELOW = 0.80
SQUARE_ABOVE = 0.88


@dataclasses.dataclass
class ObjectDescription:
    """How the object to pick looks: rgb in [0, 1]; shape "box", "cylinder" or "" (any);
    size (x, y, z) in metres, or empty (any)."""

    rgb: tuple[float, float, float]
    shape: str = ""
    size: tuple[float, ...] = ()

    def __post_init__(self):
        if len(self.rgb) != 3 or not all(0.0 <= c <= 1.0 for c in self.rgb) or sum(self.rgb) <= 0:
            raise UserError(f"object colour must be 3 numbers in [0, 1], not all 0, got {list(self.rgb)}")

    def words(self) -> str:
        """A name for messages: 'the yellow box'."""
        return f"the {colour_name(self.rgb)} {self.shape or 'object'}"


@dataclasses.dataclass
class EstimatedObject:
    """An upright box fitted to one cluster: frame O at its centre, x along `yaw`."""

    p_WO: np.ndarray  # centre, world frame
    yaw: float
    size: np.ndarray  # (along x_O, along y_O, height)
    rgb: np.ndarray  # mean colour of its top face, [0, 1]
    roundness: float  # the top face's hull area over its smallest rectangle's (nan: too few points)
    points: np.ndarray  # N x 3, its cloud points

    @property
    def X_WO(self) -> np.ndarray:
        X = np.eye(4)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        X[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        X[:3, 3] = self.p_WO
        return X

    @property
    def shape_cue(self) -> str:
        """"cylinder" or "box" where the outline says so clearly, else ""."""
        if self.roundness < ROUND_BELOW:
            return "cylinder"
        if self.roundness > SQUARE_ABOVE:
            return "box"
        return ""

    @property
    def chromaticity(self) -> np.ndarray:
        return chromaticity(self.rgb)

    def graspable(self) -> bool:
        return (
            MIN_PICK_WIDTH <= min(self.size[:2]) <= MAX_GRASP_WIDTH and max(self.size[:2]) <= MAX_PICK_LENGTH
            and PICK_HEIGHT_RANGE[0] <= self.size[2] <= PICK_HEIGHT_RANGE[1]
        )


@dataclasses.dataclass
class PickChoice:
    """The object found for a description, or why none was chosen (failure: a reason word
    and its detail, e.g. ("object_not_found", "...")."""

    object: EstimatedObject | None
    index: int | None  # its index among the estimated objects
    failure: tuple[str, str] | None = None


def chromaticity(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=float)
    return rgb / max(float(rgb.sum()), 1e-9)


def fit_object(cloud: PointCloud, table_height: float, pixel_size: float) -> EstimatedObject:
    """The upright box around one cluster's points; half of `pixel_size` (the ground size of one
    pixel there) pads the footprint, whose edges the pixels' centres fall short of."""
    p = cloud.p_W
    (cx, cy), (length, width), angle = cv2.minAreaRect(p[:, :2].astype(np.float32))
    top = float(p[:, 2].max())
    height = top - table_height
    top_face = p[:, 2] > top - TOP_FACE_DEPTH
    rgb = np.median(cloud.rgb[top_face], axis=0) / 255.0
    return EstimatedObject(
        p_WO=np.array([cx, cy, table_height + height / 2.0]),
        yaw=wrap_angle(math.radians(angle)),
        size=np.array([length + pixel_size / 2, width + pixel_size / 2, height]),
        rgb=rgb,
        roundness=_roundness(p[top_face, :2]),
        points=p,
    )


def _roundness(xy: np.ndarray) -> float:
    if len(xy) < 12:
        return float("nan")
    xy = xy.astype(np.float32)
    (_, _), (length, width), _ = cv2.minAreaRect(xy)
    return float(cv2.contourArea(cv2.convexHull(xy)) / max(length * width, 1e-12))


def choose_object(objects: list[EstimatedObject], description: ObjectDescription) -> PickChoice:
    """The graspable object whose colour best matches (its size too, where described); two
    near colours are told apart by shape where described, else the choice fails as ambiguous."""
    target = chromaticity(description.rgb)
    scored = []
    for index, candidate in enumerate(objects):
        if not candidate.graspable():
            continue
        if description.size and np.any(
            np.abs(np.sort(candidate.size[:2]) - np.sort(description.size[:2])) > SIZE_TOLERANCE
        ):
            continue
        distance = float(np.linalg.norm(candidate.chromaticity - target))
        if distance <= COLOUR_TOLERANCE:
            scored.append((distance, index))
    if not scored:
        return PickChoice(None, None, ("object_not_found",
                                       f"no graspable object looks like {description.words()} "
                                       f"among {len(objects)} seen"))
    scored.sort()
    close = [(d, i) for d, i in scored if d - scored[0][0] < AMBIGUITY_MARGIN]
    if len(close) > 1 and description.shape:
        # The shape decides between near colours only, and only where every outline is clear:
        # a few dozen pixels make a weak cue.
        cues = [objects[i].shape_cue for _, i in close]
        if all(cues) and cues.count(description.shape) == 1:
            index = close[cues.index(description.shape)][1]
            return PickChoice(objects[index], index)
    if len(close) > 1:
        where = " and ".join(str(np.round(objects[i].p_WO[:2], 3).tolist()) for _, i in close[:2])
        return PickChoice(None, None, ("ambiguous_object",
                                       f"two objects look like {description.words()}: at {where}"))
    index = scored[0][1]
    return PickChoice(objects[index], index)


def wrap_angle(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def yaw_error(estimated: float, true: float, symmetry: float) -> float:
    """|estimated - true| modulo the object's symmetry (pi / 2 for a square box, pi for a box)."""
    d = (estimated - true) % symmetry
    return min(d, symmetry - d)


def colour_name(rgb) -> str:
    hue, saturation, value = colorsys.rgb_to_hsv(*(float(c) for c in rgb))
    if value < 0.2:
        return "black"
    if saturation < 0.2:
        return "white" if value > 0.8 else "grey"
    names = ((0.04, "red"), (0.10, "orange"), (0.19, "yellow"), (0.45, "green"), (0.53, "cyan"),
             (0.71, "blue"), (0.80, "purple"), (0.95, "pink"), (1.01, "red"))
    return next(name for limit, name in names if hue < limit)
