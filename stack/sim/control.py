"""Joint-level control: PD-controlled actuators (MultibodyPlant's own, implicit in SAP) fed
desired states from trajectory sources, plus gravity compensation for the arm."""

from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import BasicVector, LeafSystem

from stack.sim.scene import RobotModels, add_robot

# Stiff enough to track within millimetres; SAP integrates the PD terms implicitly, so such
# gains are stable at a few-millisecond step. The finger gain with a 40 N effort limit gives
# a force-limited squeeze like the WSG's grip-force setting.
UR5_GAINS = {
    "shoulder_pan_joint": (4000.0, 200.0),
    "shoulder_lift_joint": (4000.0, 200.0),
    "elbow_joint": (3000.0, 150.0),
    "wrist_1_joint": (800.0, 40.0),
    "wrist_2_joint": (800.0, 40.0),
    "wrist_3_joint": (800.0, 40.0),
}
FINGER_GAINS = (2000.0, 40.0)


def set_pd_gains(plant: MultibodyPlant, models: RobotModels) -> None:
    """Gives every UR5 and finger actuator PD gains (call after Finalize: actuator lists by
    model are empty before it)."""
    for model, gains_of in ((models.ur5, UR5_GAINS.get), (models.gripper, lambda _: FINGER_GAINS)):
        for actuator_index in plant.GetJointActuatorIndices(model):
            actuator = plant.get_joint_actuator(actuator_index)
            kp, kd = gains_of(actuator.joint().name())
            actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))


class GravityCompensation(LeafSystem):
    """Feed-forward arm torques that cancel gravity on the arm and the gripper.

    Input port "ur5_state" (12): measured arm positions and velocities.
    Output port "ur5_actuation" (6): torques added to the PD actuators' output.
    """

    def __init__(self):
        super().__init__()
        self._plant = MultibodyPlant(0.0)
        add_robot(self._plant, fingers_welded_open=True)
        self._plant.Finalize()
        self._plant_context = self._plant.CreateDefaultContext()
        n = self._plant.num_positions()
        self.DeclareVectorInputPort("ur5_state", 2 * n)
        self.DeclareVectorOutputPort("ur5_actuation", n, self._calc_actuation)

    def _calc_actuation(self, context, output: BasicVector) -> None:
        n = self._plant.num_positions()
        state = self.get_input_port(0).Eval(context)
        self._plant.SetPositions(self._plant_context, state[:n])
        output.SetFromVector(-self._plant.CalcGravityGeneralizedForces(self._plant_context))

