import numpy as np
import pytest

from planner.collision import sample_times
from planner.grasp import top_down_rotation
from planner.ik import solve_ik
from planner.limits import JointLimits
from planner.pick_place import PickPlaceRequest, plan_pick_and_place
from planner.trajopt import optimize_segment
from pydrake.math import RigidTransform
from stack.sim.planning_worlds import planner_limits
from stack.sim.planning_worlds import build_planning_world
from stack.sim.scene import loose_object_resting_pose
from stack.sim.ur5_description import ur5_joint_limits, ur5_urdf_path


def _request(scenario, goal_W=None):
    target = scenario.target
    return PickPlaceRequest(
        q_start=np.asarray(scenario.ur5_initial_positions),
        X_WO=loose_object_resting_pose(scenario.object),
        object_height=scenario.object.size[2],
        object_yaw=scenario.object.yaw,
        goal_W=np.array([target.x, target.y, target.height]) if goal_W is None else goal_W,
    )


def _min_distance(world, q):
    return world.clearance(q, 0.05)


@pytest.fixture(scope="module")
def plan(scenario_seed0, approach_world):
    carry_worlds = {}

    def make_carry_world(X_GO):
        carry_worlds["carry"] = build_planning_world(scenario_seed0, X_GO)
        return carry_worlds["carry"]

    result = plan_pick_and_place(
        approach_world, make_carry_world, _request(scenario_seed0), planner_limits(approach_world)
    )
    assert result.success, result.failure
    return result, {"approach": approach_world, **carry_worlds}


def test_ik_reaches_random_reachable_targets(approach_world):
    """Targets are grasp-centre poses of random collision-free configurations."""
    rng = np.random.default_rng(3)
    plant = approach_world.plant
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    home = np.array([0.0, -2.0, 1.9, -1.47, -1.5708, 0.0])
    reached = 0
    while reached < 8:
        q = np.clip(home + rng.uniform(-0.6, 0.6, 6), lower, upper)
        if _min_distance(approach_world, q) < 0.02:
            continue
        X_WG = approach_world.tcp_pose(q)
        q_ik, failure = solve_ik(approach_world, X_WG, home)
        assert failure is None, failure
        X_reached = approach_world.tcp_pose(q_ik)
        assert np.linalg.norm(X_reached.translation() - X_WG.translation()) < 2e-3
        angle = (X_reached.rotation().inverse() @ X_WG.rotation()).ToAngleAxis().angle()
        assert angle < 2e-3
        assert _min_distance(approach_world, q_ik) >= 0.01 - 1e-4
        reached += 1


def test_ik_out_of_reach_is_reported_unreachable(approach_world):
    X_WG = RigidTransform(top_down_rotation(0.0), [1.4, 0.0, 0.3])
    q, failure = solve_ik(approach_world, X_WG, np.array([0.0, -2.0, 1.9, -1.47, -1.5708, 0.0]))
    assert q is None and failure.reason == "unreachable"


def test_planned_trajectories_respect_every_limit(plan):
    result, _ = plan
    urdf_limits = ur5_joint_limits(ur5_urdf_path())
    urdf_lower = np.array([v[0] for v in urdf_limits.values()])
    urdf_upper = np.array([v[1] for v in urdf_limits.values()])
    urdf_velocity = np.array([v[2] for v in urdf_limits.values()])
    limits = planner_limits(plan[1]["approach"])
    assert np.all(limits.velocity <= urdf_velocity)
    for segment in result.segments:
        trajectory = segment.trajectory
        velocity, acceleration = trajectory.MakeDerivative(1), trajectory.MakeDerivative(2)
        for t in np.linspace(trajectory.start_time(), trajectory.end_time(), 400):
            q = trajectory.value(t).ravel()
            assert np.all(q >= np.maximum(urdf_lower, limits.position_lower) - 1e-6)
            assert np.all(q <= np.minimum(urdf_upper, limits.position_upper) + 1e-6)
            assert np.all(np.abs(velocity.value(t).ravel()) <= limits.velocity * 1.001 + 1e-6)
            assert np.all(np.abs(acceleration.value(t).ravel()) <= limits.acceleration * 1.001 + 1e-6)
        np.testing.assert_allclose(velocity.value(trajectory.start_time()).ravel(), 0, atol=1e-6)
        np.testing.assert_allclose(velocity.value(trajectory.end_time()).ravel(), 0, atol=1e-6)


