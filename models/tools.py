"""Tools on the flange. Tool frame = flange frame (``panda_link8``): z points out of the flange.

Each tool is a welded child body ``tool`` of the flange, so MuJoCo's force/torque sensors on
``ft_site`` (at the flange) measure the wrench the tool transmits, as a wrist F/T sensor would.
``tcp_offset`` is the tool centre point in the flange frame, m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from models.contact import TIGHT_FIT, TOOL_FRICTION
from models.parts import OBJECTS, RING

ADAPTER_LENGTH = 0.012  # m, the plate between flange and tool
ADAPTER_RADIUS = 0.035
GROUP_TOOL = 2  # geom group of tool geoms (the camera ignores groups 1-2: robot and tool)


@dataclass(frozen=True)
class Tool:
    name: str
    description: str
    tcp_offset: tuple[float, float, float]
    build_geoms: Callable[[mujoco.MjsBody], None] = field(repr=False)


def _geom(body, name, gtype, size, pos, mass, rgba, tight=False, quat=(1, 0, 0, 0)):
    g = body.add_geom(name=name, type=gtype, size=list(size) + [0] * (3 - len(size)),
                      pos=list(pos), quat=list(quat), mass=mass, rgba=list(rgba), group=GROUP_TOOL)
    g.friction = [TOOL_FRICTION, 0.005, 0.0001]
    if tight:
        g.solref = list(TIGHT_FIT.solref)
        g.solimp = list(TIGHT_FIT.solimp)
    return g


def _adapter(body):
    _geom(body, "tool_adapter", mujoco.mjtGeom.mjGEOM_CYLINDER, (ADAPTER_RADIUS, ADAPTER_LENGTH / 2),
          (0, 0, ADAPTER_LENGTH / 2), 0.15, (0.3, 0.3, 0.32, 1))


def _peg(obj_name: str):
    obj = OBJECTS[obj_name]
    z0 = ADAPTER_LENGTH

    def build(body):
        _adapter(body)
        rgba = (0.85, 0.55, 0.15, 1)
        half = obj.length / 2
        if obj.shape == "box":
            _geom(body, "peg", mujoco.mjtGeom.mjGEOM_BOX, (obj.section[0] / 2, obj.section[1] / 2, half),
                  (0, 0, z0 + half), 0.12, rgba, tight=True)
        elif obj.shape == "cylinder":
            _geom(body, "peg", mujoco.mjtGeom.mjGEOM_CYLINDER, (obj.section[0] / 2, half),
                  (0, 0, z0 + half), 0.15, rgba, tight=True)
        else:  # key: a blade with a ridge along one face, so it fits its slot one way only
            w, t = obj.section
            _geom(body, "peg", mujoco.mjtGeom.mjGEOM_BOX, (w / 2, t / 2, half), (0, 0, z0 + half), 0.02,
                  rgba, tight=True)
            _geom(body, "peg_ridge", mujoco.mjtGeom.mjGEOM_BOX, (0.001, 0.001, half),
                  (w / 4, t / 2 + 0.001, z0 + half), 0.005, rgba, tight=True)
            _geom(body, "key_bow", mujoco.mjtGeom.mjGEOM_BOX, (0.012, 0.002, 0.008),
                  (0, 0, z0 - 0.004 + 0.008), 0.01, (0.7, 0.7, 0.2, 1))

    return build


def _lever(body):
    # 3 mm x 20 mm blade (A.3 §III-A), 80 mm long
    _adapter(body)
    _geom(body, "lever_blade", mujoco.mjtGeom.mjGEOM_BOX, (0.0015, 0.010, 0.040),
          (0, 0, ADAPTER_LENGTH + 0.040), 0.05, (0.6, 0.6, 0.65, 1))


def _screwdriver(body):
    _adapter(body)
    _geom(body, "driver_body", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.02, 0.05),
          (0, 0, ADAPTER_LENGTH + 0.05), 0.45, (0.15, 0.35, 0.7, 1))
    _geom(body, "driver_bit", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.0025, 0.01),
          (0, 0, ADAPTER_LENGTH + 0.11), 0.01, (0.7, 0.7, 0.7, 1))


#: The wiper's compliant pad: a Ø30 mm polyurethane-foam sponge 10 mm thick on a holder, which
#: slides on the shaft along the tool axis against a spring. k = E A / t with E ≈ 40 kPa (soft
#: PU foam, compressive modulus 10-100 kPa), A = π (15 mm)², t = 10 mm: ≈ 2.8 kN/m, so the 15 N
#: wipe compresses it ≈ 5 mm. Damping: foam is lossy (loss factor ≈ 0.3-0.5); 8 N·s/m is ≈ 0.6
#: of critical for the 25 g pad and holder (natural frequency ≈ 53 Hz).
PAD_STIFFNESS = 2800.0  # N/m
PAD_DAMPING = 8.0  # N·s/m
PAD_MASS = 0.025  # kg, the sponge and its holder
PAD_TRAVEL = 0.008  # m, the sponge's compression before the holder bottoms out (a hard stop)


def _wiper(body):
    _adapter(body)
    _geom(body, "wiper_shaft", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.01, 0.04),
          (0, 0, ADAPTER_LENGTH + 0.04), 0.08, (0.5, 0.5, 0.5, 1))
    # the pad: a body on a slide joint along the tool axis, rest at 0 (uncompressed, on its stop);
    # contact pushes it back (q < 0) against the spring. The TCP is the uncompressed pad's tip.
    pad = body.add_body(name="wiper_pad", pos=[0, 0, ADAPTER_LENGTH + 0.08])
    j = pad.add_joint(name="wiper_pad", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                      range=[-PAD_TRAVEL, 0.0], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    j.stiffness = [PAD_STIFFNESS, 0.0, 0.0]
    j.damping = [PAD_DAMPING, 0.0, 0.0]
    _geom(pad, "wiper_tip", mujoco.mjtGeom.mjGEOM_SPHERE, (0.015,), (0, 0, 0), PAD_MASS, (0.2, 0.7, 0.3, 1))


def _pusher(body):
    # Ø4 mm steel rod, 80 mm long: pushes the HCA's latch pin through its gap
    _adapter(body)
    _geom(body, "pusher_rod", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.002, 0.040), (0, 0, ADAPTER_LENGTH + 0.040),
          0.03, (0.75, 0.75, 0.78, 1))


#: the suction tool: a stem and a Ø14 mm cup whose face is the TCP (the HCA runtime seals and
#: holds a battery it is pressed on: models/devices/hca.py)
SUCTION_LENGTH = 0.070  # m, adapter face to cup face


def _suction(body):
    _adapter(body)
    _geom(body, "suction_stem", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.006, 0.030), (0, 0, ADAPTER_LENGTH + 0.030),
          0.08, (0.25, 0.25, 0.28, 1))
    _geom(body, "suction_cup", mujoco.mjtGeom.mjGEOM_CYLINDER, (0.007, 0.005),
          (0, 0, ADAPTER_LENGTH + SUCTION_LENGTH - 0.005), 0.01, (0.15, 0.15, 0.15, 1))


def _none(body):
    _adapter(body)


#: the ring gripper (A.4 §3.3): a palm with two fingers over the ring's wings, holding the copper
#: sliding ring (models/parts.py ``RING``) with its top against the palm; the TCP is the centre of
#: the ring base's bottom face
RING_PALM = 0.016  # m, palm height below the adapter
RING_TOP = ADAPTER_LENGTH + RING_PALM  # m, the ring's top in the tool frame
EAR_ARMATURE = 2.0e-5  # kg m², see ring_builder
EAR_DAMPING = 0.01  # N·m·s/rad, ≈ 0.8 of critical with the armature
EAR_RANGE = 0.4  # rad


def ring_builder(bend: float = 0.0, bent_ears: tuple[int, ...] = (), dx: float = 0.0, dy: float = 0.0,
                 rz: float = 0.0) -> Callable[[mujoco.MjsBody], None]:
    """Geom builder of the ``ring_gripper`` tool: gripper and ring, the ring shifted in the grip by
    (``dx``, ``dy``) m and turned by ``rz`` rad about the tool axis (grasp jitter); a bad part has
    the lugs in ``bent_ears`` (0: the +x lug, 1: the −x one) bent outward by ``bend`` rad at their
    arm, and both wings bent up by half of it.

    Deformable by joints, not flex. Each lug is a body on a hinge about its tangential axis at the
    arm, with the copper strip's bending stiffness (``RING.ear_stiffness`` = E I / L, a lumped
    spring: a cantilever's tip is 3× stiffer for the same E I), an armature that keeps the hinge's
    natural frequency at ≈ 300 rad/s (the lug alone, ≈ 1.5 g, would ring at ≈ 4 kHz) and damping
    near critical; the ring base is rigid (its deformation does not decide the fit: the seat has
    the same clearance either way; its lugs' does, and a bad part is a bent lug). Measured
    (``python -m bench.ring_lugs``, MuJoCo 4.2.0, 1 ms, the cell's solver settings, TIGHT_FIT
    contacts, a 12 g ring standing on its lugs under a 10 N push, 2 shared cores at load ≈ 1.9):
    hinged lugs 25 µs a step (nv 3), flex shells of 2 × 4 vertices per lug 144 µs (nv 37), of 2 × 8
    419 µs (nv 85); all three stable (no drift, no jitter under the push, 2–4 µm of contact give).
    Flex is stable but 6–17× the cost, on top of the arm's ≈ 48 µs (the whole ``ring`` scene at rest,
    hinged lugs), and it adds tens of DOFs the controller's tool model (core/robot_model.py: the
    tool and its child bodies at rest) cannot take; hence the joints (models/CONTACT.md §11)."""
    r = RING
    off = np.array([dx, dy, 0.0])
    copper = (0.80, 0.45, 0.22, 1)
    z_top = RING_TOP

    def build(body):
        R_g = _euler(0.0, 0.0, rz)

        def put(v):
            return off + R_g @ np.asarray(v, float)

        _adapter(body)
        grey = (0.35, 0.36, 0.4, 1)
        _geom(body, "ring_gripper_palm", mujoco.mjtGeom.mjGEOM_BOX, (0.018, 0.018, RING_PALM / 2),
              (0, 0, ADAPTER_LENGTH + RING_PALM / 2), 0.12, grey)
        for k, s in enumerate((1, -1)):  # fingers over the wings, ending at the ring's top
            _geom(body, f"ring_gripper_finger{k}", mujoco.mjtGeom.mjGEOM_BOX, (0.005, 0.004, 0.006),
                  (0, s * (r.base_radius + 0.004), z_top - 0.006), 0.02, grey)
        hb = r.base_height / 2
        _geom(body, "ring_base", mujoco.mjtGeom.mjGEOM_CYLINDER, (r.base_radius, hb), put((0, 0, z_top + hb)),
              r.mass * 0.6, copper, tight=True, quat=_quat(R_g))
        wb = 0.5 * bend
        for k, s in enumerate((1, -1)):  # wings along ±y at the top, bent up (towards the palm) on a bad part
            half = r.wing_length / 2
            R_w = _euler(-s * wb, 0.0, 0.0) if bend else np.eye(3)  # about x: the wing's tip to −z
            hinge = np.array([0.0, s * r.base_radius, z_top + r.wing_thickness / 2])
            c = hinge + R_w @ np.array([0.0, s * half, 0.0])
            _geom(body, f"ring_wing{k}", mujoco.mjtGeom.mjGEOM_BOX, (r.wing_width / 2, half, r.wing_thickness / 2),
                  put(c), r.mass * 0.05, copper, tight=True, quat=_quat(R_g @ R_w))
        for k, s in enumerate((1, -1)):  # lugs along ±x, each on its hinge about the tangent (tool y)
            hinge = np.array([s * r.ear_radius, 0.0, z_top + r.arm_thickness / 2])
            arm_len = r.ear_radius - r.base_radius
            _geom(body, f"ring_ear_arm{k}", mujoco.mjtGeom.mjGEOM_BOX, (arm_len / 2, r.ear_width / 2, r.arm_thickness / 2),
                  put((s * (r.base_radius + arm_len / 2), 0.0, z_top + r.arm_thickness / 2)), r.mass * 0.05, copper,
                  tight=True, quat=_quat(R_g))
            ear = body.add_body(name=f"ring_ear{k}", pos=list(put(hinge)), quat=_quat(R_g))
            j = ear.add_joint(name=f"ring_ear{k}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                              range=[-EAR_RANGE, EAR_RANGE], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
            j.stiffness = [r.ear_stiffness, 0.0, 0.0]
            j.damping = [EAR_DAMPING, 0.0, 0.0]
            j.armature = EAR_ARMATURE
            b = bend if k in bent_ears else 0.0
            # outward: the +x lug's tip to +x is a rotation about +y; the −x lug's about −y
            R_e = _euler(0.0, s * b, 0.0)
            a = r.arm_thickness / 2
            tip = r.base_height + r.ear_below - a  # the lug's tip below the hinge
            c = R_e @ np.array([s * r.ear_thickness / 2, 0.0, (tip - a) / 2])
            _geom(ear, f"ring_ear_lug{k}", mujoco.mjtGeom.mjGEOM_BOX, (r.ear_thickness / 2, r.ear_width / 2, (tip + a) / 2),
                  c, r.mass * 0.1, copper, tight=True, quat=_quat(R_e))

    return build


def _peg_tcp(name):
    return (0.0, 0.0, ADAPTER_LENGTH + OBJECTS[name].length)


TOOLS: dict[str, Tool] = {
    **{f"peg_{n}": Tool(f"peg_{n}", f"insertion object {n}", _peg_tcp(n), _peg(n)) for n in OBJECTS},
    "lever": Tool("lever", "3 mm x 20 mm lever peg", (0.0, 0.0, ADAPTER_LENGTH + 0.080), _lever),
    "screwdriver": Tool("screwdriver", "push-to-start screwdriver", (0.0, 0.0, ADAPTER_LENGTH + 0.12),
                        _screwdriver),
    "wiper": Tool("wiper", "wiping tool with a compliant foam pad (15 mm radius tip)",
                  (0.0, 0.0, ADAPTER_LENGTH + 0.08 + 0.015), _wiper),
    "pusher": Tool("pusher", "Ø4 mm pin pusher, 80 mm", (0.0, 0.0, ADAPTER_LENGTH + 0.080), _pusher),
    "suction": Tool("suction", "suction cup Ø14 mm on a 70 mm stem (vacuum on while mounted)",
                    (0.0, 0.0, ADAPTER_LENGTH + SUCTION_LENGTH), _suction),
    "none": Tool("none", "bare flange adapter", (0.0, 0.0, ADAPTER_LENGTH), _none),
    "ring_gripper": Tool("ring_gripper", "gripper holding the copper sliding ring (A.4 §3.3)",
                         (0.0, 0.0, RING_TOP + RING.base_height), ring_builder()),
}


def tool_names() -> list[str]:
    return sorted(TOOLS)


def tcp_offset(tool: str) -> np.ndarray:
    return np.array(TOOLS[tool].tcp_offset)


# ---------------------------------------------------------------------------------------------
# tool faults: the part sits wrong in the gripper, or is the wrong/deformed part (issue 9)

#: bounds of a ToolFault, SI: displacement m, angles rad
GRASP_SHIFT_MAX = 0.010
GRASP_ANGLE_MAX = 0.20
BEND_MAX = 0.30
PART_KINDS = ("nominal", "deformed", "wrong")


@dataclass(frozen=True)
class ToolFault:
    """A fault of the grasped part (peg tools only), in the tool (flange) frame.

    Grasp offset (A.4 Fig. 4b): the part is shifted by (``dx``, ``dy``) m and turned by ``rx``,
    ``ry``, ``rz`` rad (XYZ Euler angles) about the point where it is held (its top centre). The
    TCP stays where the robot believes it is (the nominal part's tip). ``part``: ``deformed``
    bends the lower half of the part by ``bend`` rad about tool y at mid length; ``wrong`` grasps
    object ``wrong_object`` instead of the skill's."""

    dx: float = 0.0
    dy: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0
    part: str = "nominal"
    bend: float = 0.0
    wrong_object: str = ""

    def __post_init__(self):
        for k in ("dx", "dy"):
            v = getattr(self, k)
            if not (np.isfinite(v) and abs(v) <= GRASP_SHIFT_MAX):
                raise ValueError(f"grasp offset {k} must be within ±{GRASP_SHIFT_MAX} m, got {v}")
        for k in ("rx", "ry", "rz"):
            v = getattr(self, k)
            if not (np.isfinite(v) and abs(v) <= GRASP_ANGLE_MAX):
                raise ValueError(f"grasp angle {k} must be within ±{GRASP_ANGLE_MAX} rad, got {v}")
        if self.part not in PART_KINDS:
            raise ValueError(f"part must be one of {', '.join(PART_KINDS)}, got {self.part!r}")
        if self.part == "deformed" and not (np.isfinite(self.bend) and 0.01 <= abs(self.bend) <= BEND_MAX):
            raise ValueError(f"bend of a deformed part must be within 0.01..{BEND_MAX} rad in magnitude, "
                             f"got {self.bend}")
        if self.part != "deformed" and self.bend != 0.0:
            raise ValueError("bend is only for part='deformed'")
        if self.part == "wrong" and self.wrong_object not in OBJECTS:
            raise ValueError(f"wrong_object must be one of {', '.join(sorted(OBJECTS))}, got "
                             f"{self.wrong_object!r}")
        if self.part != "wrong" and self.wrong_object:
            raise ValueError("wrong_object is only for part='wrong'")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("dx", "dy", "rx", "ry", "rz", "part", "bend", "wrong_object")}


