"""The UAM model on Pinocchio: arm kinematics in the body frame and world-frame poses.

The Pinocchio model holds the arm only, rooted at the body frame B (Pinocchio's universe is B),
so its ``LOCAL_WORLD_ALIGNED`` Jacobians are the body-frame Jacobians ``J_q^b`` of eq. (20) and
its centre-of-mass Jacobian is the arm CoG Jacobian ``J_g^b`` of eqs. (35)-(37), corrected as in
docs/math.md S.2.4. World-frame quantities compose the base pose ``T_world_body`` of a
:class:`UamState` with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from uamtool.geometry import Array, angular_rate_map, make_transform, rpy_to_matrix
from uamtool.model.description import (LinkDescription, VehicleDescription, builtin_path, dh_transform,
                                       link_inertia_radius, load_description)

__all__ = ["ArmCog", "ArmKinematics", "UamModel", "UamState", "dh_transform", "link_inertia_radius",
           "revolute_joint_model"]

@dataclass(frozen=True)
class UamState:
    """``x = [o_b, (roll, pitch, yaw), q]``: base position in the world (m), ZYX angles (rad), joints (rad)."""

    position: Array
    rpy: Array
    q: Array

    def __init__(self, position: ArrayLike, rpy: ArrayLike, q: ArrayLike) -> None:
        object.__setattr__(self, "position", np.array(position, dtype=float).reshape(3))
        object.__setattr__(self, "rpy", np.array(rpy, dtype=float).reshape(3))
        object.__setattr__(self, "q", np.array(q, dtype=float).reshape(-1))

    @property
    def R_world_body(self) -> Array:
        return rpy_to_matrix(self.rpy)

    @property
    def T_world_body(self) -> Array:
        return make_transform(self.R_world_body, self.position)

    @property
    def vector(self) -> Array:
        """The state as one array ``[o_b (3), rpy (3), q (nu)]``."""
        return np.concatenate([self.position, self.rpy, self.q])

    @classmethod
    def from_vector(cls, x: ArrayLike) -> UamState:
        x = np.asarray(x, dtype=float)
        return cls(x[0:3], x[3:6], x[6:])

    def derivative(self, v: ArrayLike, varpi: ArrayLike) -> Array:
        """``x_dot(x, v, varpi)`` (docs/math.md S.1.2): ``omega_world = [varpi, v[3]] = T_w(rpy) rpy_dot``."""
        v = np.asarray(v, dtype=float)
        omega = np.array([varpi[0], varpi[1], v[3]], dtype=float)
        rpy_dot = np.linalg.solve(angular_rate_map(self.rpy), omega)
        return np.concatenate([v[0:3], rpy_dot, v[4:]])

    def advanced(self, v: ArrayLike, varpi: ArrayLike, dt: float, substeps: int = 4) -> UamState:
        """The state after ``dt`` s of constant ``(v, varpi)``, integrated with RK4."""
        x = self.vector
        h = dt / substeps
        for _ in range(substeps):
            k1 = UamState.from_vector(x).derivative(v, varpi)
            k2 = UamState.from_vector(x + 0.5 * h * k1).derivative(v, varpi)
            k3 = UamState.from_vector(x + 0.5 * h * k2).derivative(v, varpi)
            k4 = UamState.from_vector(x + h * k3).derivative(v, varpi)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return UamState.from_vector(x)


class ArmKinematics(NamedTuple):
    """Arm quantities at one q, all in the body frame B.

    Attributes:
        T_body_ee: (4, 4) end-effector pose.
        J_body_ee: (6, nu) geometric Jacobian ``[J_P; J_O]`` of the EE origin (eq. 20).
        p_body_cog: (3,) arm centre of gravity (eq. 33).
        J_body_cog: (3, nu) its Jacobian (eqs. 35-37 corrected, docs/math.md S.2.4).
    """

    T_body_ee: Array
    J_body_ee: Array
    p_body_cog: Array
    J_body_cog: Array


class ArmCog(NamedTuple):
    """Arm centre of gravity in the world and in the body frame (m)."""

    world: Array
    body: Array


class UamModel:
    """The UAM: a vehicle description and its arm on Pinocchio.

    Example:
        >>> model = UamModel.default()
        >>> state = UamState(position=[0, 0, 1], rpy=[0, 0, 0], q=model.q_initial)
        >>> model.end_effector_pose(state).shape
        (4, 4)
    """

    def __init__(self, description: VehicleDescription) -> None:
        self.description = description
        self.pin_model, self.ee_frame = _build_pinocchio(description)
        self.pin_data = self.pin_model.createData()
        self._com = self.pin_data.com  # Pinocchio's centres of mass of the data (the binding, fetched once)
        self._cache_key: bytes | None = None
        self._cache: ArmKinematics | None = None

    @classmethod
    def default(cls) -> UamModel:
        """The Section VI quadrotor of the paper (docs/math.md S.1.4 reference geometry)."""
        return cls.from_file(builtin_path("section6-quadrotor"))

    @classmethod
    def from_file(cls, path: str | Path) -> UamModel:
        """Load a vehicle description TOML file (or a built-in name such as ``arcas-octorotor``)."""
        return cls(load_description(path))

    @property
    def dof(self) -> int:
        """Number of arm joints nu."""
        return self.description.arm.dof

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The arm joints' names in chain order (``joint1``.. for a DH arm; the URDF's names otherwise)."""
        return tuple(self.pin_model.names[1:])

    @property
    def n_controlled(self) -> int:
        """Size n = 4 + nu of the controlled velocity ``v = [o_b_dot, omega_z, q_dot]``."""
        return 4 + self.dof

    @property
    def joint_limits(self) -> tuple[Array, Array]:
        """``(q_low, q_high)`` in rad, each (nu,)."""
        return self.description.arm.q_low.copy(), self.description.arm.q_high.copy()

    @property
    def q_initial(self) -> Array:
        return self.description.arm.q_initial.copy()

    @property
    def T_body_cam(self) -> Array:
        return self.description.camera.T_body_cam.copy()

    @property
    def arm_mass(self) -> float:
        return float(self.description.arm.masses.sum())

    def arm(self, q: ArrayLike) -> ArmKinematics:
        """Arm kinematics at q in the body frame; the last result is cached."""
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.flags.c_contiguous):
            q = np.ascontiguousarray(q, dtype=float)
        key = q.tobytes()
        if key != self._cache_key or self._cache is None:
            m, d, ee = self.pin_model, self.pin_data, self.ee_frame
            J = pin.computeFrameJacobian(m, d, q, ee, pin.LOCAL_WORLD_ALIGNED)
            T = pin.updateFramePlacement(m, d, ee).homogeneous
            Jg = pin.jacobianCenterOfMass(m, d, q, False)
            # Pinocchio returns the Jacobians and the placement as new arrays, com[0] as a view
            self._cache = ArmKinematics(T, J, self._com[0].copy(), Jg)
            self._cache_key = key
        return self._cache

    def link_poses(self, q: ArrayLike) -> list[Array]:
        """Poses ``T_body_link_i`` of the arm frames {1}..{nu} (DH frames, at the joints)."""
        q = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.pin_model, self.pin_data, q)
        self._cache_key = None
        return [self.pin_data.oMi[i].homogeneous.copy() for i in range(1, self.pin_model.njoints)]

    def end_effector_pose(self, state: UamState) -> Array:
        """``T_world_ee`` (4, 4)."""
        return state.T_world_body @ self.arm(state.q).T_body_ee

    def camera_pose(self, state: UamState) -> Array:
        """``T_world_cam`` (4, 4) of the optical frame (z forward, x right, y down)."""
        return state.T_world_body @ self.description.camera.T_body_cam

    def arm_cog(self, state: UamState) -> ArmCog:
        """Arm centre of gravity ``p_g`` (eq. 33) in the world and in the body frame."""
        p_body = self.arm(state.q).p_body_cog
        return ArmCog(world=state.position + state.R_world_body @ p_body, body=p_body.copy())


