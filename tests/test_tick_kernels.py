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
from core.robot_model import ModelMismatch, RobotModel, chain_dynamics
from models.panda import TORQUE_LIMITS, TORQUE_RATE_LIMITS, VELOCITY_LIMITS
from models.workcell import SceneConfig, build_workcell


def test_chain_kinematics_and_gravity_are_pinocchios():
    robot = RobotModel(build_workcell(SceneConfig(tool="wiper")), ModelMismatch())
    rng = np.random.default_rng(0)
    J, p, R, g, nle = np.empty((6, 7)), np.empty(3), np.empty((3, 3)), np.empty(7), np.empty(7)
    for k in range(300):
        q, dq = rng.uniform(-2.8, 2.8, 7), rng.uniform(-2.0, 2.0, 7) * (k % 3 > 0)
        chain_dynamics(q, dq, robot.chain, J, p, R, g, nle)
        d = robot.model.createData()
        J_ref = pin.computeFrameJacobian(robot.model, d, q, robot.tcp_frame, pin.LOCAL_WORLD_ALIGNED)
        oMf = pin.updateFramePlacement(robot.model, d, robot.tcp_frame)
        g_ref = pin.computeGeneralizedGravity(robot.model, d, q)
        nle_ref = pin.nonLinearEffects(robot.model, d, q, dq)
        assert np.abs(nle - nle_ref).max() < 1e-12 * max(1.0, np.abs(nle_ref).max()), (nle, nle_ref)
        assert np.abs(J - J_ref).max() < 1e-14 and np.abs(p - oMf.translation).max() < 1e-14
        assert np.abs(R - oMf.rotation).max() < 1e-14
        assert np.abs(g - g_ref).max() < 1e-12 * max(1.0, np.abs(g_ref).max())
    assert np.abs(g_ref).max() > 1.0 and np.abs(nle_ref - g_ref).max() > 0.1  # gravity and C q̇ act


def test_the_tool_mass_the_model_believes_is_the_kernels():
    mj = build_workcell(SceneConfig(tool="peg_A"))
    exact, heavy = RobotModel(mj), RobotModel(mj, ModelMismatch(tool_mass_error=0.5))
    q = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.8])
    ga, gb = np.empty(7), np.empty(7)
    for robot, g in ((exact, ga), (heavy, gb)):
        chain_dynamics(q, np.zeros(7), robot.chain, np.empty((6, 7)), np.empty(3), np.empty((3, 3)), g, np.empty(7))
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
    assert np.abs(obs.dyn.nle - dyn.nle).max() < 1e-11 and np.abs(obs.dyn.g - dyn.g).max() < 1e-11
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


def test_rotation_log_is_pinocchios_log3():
    from core.control.task_space import rotation_log
    rng = np.random.default_rng(3)
    out = np.empty(3)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.concatenate((rng.uniform(0, math.pi, 300), [0.0, 1e-9, 1e-6, 1e-4, 2e-4],
                             math.pi - np.array([1e-2, 2e-3, 1e-3, 5e-4, 1e-4]), rng.uniform(0, 1e-3, 90)))
    for u, th in zip(axes, angles):
        E = pin.exp3(th * u)
        rotation_log(E, out, 0)
        # acos loses digits as sin θ → 0 (near π): the tolerance follows the conditioning
        tol = 1e-6 if th > math.pi - 1e-3 else 1e-12 * (1.0 + 1.0 / max(math.sin(th), 1e-3))
        assert np.abs(out - pin.log3(E)).max() < tol, (th, out, pin.log3(E))


def test_pose_along_is_numpy_and_pinocchios_exp3():
    from core.control.pose import pose_along
    rng = np.random.default_rng(5)
    p, R = np.empty(3), np.empty((3, 3))
    for k in range(500):
        p0, dp = rng.normal(size=3), rng.normal(size=3) * 0.3
        R0 = pin.exp3(rng.normal(size=3))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        # angles across exp3's two branches: its series below θ = 1e-4 rad, the closed form above
        rot = u * (rng.uniform(0.0, 3.0) if k % 4 else 10.0 ** rng.uniform(-9, -3))
        s = rng.uniform(0.0, 1.0) if k % 5 else float(k % 2)
        pose_along(p0, dp, R0, rot, s, p, R)
        assert np.array_equal(p, p0 + s * dp)
        assert np.abs(R - pin.exp3(s * rot).dot(R0)).max() < 1e-15 * 4, (k, s, rot)


def _impedance_reference(law, obs, p_d, R_d, twist, f_ee, w_base):
    """A.1 eq. 2 written with numpy and pinocchio from the law's gains and refreshed terms."""
    dyn = obs.dyn
    R6 = np.zeros((6, 6))
    R6[:3, :3] = R6[3:, 3:] = dyn.R_tcp
    xt = np.concatenate((dyn.R_tcp.T @ (dyn.p_tcp - p_d), pin.log3(R_d.T @ dyn.R_tcp)))
    xdt = R6.T @ (dyn.v_tcp - twist)
    F = R6 @ (f_ee - law.K * xt - law.D * xdt) + w_base
    N = law.ts.N
    tau_null = N @ (law.null._k * (law.null.q_n - obs.q) - law.null._d * obs.dq)
    return dyn.J_tcp.T @ F + dyn.nle + tau_null, F, xt


def test_impedance_law_is_eq_2_in_numpy():
    from core.control.impedance import CartesianImpedance
    from core.control.limits import NonFiniteCommand
    sim = Simulator(SceneConfig.for_task("insertion_A"), SimOptions())
    law = CartesianImpedance()
    rng = np.random.default_rng(5)
    obs = sim.observe()
    p0, R0 = obs.dyn.p_tcp.copy(), obs.dyn.R_tcp.copy()
    sim.push("tool", np.array([8.0, -5.0, -12.0, 0.5, 0.0, 0.3]), 1.0)  # the hold gives way: q̇ ≠ 0
    for k in range(60):
        obs = sim.tick()
        p_d = p0 + rng.normal(0, 0.01, 3)
        R_d = pin.exp3(rng.normal(0, 0.2, 3)) @ R0
        twist, f_ee, w_base = rng.normal(0, 0.1, 6), rng.normal(0, 5, 6), rng.normal(0, 5, 6)
        tau = law.torque(obs, p_d, R_d, twist, wrench_ff_ee=f_ee.tolist() if k % 2 else f_ee, wrench_ff=w_base)
        tau_ref, F_ref, xt_ref = _impedance_reference(law, obs, p_d, R_d, twist, f_ee, w_base)
        assert np.abs(tau - tau_ref).max() < 1e-9 and np.abs(law.wrench - F_ref).max() < 1e-10
        assert np.abs(np.array(law.error_ee) - xt_ref).max() < 1e-13
    assert np.abs(tau_ref).max() > 1.0 and np.abs(law.ts.N - np.eye(7)).max() > 1e-3  # the posture term acts
    assert np.abs(obs.dq).max() > 1e-3
    # without F_ff, twist and base feed-forward the defaults are zeros
    tau = law.torque(obs, p_d, R_d)
    ref, _, _ = _impedance_reference(law, obs, p_d, R_d, np.zeros(6), np.zeros(6), np.zeros(6))
    assert np.abs(tau - ref).max() < 1e-9
    with pytest.raises(NonFiniteCommand, match="cartesian_impedance"):
        law.torque(obs, p_d * np.nan, R_d)


@pytest.mark.parametrize("projector", ["dynamic", "static"])
def test_inertia_refresh_is_the_numpy_expressions(projector):
    from core.control.task_space import TaskSpace
    robot = RobotModel(build_workcell(SceneConfig(tool="peg_A")), ModelMismatch())
    rng = np.random.default_rng(8)
    ts = TaskSpace(1, projector)
    for _ in range(50):
        dyn = robot.compute(rng.uniform(-2.0, 2.0, 7), np.zeros(7))
        N_before = ts.N
        ts.refresh_inertia(dyn)
        J, M = dyn.J_tcp, dyn.M
        R6 = np.zeros((6, 6))
        R6[:3, :3] = R6[3:, 3:] = dyn.R_tcp
        Minv = np.linalg.inv(M)
        Lam = np.linalg.inv(J @ Minv @ J.T)
        N = np.eye(7) - (J.T @ np.linalg.solve(J @ J.T, J) if projector == "static" else J.T @ Lam @ J @ Minv)
        scale = np.abs(Lam).max()
        assert np.abs(ts.Minv - Minv).max() < 1e-9 * np.abs(Minv).max()
        assert np.abs(ts.Lam - Lam).max() < 1e-9 * scale
        assert np.abs(ts.lam_ee_diag - np.diag(R6.T @ Lam @ R6)).max() < 1e-9 * scale
        assert np.abs(ts.N - N).max() < 1e-8 and ts.N is not N_before


def test_damping_and_posture_terms_are_the_numpy_expressions():
    from core.control.task_space import NullSpace, NullSpaceParams, TaskSpace, damping_from_ratio, damping_rows
    rng = np.random.default_rng(9)
    KD = np.empty((2, 6))
    null = NullSpace(NullSpaceParams(stiffness=10.0, damping=3.0))
    ts = TaskSpace(1)
    for _ in range(100):
        K, zeta, lam = rng.uniform(10, 3000, 6), rng.uniform(0.1, 2.0, 6), rng.uniform(0.01, 5.0, 6)
        damping_rows(K, zeta, lam, KD)
        assert np.array_equal(KD, np.vstack((K, damping_from_ratio(K, zeta, lam))))  # bit for bit
        q_dq = rng.normal(0, 1, 14)
        null.start(q_dq[:7] + rng.normal(0, 0.3, 7))
        A = rng.normal(size=(7, 7))
        ts.N = A @ A.T  # a symmetric N, as the projectors are; a new array: a refresh
        tau = null.torque(ts, q_dq)
        law = null.law_matrix(ts)
        ref = ts.N @ (10.0 * (null.q_n - q_dq[:7]) - 3.0 * q_dq[7:])
        assert np.abs(tau - ref).max() < 1e-12 * max(1.0, np.abs(ref).max())
        assert np.abs(law[:, :14] @ q_dq + law[:, 14] - ref).max() < 1e-12 * max(1.0, np.abs(ref).max())


def test_a_skills_kernels_are_ready_before_its_first_tick():
    # the Simulator warms them (compiled or loaded from numba's cache), so no skill's first tick
    # waits for a compile: each has its one C-ordered specialization already
    from core.control.pose import pose_along
    from core.control.task_space import _inertia_terms, _null_law, damping_rows, impedance_law
    from core.estimation.filters import _fir_step, _fir_step_channels
    from core.skills.runner import simulate
    Simulator(SceneConfig.for_task("free"), SimOptions())
    kernels = (_inertia_terms, impedance_law, damping_rows, _null_law, pose_along, _fir_step, _fir_step_channels)
    assert all(len(k.signatures) == 1 for k in kernels)
    simulate("insertion", {"object": "A"}, max_time=0.5)  # the law, its refresh, the path, a filter at work
    assert all(len(k.signatures) == 1 for k in kernels)  # the calls were the warmed ones
