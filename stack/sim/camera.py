"""The robot's RGB-D camera: a Drake RgbdSensor rendered by VTK (headless EGL).

Images are computed only when a system or a caller evaluates the sensor's output ports, so
the camera costs nothing while the arm moves (a 10 Hz camera in the loop would drop the
real-time factor below 1).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from perception.calibration import CameraCalibration
from perception.camera_model import CameraIntrinsics, look_at
from stack.sim.scenario import CameraSpec

RENDERER_NAME = "vtk"


def camera_intrinsics(spec: CameraSpec) -> CameraIntrinsics:
    focal = (spec.width / 2.0) / math.tan(math.radians(spec.horizontal_fov_deg) / 2.0)
    return CameraIntrinsics(
        spec.width, spec.height, focal, focal, (spec.width - 1) / 2.0, (spec.height - 1) / 2.0
    )


def camera_pose(spec: CameraSpec) -> np.ndarray:
    return look_at(np.array(spec.eye), np.array(spec.target))


def camera_calibration(spec: CameraSpec) -> CameraCalibration:
    intrinsics = camera_intrinsics(spec)
    return CameraCalibration(intrinsics.K, camera_pose(spec), intrinsics.width, intrinsics.height)


def add_renderer(scene_graph, params: RenderEngineVtkParams | None = None) -> None:
    if not scene_graph.HasRenderer(RENDERER_NAME):
        scene_graph.AddRenderer(
            RENDERER_NAME, MakeRenderEngineVtk(params or RenderEngineVtkParams(backend="EGL"))
        )


def add_rgbd_camera(
    builder, scene_graph, spec: CameraSpec, name: str = "robot_camera",
    renderer_params: RenderEngineVtkParams | None = None,
):
    """Adds an RgbdSensor fixed in the world and connects it to the scene graph;
    `renderer_params` (lights, background) apply when this adds the renderer."""
    add_renderer(scene_graph, renderer_params)
    intrinsics = camera_intrinsics(spec)
    core = RenderCameraCore(
        RENDERER_NAME,
        CameraInfo(
            intrinsics.width,
            intrinsics.height,
            intrinsics.focal_x,
            intrinsics.focal_y,
            intrinsics.center_x,
            intrinsics.center_y,
        ),
        ClippingRange(0.05, 10.0),
        RigidTransform(),
    )
    near, far = spec.depth_range
    sensor = builder.AddNamedSystem(
        name,
        RgbdSensor(
            scene_graph.world_frame_id(),
            RigidTransform(camera_pose(spec)),
            ColorRenderCamera(core, show_window=False),
            DepthRenderCamera(core, DepthRange(near, far)),
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor
