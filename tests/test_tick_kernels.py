"""The tick's compiled kernels (core.jit) give the numbers the numpy and pinocchio code they
replaced gives: bit for bit where that code had no sum of products, within round-off where it
had (BLAS may add in another order), and the same decisions in the guard and the limits."""

import math

import numpy as np
import pinocchio as pin
import pytest

from core.cell.guard import GuardConfig, InstabilityGuard
from core.cell.sensors import BLOCK, SensorConfig, SensorModel
from core.cell.sim import SimOptions, Simulator
from core.control.joint_hold import JointHold
from core.control.limits import NonFiniteCommand, apply_limits
from core.robot_model import ModelMismatch, RobotModel, chain_kinematics_gravity
from models.panda import TORQUE_LIMITS, TORQUE_RATE_LIMITS, VELOCITY_LIMITS
from models.workcell import SceneConfig, build_workcell


def test_chain_kinematics_and_gravity_are_pinocchios():
    robot = RobotModel(build_workcell(SceneConfig(tool="wiper")), ModelMismatch())
    rng = np.random.default_rng(0)
    J, p, R, g = np.empty((6, 7)), np.empty(3), np.empty((3, 3)), np.empty(7)
    for _ in range(300):
        q = rng.uniform(-2.8, 2.8, 7)
        chain_kinematics_gravity(q, robot.chain, J, p, R, g)
        d = robot.model.createData()
        J_ref = pin.computeFrameJacobian(robot.model, d, q, robot.tcp_frame, pin.LOCAL_WORLD_ALIGNED)
        oMf = pin.updateFramePlacement(robot.model, d, robot.tcp_frame)
        g_ref = pin.computeGeneralizedGravity(robot.model, d, q)
        assert np.abs(J - J_ref).max() < 1e-14 and np.abs(p - oMf.translation).max() < 1e-14
        assert np.abs(R - oMf.rotation).max() < 1e-14
        assert np.abs(g - g_ref).max() < 1e-12 * max(1.0, np.abs(g_ref).max())
    assert np.abs(g_ref).max() > 1.0  # gravity really loads the arm


def test_the_tool_mass_the_model_believes_is_the_kernels():
    mj = build_workcell(SceneConfig(tool="peg_A"))
    exact, heavy = RobotModel(mj), RobotModel(mj, ModelMismatch(tool_mass_error=0.5))
    q = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.8])
    ga, gb = np.empty(7), np.empty(7)
    chain_kinematics_gravity(q, exact.chain, np.empty((6, 7)), np.empty(3), np.empty((3, 3)), ga)
    chain_kinematics_gravity(q, heavy.chain, np.empty((6, 7)), np.empty(3), np.empty((3, 3)), gb)
    assert np.abs(gb - heavy.compute(q, np.zeros(7)).g).max() < 1e-12
    assert np.abs(gb - ga).max() > 0.05


def test_observation_is_the_sensor_model_and_pinocchio_at_the_sensed_state():
    sim = Simulator(SceneConfig.for_task("insertion_A"), SimOptions(sensors=SensorConfig(seed=4)))
    ref = SensorModel(SensorConfig(seed=4), sim.dt)
    ref.sense(np.zeros(7), np.zeros(7), np.zeros(13))  # the simulator's start observed once
    sim.push("tool", np.array([0.0, 0.0, -15.0, 0.0, 0.0, 0.0]), 2.0)  # a wrench on the F/T
    for _ in range(1200):  # past a noise block
        exact = np.concatenate((sim.data.qpos[:7], sim.data.qvel[:7], sim._ft_tau_view))
        obs = sim.tick()
        s = ref.sense(exact[:7], exact[7:14], exact[14:])
        assert np.array_equal(obs.q_dq, s[:14]) and np.array_equal(obs.tau_measured, s[20:])
    dyn = sim.robot.compute(obs.q, obs.dq)
    assert np.abs(obs.dyn.J_tcp - dyn.J_tcp).max() < 1e-14 and np.abs(obs.dyn.p_tcp - dyn.p_tcp).max() < 1e-14
    assert np.abs(obs.dyn.R_tcp - dyn.R_tcp).max() < 1e-14 and np.abs(obs.dyn.v_tcp - dyn.v_tcp).max() < 1e-14
    assert np.abs(obs.dyn.g - dyn.g).max() < 1e-12
    assert obs.dyn.R_tcp.flags.c_contiguous
    # the wrench, as the numpy map gives it: x = [f_s; m_s; Rᵀ w], then into base axes
    R = obs.dyn.R_tcp
    x = np.concatenate((s[14:20], R.T @ sim._tool_weight))
    want = (sim._ft_map @ x).reshape(2, 3) @ R.T
    assert np.abs(obs.wrench_ext - want.reshape(-1)).max() < 1e-12
    assert obs.wrench_ext[2] < -10.0  # the push (15 N down) shows


