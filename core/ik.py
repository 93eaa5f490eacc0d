"""Damped least-squares inverse kinematics on the Pinocchio model (for set-up, not the loop)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from core.robot_model import RobotModel


def solve_ik(robot: RobotModel, p_des: np.ndarray, R_des: np.ndarray, q0: np.ndarray,
             iters: int = 200, tol: float = 1e-6, damping: float = 1e-4) -> np.ndarray:
    """Joint angles (rad) placing the TCP at ``p_des`` (m) with orientation ``R_des``, base frame.
    Raises ValueError when it does not converge within ``tol`` (m / rad)."""
    m, d = robot.model, robot.data
    q = np.array(q0, dtype=float)
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    for _ in range(iters):
        pin.forwardKinematics(m, d, q)
        pin.updateFramePlacement(m, d, robot.tcp_frame)
        oMf = d.oMf[robot.tcp_frame]
        err = np.concatenate([p_des - oMf.translation, pin.log3(R_des @ oMf.rotation.T)])
        if np.linalg.norm(err) < tol:
            return q
        pin.computeJointJacobians(m, d, q)
        J = pin.getFrameJacobian(m, d, robot.tcp_frame, pin.LOCAL_WORLD_ALIGNED)
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        q = np.clip(q + dq, lo, hi)
    raise ValueError(f"IK did not converge to {p_des} (residual {np.linalg.norm(err):.2e})")


def R_down(yaw: float = 0.0) -> np.ndarray:
    """Tool pointing down (tool z = −base z), rotated by ``yaw`` (rad) about the base z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