def revolute_joint_model(axis: Array) -> pin.JointModel:
    """RX/RY/RZ for an axis along x, y or z (exactly), a general revolute joint otherwise."""
    for k, jm in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        if np.array_equal(axis, np.eye(3)[k]):
            return jm()
    return pin.JointModelRevoluteUnaligned(np.asarray(axis, dtype=float))


def _build_pinocchio(desc: VehicleDescription) -> tuple[pin.Model, int]:
    """The arm chain from ``desc.arm.links``; the universe is the body frame B."""
    arm = desc.arm
    model = pin.Model()
    model.name = desc.name
    parent, parent_frame = 0, 0
    big = np.array([1e3])
    link: LinkDescription
    for link in arm.links:
        M = link.T_parent_joint
        jid = model.addJoint(parent, revolute_joint_model(link.axis), pin.SE3(M[:3, :3], M[:3, 3]), link.joint,
                             max_effort=big, max_velocity=np.array([link.max_rate]),
                             min_config=np.array([link.q_low]), max_config=np.array([link.q_high]))
        model.appendBodyToJoint(jid, pin.Inertia(link.mass, link.com, link.inertia), pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, parent_frame)
        parent_frame = model.addBodyFrame(link.body, jid, pin.SE3.Identity(), joint_frame)
        parent = jid
    T = arm.T_flange_ee
    ee = model.addFrame(pin.Frame("ee", parent, parent_frame, pin.SE3(T[:3, :3], T[:3, 3]), pin.FrameType.OP_FRAME))
    return model, ee
