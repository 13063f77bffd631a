"""Pinocchio model of the floating robot, built from the generated URDF, and its kinematics."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from .robot import FOOT_LINKS, JOINT_NAMES, SIDES, RobotParams, Side
from .state import RobotState


@dataclass(frozen=True)
class FootPose:
    """World pose of a sole frame (origin at the sole centre, axes of the foot)."""

    position: np.ndarray
    rotation: np.ndarray


class FloatingModel:
    """The free-flyer Pinocchio model (nq = 21, nv = 20) with sole frames ``{side}_sole``.

    Pinocchio's base velocity is local (base frame); `RobotState` carries it in world
    coordinates: `RobotState.to_pinocchio` converts.
    """

    def __init__(self, robot: RobotParams) -> None:
        self.robot = robot
        self.model = pin.buildModelFromXML(robot.urdf(), pin.JointModelFreeFlyer())
        self.model.gravity.linear = np.array([0.0, 0.0, -9.81])
        # Pinocchio orders URDF children by name; map to the canonical order by name.
        jid = [self.model.getJointId(n) for n in JOINT_NAMES]
        if any(j >= self.model.njoints for j in jid):
            raise AssertionError(f"URDF lacks joints of {JOINT_NAMES}")
        #: index into the pinocchio joint part of q (and v) of each canonical joint
        self.pin_index = np.array([self.model.joints[j].idx_q - 7 for j in jid])
        self.sole_frame: dict[Side, int] = {}
        for side in SIDES:
            fid = self.model.getFrameId(FOOT_LINKS[side])
            parent = self.model.frames[fid].parentJoint
            placement = self.model.frames[fid].placement * pin.SE3(
                np.eye(3), robot.sole_center_in_foot()
            )
            self.sole_frame[side] = self.model.addFrame(
                pin.Frame(f"{side}_sole", parent, fid, placement, pin.FrameType.OP_FRAME)
            )
        self.foot_frame: dict[Side, int] = {s: self.model.getFrameId(FOOT_LINKS[s]) for s in SIDES}
        self.base_frame = self.model.getFrameId("torso")
        self.data = self.model.createData()

    @cached_property
    def mass(self) -> float:
        return float(sum(self.model.inertias[i].mass for i in range(self.model.njoints)))

    # ------------------------------------------------------------------ coordinates
    def to_pinocchio(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v): q = [p, quat xyzw, joints], v = [base twist local, joint rates]."""
        R = state.rotation
        qj = np.empty(14)
        vj = np.empty(14)
        qj[self.pin_index] = state.q
        vj[self.pin_index] = state.dq
        q = np.concatenate([state.base_pos, state.base_quat, qj])
        v = np.concatenate([R.T @ state.base_lin_vel, R.T @ state.base_ang_vel, vj])
        return q, v

    def from_pinocchio(self, q: np.ndarray, v: np.ndarray) -> RobotState:
        quat = np.asarray(q[3:7], float)
        quat = quat / np.linalg.norm(quat)
        R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
        return RobotState(
            q[:3], quat, R @ v[:3], R @ v[3:6], q[7:][self.pin_index], v[6:][self.pin_index]
        )

    def joint_selector(self) -> np.ndarray:
        """P (20x20) with v_pin = P @ [base(6), dq canonical(14)] for local base twist."""
        P = np.zeros((20, 20))
        P[:6, :6] = np.eye(6)
        P[6 + self.pin_index, 6 + np.arange(14)] = 1.0
        return P

    # ------------------------------------------------------------------ kinematics
    def update(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Run forward kinematics (positions and velocities) and frame placements."""
        q, v = self.to_pinocchio(state)
        pin.forwardKinematics(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        return q, v

    def sole_pose(self, state: RobotState, side: Side) -> FootPose:
        self.update(state)
        M = self.data.oMf[self.sole_frame[side]]
        return FootPose(M.translation.copy(), M.rotation.copy())

    def sole_corners(self, state: RobotState, side: Side) -> np.ndarray:
        """World positions of P1..P4 of one sole, shape (4, 3)."""
        self.update(state)
        M = self.data.oMf[self.foot_frame[side]]
        return (M.rotation @ self.robot.sole_corners_in_foot().T).T + M.translation

    def sole_twist(self, state: RobotState, side: Side) -> np.ndarray:
        """[linear velocity of the sole centre, angular velocity], world frame."""
        self.update(state)
        v = pin.getFrameVelocity(
            self.model, self.data, self.sole_frame[side], pin.LOCAL_WORLD_ALIGNED
        )
        return np.concatenate([v.linear, v.angular])

    def standing_state(self, q: np.ndarray, xy=(0.0, 0.0)) -> RobotState:
        """Upright torso at rest with joints ``q``, lowered so the lowest sole corner touches
        z = 0 (for a left-right symmetric posture both soles are then flat on the ground)."""
        s = RobotState.standing(self.robot, q, base_pos=(xy[0], xy[1], 0.0))
        low = min(self.sole_corners(s, side)[:, 2].min() for side in SIDES)
        return s.replace(base_pos=np.array([xy[0], xy[1], -low]))

    def com(self, state: RobotState) -> np.ndarray:
        q, _ = self.to_pinocchio(state)
        return pin.centerOfMass(self.model, self.data, q).copy()

    # ------------------------------------------------------------------ dynamics
    def velocity_map(self, state: RobotState) -> np.ndarray:
        """T with v_pin = T @ state.generalized_velocity() (world base twist -> local,
        canonical joint order -> Pinocchio's)."""
        R = state.rotation
        T = self.joint_selector()
        T[:3, :3] = R.T
        T[3:6, 3:6] = R.T
        return T

    def mass_matrix(self, state: RobotState) -> np.ndarray:
        """Mass matrix in `RobotState.generalized_velocity` coordinates (T^T M T)."""
        q, _ = self.to_pinocchio(state)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        T = self.velocity_map(state)
        return T.T @ M @ T

    def bias_forces(self, state: RobotState) -> np.ndarray:
        """Coriolis, centrifugal and gravity in `generalized_velocity` coordinates.

        With x = generalized_velocity, v = T x and T depending on the orientation, the
        equations T^T M T ẋ + T^T (h + M Ṫ x) = T^T S^T τ hold; T^T M Ṫ x is included.
        """
        q, v = self.to_pinocchio(state)
        h = pin.nonLinearEffects(self.model, self.data, q, v)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        T = self.velocity_map(state)
        # Ṫ x: d/dt (R^T a) = -ω_local × (R^T a) for a the world-frame base vectors
        w_local = v[3:6]
        tdot_x = np.zeros(self.model.nv)
        tdot_x[:3] = -np.cross(w_local, v[:3])
        tdot_x[3:6] = -np.cross(w_local, v[3:6])
        return T.T @ (h + M @ tdot_x)

    def inverse_dynamics(self, state: RobotState, accel: np.ndarray) -> np.ndarray:
        """Generalised forces (20, `generalized_velocity` coordinates) for ẋ = ``accel``."""
        return self.mass_matrix(state) @ accel + self.bias_forces(state)

    def forward_dynamics(self, state: RobotState, torques: np.ndarray) -> np.ndarray:
        """ẋ (20) of the contact-free robot for joint torques (14)."""
        tau = np.concatenate([np.zeros(6), torques])
        return np.linalg.solve(self.mass_matrix(state), tau - self.bias_forces(state))
