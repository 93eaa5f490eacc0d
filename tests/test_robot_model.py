"""Pinocchio (control) and MuJoCo (simulation) describe the same robot and tool."""

import mujoco
import numpy as np
import pytest

from core.robot_model import RobotModel
from models.tools import TOOLS
from models.workcell import TCP_SITE, SceneConfig, build_workcell


@pytest.mark.parametrize("tool", sorted(TOOLS))
def test_pinocchio_agrees_with_mujoco(tool):
    m = build_workcell(SceneConfig(tool=tool))
    d = mujoco.MjData(m)
    robot = RobotModel(m)
    rng = np.random.default_rng(7)
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    site = m.site(TCP_SITE).id
    M_mj = np.zeros((7, 7))
    jp, jr = np.zeros((3, 7)), np.zeros((3, 7))
    worst = dict(p=0.0, R=0.0, J=0.0, M=0.0, b=0.0)
    for _ in range(100):
        q = rng.uniform(lo, hi)
        dq = rng.normal(0.0, 1.0, 7)
        d.qpos[:7], d.qvel[:7] = q, dq
        mujoco.mj_forward(m, d)
        dyn = robot.compute(q, dq)
        mujoco.mj_fullM(m, d, M_mj)
        mujoco.mj_jacSite(m, d, jp, jr, site)
        worst["p"] = max(worst["p"], np.abs(d.site_xpos[site] - dyn.p_tcp).max())
        worst["R"] = max(worst["R"], np.abs(d.site_xmat[site].reshape(3, 3) - dyn.R_tcp).max())
        worst["J"] = max(worst["J"], np.abs(np.vstack([jp, jr]) - dyn.J_tcp).max())
        worst["M"] = max(worst["M"], np.abs(M_mj - dyn.M).max())
        worst["b"] = max(worst["b"], np.abs(d.qfrc_bias[:7] - dyn.nle).max())
    assert all(v < 1e-8 for v in worst.values()), worst
    # the tool really is in the model: its mass shows up in the gravity torque
    assert robot.tool_mass > 0.1


def test_gravity_vector_matches_static_bias():
    m = build_workcell(SceneConfig(tool="peg_A"))
    d = mujoco.MjData(m)
    robot = RobotModel(m)
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.4])
    d.qpos[:7] = q
    mujoco.mj_forward(m, d)
    assert np.allclose(robot.compute(q, np.zeros(7)).g, d.qfrc_bias[:7], atol=1e-10)
