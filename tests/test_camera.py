import numpy as np
from pydrake.math import RigidTransform

from perception.camera_model import REALSENSE_D435_COLOR, REALSENSE_D435_SQUARE, look_at, project_points
from stack.sim.camera import camera_intrinsics
from stack.sim.station import build_station, set_initial_state


def test_look_at_and_projection_agree():
    X_WC = look_at([1.0, 0.2, 0.9], [0.4, 0.0, 0.0])
    uv, depth = project_points(REALSENSE_D435_COLOR, X_WC, [[0.4, 0.0, 0.0]])
    np.testing.assert_allclose(uv[0], [319.5, 239.5], atol=1e-9)
    assert depth[0] > 0
    R = X_WC[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert RigidTransform(X_WC).rotation().IsValid()


def test_default_camera_has_the_d435_field_of_view(scenario_seed0):
    intrinsics = camera_intrinsics(scenario_seed0.camera)
    # A square centre crop of the D435's colour sensor: its vertical field of view.
    assert abs(intrinsics.horizontal_fov() - REALSENSE_D435_SQUARE.horizontal_fov()) < 1e-9
    assert abs(REALSENSE_D435_SQUARE.horizontal_fov() - 2 * np.arctan(240 / 615)) < 1e-12
    scaled = REALSENSE_D435_COLOR.scaled_to(320, 240)
    assert abs(scaled.focal_x - 307.5) < 1e-9


def test_robot_camera_renders_colour_and_depth_on_demand(scenario_seed0):
    station = build_station(scenario_seed0)
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, scenario_seed0)
    camera_context = station.camera.GetMyContextFromRoot(context)
    rgb = np.array(station.camera.color_image_output_port().Eval(camera_context).data)[:, :, :3]
    depth = np.array(station.camera.depth_image_32F_output_port().Eval(camera_context).data)[:, :, 0]
    assert rgb.shape == (128, 128, 3) and rgb.dtype == np.uint8
    assert rgb.reshape(-1, 3).std(axis=0).max() > 10  # not a blank frame
    # The optical axis hits the table at the camera's target: depth there is its distance.
    camera = scenario_seed0.camera
    expected = np.linalg.norm(np.array(camera.eye) - camera.target)
    centre_depth = depth[63:65, 63:65].mean()
    assert abs(centre_depth - expected) < 0.1
