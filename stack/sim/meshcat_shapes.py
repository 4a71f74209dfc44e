"""Shapes Meshcat lacks, built from the ones it has: a tube along a polyline (WebGL draws
lines one pixel wide, so paths meant to be seen are tubes) and a closed outline of thin bars."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Meshcat, Rgba
from pydrake.math import RigidTransform, RotationMatrix


def tube_mesh(points_W: np.ndarray, radius: float, sides: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (3 x N) and faces (3 x M) of a tube of `radius` around the polyline of
    `points_W` (K x 3); repeated points are dropped."""
    points = np.asarray(points_W, dtype=float)
    keep = np.r_[True, np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6]
    points = points[keep]
    if len(points) < 2:
        raise ValueError("a tube needs two distinct points")
    tangents = np.gradient(points, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    angles = 2 * np.pi * np.arange(sides) / sides
    vertices = []
    normal = _perpendicular(tangents[0])
    for point, tangent in zip(points, tangents):
        # Carry the ring's frame along the path (parallel transport) so the tube does not twist.
        normal = normal - tangent * (normal @ tangent)
        normal = normal / np.linalg.norm(normal) if np.linalg.norm(normal) > 1e-9 else _perpendicular(tangent)
        binormal = np.cross(tangent, normal)
        for angle in angles:
            vertices.append(point + radius * (np.cos(angle) * normal + np.sin(angle) * binormal))
    faces = []
    for ring in range(len(points) - 1):
        for k in range(sides):
            a, b = ring * sides + k, ring * sides + (k + 1) % sides
            faces += [[a, b, a + sides], [b, b + sides, a + sides]]
    return np.asfortranarray(np.array(vertices).T), np.asfortranarray(np.array(faces, dtype=np.int32).T)


def set_tube(meshcat: Meshcat, path: str, points_W: np.ndarray, radius: float, rgba: Rgba) -> None:
    vertices, faces = tube_mesh(points_W, radius)
    meshcat.SetTriangleMesh(path, vertices, faces, rgba)


def set_outline(meshcat: Meshcat, path: str, corners_W: np.ndarray, thickness: float, rgba: Rgba) -> None:
    """A closed loop through the horizontal polygon `corners_W` (K x 3), one thin box per edge
    under `path`/edge_<k>."""
    corners = np.asarray(corners_W, dtype=float)
    for k, (start, end) in enumerate(zip(corners, np.roll(corners, -1, axis=0))):
        edge = end - start
        length = float(np.linalg.norm(edge[:2]))
        if length < 1e-9:
            continue
        edge_path = f"{path}/edge_{k}"
        meshcat.SetObject(edge_path, Box(length + thickness, thickness, thickness), rgba)
        rotation = RotationMatrix.MakeZRotation(float(np.arctan2(edge[1], edge[0])))
        meshcat.SetTransform(edge_path, RigidTransform(rotation, (start + end) / 2))


def _perpendicular(direction: np.ndarray) -> np.ndarray:
    axis = np.eye(3)[int(np.argmin(np.abs(direction)))]
    normal = np.cross(direction, axis)
    return normal / np.linalg.norm(normal)
