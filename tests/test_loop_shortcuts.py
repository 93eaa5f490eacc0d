"""The tick's shortcuts (bench loop's overhead goal) give the answers the long way gives.

Lazy dynamics terms are those of computeAllTerms at the state they were made for, whatever was
computed in between; the guard's sum-of-squares fast paths decide as the per-joint checks do; the
telemetry row written field by field reads back as written (quat_tcp, stored as the rotation
matrix, is mju_mat2Quat's), and a row without info is all NaN in its info columns even where an
earlier lap of the ring wrote some.
"""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from core.cell.guard import GuardConfig, InstabilityGuard
from core.cell.telemetry import INFO_FIELDS, TelemetryBuffer
from core.robot_model import ModelMismatch, RobotModel
from models.panda import TORQUE_LIMITS, VELOCITY_LIMITS
from models.workcell import SceneConfig, build_workcell


def _all_terms(robot: RobotModel, q, dq):
    m, d = robot.model, robot.model.createData()
    pin.computeAllTerms(m, d, q, dq)
    M = np.triu(d.M) + np.triu(d.M, 1).T
    return M, d.nle.copy(), d.g.copy()


def test_lazy_terms_belong_to_their_own_state():
    robot = RobotModel(build_workcell(SceneConfig(tool="peg_A")), ModelMismatch())
    rng = np.random.default_rng(3)
    q1, dq1, q2, dq2 = rng.uniform(-1.5, 1.5, 7), rng.normal(0, 1, 7), rng.uniform(-1.5, 1.5, 7), rng.normal(0, 1, 7)
    d1 = robot.compute(q1, dq1)
    q1_given = q1.copy()
    q1[:] = 0.0  # copy=True (the default): the caller may reuse its arrays
    q1 = q1_given
    d2 = robot.compute(q2, dq2, copy=False)
    _ = d2.M, d2.nle, d2.g  # the shared pinocchio Data now holds state 2
    for dyn, (q, dq) in ((d1, (q1, dq1)), (d2, (q2, dq2))):
        M, nle, g = _all_terms(robot, q, dq)
        assert np.abs(dyn.M - M).max() < 1e-12 and np.abs(dyn.nle - nle).max() < 1e-12
        assert np.abs(dyn.g - g).max() < 1e-12
        assert np.array_equal(dyn.M, dyn.M.T)
    assert d1.g is d1.g  # computed once, then kept
    assert np.abs(d1.g - d2.g).max() > 1e-3  # the two states really differ


def test_guard_fast_paths_decide_as_the_per_joint_checks():
    g = InstabilityGuard(GuardConfig())
    vmax = VELOCITY_LIMITS * GuardConfig().velocity_factor
    qpos = np.zeros(7)
    assert g.check_state(qpos, 0.9 * vmax) is None  # Σ (v/vmax)² = 5.7 > 1: the per-joint check, passes
    one = np.zeros(7)
    one[3] = 1.01 * vmax[3]
    assert "joint 4 velocity" in g.check_state(qpos, one)
    one[3] = np.nan
    assert "non-finite" in g.check_state(qpos, one)

    dt, v = 1e-3, np.zeros(6)
    steps = int(round(GuardConfig().saturation_time / dt))
    for _ in range(2 * steps):  # every joint at 90 %: Σ² > 1, yet nothing saturates
        assert g.check_command(0.9 * TORQUE_LIMITS, dt, v) is None
    tau = np.zeros(7)
    tau[6] = -TORQUE_LIMITS[6]  # one joint at its limit: Σ² = 1
    out = [g.check_command(tau, dt, v) for _ in range(steps)]
    assert out[:-1] == [None] * (steps - 1) and "saturated" in out[-1]


