"""An independent dynamic model for the oracles: pinocchio on the checked-in URDF.

The URDF's root (``base_link``, at the hip) gets a planar floating base: prismatic x,
prismatic z, revolute about y (the torso pitch theta_3). The ankles drive massless feet,
so they are locked (``buildReducedModel``): the model has 7 velocities
(x', z', pitch', left hip, left knee, right hip, right knee). The foot frames
(``left_foot``, ``right_foot``) stay at the tips.

Nothing here calls the package's dynamics: only the documented joint conventions
(``biped_gait/model/joints.py``: hip = theta_thigh - theta_torso, knee = theta_shank -
theta_thigh, all joints about +y, ROS x forward, z up) link the paper's absolute
angles theta_1..theta_5 to this model. World frame: x forward, z up (the paper's y).
"""

from typing import Dict, Tuple

import numpy as np
import pinocchio as pin

from biped_gait.model.joints import JOINT_NAMES
from biped_gait.model.robot import RobotModel, urdf_file

SIDES = ('left', 'right')
#: Rows of a LOCAL_WORLD_ALIGNED frame Jacobian: linear x, linear z, angular y.
X, Z, PITCH = 0, 2, 4


class PlanarBiped:
    """Pinocchio model of a robot preset's URDF with a planar floating base."""

    def __init__(self, robot: RobotModel) -> None:
        """Build the model (planar root, ankles locked) and its data."""
        root = pin.JointModelComposite(3)
        root.addJoint(pin.JointModelPX())
        root.addJoint(pin.JointModelPZ())
        root.addJoint(pin.JointModelRY())
        full = pin.buildModelFromUrdf(str(urdf_file(robot)), root)
        ankles = [full.getJointId(f'{side}_ankle') for side in SIDES]
        self.model = pin.buildReducedModel(full, ankles, pin.neutral(full))
        self.data = self.model.createData()
        self.foot = {side: self.model.getFrameId(f'{side}_foot') for side in SIDES}
        #: velocity index of each actuated joint (hip, knee per side).
        self.joint = {f'{side}_{j}': self.model.joints[self.model.getJointId(
            f'{side}_{j}')].idx_v for side in SIDES for j in ('hip', 'knee')}
        self.nv = self.model.nv

    # -- coordinates --------------------------------------------------------
    def _joint_vector(self, pitch: float, values: Dict[str, float]) -> np.ndarray:
        x = np.zeros(self.nv)
        x[2] = pitch
        for name, value in values.items():
            x[self.joint[name]] = value
        return x

    @staticmethod
    def paper_joints(theta: np.ndarray, stance: str) -> Dict[str, float]:
        """Hip and knee values (or rates) of both sides from theta_1..theta_5 (or rates)."""
        swing = SIDES[1 - SIDES.index(stance)]
        return {f'{stance}_hip': theta[1] - theta[2], f'{stance}_knee': theta[0] - theta[1],
                f'{swing}_hip': theta[3] - theta[2], f'{swing}_knee': theta[4] - theta[3]}

    def paper_rates(self, v: np.ndarray, stance: str) -> np.ndarray:
        """theta_1'..theta_5' from a model velocity v (inverse of :meth:`paper_joints`)."""
        swing = SIDES[1 - SIDES.index(stance)]
        th3 = v[2]
        th2 = v[self.joint[f'{stance}_hip']] + th3
        th1 = v[self.joint[f'{stance}_knee']] + th2
        th4 = v[self.joint[f'{swing}_hip']] + th3
        th5 = v[self.joint[f'{swing}_knee']] + th4
        return np.array([th1, th2, th3, th4, th5])

    def foot_jacobian(self, q: np.ndarray, side: str) -> np.ndarray:
        """6 x nv Jacobian of a foot frame (LOCAL_WORLD_ALIGNED) at q."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.foot[side],
                                    pin.LOCAL_WORLD_ALIGNED)

    def foot_position(self, q: np.ndarray, side: str) -> np.ndarray:
        """World (x, z) of a foot frame at q."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.foot[side]].translation[[0, 2]].copy()

    def state(self, pitch: Tuple[float, float, float], joints: Tuple[Dict[str, float], ...],
              stance: str, stance_tip: np.ndarray = np.zeros(2)
              ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, v, a with the stance foot at rest at ``stance_tip`` (world x, z).

        Args:
            pitch: torso pitch, its rate and acceleration.
            joints: hip/knee positions, rates and accelerations (name -> value).
            stance: 'left' or 'right', the foot that stays at rest.
            stance_tip: where that foot is [m].
        """
        q = self._joint_vector(pitch[0], joints[0])
        q[:2] = 0.0
        q[:2] = stance_tip - self.foot_position(q, stance)
        v = self._joint_vector(pitch[1], joints[1])
        a = self._joint_vector(pitch[2], joints[2])
        jac = self.foot_jacobian(q, stance)[[X, Z]]
        assert np.allclose(jac[:, :2], np.eye(2), atol=1e-12)     # base x, z move the foot 1:1
        v[:2] = -jac[:, 2:] @ v[2:]
        pin.forwardKinematics(self.model, self.data, q, v, a)
        pin.updateFramePlacements(self.model, self.data)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.foot[stance],
                                                pin.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
        a[:2] = -acc                      # base acceleration enters the foot's 1:1
        return q, v, a

    def state_from_theta(self, theta: np.ndarray, dtheta: np.ndarray, stance: str = 'left',
                         ddtheta: np.ndarray = np.zeros(5)
                         ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, v, a for the paper's angles (stance tip pinned at the origin)."""
        return self.state((theta[2], dtheta[2], ddtheta[2]),
                          tuple(self.paper_joints(x, stance) for x in (theta, dtheta, ddtheta)),
                          stance)

    # -- dynamics -----------------------------------------------------------
    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """M(q) a + h(q, v): the generalised force the motion needs."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def external(self, q: np.ndarray, side: str, force: np.ndarray,
                 moment: float) -> np.ndarray:
        """Generalised force of a ground wrench on a foot (force x, z [N], moment about y)."""
        jac = self.foot_jacobian(q, side)
        return jac[X] * force[0] + jac[Z] * force[1] + jac[PITCH] * moment

    def actuation(self, torques: Dict[str, float]) -> np.ndarray:
        """Generalised force of hip/knee joint torques."""
        return self._joint_vector(0.0, torques)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic energy [J]."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def potential_energy(self, q: np.ndarray) -> float:
        """Potential energy [J] (zero at z = 0)."""
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    def impact(self, q: np.ndarray, v_before: np.ndarray) -> np.ndarray:
        """Velocity after a plastic impact that stops both feet (``pin.impulseDynamics``)."""
        jac = np.vstack([self.foot_jacobian(q, side)[[X, Z]] for side in SIDES])
        return pin.impulseDynamics(self.model, self.data, q, v_before, jac, 0.0, 0.0).copy()


def samples_state(biped: PlanarBiped, samples, k: int
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """q, v, a and the stance side of sample k of a ``GaitSamples`` (joint-space motion)."""
    stance = SIDES[int(samples.stance[k])]
    joints = tuple({name: float(values[k, JOINT_NAMES.index(name)]) for name in biped.joint}
                   for values in (samples.positions, samples.velocities, samples.accelerations))
    pitch = (samples.theta[k, 2], samples.dtheta[k, 2], samples.ddtheta[k, 2])
    return (*biped.state(pitch, joints, stance, samples.stance_tip[k]), stance)


def inverse_dynamics(biped: PlanarBiped, samples) -> Dict[str, np.ndarray]:
    """Joint torques and tip forces that pinocchio's dynamics needs for the sampled motion.

    Single support (phase 0): the five torques (stance ankle, hips, knees) and the stance
    tip force are unique: 7 equations, 7 unknowns. The stance ankle torque tau_a acts
    between ground and shank, so the ground's moment on the (locked, massless) foot is
    -tau_a. Double support: ankles free of torque (point contacts), both tip forces, and
    of the one-parameter family of hip/knee torques the one of least norm (the package's
    documented rule), found from the null space of the equations.

    Returns:
        'tau' (N, 6) in JOINT_NAMES order, 'left'/'right' (N, 2) ground forces (x, z) [N].
    """
    n = len(samples.time)
    tau, forces = np.zeros((n, 6)), {side: np.zeros((n, 2)) for side in SIDES}
    names = list(biped.joint)
    for k in range(n):
        q, v, a, stance = samples_state(biped, samples, k)
        rhs = biped.rnea(q, v, a)
        torque_cols = [biped.actuation({name: 1.0}) for name in names]
        jac = {side: biped.foot_jacobian(q, side) for side in SIDES}
        if samples.phase[k] == 0:
            cols = torque_cols + [-jac[stance][PITCH], jac[stance][X], jac[stance][Z]]
            u = np.linalg.solve(np.stack(cols, -1), rhs)
            tau[k, JOINT_NAMES.index(f'{stance}_ankle')] = u[4]
            forces[stance][k] = u[5:7]
        else:
            a_mat = np.stack(torque_cols + [jac[s][r] for s in SIDES for r in (X, Z)], -1)
            u0 = np.linalg.lstsq(a_mat, rhs, rcond=None)[0]
            null = np.linalg.svd(a_mat)[2][-1]
            u = u0 - null * (null[:4] @ u0[:4]) / (null[:4] @ null[:4])
            for i, side in enumerate(SIDES):
                forces[side][k] = u[4 + 2 * i:6 + 2 * i]
        for i, name in enumerate(names):
            tau[k, JOINT_NAMES.index(name)] = u[i]
    return {'tau': tau, **forces}
