"""The stance-chain model in the paper's coordinates q1..q14 and the mirror symmetry E.

The chain is rooted at the stance sole (a free-flyer root so the ground wrench appears as the
root rows of the dynamics; fixing the root gives the paper's single-support model). Its joints
are the stance leg's in reverse order with negated axes, so each q_j is the physical joint
angle and its torque keeps its meaning (docs/design.md, "Measured pitfalls"):

    q1..q3  stance ankle yaw, roll, pitch     q8..q10  swing hip yaw, roll, pitch
    q4      stance knee                       q11      swing knee
    q5..q7  stance hip pitch, roll, yaw       q12..q13 swing ankle pitch, roll;  q14 swing ankle yaw

The model is that of right stance. Left stance is handled by the robot's sagittal mirror
symmetry (y -> -y): a left-stance state is mirrored into a right-stance state of the mirror
image, so one model and one controller serve both sides (the paper's relabelling E, eq. 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import InvalidInput
from .models import FloatingModel
from .robot import JOINT_NAMES, LEG_JOINTS, MIRROR_SIGN, SIDES, RobotParams, Side
from .state import RobotState

#: canonical joint index of each paper coordinate q1..q14 in right stance
PAPER_FROM_CANONICAL = np.array([6, 5, 4, 3, 2, 1, 0, 7, 8, 9, 10, 11, 12, 13])
#: sign of each paper coordinate relative to the physical angle (all +1: axes are negated)
_AXIS = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}

#: θ = cᵀ q, the angle of the virtual stance leg (eq. 8). The paper writes θ = q3 + q4/2 with
#: its own joint axes; ours are the URDF's pitch axes, +y for ankle, knee and hip, on which a
#: stance leg leaning forward has q3 + q4/2 < 0 and decreasing as the robot walks. So that θ
#: increases during forward walking, as in the paper (and θ_i < θ* < θ_f), we take
#: θ = −(q3 + q4/2): the same virtual leg, measured positive forward.
THETA_WEIGHTS = np.zeros(14)
THETA_WEIGHTS[2] = -1.0  # -q3
THETA_WEIGHTS[3] = -0.5  # -q4 / 2
#: Q = [q1, q4..q11, q14] (eq. 20), as 0-based indices into q
Q_INDEX = np.array([0, 3, 4, 5, 6, 7, 8, 9, 10, 13])


def _e_matrix() -> np.ndarray:
    """E of eq. (7): post-impact coordinates (new stance = old swing) from pre-impact ones."""
    E = np.zeros((14, 14))
    # q_j+ = s_j q_(15-j)- : the chain is reversed; roll and yaw flip sign under the mirror
    sign = np.array([-1, -1, 1, 1, 1, -1, -1, -1, -1, 1, 1, 1, -1, -1], float)
    for j in range(14):
        E[j, 13 - j] = sign[j]
    return E


E_MATRIX = _e_matrix()

# left stance: paper q_j = sign_j * canonical q[index_j] (mirror: legs swapped, roll/yaw negated)
_SWAP = np.concatenate([np.arange(7, 14), np.arange(7)])
_LEFT_INDEX = _SWAP[PAPER_FROM_CANONICAL]
_LEFT_SIGN = MIRROR_SIGN[PAPER_FROM_CANONICAL]
# canonical joint j of the real robot from the paper torques: Γ[P[j]] in right stance (P is its
# own inverse), Γ[P[swap(j)]] times the mirror sign in left stance
_CANON_LEFT_INDEX = PAPER_FROM_CANONICAL[_SWAP]


def paper_joint_coordinates(state: RobotState, side: Side) -> tuple[np.ndarray, np.ndarray]:
    """(q, q̇) in paper coordinates for stance ``side`` (the mirror image for left stance),
    from the joint state alone: no kinematics."""
    if side == "right":
        return state.q[PAPER_FROM_CANONICAL], state.dq[PAPER_FROM_CANONICAL]
    if side == "left":
        return state.q[_LEFT_INDEX] * _LEFT_SIGN, state.dq[_LEFT_INDEX] * _LEFT_SIGN
    raise InvalidInput(f"unknown stance side {side!r}; valid: right, left")


def theta(q: np.ndarray) -> float:
    """θ = −(q3 + q4/2): eq. (8) on our joint axes (see `THETA_WEIGHTS`), increasing as the
    robot walks forward."""
    return float(THETA_WEIGHTS @ q)


# --------------------------------------------------------------------------- mirror
_Y_FLIP = np.array([1.0, -1.0, 1.0])
#: pin.SE3ToXYZQUAT of the identity: the stance sole at the origin, as the law assumes it
_XYZQUAT_ID = np.array([0.0, 0, 0, 0, 0, 0, 1])
_ZEROS6 = np.zeros(6)
#: the quaternion (x, y, z, w) of the mirror image is (-x, y, -z, w)
_QUAT_FLIP = np.array([-1.0, 1.0, -1.0, 1.0])


def mirror_state(s: RobotState) -> RobotState:
    """The sagittal mirror image (y -> -y) of a floating state, legs swapped.

    The image of a valid state is valid (sign changes and a permutation), so it is built
    without the public constructor's checks (`RobotState.trusted`)."""
    return RobotState.trusted(
        s.base_pos * _Y_FLIP,
        s.base_quat * _QUAT_FLIP,
        s.base_lin_vel * _Y_FLIP,
        -s.base_ang_vel * _Y_FLIP,
        s.q[_SWAP] * MIRROR_SIGN,
        s.dq[_SWAP] * MIRROR_SIGN,
    )