def test_planned_trajectories_are_collision_free(plan):
    result, worlds = plan
    names = [s.name for s in result.segments]
    assert names == ["approach", "descend", "lift", "transfer", "lower", "retreat"]
    for segment in result.segments:
        world = worlds[segment.world]
        for t in sample_times(segment.trajectory, 0.005):
            assert _min_distance(world, segment.trajectory.value(t).ravel()) > 0.0, (segment.name, t)


def test_segments_connect_the_waypoints(plan):
    result, _ = plan
    for previous, following in zip(result.segments, result.segments[1:]):
        np.testing.assert_allclose(
            previous.trajectory.value(previous.trajectory.end_time()).ravel(),
            following.trajectory.value(following.trajectory.start_time()).ravel(),
            atol=1e-6,
        )


def test_unreachable_goal_fails_with_a_reason(scenario_seed0, approach_world):
    request = _request(scenario_seed0, goal_W=np.array([0.85, 0.75, 0.08]))
    result = plan_pick_and_place(
        approach_world, lambda X_GO: build_planning_world(scenario_seed0, X_GO), request,
        planner_limits(approach_world),
    )
    assert not result.success
    assert result.failure.reason == "unreachable"
    assert "preplace" in result.failure.detail or "place" in result.failure.detail
    assert result.segments == []


def test_bad_inputs_are_refused_before_drake_sees_them(scenario_seed0, approach_world):
    request = _request(scenario_seed0, goal_W=np.array([np.nan, 0.0, 0.1]))
    result = plan_pick_and_place(approach_world, None, request, planner_limits(approach_world))
    assert result.failure.reason == "invalid_goal"
    limits = planner_limits(approach_world)
    trajectory, failure = optimize_segment(approach_world, np.zeros(5), np.zeros(6), limits)
    assert trajectory is None and failure.reason == "invalid_goal"
    with pytest.raises(ValueError, match="finite"):
        JointLimits(np.zeros(2), np.ones(2), np.array([1.0, np.inf]), np.ones(2))


def test_a_free_space_solution_is_kept_only_when_it_is_clear(scenario_seed0, approach_world, monkeypatch):
    """IK and trajectory optimisation solve without the distance constraints first and keep
    that solution only when it clears every obstacle by min_distance; otherwise the
    constrained problem is solved (forced here by reporting every free-space answer as too
    close), and either way the answer clears the obstacles."""
    import planner.trajopt as trajopt
    from planner.collision import PlanFailure
    from planner.trajopt import SegmentOptions

    home = np.array([0.0, -2.0, 1.9, -1.47, -1.5708, 0.0])
    object_top = loose_object_resting_pose(scenario_seed0.object).translation() + [0, 0, 0.12]
    X_WG = RigidTransform(top_down_rotation(0.0), object_top)
    limits = planner_limits(approach_world)
    kept, _ = solve_ik(approach_world, X_WG, home)
    assert _min_distance(approach_world, kept) >= 0.01 - 1e-6
    segment, failure = optimize_segment(approach_world, home, kept, limits)
    assert failure is None
    for t in sample_times(segment, SegmentOptions().free_space_check_step):
        assert _min_distance(approach_world, segment.value(t).ravel()) >= 0.01 - 1e-6

    clearance = type(approach_world).clearance
    monkeypatch.setattr(type(approach_world), "clearance", lambda self, q, influence: 0.0)
    monkeypatch.setattr(trajopt, "check_trajectory_collision_free",
                        lambda *args: PlanFailure("in_collision", "forced"))
    constrained, failure = solve_ik(approach_world, X_WG, home)
    assert failure is None and clearance(approach_world, constrained, 0.05) >= 0.01 - 1e-4
    segment, failure = optimize_segment(approach_world, home, constrained, limits)
    assert failure is None and segment is not None