def test_telemetry_rows_read_back_as_written_and_info_laps_clear():
    rng = np.random.default_rng(5)
    a = TelemetryBuffer(seconds=0.01, dt=1e-3, margin=0.002)
    rows = []
    for k in range(3 * a.capacity):
        q_dq, tau, p, v, w = rng.normal(size=14), rng.normal(size=7), rng.normal(size=3), rng.normal(size=6), rng.normal(size=6)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R *= np.linalg.det(R)  # a rotation
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        info = {"rho_align": 0.5, "s": 0.1} if k < a.capacity + 3 else {}  # info only in the first lap and a bit
        a.write_tick(k * 1e-3, q_dq, tau, p, v, w, R, info)
        rows.append({"t": k * 1e-3, "q": q_dq[:7], "dq": q_dq[7:], "tau": tau, "p_tcp": p, "v_tcp": v,
                     "wrench_ext": w, "quat_tcp": quat})
    ra = a.last(a.readable)
    assert list(ra) == a.fields and "quat_tcp" in a.fields and "R_tcp" not in a.fields
    want = rows[-a.readable:]
    for f in want[0]:  # quat_tcp computed on reading: mju_mat2Quat's numbers bit for bit
        assert np.array_equal(ra[f], np.array([r[f] for r in want])), f
    assert all(np.isnan(ra[f]).all() for f in INFO_FIELDS)
    # since(): the rows from t on, only the fields asked for (unknown ones left out)
    t0 = want[4]["t"]
    got = a.since(t0, ["quat_tcp", "no_such_field"])
    assert list(got) == ["t", "quat_tcp"] and np.array_equal(got["t"], ra["t"][4:])
    assert np.array_equal(got["quat_tcp"], ra["quat_tcp"][4:])
    with pytest.raises(KeyError, match="R_tcp"):
        a.last(3, ["R_tcp"])


def test_mat2quat_is_mju_mat2quat_in_every_case():
    from core.cell.telemetry import mat2quat

    rng = np.random.default_rng(11)
    A = rng.normal(size=(20000, 3, 3))
    Q = np.linalg.qr(A)[0] * np.sign(np.linalg.det(np.linalg.qr(A)[0]))[:, None, None]
    # the tool pointing down (the skills' pose: trace −1, not the w case), turned a little
    down = np.diag([1.0, -1.0, -1.0])
    small = np.empty((2000, 9))
    for r in small:
        quat = np.zeros(4)
        axis = rng.normal(size=3)  # left un-normalised: slightly non-orthonormal matrices take
        # mju_mat2Quat's rescaling branch too
        mujoco.mju_axisAngle2Quat(quat, axis / np.sqrt(3), rng.normal(0, 0.1))
        mujoco.mju_quat2Mat(r, quat)
    small = small.reshape(-1, 3, 3)
    R = np.concatenate([Q, small @ down, [np.eye(3), down, np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]])
    R = R.reshape(-1, 9)
    ref = np.empty((len(R), 4))
    for i, r in enumerate(R):
        mujoco.mju_mat2Quat(ref[i], r)
    got = mat2quat(R)
    assert np.array_equal(got, ref)
    big = np.argmax(np.abs(ref), axis=1)
    assert set(big.tolist()) == {0, 1, 2, 3}  # every case taken


def test_shared_memory_ring_starts_with_nan_info_columns():
    from multiprocessing import shared_memory

    reader = TelemetryBuffer.create_shared(0.01, 1e-3, 0.002)  # new shared memory is zeros
    writer_shm = shared_memory.SharedMemory(name=reader.shm.name)  # the writer attaches by name
    try:
        writer = TelemetryBuffer(0.01, 1e-3, 0.002, shm=writer_shm)
        writer.write_tick(0.0, np.zeros(14), np.zeros(7), np.zeros(3), np.zeros(6), np.zeros(6), np.eye(3), {})
        row = reader.last(1)
        assert all(np.isnan(row[f]).all() for f in INFO_FIELDS)
        assert row["quat_tcp"][0].tolist() == pytest.approx([1.0, 0.0, 0.0, 0.0])
        for k in range(1, 3 * writer.capacity):  # info rows, then info-less ones over them
            writer.write_tick(k * 1e-3, np.zeros(14), np.zeros(7), np.zeros(3), np.zeros(6), np.zeros(6), np.eye(3),
                              {"rho_align": 0.5} if k < writer.capacity else {})
        assert np.isnan(reader.last(reader.readable)["rho_align"]).all()
    finally:
        writer_shm.close()
        reader.shm.close()
        reader.shm.unlink()