def mirror_torques(tau: np.ndarray) -> np.ndarray:
    """Canonical-order torques of the mirror image (legs swapped, roll and yaw negated)."""
    tau = np.asarray(tau, float)
    return np.concatenate([tau[7:], tau[:7]]) * MIRROR_SIGN


def mirror_pose(M: pin.SE3) -> pin.SE3:
    """Mirror a pose: p -> S p, R -> S R S with S = diag(1, -1, 1)."""
    S = np.diag([1.0, -1.0, 1.0])
    return pin.SE3(S @ M.rotation @ S, S @ M.translation)


def mirror_twist(v: np.ndarray) -> np.ndarray:
    """Mirror a [linear, angular] world twist (angular velocity is a pseudo-vector)."""
    return np.concatenate([v[:3] * [1, -1, 1], -v[3:] * [1, -1, 1]])


@dataclass(frozen=True)
class StanceCoordinates:
    """Paper coordinates of a floating state for a stance side.

    ``q``, ``dq``: q1..q14 and their rates. ``sole_pose`` / ``sole_twist``: the stance sole
    in world ([linear velocity of the sole centre, angular velocity], world axes) — for left
    stance these are of the mirror image, the frame the right-stance model works in; use
    `StanceChain.to_state` to go back.
    """

    side: Side
    q: np.ndarray
    dq: np.ndarray
    sole_pose: pin.SE3
    sole_twist: np.ndarray

    @property
    def theta(self) -> float:
        return theta(self.q)