@pytest.mark.parametrize("rate_hz", [1000.0, 250.0])
def test_sense_is_the_numpy_sensor_model(rate_hz):
    cfg = SensorConfig(ft_rate_hz=rate_hz, tau_rate_hz=rate_hz / 2)
    sm = SensorModel(cfg, 1e-3)
    rng = np.random.default_rng(2)
    held = np.zeros(13)
    for k in range(2500):  # past two noise blocks
        q, dq, ft_tau = rng.normal(size=7), rng.normal(size=7), rng.normal(size=13)
        row = sm.noise[k % BLOCK].copy()  # this tick's draws (the block is replaced after its last)
        out = sm.sense(q, dq, ft_tau)
        assert np.array_equal(out[:7], np.rint(q * (1 / cfg.q_resolution)) * cfg.q_resolution)
        assert np.array_equal(out[7:14], dq + row[7:14])
        if k % 4 ** (rate_hz < 1000) == 0:  # F/T held 4 ticks at 250 Hz
            held[:6] = ft_tau[:6] + row[14:20]
        if k % (2 * 4 ** (rate_hz < 1000)) == 0:  # τ_J at half the F/T's rate
            held[6:] = ft_tau[6:] + row[20:]
        assert np.array_equal(out[14:], held)


def test_joint_hold_law_is_the_numpy_expression():
    sim = Simulator(SceneConfig.for_task("free"))
    obs = sim.tick()
    hold = JointHold(q_hold=list(obs.q + 0.01))  # a list: the program makes it an array
    hold.start(obs)
    tau = hold.tick(obs)
    assert np.array_equal(tau, obs.dyn.g + hold._K * (hold.q_hold - obs.q) - hold._D * obs.dq)


def test_limits_are_np_clip_and_refuse_non_finite():
    rng = np.random.default_rng(7)
    step = TORQUE_RATE_LIMITS * 1e-3
    for _ in range(500):
        tau, prev = rng.normal(0, 60, 7), rng.uniform(-1, 1, 7) * TORQUE_LIMITS
        want = np.clip(np.clip(tau, prev - step, prev + step), -TORQUE_LIMITS, TORQUE_LIMITS)
        assert np.array_equal(apply_limits(tau, prev, 1e-3), want)
        assert np.array_equal(apply_limits(tau, None, 1e-3), np.clip(tau, -TORQUE_LIMITS, TORQUE_LIMITS))
    for bad in (np.nan, np.inf, -np.inf):
        tau = np.zeros(7)
        tau[4] = bad
        with pytest.raises(NonFiniteCommand, match="non-finite"):
            apply_limits(tau, np.zeros(7), 1e-3)


def test_guard_in_one_call_decides_as_the_checks_one_by_one():
    rng = np.random.default_rng(9)
    vmax = VELOCITY_LIMITS * GuardConfig().velocity_factor
    qpos, no_warnings = np.zeros(20), np.zeros(3, dtype=np.int32)
    for _ in range(3000):
        a, b = InstabilityGuard(GuardConfig(saturation_time=0.002)), InstabilityGuard(GuardConfig(saturation_time=0.002))
        qvel = np.concatenate((rng.normal(0, 0.7, 7) * vmax, np.zeros(13)))
        tau = np.clip(rng.normal(0, 0.6, 7) * TORQUE_LIMITS, -TORQUE_LIMITS, TORQUE_LIMITS)
        v = rng.normal(0, 1.2, 6)
        warn = no_warnings if rng.random() < 0.9 else np.array([0, 1, 0], dtype=np.int32)
        for _ in range(3):  # the saturation counter too
            got = a.check_tick(qpos, qvel, qvel[:7], warn, tau, 1e-3, v)
            want = b.check_state(qpos, qvel, qvel[:7])
            if want is None and warn.any():
                want = "simulator instability"
            if want is None:
                want = b.check_command(tau, 1e-3, v)
            assert (got is None) == (want is None) and (got is None or got.startswith(want[:20]))
    # a NaN velocity is caught in one call too
    qvel = np.zeros(20)
    qvel[2] = math.nan
    assert "non-finite" in InstabilityGuard().check_tick(qpos, qvel, qvel[:7], no_warnings, np.zeros(7), 1e-3, np.zeros(6))
