"""Perception from the point cloud, on synthetic clouds (numpy only, fast): back-projection,
table removal, clustering, the object fit, the choice by appearance, the obstacles, the grasps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.objects import ObjectDescription, choose_object, fit_object, yaw_error
from perception.point_cloud.cloud import PointCloud, depth_to_point_cloud
from perception.point_cloud.obstacles import obstacle_boxes
from perception.point_cloud.scene_estimate import estimate_scene
from perception.point_cloud.segment import cluster_labels

YELLOW = (0.95, 0.83, 0.12)
RED = (0.8, 0.1, 0.1)


def _box_points(centre_xy, yaw, size, step=0.004, rgb=YELLOW):
    """Points on the top face and the four sides of an upright box on the table (z = 0)."""
    length, width, height = size
    u, v = np.meshgrid(np.arange(-length / 2, length / 2 + 1e-9, step), np.arange(-width / 2, width / 2 + 1e-9, step))
    top = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, height)])
    sides = []
    for z in np.arange(0.01, height, 0.02):
        for x in np.arange(-length / 2, length / 2 + 1e-9, step):
            sides += [[x, -width / 2, z], [x, width / 2, z]]
        for y in np.arange(-width / 2, width / 2 + 1e-9, step):
            sides += [[-length / 2, y, z], [length / 2, y, z]]
    p_O = np.vstack([top, sides])
    c, s = math.cos(yaw), math.sin(yaw)
    p_W = p_O @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + [*centre_xy, 0.0]
    return PointCloud(p_W, np.tile((np.array(rgb) * 200).astype(np.uint8), (len(p_W), 1)), np.zeros((len(p_W), 2), int))


def _look_down_camera(width=64, height=1.0):
    K = np.array([[60.0, 0, width / 2], [0, 60.0, width / 2], [0, 0, 1]])
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_WC[:3, 3] = [0.4, 0.0, height]
    return K, X_WC


def test_a_flat_depth_image_is_the_table_plane_and_invalid_pixels_give_no_point():
    K, X_WC = _look_down_camera()
    depth = np.ones((64, 64))
    depth[0, :5] = np.nan
    depth[1, :3] = np.inf
    cloud = depth_to_point_cloud(depth, np.zeros((64, 64, 3), np.uint8), K, X_WC, (0.1, 3.0))
    assert len(cloud) == 64 * 64 - 8
    np.testing.assert_allclose(cloud.p_W[:, 2], 0.0, atol=1e-12)
    # Pixel centres at (u + 0.5, v + 0.5), as Drake renders: with cx = W / 2 the image's middle
    # is the optical axis.
    np.testing.assert_allclose(cloud.p_W[:, :2].mean(axis=0), [0.4, 0.0], atol=2e-3)


def test_clusters_split_apart_objects_and_join_an_objects_sparse_side():
    a = _box_points((0.3, 0.0), 0.0, (0.045, 0.045, 0.06)).p_W
    b = _box_points((0.4, 0.1), 0.3, (0.04, 0.05, 0.05)).p_W
    # A side seen steeply: its points 2.5 cm apart in z still join the top.
    a = a[(a[:, 2] > 0.05) | (a[:, 2] < 0.02)]
    labels = cluster_labels(np.vstack([a, b]))
    assert set(labels[: len(a)]) == {labels[0]} and set(labels[len(a):]) == {labels[len(a)]}
    assert labels[0] != labels[len(a)]


def test_the_fitted_box_recovers_pose_and_size():
    cloud = _box_points((0.35, -0.12), 0.6, (0.045, 0.045, 0.06))
    estimate = fit_object(cloud, table_height=0.0, pixel_size=0.0)
    np.testing.assert_allclose(estimate.p_WO, [0.35, -0.12, 0.03], atol=1e-3)
    assert math.degrees(yaw_error(estimate.yaw, 0.6, math.pi / 2)) < 1.0
    np.testing.assert_allclose(np.sort(estimate.size[:2]), [0.045, 0.045], atol=2e-3)
    assert estimate.size[2] == pytest.approx(0.06) and estimate.graspable()


def test_the_object_is_chosen_by_the_described_colour_not_a_fixed_one():
    yellow = fit_object(_box_points((0.3, 0.0), 0.0, (0.045, 0.045, 0.06), rgb=YELLOW), 0.0, 0.0)
    red = fit_object(_box_points((0.4, 0.1), 0.0, (0.045, 0.045, 0.06), rgb=RED), 0.0, 0.0)
    large_yellow_bin = fit_object(_box_points((0.5, -0.2), 0.0, (0.25, 0.17, 0.08), rgb=YELLOW), 0.0, 0.0)
    objects = [large_yellow_bin, red, yellow]
    assert choose_object(objects, ObjectDescription(YELLOW, "box")).index == 2
    assert choose_object(objects, ObjectDescription(RED)).index == 1
    missing = choose_object(objects, ObjectDescription((0.1, 0.2, 0.9)))
    assert missing.object is None and missing.failure[0] == "object_not_found"
    assert "the blue object" in missing.failure[1]
    twin = fit_object(_box_points((0.2, -0.1), 0.0, (0.045, 0.045, 0.06), rgb=YELLOW), 0.0, 0.0)
    ambiguous = choose_object([yellow, twin], ObjectDescription(YELLOW))
    assert ambiguous.object is None and ambiguous.failure[0] == "ambiguous_object"
    with pytest.raises(ValueError, match="colour"):
        ObjectDescription((0.0, 0.0, 0.0))


def test_obstacle_boxes_cover_every_point_and_fill_hidden_columns_next_to_them():
    wall = _box_points((0.5, 0.0), 0.0, (0.01, 0.2, 0.08)).p_W
    table = np.column_stack([np.random.default_rng(0).uniform([0.3, -0.2], [0.7, 0.2], (4000, 2)), np.zeros(4000)])
    hidden = (table[:, 0] > 0.505) & (table[:, 0] < 0.525)  # the wall's shadow: no return there
    boxes = obstacle_boxes(wall, np.vstack([table[~hidden], wall]), 0.0)
    assert 1 <= len(boxes) <= 10

    def covered(p):
        return any(np.all(np.abs(p - b.centre) <= b.size / 2 + 1e-9) for b in boxes)

    assert all(covered(p) for p in wall)
    assert covered(np.array([0.515, 0.0, 0.05]))  # hidden, next to the wall: occupied
    assert not covered(np.array([0.6, 0.0, 0.01]))  # seen table: free


def test_grasps_close_across_the_narrow_side_and_avoid_a_neighbour():
    from planner.cloud_grasp import sample_grasps
    from planner.grasp import gripper_yaw

    box = _box_points((0.4, 0.0), 0.0, (0.03, 0.07, 0.05)).p_W
    grasps = sample_grasps(box, box, 0.0, preferred_yaw=0.0)
    assert grasps and abs(math.sin(gripper_yaw(grasps[0].X_WG.rotation()))) < 0.1  # closing along x
    assert grasps[0].width == pytest.approx(0.03, abs=2e-3)
    np.testing.assert_allclose(grasps[0].X_WG.translation()[:2], [0.4, 0.0], atol=1e-3)
    # A tall neighbour where the +x finger would go leaves only grasps that turn away from it.
    neighbour = _box_points((0.46, 0.0), 0.0, (0.02, 0.02, 0.08)).p_W
    blocked = sample_grasps(box, np.vstack([box, neighbour]), 0.0, preferred_yaw=0.0)
    assert all(abs(math.cos(gripper_yaw(g.X_WG.rotation()))) < 0.9 for g in blocked)


def test_the_grasps_the_planner_tries_close_in_directions_apart():
    from planner.cloud_grasp import MIN_CLOSING_SPREAD, sample_grasps, spread_grasps

    box = _box_points((0.4, 0.0), 0.3, (0.04, 0.05, 0.05)).p_W
    ranked = sample_grasps(box, box, 0.0, preferred_yaw=0.0)
    tried = spread_grasps(ranked, 8)
    assert len(tried) == 8 and tried[0] is ranked[0]
    # The best eight are all near one face pair; the tried ones also close across the other.
    directions = sorted({round(g.closing_yaw, 6) for g in tried})
    assert len(directions) == 4
    gaps = [abs(math.remainder(a - b, math.pi)) for i, a in enumerate(directions) for b in directions[:i]]
    assert min(gaps) >= MIN_CLOSING_SPREAD - 1e-5
    best = ranked[0].closing_yaw
    assert all(abs(math.remainder(g.closing_yaw - best, math.pi)) < MIN_CLOSING_SPREAD for g in ranked[:8])
    every = spread_grasps(ranked, len(ranked))  # all of them, each once
    assert len(every) == len(ranked) and {id(g) for g in every} == {id(g) for g in ranked}


def test_an_empty_or_nan_depth_image_is_a_named_failure():
    K, X_WC = _look_down_camera()
    for depth in (np.full((64, 64), np.nan), np.zeros((64, 64))):
        estimate = estimate_scene(depth, np.zeros((64, 64, 3), np.uint8), K, X_WC, ObjectDescription(YELLOW),
                                  (0.1, 3.0))
        assert estimate.object_to_pick is None and estimate.failure[0] == "no_depth"


def test_a_seen_obstacle_box_is_cut_back_to_its_points_plus_the_margin():
    """A 6 mm post standing inside one 2 cm column, the table seen all round it: its box is
    the post plus MARGIN on each side, not the whole column."""
    from perception.point_cloud.obstacles import MARGIN

    post = _box_points((0.51, 0.01), 0.0, (0.006, 0.006, 0.06)).p_W
    table = np.column_stack([np.random.default_rng(1).uniform([0.45, -0.05], [0.55, 0.05], (6000, 2)), np.zeros(6000)])
    (box,) = obstacle_boxes(post, np.vstack([table, post]), 0.0)
    np.testing.assert_allclose(box.size[:2], post[:, :2].max(axis=0) - post[:, :2].min(axis=0) + 2 * MARGIN, atol=1e-9)
    assert box.size[0] < 0.02 and box.size[1] < 0.02