class StanceChain:
    """The right-stance chain model (free-flyer root at the stance sole centre)."""

    def __init__(self, robot: RobotParams, floating: FloatingModel | None = None) -> None:
        self.robot = robot
        self.floating = FloatingModel(robot) if floating is None else floating
        self.model = self._build()
        self.data = self.model.createData()
        self.torso_frame = self.model.getFrameId("torso")
        self.swing_sole_frame = self.model.getFrameId("swing_sole")
        self.swing_foot_frame = self.model.getFrameId("swing_foot")
        self.stance_sole_frame = self.model.getFrameId("stance_sole")
        # `sole_pose`'s configuration of the floating model, and where the joints go in it
        self._qf = np.zeros(self.floating.model.nq)
        self._qf_joints = 7 + self.floating.pin_index

    # ------------------------------------------------------------------ construction
    def _build(self) -> pin.Model:
        fm = self.floating.model
        fd = fm.createData()
        pin.forwardKinematics(fm, fd, pin.neutral(fm))
        pos = {fm.names[j]: fd.oMi[j].translation.copy() for j in range(1, fm.njoints)}
        inert = {fm.names[j]: fm.inertias[j] for j in range(1, fm.njoints)}
        for j in range(1, fm.njoints):
            if not np.allclose(fd.oMi[j].rotation, np.eye(3), atol=1e-12):
                raise AssertionError("joint frames must be world-aligned at zero configuration")
        axis_of = {f"{s}_{jn}": ax for s in SIDES for jn, ax in LEG_JOINTS}
        for n in JOINT_NAMES:
            ax = fm.joints[fm.getJointId(n)].shortname()
            if not ax.endswith(axis_of[n].upper()):
                raise AssertionError(f"joint {n} is {ax}, expected an {axis_of[n]} revolute")

        def moved(I: pin.Inertia, old_origin: np.ndarray, new_origin: np.ndarray) -> pin.Inertia:
            return pin.Inertia(I.mass, I.lever + old_origin - new_origin, I.inertia)

        sole0 = pos["right_ankle_yaw"] + self.robot.sole_center_in_foot()
        m = pin.Model()
        m.name = "stance_chain"
        m.gravity.linear = np.array([0.0, 0.0, -9.81])
        root = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "stance_sole_root")
        m.appendBodyToJoint(
            root, moved(inert["right_ankle_yaw"], pos["right_ankle_yaw"], sole0), pin.SE3.Identity()
        )
        # stance leg reversed: (joint, body carried after it, origin of that body's inertia)
        rev = [
            ("right_ankle_yaw", "right_ankle_roll"),
            ("right_ankle_roll", "right_ankle_pitch"),
            ("right_ankle_pitch", "right_knee"),
            ("right_knee", "right_hip_pitch"),
            ("right_hip_pitch", "right_hip_roll"),
            ("right_hip_roll", "right_hip_yaw"),
            ("right_hip_yaw", "root_joint"),
        ]
        pos["root_joint"] = fd.oMi[1].translation.copy()
        inert["root_joint"] = fm.inertias[1]
        parent, parent_pos = root, sole0
        for jn, body in rev:
            p = pos[jn]
            jid = m.addJoint(
                parent,
                pin.JointModelRevoluteUnaligned(-_AXIS[axis_of[jn]]),
                pin.SE3(np.eye(3), p - parent_pos),
                f"stance_{jn}",
            )
            m.appendBodyToJoint(jid, moved(inert[body], pos[body], p), pin.SE3.Identity())
            parent, parent_pos = jid, p
        torso_joint = parent
        m.addFrame(
            pin.Frame(
                "torso",
                torso_joint,
                0,
                pin.SE3(np.eye(3), pos["root_joint"] - parent_pos),
                pin.FrameType.OP_FRAME,
            )
        )
        for jn in JOINT_NAMES[7:]:
            p = pos[jn]
            jid = m.addJoint(
                parent,
                pin.JointModelRevoluteUnaligned(_AXIS[axis_of[jn]]),
                pin.SE3(np.eye(3), p - parent_pos),
                f"swing_{jn}",
            )
            m.appendBodyToJoint(jid, inert[jn], pin.SE3.Identity())
            parent, parent_pos = jid, p
        m.addFrame(pin.Frame("swing_foot", parent, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        m.addFrame(
            pin.Frame(
                "swing_sole",
                parent,
                0,
                pin.SE3(np.eye(3), self.robot.sole_center_in_foot()),
                pin.FrameType.OP_FRAME,
            )
        )
        m.addFrame(pin.Frame("stance_sole", root, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        return m

    # ------------------------------------------------------------------ coordinates
    def joint_coordinates(self, state: RobotState, side: Side) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in paper coordinates only: what `coordinates` gives without kinematics."""
        return paper_joint_coordinates(state, side)

    def coordinates(self, state: RobotState, side: Side) -> StanceCoordinates:
        """Floating state + stance side -> paper coordinates and stance-sole pose/twist."""
        if side not in SIDES:
            raise InvalidInput(f"unknown stance side {side!r}; valid: right, left")
        s = mirror_state(state) if side == "left" else state
        q = s.q[PAPER_FROM_CANONICAL].copy()
        dq = s.dq[PAPER_FROM_CANONICAL].copy()
        fl = self.floating
        fl.update(s)
        M = fl.data.oMf[fl.sole_frame["right"]]
        v = pin.getFrameVelocity(fl.model, fl.data, fl.sole_frame["right"], pin.LOCAL_WORLD_ALIGNED)
        return StanceCoordinates(side, q, dq, M.copy(), np.concatenate([v.linear, v.angular]))

    def sole_pose(self, state: RobotState, side: Side) -> pin.SE3:
        """The stance sole's pose in world, as `coordinates` gives it (the mirror image's for
        left stance), by one position-only kinematics pass: what a law would need of the
        floating state besides its joint coordinates to place a sole-frame point in world (the
        built-in laws leave that to the trajectory, `core.trajectory.stance_sole_points`,
        whose test checks it against this)."""
        if side not in SIDES:
            raise InvalidInput(f"unknown stance side {side!r}; valid: right, left")
        qf, fl = self._qf, self.floating
        if side == "left":  # the mirror image's configuration, as mirror_state builds it
            qf[:3] = state.base_pos * _Y_FLIP
            qf[3:7] = state.base_quat * _QUAT_FLIP
            qf[self._qf_joints] = state.q[_SWAP] * MIRROR_SIGN
        else:
            qf[:3] = state.base_pos
            qf[3:7] = state.base_quat
            qf[self._qf_joints] = state.q
        pin.forwardKinematics(fl.model, fl.data, qf)
        return pin.updateFramePlacement(fl.model, fl.data, fl.sole_frame["right"])

    def pin_configuration(self, q: np.ndarray, sole_pose: pin.SE3 | None = None) -> np.ndarray:
        """Configuration vector of the stance model: [sole pose (7), q1..q14]."""
        pose = _XYZQUAT_ID if sole_pose is None else pin.SE3ToXYZQUAT(sole_pose)
        return np.concatenate([pose, np.asarray(q, float)])

    def pin_velocity(
        self, dq: np.ndarray, sole_pose: pin.SE3 | None = None, sole_twist: np.ndarray | None = None
    ) -> np.ndarray:
        """Velocity vector of the stance model: [sole twist local (6), dq1..dq14]."""
        if sole_twist is None:
            return np.concatenate([np.zeros(6), np.asarray(dq, float)])
        R = (pin.SE3.Identity() if sole_pose is None else sole_pose).rotation
        return np.concatenate([R.T @ sole_twist[:3], R.T @ sole_twist[3:], dq])

    def to_state(self, c: StanceCoordinates) -> RobotState:
        """Paper coordinates + stance-sole pose/twist -> floating state (inverse of
        `coordinates`)."""
        qp = self.pin_configuration(c.q, c.sole_pose)
        vp = self.pin_velocity(c.dq, c.sole_pose, c.sole_twist)
        pin.forwardKinematics(self.model, self.data, qp, vp)
        pin.updateFramePlacements(self.model, self.data)
        M = self.data.oMf[self.torso_frame]
        v = pin.getFrameVelocity(self.model, self.data, self.torso_frame, pin.LOCAL_WORLD_ALIGNED)
        canon_q = np.empty(14)
        canon_dq = np.empty(14)
        canon_q[PAPER_FROM_CANONICAL] = c.q
        canon_dq[PAPER_FROM_CANONICAL] = c.dq
        quat = pin.Quaternion(M.rotation).coeffs()  # x, y, z, w
        s = RobotState(
            M.translation, quat / np.linalg.norm(quat), v.linear, v.angular, canon_q, canon_dq
        )
        return mirror_state(s) if c.side == "left" else s

    def paper_torques_to_canonical(self, tau_paper: np.ndarray, side: Side) -> np.ndarray:
        """Torques Γ1..Γ14 of the stance model -> canonical joint torques of the real robot."""
        tau_paper = np.asarray(tau_paper, float)
        if side == "left":  # mirror_torques of the right-stance mapping, in one step
            return tau_paper[_CANON_LEFT_INDEX] * MIRROR_SIGN
        return tau_paper[PAPER_FROM_CANONICAL]

    # ------------------------------------------------------------------ dynamics
    def rnea(
        self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, sole_pose: pin.SE3 | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Single-support inverse dynamics (eq. 1): the stance sole fixed (at ``sole_pose``,
        default the identity), returns (Γ (14), ground wrench on the stance foot at the sole
        centre in the sole frame [F, M] (6))."""
        qp = self.pin_configuration(q, sole_pose)
        vp = np.concatenate([_ZEROS6, dq])
        ap = np.concatenate([_ZEROS6, ddq])
        tau = pin.rnea(self.model, self.data, qp, vp, ap)
        # root rows: the wrench the root "joint" (the ground) applies to the stance foot
        return tau[6:].copy(), tau[:6].copy()

    def gravity_torques(self, q: np.ndarray, sole_pose: pin.SE3 | None = None) -> np.ndarray:
        """Joint torques holding posture ``q`` at rest in single support."""
        return self.rnea(q, np.zeros(14), np.zeros(14), sole_pose)[0]

    def swing_sole_pose(self, q: np.ndarray, sole_pose: pin.SE3 | None = None) -> pin.SE3:
        qp = self.pin_configuration(q, sole_pose)
        pin.framesForwardKinematics(self.model, self.data, qp)
        return self.data.oMf[self.swing_sole_frame].copy()

    @property
    def mass(self) -> float:
        return float(sum(self.model.inertias[i].mass for i in range(self.model.njoints)))
