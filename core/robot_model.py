"""Pinocchio model of the Panda with its tool: the dynamics every controller uses.

Built from the same pruned URDF as the simulator; the tool's mass properties and TCP are read
from the compiled MuJoCo scene so that tool and robot are defined once. Frames: ``_base`` is the
robot base (= world), Jacobians are LOCAL_WORLD_ALIGNED (base axes, at the TCP point).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from models import panda
from models.workcell import TCP_SITE


@dataclass(slots=True)  # read-only by convention: a frozen dataclass's __init__ costs 1 µs more per tick
class Dynamics:
    """Model quantities at one state. SI units; vectors in the base frame. Treat as read-only."""

    M: np.ndarray  # (7, 7) joint-space inertia incl. armature, kg m^2
    nle: np.ndarray  # (7,) C(q, dq) dq + g(q), Nm
    g: np.ndarray  # (7,) gravity torque, Nm
    J_tcp: np.ndarray  # (6, 7) [linear; angular] TCP Jacobian, base axes
    p_tcp: np.ndarray  # (3,) TCP position in base, m
    R_tcp: np.ndarray  # (3, 3) TCP orientation in base
    v_tcp: np.ndarray  # (6,) TCP twist [v; w] in base, m/s and rad/s


class RobotModel:
    """Pinocchio model, data and frame ids; ``compute`` fills a :class:`Dynamics`."""

    def __init__(self, mj_model: mujoco.MjModel):
        model = pin.buildModelFromXML(panda.panda_urdf())
        model.armature = panda.ARMATURE.copy()
        flange_frame = model.getFrameId(panda.FLANGE_BODY)
        joint7 = model.frames[flange_frame].parentJoint
        j7_M_flange = model.frames[flange_frame].placement

        tool_id = mj_model.body("tool").id
        mass = float(mj_model.body_mass[tool_id])
        com = mj_model.body_ipos[tool_id].copy()
        R_i = np.zeros(9)
        mujoco.mju_quat2Mat(R_i, mj_model.body_iquat[tool_id])
        R_i = R_i.reshape(3, 3)
        inertia_com = R_i @ np.diag(mj_model.body_inertia[tool_id]) @ R_i.T
        tool_inertia = pin.Inertia(mass, com, inertia_com)
        model.appendBodyToJoint(joint7, tool_inertia, j7_M_flange)

        tcp_pos = mj_model.site_pos[mj_model.site(TCP_SITE).id].copy()
        self.tcp_offset = tcp_pos  # in the flange frame, m
        self.tcp_frame = model.addFrame(
            pin.Frame("tcp", joint7, flange_frame, j7_M_flange * pin.SE3(np.eye(3), tcp_pos),
                      pin.FrameType.OP_FRAME))
        self.flange_frame = flange_frame
        self.model = model
        self.data = model.createData()
        self.tool_mass = mass
        self.torque_limits = panda.TORQUE_LIMITS.copy()
        # Pinocchio fills only M's upper triangle; mirror it by flat index (1 µs, np.triu: 9 µs)
        lo_r, lo_c = np.tril_indices(7, -1)
        self._lower = lo_r * 7 + lo_c
        self._upper = lo_c * 7 + lo_r

    def compute(self, q: np.ndarray, dq: np.ndarray) -> Dynamics:
        m, d = self.model, self.data
        pin.computeAllTerms(m, d, q, dq)  # M (upper triangle), nle, g, joint Jacobians, FK
        M = d.M.copy()
        flat = M.reshape(-1)
        flat[self._lower] = flat[self._upper]
        oMf = pin.updateFramePlacement(m, d, self.tcp_frame)  # returns d.oMf[tcp] (indexing it: +1 µs)
        J = pin.getFrameJacobian(m, d, self.tcp_frame, pin.LOCAL_WORLD_ALIGNED)
        return Dynamics(M=M, nle=d.nle.copy(), g=d.g.copy(), J_tcp=J, p_tcp=oMf.translation.copy(),
                        R_tcp=oMf.rotation.copy(), v_tcp=J.dot(dq))  # J.dot: 1 µs less than J @ dq