def _quat(R: np.ndarray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    return q.tolist()


def _euler(rx, ry, rz) -> np.ndarray:
    """Rotation of intrinsic XYZ Euler angles, rad."""
    return Rotation.from_euler("XYZ", [rx, ry, rz]).as_matrix()


def faulted_peg(tool: str, fault: ToolFault) -> Callable[[mujoco.MjsBody], None]:
    """Geom builder of peg tool ``tool`` (``peg_A`` …) with ``fault`` applied; for the
    ``ring_gripper`` the ring's grasp jitter (``dx``, ``dy``, ``rz``) and a bad part
    (``part="deformed"``: the +x lug bent outward by ``bend`` rad if ``bend`` > 0, the −x lug by
    |``bend``| if < 0; :func:`ring_builder`)."""
    if tool == "ring_gripper":
        if fault.part == "wrong" or fault.rx or fault.ry:
            raise ValueError("the ring gripper's faults are a grasp shift (dx, dy), a turn rz and a bad "
                             "(deformed) ring; not rx, ry or a wrong part")
        b = abs(fault.bend)
        return ring_builder(b, ((0,) if fault.bend > 0 else (1,)) if b else (), fault.dx, fault.dy, fault.rz)
    if not tool.startswith("peg_") or tool[4:] not in OBJECTS:
        raise ValueError(f"tool faults apply to peg tools only ({', '.join(f'peg_{n}' for n in OBJECTS)}), "
                         f"got {tool!r}")
    obj = OBJECTS[fault.wrong_object if fault.part == "wrong" else tool[4:]]
    z0 = ADAPTER_LENGTH
    R_g = _euler(fault.rx, fault.ry, fault.rz)
    top = np.array([fault.dx, fault.dy, z0])
    rgba = (0.85, 0.55, 0.15, 1)

    def seg(body, name, z_from, z_to, R_local=np.eye(3), pivot=np.zeros(3)):
        """One straight piece of the part from z_from to z_to below its top, turned by R_local
        about ``pivot`` (part frame), then placed by the grasp."""
        half = (z_to - z_from) / 2
        c_part = pivot + R_local @ (np.array([0, 0, z_from + half]) - pivot)
        pos = top + R_g @ c_part
        quat = _quat(R_g @ R_local)
        if obj.shape == "box" or obj.shape == "key":
            size = (obj.section[0] / 2, obj.section[1] / 2, half)
            gtype = mujoco.mjtGeom.mjGEOM_BOX
        else:
            size = (obj.section[0] / 2, half)
            gtype = mujoco.mjtGeom.mjGEOM_CYLINDER
        _geom(body, name, gtype, size, pos, 0.12 * (z_to - z_from) / obj.length, rgba, tight=True, quat=quat)

    def build(body):
        _adapter(body)
        L = obj.length
        if fault.part == "deformed":
            seg(body, "peg", 0.0, L / 2)
            seg(body, "peg_bent", L / 2, L, _euler(0.0, fault.bend, 0.0), np.array([0, 0, L / 2]))
        else:
            seg(body, "peg", 0.0, L)

    return build
