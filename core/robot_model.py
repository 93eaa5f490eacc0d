"""Pinocchio model of the Panda with its tool: the dynamics every controller uses.

Built from the same pruned URDF as the simulator; the tool's mass properties and TCP are read
from the compiled MuJoCo scene so that tool and robot are defined once. Frames: ``_base`` is the
robot base (= world), Jacobians are LOCAL_WORLD_ALIGNED (base axes, at the TCP point).

A real controller's model is not the robot: :class:`ModelMismatch` says how this one differs from
the simulated robot (the tool's mass and centre of mass as a CAD estimate gets them; the joint
friction the simulated robot has and the model lacks). The Simulator uses
``ModelMismatch()`` by default; ``RobotModel(mj_model)`` alone is the exact model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import pinocchio as pin

from core.jit import kernel
from models import panda
from models.workcell import TCP_SITE


class Dynamics:
    """Model quantities at one state. SI units; vectors in the base frame. Treat as read-only.

    ``J_tcp`` (6, 7) [linear; angular] TCP Jacobian, base axes; ``p_tcp`` (3,) TCP position in
    base, m; ``R_tcp`` (3, 3) TCP orientation in base; ``v_tcp`` (6,) TCP twist [v; w] in base,
    m/s and rad/s: computed with the object (the loop's guard and telemetry read them every tick).
    ``M`` (7, 7) joint-space inertia incl. armature, kg m^2; ``nle`` (7,) C(q, dq) dq + g(q), Nm;
    ``g`` (7,) gravity torque, Nm: each computed by pinocchio on first read, at this object's
    (q, dq), and kept — except ``g`` and ``nle`` in the loop's observations, which its tick
    computes with the kinematics (:func:`chain_dynamics`, pinocchio's numbers within round-off).
    The Cartesian laws read M once per 10–20 ticks (TaskSpace's refresh). M, nle
    and g differ from computeAllTerms' by round-off (≤ 4e-14 on random states), J by ≤ 3e-16.
    The lazy terms use the RobotModel's one pinocchio Data as scratch: read them in the thread
    that owns the robot (the loop's), as every program, guard and recorder does."""

    __slots__ = ("J_tcp", "p_tcp", "R_tcp", "v_tcp", "_robot", "_q", "_dq", "_M", "_nle", "_g")

    def __init__(self, robot: "RobotModel", q: np.ndarray, dq: np.ndarray, J_tcp: np.ndarray,
                 p_tcp: np.ndarray, R_tcp: np.ndarray, v_tcp: np.ndarray, g: np.ndarray | None = None,
                 nle: np.ndarray | None = None):
        self._robot, self._q, self._dq = robot, q, dq
        self.J_tcp, self.p_tcp, self.R_tcp, self.v_tcp = J_tcp, p_tcp, R_tcp, v_tcp
        self._M = None
        self._g, self._nle = g, nle  # the loop's tick computes them with the kinematics (chain_dynamics)

    @property
    def M(self) -> np.ndarray:
        M = self._M
        if M is None:
            # crba's Python binding returns a new array with both triangles filled
            M = self._M = pin.crba(self._robot.model, self._robot.data, self._q)
        return M

    @property
    def nle(self) -> np.ndarray:
        nle = self._nle
        if nle is None:
            nle = self._nle = pin.nonLinearEffects(self._robot.model, self._robot.data, self._q, self._dq)
        return nle

    @property
    def g(self) -> np.ndarray:
        g = self._g
        if g is None:
            g = self._g = pin.computeGeneralizedGravity(self._robot.model, self._robot.data, self._q)
        return g


@dataclass(frozen=True)
class ModelMismatch:
    """How the controllers' model differs from the simulated robot.

    ``tool_mass_error``: the model's tool mass is (1 + this) × the true one (default +5 %: a CAD
    mass estimate of a tool with cables and fasteners is typically within ±5 %);
    ``tool_com_error``: the model's tool centre of mass is this far from the true one, flange
    frame, m (default 3 mm along the tool axis); ``joint_friction``: Coulomb friction of the
    simulated robot's joints (MuJoCo frictionloss, Nm), which the model does not have (default
    models.panda.joint_friction(): 10 % of the identified Panda friction unless
    $RECONCELL_JOINT_FRICTION says otherwise; models/CONTACT.md §8)."""

    tool_mass_error: float = 0.05
    tool_com_error: tuple[float, float, float] = (0.0, 0.0, 0.003)
    joint_friction: tuple[float, ...] = field(default_factory=lambda: tuple(panda.joint_friction().tolist()))

    def __post_init__(self):
        if not -0.5 <= self.tool_mass_error <= 0.5:
            raise ValueError(f"model mismatch tool_mass_error must be within [-0.5, 0.5] (relative), "
                             f"got {self.tool_mass_error!r}")
        if len(self.tool_com_error) != 3 or not all(abs(v) <= 0.05 for v in self.tool_com_error):
            raise ValueError(f"model mismatch tool_com_error must be 3 offsets within ±0.05 m, "
                             f"got {self.tool_com_error!r}")
        if len(self.joint_friction) != 7 or not all(0.0 <= v <= 10.0 for v in self.joint_friction):
            raise ValueError(f"model mismatch joint_friction must be 7 values within [0, 10] Nm, "
                             f"got {self.joint_friction!r}")

    @classmethod
    def none(cls) -> "ModelMismatch":
        """The model is the simulated robot (exact tool, no joint friction)."""
        return cls(tool_mass_error=0.0, tool_com_error=(0.0, 0.0, 0.0), joint_friction=(0.0,) * 7)


def _body_inertia(mj_model: mujoco.MjModel, b: int, pos: np.ndarray, R: np.ndarray) -> pin.Inertia:
    """Body ``b``'s spatial inertia in a frame where the body sits at (pos, R)."""
    R_i = np.zeros(9)
    mujoco.mju_quat2Mat(R_i, mj_model.body_iquat[b])
    R_i = R @ R_i.reshape(3, 3)
    I_c = R_i @ np.diag(mj_model.body_inertia[b]) @ R_i.T
    return pin.Inertia(float(mj_model.body_mass[b]), pos + R @ mj_model.body_ipos[b], I_c)


def _tool_inertia(mj_model: mujoco.MjModel, tool_id: int) -> pin.Inertia:
    """The tool body and its children (the wiper's sprung pad) at their rest pose, as one rigid
    inertia in the tool (= flange) frame: what the robot carries."""
    total = _body_inertia(mj_model, tool_id, np.zeros(3), np.eye(3))
    for b in range(mj_model.nbody):
        if b != tool_id and mj_model.body_parentid[b] == tool_id:
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, mj_model.body_quat[b])
            total = total + _body_inertia(mj_model, b, mj_model.body_pos[b].copy(), R.reshape(3, 3))
    return total


class RobotModel:
    """Pinocchio model, data and frame ids; ``compute`` fills a :class:`Dynamics`.

    ``tool_mass`` (kg) and ``tool_com`` (flange frame, m) are what the model believes."""

    def __init__(self, mj_model: mujoco.MjModel, mismatch: ModelMismatch | None = None):
        model = pin.buildModelFromXML(panda.panda_urdf())
        model.armature = panda.ARMATURE.copy()
        flange_frame = model.getFrameId(panda.FLANGE_BODY)
        joint7 = model.frames[flange_frame].parentJoint
        j7_M_flange = model.frames[flange_frame].placement

        tool_id = mj_model.body("tool").id
        mm = mismatch or ModelMismatch.none()
        exact = _tool_inertia(mj_model, tool_id)  # the tool with its sprung parts at rest, flange frame
        mass = exact.mass * (1.0 + mm.tool_mass_error)
        com = exact.lever + np.asarray(mm.tool_com_error, dtype=float)
        tool_inertia = pin.Inertia(mass, com, np.array(exact.inertia) * (1.0 + mm.tool_mass_error))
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
        self.tool_com = com
        self.torque_limits = panda.TORQUE_LIMITS.copy()
        self.chain = _chain_table(model, self.tcp_frame)  # the tick's kinematics (chain_dynamics)

    def compute(self, q: np.ndarray, dq: np.ndarray, copy: bool = True) -> Dynamics:
        """The dynamics at (q rad, dq rad/s): kinematics now, M/nle/g when first read (see
        :class:`Dynamics`). The lazy terms are computed from ``q``/``dq`` as given here, so they
        are copied unless ``copy=False`` (the caller promises not to change them afterwards).
        The loop's tick computes the same with :func:`chain_dynamics` instead."""
        if copy:
            q, dq = np.array(q, dtype=float), np.array(dq, dtype=float)
        m, d = self.model, self.data
        # FK and the TCP Jacobian in one call (it sets d.oMf[tcp] too): p and R are bit for bit
        # those of computeAllTerms, J within round-off (≤ 3e-16)
        J = pin.computeFrameJacobian(m, d, q, self.tcp_frame, pin.LOCAL_WORLD_ALIGNED)  # a new array
        oMf = pin.updateFramePlacement(m, d, self.tcp_frame)  # returns d.oMf[tcp]
        # .translation returns a new array; .rotation a new Fortran-ordered one: copy to C order
        return Dynamics(self, q, dq, J, oMf.translation, oMf.rotation.copy(), J.dot(dq))


def _chain_table(model: pin.Model, tcp_frame: int) -> np.ndarray:
    """The kinematic chain as :func:`chain_dynamics` reads it, from pinocchio's model
    (so the tool's mass as the model believes it, ModelMismatch): row j < 7 is joint j + 1's
    placement in its parent [R (9, row-major), p (3)], its body's mass (kg) and centre of mass
    (3, joint frame, m) and its rotational inertia about that centre (9, joint axes, row-major,
    kg m²); row 7 the TCP's placement in joint 7 and the gravity vector (m/s²)."""
    assert model.nq == 7 and list(model.parents)[1:] == list(range(7)), "a serial 7-joint chain"
    assert all(model.joints[j].shortname() == "JointModelRZ" for j in range(1, 8)), "revolute z joints"
    frame = model.frames[tcp_frame]
    assert frame.parentJoint == 7
    table = np.zeros((8, 25))
    for j in range(7):
        M, body = model.jointPlacements[j + 1], model.inertias[j + 1]
        table[j, :9], table[j, 9:12] = M.rotation.reshape(-1), M.translation
        table[j, 12], table[j, 13:16] = body.mass, body.lever
        table[j, 16:25] = body.inertia.reshape(-1)
    table[7, :9], table[7, 9:12] = frame.placement.rotation.reshape(-1), frame.placement.translation
    table[7, 12:15] = model.gravity.linear
    return table


@kernel
def chain_dynamics(q, dq, chain, J, p, R, g, nle):
    """At joint angles ``q`` (7,) rad and rates ``dq`` (7,) rad/s: the TCP position ``p`` (3,) m
    and orientation ``R`` (3, 3) in base, its Jacobian ``J`` (6, 7) [linear; angular], base axes
    at the TCP point (LOCAL_WORLD_ALIGNED), the gravity torque ``g`` (7,) Nm and
    nle = C(q, q̇) q̇ + g (7,) Nm — what pinocchio's computeFrameJacobian, updateFramePlacement,
    computeGeneralizedGravity and nonLinearEffects give (within round-off:
    tests/test_tick_kernels.py), for the serial chain of revolute-z joints ``chain``
    (:func:`_chain_table`).

    Written here because the tick needs these 65 numbers every 1 ms: pinocchio gives them in
    four binding calls and two attribute reads (≈ 8 µs beside mj_step); compiled into the tick's
    one kernel they cost ≈ 0.5 µs. pinocchio stays the model (this reads its tables) and gives
    M. Gravity: g_j = −z_j · ((Σ_{i≥j} m_i c_i − p_j Σ_{i≥j} m_i) × g⃗), the revolute joints'
    column of each body's centre-of-mass Jacobian; C q̇: Newton–Euler in base axes with q̈ = 0
    and no gravity (the forward pass gives each body's ω, α and centre-of-mass acceleration, the
    backward pass the moment about each joint)."""
    Rw = np.empty((7, 3, 3))  # joint frames in base
    pw = np.empty((7, 3))
    cw = np.empty((7, 3))  # centres of mass in base
    Rp = np.eye(3)
    pp = np.zeros(3)
    for j in range(7):
        row = chain[j]
        for a in range(3):  # the joint's origin, then its rotated frame: parent · placement · Rz(q)
            pw[j, a] = pp[a] + Rp[a, 0] * row[9] + Rp[a, 1] * row[10] + Rp[a, 2] * row[11]
        c, s = math.cos(q[j]), math.sin(q[j])
        for a in range(3):
            m0 = Rp[a, 0] * row[0] + Rp[a, 1] * row[3] + Rp[a, 2] * row[6]
            m1 = Rp[a, 0] * row[1] + Rp[a, 1] * row[4] + Rp[a, 2] * row[7]
            m2 = Rp[a, 0] * row[2] + Rp[a, 1] * row[5] + Rp[a, 2] * row[8]
            Rw[j, a, 0] = c * m0 + s * m1
            Rw[j, a, 1] = c * m1 - s * m0
            Rw[j, a, 2] = m2
        for a in range(3):
            cw[j, a] = pw[j, a] + Rw[j, a, 0] * row[13] + Rw[j, a, 1] * row[14] + Rw[j, a, 2] * row[15]
        Rp = Rw[j]
        pp = pw[j]
    tcp = chain[7]
    for a in range(3):
        p[a] = pp[a] + Rp[a, 0] * tcp[9] + Rp[a, 1] * tcp[10] + Rp[a, 2] * tcp[11]
        for b in range(3):
            R[a, b] = Rp[a, 0] * tcp[b] + Rp[a, 1] * tcp[3 + b] + Rp[a, 2] * tcp[6 + b]
    gx, gy, gz = tcp[12], tcp[13], tcp[14]
    mass, mc0, mc1, mc2 = 0.0, 0.0, 0.0, 0.0
    for j in range(6, -1, -1):
        z0, z1, z2 = Rw[j, 0, 2], Rw[j, 1, 2], Rw[j, 2, 2]
        r0, r1, r2 = p[0] - pw[j, 0], p[1] - pw[j, 1], p[2] - pw[j, 2]
        J[0, j], J[1, j], J[2, j] = z1 * r2 - z2 * r1, z2 * r0 - z0 * r2, z0 * r1 - z1 * r0
        J[3, j], J[4, j], J[5, j] = z0, z1, z2
        m = chain[j, 12]
        mass += m
        mc0 += m * cw[j, 0]
        mc1 += m * cw[j, 1]
        mc2 += m * cw[j, 2]
        d0, d1, d2 = mc0 - mass * pw[j, 0], mc1 - mass * pw[j, 1], mc2 - mass * pw[j, 2]
        g[j] = -(z0 * (d1 * gz - d2 * gy) + z1 * (d2 * gx - d0 * gz) + z2 * (d0 * gy - d1 * gx))
    _coriolis(dq, chain, Rw, pw, cw, g, nle)


@kernel
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@kernel
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@kernel
def _rigid_accel(a, al, w, r):
    """a + α × r + ω × (ω × r): the acceleration of a point at ``r`` from one whose is ``a``."""
    return _add(_add(a, _cross(al, r)), _cross(w, _cross(w, r)))


@kernel
def _coriolis(dq, chain, Rw, pw, cw, g, nle):
    """nle = g + C(q, q̇) q̇ from the joint frames ``Rw`` (7, 3, 3), origins ``pw`` and centres of
    mass ``cw`` (7, 3) in base (:func:`chain_dynamics`). On 3-tuples: no allocation."""
    w = al = a = po = (0.0, 0.0, 0.0)  # the previous body's ω, α, its origin's acceleration, origin
    F = np.empty((7, 3))  # each body's m a_c and moment about its centre of mass, base axes
    Nm = np.empty((7, 3))
    for j in range(7):
        Rj = Rw[j]
        p_j = (pw[j, 0], pw[j, 1], pw[j, 2])
        wz = (Rj[0, 2] * dq[j], Rj[1, 2] * dq[j], Rj[2, 2] * dq[j])  # z_j q̇_j
        a = _rigid_accel(a, al, w, (p_j[0] - po[0], p_j[1] - po[1], p_j[2] - po[2]))  # on the parent
        al = _add(al, _cross(w, wz))
        w = _add(w, wz)
        ac = _rigid_accel(a, al, w, (cw[j, 0] - p_j[0], cw[j, 1] - p_j[1], cw[j, 2] - p_j[2]))
        m = chain[j, 12]
        F[j, 0], F[j, 1], F[j, 2] = m * ac[0], m * ac[1], m * ac[2]
        # I_w = R I Rᵀ: I_w x = R (I (Rᵀ x)), for x = α and x = ω
        wl = (Rj[0, 0] * w[0] + Rj[1, 0] * w[1] + Rj[2, 0] * w[2], Rj[0, 1] * w[0] + Rj[1, 1] * w[1] + Rj[2, 1] * w[2],
              Rj[0, 2] * w[0] + Rj[1, 2] * w[1] + Rj[2, 2] * w[2])
        all_ = (Rj[0, 0] * al[0] + Rj[1, 0] * al[1] + Rj[2, 0] * al[2],
                Rj[0, 1] * al[0] + Rj[1, 1] * al[1] + Rj[2, 1] * al[2],
                Rj[0, 2] * al[0] + Rj[1, 2] * al[1] + Rj[2, 2] * al[2])
        I = chain[j, 16:25]
        Iw_l = (I[0] * wl[0] + I[1] * wl[1] + I[2] * wl[2], I[3] * wl[0] + I[4] * wl[1] + I[5] * wl[2],
                I[6] * wl[0] + I[7] * wl[1] + I[8] * wl[2])
        Ia_l = (I[0] * all_[0] + I[1] * all_[1] + I[2] * all_[2], I[3] * all_[0] + I[4] * all_[1] + I[5] * all_[2],
                I[6] * all_[0] + I[7] * all_[1] + I[8] * all_[2])
        n_l = _add(Ia_l, _cross(wl, Iw_l))  # I α + ω × I ω in the joint's axes
        for k in range(3):
            Nm[j, k] = Rj[k, 0] * n_l[0] + Rj[k, 1] * n_l[1] + Rj[k, 2] * n_l[2]
        po = p_j
    f = n = (0.0, 0.0, 0.0)  # the force and moment (about the child's origin) the child takes
    for j in range(6, -1, -1):
        if j < 6:  # the child's moment moved to this joint's origin
            n = _add(n, _cross((pw[j + 1, 0] - pw[j, 0], pw[j + 1, 1] - pw[j, 1], pw[j + 1, 2] - pw[j, 2]), f))
        Fj = (F[j, 0], F[j, 1], F[j, 2])
        n = _add(_add(n, (Nm[j, 0], Nm[j, 1], Nm[j, 2])),
                 _cross((cw[j, 0] - pw[j, 0], cw[j, 1] - pw[j, 1], cw[j, 2] - pw[j, 2]), Fj))
        f = _add(f, Fj)
        nle[j] = g[j] + Rw[j, 0, 2] * n[0] + Rw[j, 1, 2] * n[1] + Rw[j, 2, 2] * n[2]
