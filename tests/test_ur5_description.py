import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from stack.sim.ur5_description import (
    UR5_JOINT_NAMES,
    ur5_joint_limits,
    ur5_standard_dh_transform,
    ur5_urdf_path,
)


def _ur5_plant():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ur5_urdf_path()))
    plant.Finalize()
    return plant


def test_forward_kinematics_matches_standard_dh_at_random_configurations():
    plant = _ur5_plant()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(context, q)
        X_base_tool0 = plant.CalcRelativeTransform(
            context, plant.GetFrameByName("base"), plant.GetFrameByName("tool0")
        ).GetAsMatrix4()
        np.testing.assert_allclose(X_base_tool0, ur5_standard_dh_transform(q), atol=1e-9)


def test_dh_table_gives_the_published_zero_pose():
    # At q = 0 the UR5 lies stretched along -x of its base frame: a2 + a3 = 0.81725 m.
    X = ur5_standard_dh_transform(np.zeros(6))
    np.testing.assert_allclose(X[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-6)


def test_converted_description_uses_only_obj_meshes_and_keeps_urdf_limits():
    urdf_text = ur5_urdf_path().read_text()
    assert ".dae" not in urdf_text and ".stl" not in urdf_text
    assert urdf_text.count(".obj") >= 14
    limits = ur5_joint_limits(ur5_urdf_path())
    assert set(limits) == set(UR5_JOINT_NAMES)
    plant = _ur5_plant()
    for name, (lower, upper, velocity) in limits.items():
        joint = plant.GetJointByName(name)
        assert joint.position_lower_limits()[0] == lower
        assert joint.position_upper_limits()[0] == upper
        assert joint.velocity_upper_limits()[0] == velocity
    assert len(plant.GetJointActuatorIndices()) == 6
