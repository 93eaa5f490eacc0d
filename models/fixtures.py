"""Fixtures on the table, built into the world with MjSpec.

Frames: every position is in the robot base frame (= MuJoCo world), z up, table top at z = 0,
metres. Each fixture has a nominal reference point ``origin``; the scene may move it by an
(dx, dy) offset (the fault-injection hook of ``SceneConfig``). The pose helpers below
(``hole_pose``, ``lever_pose``, ``screw_pose``, ``wipe_start_pose``) take the same offset, so a
skill can be told where the fixture really is, or where it was believed to be.

Rules every fixture keeps: geoms in group 0 (the flange depth camera sees groups 0 and 3);
fixture joints and actuators are compiled after the arm's 7, and only ``pre_step`` writes
them; contact and material numbers come from ``models.contact`` and are explained in
``models/CONTACT.md``.

Orientations returned by the pose helpers are TCP orientations: the columns of ``R`` are the
tool axes in the base frame, tool z pointing into the work (down), tool x along base x, so a
flange pointing straight down has ``R = diag(1, -1, -1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from models import contact
from models.parts import OBJECTS, RING

GROUP_FIXTURE = 0
#: TCP orientation "flange pointing down": tool x = base x, tool z = base -z.
R_DOWN = np.diag([1.0, -1.0, -1.0])
_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
_ELL = mujoco.mjtGeom.mjGEOM_ELLIPSOID


class FixtureRuntime:
    """A fixture bound to a compiled model: ground-truth readouts and per-tick fixture behaviour
    (e.g. the push-to-start screwdriver turning the screw). The default does nothing."""

    def state(self, d: mujoco.MjData) -> dict[str, float]:
        return {}

    def pre_step(self, d: mujoco.MjData) -> None:
        pass


@dataclass(frozen=True)
class Fixture:
    name: str
    description: str
    #: nominal position of the fixture's reference point in the base frame, m
    origin: tuple[float, float, float]
    builder: Callable[[mujoco.MjSpec, np.ndarray], None]
    binder: Callable[[mujoco.MjModel], FixtureRuntime] = lambda m: FixtureRuntime()

    def build(self, spec: mujoco.MjSpec, offset_xy: np.ndarray) -> None:
        self.builder(spec, np.array(self.origin) + np.array([offset_xy[0], offset_xy[1], 0.0]))

    def bind(self, m: mujoco.MjModel) -> FixtureRuntime:
        return self.binder(m)


# ---------------------------------------------------------------------------------------------
# helpers


def _offset(offset_xy) -> np.ndarray:
    """(dx, dy) as a 3-vector, m; rejects anything that is not two finite numbers."""
    off = np.asarray(offset_xy, dtype=float).reshape(-1)
    if off.shape != (2,) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset_xy must be two finite numbers (dx, dy) in m, got {offset_xy!r}")
    return np.array([off[0], off[1], 0.0])


def _box(body: mujoco.MjsBody, name: str, lo, hi, rgba, params=contact.DEFAULT, mass=None,
         friction=contact.FIXTURE_FRICTION) -> mujoco.MjsGeom:
    """Axis-aligned box spanning corner ``lo`` to corner ``hi`` in the body frame, m."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi <= lo):
        raise ValueError(f"box {name!r}: empty extent {lo} .. {hi}")
    g = body.add_geom(name=name, type=_BOX, size=list((hi - lo) / 2), pos=list((hi + lo) / 2),
                      rgba=list(rgba), group=GROUP_FIXTURE)
    _material(g, params, friction)
    if mass is not None:
        g.mass = mass
    return g


def _material(g: mujoco.MjsGeom, params: contact.ContactParams, friction: float) -> None:
    g.friction = [friction, 0.005, 0.0001]
    g.solref = list(params.solref)
    g.solimp = list(params.solimp)
    g.margin = 0.0  # SPEC §6: margin inflates the geometry in MuJoCo 4


def _rect_fill(half: float, holes: list[tuple[float, float, float, float]]):
    """Cover the square [-half, half]^2 minus the union of rectangles ``holes`` (x0, x1, y0, y1)
    with few axis-aligned rectangles: cut on every hole edge, keep the grid cells outside all
    holes, merge runs along x and stack equal runs along y. Exact, so the hole walls sit
    precisely where the holes say."""
    xs = sorted({-half, half, *(v for h in holes for v in h[:2])})
    ys = sorted({-half, half, *(v for h in holes for v in h[2:])})
    out = []
    for y0, y1 in zip(ys, ys[1:]):
        run = None
        for x0, x1 in zip(xs, xs[1:]):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            solid = not any(h[0] < cx < h[1] and h[2] < cy < h[3] for h in holes)
            if solid:
                run = (run[0], x1) if run else (x0, x1)
            elif run:
                out.append((run[0], run[1], y0, y1))
                run = None
        if run:
            out.append((run[0], run[1], y0, y1))
    merged: list[tuple[float, float, float, float]] = []  # stack rows with equal x spans
    for r in out:
        prev = next((k for k, q in enumerate(merged) if q[:2] == r[:2] and q[3] == r[2]), None)
        if prev is None:
            merged.append(r)
        else:
            q = merged[prev]
            merged[prev] = (q[0], q[1], q[2], r[3])
    return merged


# ---------------------------------------------------------------------------------------------
# peg board (A.1 Fig. 1 objects A-D)

#: Depth of every hole from the board top to the hole floor, m. A's 60 mm peg bottoms out with
#: 15 mm still outside; B/C (50 mm) bottom out 5 mm before the tool adapter reaches the board;
#: D's key bow reaches the board top after 25 mm of its 37 mm blade (the bow stops it first).
HOLE_DEPTH = 0.045
BOARD_FLOOR = 0.005  # m, floor plate under the holes
BOARD_TOP = BOARD_FLOOR + HOLE_DEPTH  # m above the table
CELL_HALF = 0.05  # m, each hole sits in a 100 mm square cell of the board
RING_BOXES = 28  # SPEC §6: 24-32 boxes per round hole; divisible by 4 so faces meet ±x, ±y
RING_WALL = 0.012  # m, radial thickness of the ring (enough for the corner filler, see below)
#: Hole centres relative to the board origin (board centre at table level), m.
HOLE_CENTRES = {"A": (-0.05, -0.05), "B": (0.05, -0.05), "C": (-0.05, 0.05), "D": (0.05, 0.05)}
BOARD_ORIGIN = (0.50, 0.05, 0.0)


def hole_size(obj: str) -> tuple[float, float]:
    """Inner size of the hole for ``obj`` (object size + 2 sim_clearance), m: (x, y) side
    lengths for A, (diameter, diameter) for B/C, the blade slot (width, thickness) for D."""
    o = _object(obj)
    c = o.sim_clearance
    return (o.section[0] + 2 * c, o.section[1] + 2 * c)


def _object(obj: str):
    if obj not in OBJECTS:
        raise ValueError(f"unknown insertion object {obj!r}; known: {', '.join(sorted(OBJECTS))}")
    return OBJECTS[obj]


def hole_pose(obj: str, offset_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Entrance of the hole for ``obj``: (pos, R) in the base frame.

    ``pos`` (m) is the hole's centre on the board's top surface; ``R`` is the TCP orientation
    with which the peg tool fits the hole (tool z down the hole axis, tool x along the object's
    first section side; for D the ridge, on the tool's +y face, meets the groove on base -y).
    ``offset_xy`` is the board's (dx, dy) offset from its nominal place, m."""
    _object(obj)
    cx, cy = HOLE_CENTRES[obj]
    pos = np.array(BOARD_ORIGIN) + _offset(offset_xy) + np.array([cx, cy, BOARD_TOP])
    return pos, R_DOWN.copy()


def _key_slot(obj) -> list[tuple[float, float, float, float]]:
    """Slot rectangles of the key D in board-cell coordinates. The peg (models/tools._peg) has
    its ridge (2 x 2 mm) on its +y face at x = +w/4; R_DOWN maps tool +y to base -y."""
    w, t = obj.section
    c = obj.sim_clearance
    blade = (-w / 2 - c, w / 2 + c, -t / 2 - c, t / 2 + c)
    groove = (w / 4 - 0.001 - c, w / 4 + 0.001 + c, -t / 2 - 0.002 - c, -t / 2)
    return [blade, groove]


def _ring(body, name, centre, r_in, z0, z1, rgba):
    """Round hole as a ring of RING_BOXES boxes whose inner faces are tangent to radius r_in,
    plus a square frame that fills the cell around the ring (both overlap, which is fine:
    geoms of one body never collide with each other)."""
    n = RING_BOXES
    r_out = r_in + RING_WALL
    half_t = r_out * math.tan(math.pi / n)  # tangential half length: outer corners meet
    hz = (z1 - z0) / 2
    for i in range(n):
        phi = 2 * math.pi * i / n
        rc = r_in + RING_WALL / 2
        g = body.add_geom(name=f"{name}_ring{i}", type=_BOX, size=[RING_WALL / 2, half_t, hz],
                          pos=[centre[0] + rc * math.cos(phi), centre[1] + rc * math.sin(phi), z0 + hz],
                          quat=[math.cos(phi / 2), 0, 0, math.sin(phi / 2)], rgba=list(rgba),
                          group=GROUP_FIXTURE)
        _material(g, contact.TIGHT_FIT, contact.FIXTURE_FRICTION)
    # The frame's inner square must lie outside the hole (a >= r_in) and inside the ring's
    # outer polygon (a*sqrt(2) <= r_out*cos(pi/n)); RING_WALL is chosen so both hold.
    a_max = r_out * math.cos(math.pi / n) / math.sqrt(2)
    if a_max <= r_in:
        raise ValueError(f"{name}: RING_WALL too thin for a {2 * r_in * 1e3:.1f} mm hole")
    a = (r_in + a_max) / 2
    for k, (x0, x1, y0, y1) in enumerate(_rect_fill(CELL_HALF, [(-a, a, -a, a)])):
        _box(body, f"{name}_frame{k}", (centre[0] + x0, centre[1] + y0, z0),
             (centre[0] + x1, centre[1] + y1, z1), rgba, contact.TIGHT_FIT)


def _peg_board(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    body = spec.worldbody.add_body(name="peg_board", pos=list(pos))
    rgba = (0.55, 0.6, 0.65, 1)
    n_cells = 2
    half_board = CELL_HALF * n_cells
    _box(body, "peg_board_floor", (-half_board, -half_board, 0), (half_board, half_board, BOARD_FLOOR),
         rgba, contact.TIGHT_FIT)
    z0, z1 = BOARD_FLOOR, BOARD_TOP
    for name, (cx, cy) in HOLE_CENTRES.items():
        obj = OBJECTS[name]
        tag = f"hole_{name}"
        if obj.shape == "cylinder":
            _ring(body, tag, (cx, cy), hole_size(name)[0] / 2, z0, z1, rgba)
            continue
        if obj.shape == "box":
            hx, hy = (s / 2 for s in hole_size(name))
            holes = [(-hx, hx, -hy, hy)]
        else:
            holes = _key_slot(obj)
        for k, (x0, x1, y0, y1) in enumerate(_rect_fill(CELL_HALF, holes)):
            _box(body, f"{tag}_wall{k}", (cx + x0, cy + y0, z0), (cx + x1, cy + y1, z1), rgba,
                 contact.TIGHT_FIT)
    for name, (cx, cy) in HOLE_CENTRES.items():  # markers for viewers and tests, not collided
        body.add_site(name=f"hole_{name}_entrance", pos=[cx, cy, z1], size=[0.002] * 3, group=4)


# ---------------------------------------------------------------------------------------------
# plate


def _plate(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    body = spec.worldbody.add_body(name="plate", pos=list(pos))
    g = body.add_geom(name="plate", type=_BOX, size=[0.15, 0.15, 0.01], pos=[0, 0, -0.01],
                      rgba=[0.4, 0.45, 0.5, 1], group=GROUP_FIXTURE)
    g.friction = [contact.FIXTURE_FRICTION, 0.005, 0.0001]


# ---------------------------------------------------------------------------------------------
# lid with a latch, for levering (A.3 §III-A)
#
# A tool held flange-down that only translates cannot pry a lid up with contact normal forces
# (a vertical blade face pushes only horizontally), so the lid is a seesaw: it turns on a hinge
# along base y, its lid plate reaches away from the robot (+x) and a lever tail reaches towards
# it (-x) into a slot 8 mm below the housing top. The lever tip pushes the tail down; the lid
# plate rises. A detent latch holds it shut up to LATCH_TORQUE.

LID_ORIGIN = (0.42, 0.33, 0.0)  # housing centre at table level, m (clear of board and surface)
LID_HINGE = (-0.005, 0.0, 0.040)  # hinge axis point relative to the origin, m; axis along base y
LID_LENGTH = 0.060  # m, hinge to the lid plate's far edge
LID_HALF_WIDTH = 0.050  # m, along the hinge axis
TAIL_LENGTH = 0.040  # m, hinge to the tail's front edge
TAIL_DROP = 0.008  # m, tail top below the housing top: the slot the lever tip enters
LEVER_ARM = 0.022  # m, nominal push point on the tail, measured from the hinge along -x;
#: short enough that the tail (which swings back as it drops) is still under it at LID_MAX_ANGLE
LATCH_TORQUE = 0.15  # N·m the latch holds before it lets go (≈ 7.4 N at LEVER_ARM with gravity)
LATCH_ANGLE = 0.01  # rad: the detent spring is LATCH_TORQUE/LATCH_ANGLE stiff up to this angle
LID_MAX_ANGLE = 0.70  # rad, the tail's front edge reaches the slot floor
LID_OPEN_ANGLE = 0.35  # rad: levering has succeeded once lid_angle passes this
_LID_MASS, _TAIL_MASS = 0.06, 0.03  # kg, aluminium-plastic lid and tail


def _lid(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    house = spec.worldbody.add_body(name="lid_housing", pos=list(pos))
    grey = (0.35, 0.37, 0.4, 1)
    hx, hy, top = 0.057, 0.057, LID_HINGE[2]
    floor = 0.003  # slot floor, m
    xh = LID_HINGE[0]
    slot_hy = LID_HALF_WIDTH + 0.002
    _box(house, "lid_housing_floor", (-hx, -hy, 0), (hx, hy, floor), grey)
    _box(house, "lid_housing_rear", (xh, -hy, floor), (hx, hy, top), grey)
    _box(house, "lid_housing_front", (-hx, -hy, floor), (-0.047, hy, top), grey)
    _box(house, "lid_housing_left", (-0.047, slot_hy, floor), (xh, hy, top), grey)
    _box(house, "lid_housing_right", (-0.047, -hy, floor), (xh, -slot_hy, top), grey)

    lid = house.add_body(name="lid", pos=list(LID_HINGE))
    # axis -y: a positive angle lifts the lid plate (+x side) and lowers the tail
    j = lid.add_joint(name="lid_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0],
                      range=[0.0, LID_MAX_ANGLE], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    # N·m·s/rad: ≈0.6 of critical for the detent, so a suddenly applied torque below
    # LATCH_TORQUE does not overshoot past LATCH_ANGLE and pop the latch
    j.damping = [0.06, 0.0, 0.0]
    j.solref_limit = [0.005, 1.0]  # a firm stop at 0 (closed) and LID_MAX_ANGLE
    j.stiffness = [0.02, 0.0, 0.0]  # N·m/rad: weak return spring of the lid
    j.armature = 5e-5  # kg·m², keeps the stiff detent well inside 1 ms stability
    blue = (0.2, 0.35, 0.65, 1)
    _box(lid, "lid_plate", (0, -LID_HALF_WIDTH, 0), (LID_LENGTH, LID_HALF_WIDTH, 0.005), blue,
         mass=_LID_MASS)
    _box(lid, "lid_tail", (-TAIL_LENGTH, -LID_HALF_WIDTH, -TAIL_DROP - 0.005),
         (0, LID_HALF_WIDTH, -TAIL_DROP), blue, mass=_TAIL_MASS)
    _box(lid, "lid_web", (-0.003, -LID_HALF_WIDTH, -TAIL_DROP - 0.005), (0.0, LID_HALF_WIDTH, 0.005),
         blue, mass=0.005)
    # the hinge and the closed stop are the joint's; housing contacts would only add chatter
    spec.add_exclude(bodyname1="lid_housing", bodyname2="lid")


def lever_pose(offset_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the lever tip starts: (pos, R, direction) in the base frame.

    ``pos`` (m): the push point on the lid's tail, LEVER_ARM in front of the hinge, on the
    tail's top surface (the slot floor the tip meets); ``R``: TCP orientation, blade's 20 mm
    side along the hinge axis; ``direction``: unit vector the tip pushes along to lever the lid
    open (base -z). Pushing with F at LEVER_ARM gives F·LEVER_ARM N·m on the hinge. The tail
    is 100 mm wide along the hinge axis (tool y for R): A.3's sweep B sin(2πωt), B = 0.04 m,
    along tool y keeps the 20 mm blade on the tail."""
    p = np.array(LID_ORIGIN) + _offset(offset_xy) + np.array(LID_HINGE)
    p += np.array([-LEVER_ARM, 0.0, -TAIL_DROP])
    return p, R_DOWN.copy(), np.array([0.0, 0.0, -1.0])


class _LidRuntime(FixtureRuntime):
    def __init__(self, m: mujoco.MjModel):
        j = m.joint("lid_hinge")
        self._q, self._v = int(j.qposadr[0]), int(j.dofadr[0])

    def state(self, d):
        a = float(d.qpos[self._q])
        return {"lid_angle": a, "lid_latched": float(a < LATCH_ANGLE)}

    def pre_step(self, d):
        # detent: a stiff spring until LATCH_ANGLE, then it lets go (the catch has slipped)
        a = float(d.qpos[self._q])
        d.qfrc_applied[self._v] = -LATCH_TORQUE * a / LATCH_ANGLE if a < LATCH_ANGLE else 0.0


LID = Fixture("lid", f"hinged lid with a {LATCH_TORQUE} N·m latch, levered open by pushing its tail "
              f"down; open past {LID_OPEN_ANGLE} rad", LID_ORIGIN, _lid, _LidRuntime)


# ---------------------------------------------------------------------------------------------
# screw for a push-to-start screwdriver (A.3 §III-B)
#
# The screw is an M8x25 (A.3) with its real coarse pitch 1.25 mm: 20 turns rise it 25 mm. It
# has a hinge (turn) and a slide (rise), each held by a position servo on one commanded angle
# θ: turn = θ, rise = pitch/2π · θ. The thread is self-locking: an axial push only meets the
# slide servo's SCREW_AXIAL_STIFFNESS (50 µm at 20 N). While the screwdriver's bit pushes the
# head along the screw axis with more than TRIGGER_FORCE, θ advances at DRIVER_SPEED (the
# driver turning); below RELEASE_FORCE it stops. Why not a joint equality rise = c·turn:
# MuJoCo sizes that constraint's softness with the sum of both joints' inverse weights, not
# c², so the light hinge made it a 500 N/m spring (40 mm of sink at 20 N, measured).

SCREW_ORIGIN = (0.42, -0.33, 0.0)  # block centre at table level, m
SCREW_BLOCK_TOP = 0.030  # m, aluminium block the screw is threaded into
SCREW_PITCH = 1.25e-3  # m per turn (M8 coarse)
SCREW_TRAVEL = 0.025  # m, fully unscrewed
SCREW_HEAD = (0.0065, 0.008)  # m, head radius and height (M8 socket head Ø13)
SCREW_HEAD_DOME = 0.0005  # m, the head's top is a flat dome this high (see _screw)
TRIGGER_FORCE = 10.0  # N axial push that starts the driver
RELEASE_FORCE = 8.0  # N: below this it stops (hysteresis, as a clutch has; no chatter at 10 N)
SCREW_AXIAL_ARMATURE = 2.0  # kg, see _screw
SCREW_AXIAL_STIFFNESS = 4.0e5  # N/m, the thread's axial hold (slide servo gain)
DRIVER_SPEED = 2 * math.pi * 10.0  # rad/s (600 rpm): 12.5 mm/s rise, 2 s for the full 25 mm
DRIVER_SPINUP = 0.1  # s from standstill to DRIVER_SPEED (and back), as a small motor does


def _screw(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    block = spec.worldbody.add_body(name="screw_block", pos=list(pos))
    _box(block, "screw_block", (-0.03, -0.03, 0), (0.03, 0.03, SCREW_BLOCK_TOP), (0.7, 0.72, 0.75, 1))
    screw = block.add_body(name="screw", pos=[0, 0, SCREW_BLOCK_TOP])
    rise = screw.add_joint(name="screw_rise", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                           range=[0.0, SCREW_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    # 2 kg of axial armature lets the stiff thread servo run stably at 1 ms (ω·dt ≈ 0.45)
    rise.armature = SCREW_AXIAL_ARMATURE
    turn = screw.add_joint(name="screw_turn", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    turn.armature = 1e-4  # kg·m²: the light screw's servo needs some inertia at 1 ms
    r, h = SCREW_HEAD
    t = SCREW_HEAD_DOME
    head = screw.add_geom(name="screw_head", type=_CYL, size=[r, (h - t) / 2, 0], pos=[0, 0, (h - t) / 2],
                          rgba=[0.25, 0.25, 0.28, 1], group=GROUP_FIXTURE, mass=0.008)
    # The head's top face is a flat ellipsoid (semi-axes r, r, t) standing t proud of the
    # cylinder. Bit face on a cylinder's flat face went through MuJoCo 4.0.1's multi-point
    # convex collider, which now and then reported, for one step, a 5.8 mm penetration with a
    # sideways normal (a ≈ 700 N kick): at the full 20 N push 5 of 21 unscrewing trials hit the
    # 40 N force limit that way (measured; disabling multiccd also cured it), none with this
    # smooth top, which meets the bit at one point. With the bit's axis within its 2.5 mm radius
    # of the screw axis the apex is under the bit face and the normal is exactly axial; further
    # out the dome's slope (< 0.1 up to 5 mm off-axis) pushes the bit gently outwards.
    top = screw.add_geom(name="screw_head_top", type=_ELL, size=[r, r, t], pos=[0, 0, h - t],
                         rgba=[0.25, 0.25, 0.28, 1], group=GROUP_FIXTURE, mass=0.0)
    for g in (head, top):
        _material(g, contact.DEFAULT, contact.FIXTURE_FRICTION)
        # A real bit turns with the screw; ours is welded to the tool, so the head spins under
        # it. With friction that spin made the bit bounce (contact lost on 44 % of ticks at
        # 20 N, measured); the head wins the contact (priority) and makes it frictionless.
        g.priority = 1
        g.condim = 1
    # a stripe across the head top, so the turning is visible (no collisions; it stands
    # 0.1 mm proud, which the depth camera may see)
    screw.add_geom(name="screw_mark", type=_BOX, size=[r * 0.9, 0.0008, 0.0003], pos=[0, 0, h - 0.0002],
                   rgba=[0.9, 0.6, 0.1, 1], group=GROUP_FIXTURE, contype=0, conaffinity=0, mass=0.0)
    screw.add_geom(name="screw_shank", type=_CYL, size=[0.004, 0.0125, 0], pos=[0, 0, -0.0125],
                   rgba=[0.6, 0.6, 0.6, 1], group=GROUP_FIXTURE, contype=0, conaffinity=0, mass=0.004)
    # The thread as two servos on one commanded angle (see the section comment for why not a
    # joint equality): the hinge follows the angle, the slide follows pitch/2π times it.
    turn_act = spec.add_actuator(name="screw_driver", target="screw_turn", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    turn_act.set_to_position(kp=1.0, kv=0.03)  # N·m/rad, N·m·s/rad: visual turning, light load
    lift = spec.add_actuator(name="screw_thread", target="screw_rise", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    lift.set_to_position(kp=SCREW_AXIAL_STIFFNESS, kv=1500.0)  # N/m, N·s/m: ≈0.8 of critical
    spec.add_exclude(bodyname1="screw_block", bodyname2="screw")  # the thread is the equality


def screw_pose(offset_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Centre of the screw head's top face before unscrewing, and the TCP orientation that puts
    the bit on the screw axis (tool z down the axis): (pos m, R) in the base frame."""
    p = np.array(SCREW_ORIGIN) + _offset(offset_xy) + np.array([0.0, 0.0, SCREW_BLOCK_TOP + SCREW_HEAD[1]])
    return p, R_DOWN.copy()


class _ScrewRuntime(FixtureRuntime):
    def __init__(self, m: mujoco.MjModel):
        self._m = m
        self._rise = int(m.joint("screw_rise").qposadr[0])
        self._turn = int(m.joint("screw_turn").qposadr[0])
        self._act = m.actuator("screw_driver").id
        self._lift = m.actuator("screw_thread").id
        self._head = (m.geom("screw_head").id, m.geom("screw_head_top").id)
        bit = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "driver_bit")
        self._bit = bit  # -1 when the scene has no screwdriver: then it never triggers
        self._dt = float(m.opt.timestep)
        self._target = None
        self._speed = 0.0  # rad/s, the driver's current speed
        self._t_last = -1.0
        self.triggered = False
        self._f6 = np.zeros(6)

    def push_force(self, d: mujoco.MjData) -> float:
        """Axial force (N) the bit presses on the head, from the last step's contacts."""
        if self._bit < 0 or d.ncon == 0:
            return 0.0
        g = d.contact.geom[: d.ncon]
        head = np.isin(g, self._head)
        hits = np.nonzero(((g[:, 0] == self._bit) & head[:, 1]) | (head[:, 0] & (g[:, 1] == self._bit)))[0]
        total = 0.0
        for i in hits:
            mujoco.mj_contactForce(self._m, d, int(i), self._f6)
            normal = d.contact.frame[i, :3]  # contact frame x = contact normal
            total += abs(self._f6[0] * normal[2])  # its share along the screw axis (base z)
        return total

    def pre_step(self, d):
        if self._target is None or d.time <= self._t_last:  # first tick or the data was reset
            self._target = float(d.qpos[self._turn])
            self.triggered = False
            self._speed = 0.0
        self._t_last = float(d.time)
        f = self.push_force(d)
        self.triggered = f > (RELEASE_FORCE if self.triggered else TRIGGER_FORCE)
        full = 2 * math.pi * SCREW_TRAVEL / SCREW_PITCH
        # the motor spins up and down over DRIVER_SPINUP instead of jumping to speed: a speed
        # step would kick the pushing tool off the head and make the trigger chatter
        dv = DRIVER_SPEED * self._dt / DRIVER_SPINUP
        self._speed = min(self._speed + dv, DRIVER_SPEED) if self.triggered else max(self._speed - dv, 0.0)
        self._target = min(self._target + self._speed * self._dt, full)
        d.ctrl[self._act] = self._target
        d.ctrl[self._lift] = self._target * SCREW_PITCH / (2 * math.pi)

    def state(self, d):
        return {"screw_rise": float(d.qpos[self._rise]),
                "screw_turns": float(d.qpos[self._turn]) / (2 * math.pi),
                "screw_push": self.push_force(d),
                "screw_triggered": float(self.triggered),
                "screw_speed": self._speed / (2 * math.pi)}  # turns/s


SCREW = Fixture("screw", f"M8x25 screw, {SCREW_PITCH * 1e3} mm pitch, rises {SCREW_TRAVEL * 1e3:.0f} mm "
                f"while the screwdriver bit pushes it with > {TRIGGER_FORCE:.0f} N", SCREW_ORIGIN, _screw,
                _ScrewRuntime)


# ---------------------------------------------------------------------------------------------
# curved wiping surface (A.2 §IV)
#
# Surface frame: origin at the surface's corner of least x and y on the table, axes parallel
# to the base frame; the surface covers x_l in [0, 0.26], y_l in [0, 0.51] and its height above
# the table is h(y_l) = 0.02 sin(π/0.19 · y_l + 0.44) + 0.02 m. It is a height field (one
# triangle strip per 1 mm of y, exact in x since h does not depend on x).

SURFACE_ORIGIN = (0.32, -0.255, 0.0)  # corner (x_l, y_l) = (0, 0) in the base frame, m
SURFACE_SIZE = (0.26, 0.51)  # m along x_l, y_l
SURFACE_ROWS = 511  # samples along y_l: 1 mm spacing, linear interpolation error < 1 µm
_A, _K, _PHI, _H0 = 0.02, math.pi / 0.19, 0.44, 0.02


def _h(y_l):
    return _A * np.sin(_K * y_l + _PHI) + _H0


def _local(x, y, offset_xy):
    x_l = np.asarray(x, float) - SURFACE_ORIGIN[0] - _offset(offset_xy)[0]
    y_l = np.asarray(y, float) - SURFACE_ORIGIN[1] - _offset(offset_xy)[1]
    tol = 1e-9
    if np.any(~np.isfinite(x_l)) or np.any(~np.isfinite(y_l)) or np.any(x_l < -tol) or np.any(
            x_l > SURFACE_SIZE[0] + tol) or np.any(y_l < -tol) or np.any(y_l > SURFACE_SIZE[1] + tol):
        raise ValueError(f"point ({x}, {y}) is not over the wiping surface: x in "
                         f"[{SURFACE_ORIGIN[0] + _offset(offset_xy)[0]:.3f}, +{SURFACE_SIZE[0]}], y in "
                         f"[{SURFACE_ORIGIN[1] + _offset(offset_xy)[1]:.3f}, +{SURFACE_SIZE[1]}] m")
    return x_l, y_l


def surface_height(x, y, offset_xy=(0.0, 0.0)):
    """Height z (m, base frame) of the wiping surface over base point (x, y); arrays broadcast."""
    _, y_l = _local(x, y, offset_xy)
    z = _h(y_l)
    return float(z) if np.ndim(z) == 0 else z


def surface_normal(x, y, offset_xy=(0.0, 0.0)) -> np.ndarray:
    """Unit outward normal of the wiping surface at base point (x, y), base frame."""
    _, y_l = _local(x, y, offset_xy)
    if np.ndim(y_l):
        raise ValueError("surface_normal takes one point (scalars x, y)")
    n = np.array([0.0, -_A * _K * math.cos(_K * float(y_l) + _PHI), 1.0])
    return n / np.linalg.norm(n)


def wipe_start_pose(offset_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Start of the A.2 wiping policy: (pos, R) in the base frame. ``pos`` is on the surface at
    x_l = 0.13 (mid width), y_l = 0.165: the policy's drift 0.04(cos 2t - 1) - 0.005 t spans
    0.18 m over 20 s along tool y, which is base -y for R_DOWN, so the path ends near
    y_l = 0.345 and stays on the surface. ``R``: tool z along the inward normal, tool x = base x."""
    o = np.array(SURFACE_ORIGIN) + _offset(offset_xy)
    x, y = o[0] + 0.13, o[1] + 0.165
    n = surface_normal(x, y, offset_xy)
    z_t = -n
    x_t = np.array([1.0, 0.0, 0.0])  # normal has no x part, so this is already orthogonal
    y_t = np.cross(z_t, x_t)
    return np.array([x, y, surface_height(x, y, offset_xy)]), np.column_stack([x_t, y_t, z_t])


def _wiping_surface(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    sx, sy = SURFACE_SIZE
    y_l = np.linspace(0.0, sy, SURFACE_ROWS)
    h = _h(y_l)
    lo, hi = float(h.min()), float(h.max())
    # MuJoCo rescales height-field data to [0, 1]; placing the geom at the sampled minimum
    # with elevation (max - min) reproduces the sampled heights exactly.
    data = np.repeat(((h - lo) / (hi - lo))[:, None], 2, axis=1)  # rows along y, 2 columns in x
    spec.add_hfield(name="wiping_surface", size=[sx / 2, sy / 2, hi - lo, 0.01], nrow=SURFACE_ROWS,
                    ncol=2, userdata=data.ravel().tolist())
    body = spec.worldbody.add_body(name="wiping_surface", pos=list(pos))
    g = body.add_geom(name="wiping_surface", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="wiping_surface",
                      pos=[sx / 2, sy / 2, lo], rgba=[0.75, 0.7, 0.55, 1], group=GROUP_FIXTURE)
    _material(g, contact.DEFAULT, contact.WIPING_FRICTION)
    g.priority = 1  # its friction, not the max with the tool's, decides the pair


WIPING_SURFACE = Fixture("wiping_surface", "curved surface of A.2 §IV, 0.26 x 0.51 m, "
                         "h(y) = 0.02 sin(π/0.19·y + 0.44) + 0.02 m", SURFACE_ORIGIN, _wiping_surface)

# ---------------------------------------------------------------------------------------------
# the copper sliding ring's pallet (A.4 §3.3, Fig. 5: "inserting copper sliding rings into metal
# pallets ... a multiple peg-in-hole problem"): a steel block with a round seat for the ring base
# and two lug holes beside it, four screw heads on its top (the "mold" and "screws" of A.4 Fig. 8)

PALLET_ORIGIN = (0.47, 0.0, 0.0)  # m, centre of the pallet's bottom; in the cell camera's view
PALLET_HALF = 0.035  # m, the pallet is 70 × 70 mm
PALLET_BASE = 0.004  # m, solid plate under the lug holes
PALLET_LUG = 0.010  # m, the layer the lug holes go through
PALLET_TOP = PALLET_BASE + PALLET_LUG + RING.seat_depth  # m above the table (20 mm)
SEAT_WALL = 0.0065  # m, radial wall of the seat's box ring (its frame's square must fit inside it)
PALLET_SCREWS = ((0.026, 0.026), (-0.026, 0.026), (0.026, -0.026), (-0.026, -0.026))


def lug_holes() -> list[tuple[float, float, float, float]]:
    """The two lug holes (x0, x1, y0, y1) relative to the seat's centre, m."""
    r, c = RING, RING.clearance
    lo, hi = r.ear_radius - c, r.ear_radius + r.ear_thickness + c
    w = r.ear_width / 2 + c
    return [(lo, hi, -w, w), (-hi, -lo, -w, w)]


def ring_seat_pose(offset_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Entrance of the ring's seat: (pos, R) in the base frame; ``pos`` the seat's centre on the
    pallet top, ``R`` the TCP orientation with which the ring fits (lugs along base x)."""
    return np.array(PALLET_ORIGIN) + _offset(offset_xy) + np.array([0.0, 0.0, PALLET_TOP]), R_DOWN.copy()


def _ring_pallet(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    body = spec.worldbody.add_body(name="ring_pallet", pos=list(pos))
    steel = (0.5, 0.52, 0.56, 1)
    h = PALLET_HALF
    _box(body, "ring_mold_base", (-h, -h, 0), (h, h, PALLET_BASE), steel, contact.TIGHT_FIT)
    holes = lug_holes()
    z0, z1 = PALLET_BASE, PALLET_BASE + PALLET_LUG
    for k, (x0, x1, y0, y1) in enumerate(_rect_fill(h, holes)):
        _box(body, f"ring_mold_lug{k}", (x0, y0, z0), (x1, y1, z1), steel, contact.TIGHT_FIT)
    # the seat: a ring of boxes tangent to the seat's radius, and a frame around it (as _ring)
    n = RING_BOXES
    r_in = RING.base_radius + RING.clearance
    r_out = r_in + SEAT_WALL
    half_t = r_out * math.tan(math.pi / n)
    hz = RING.seat_depth / 2
    for i in range(n):
        phi = 2 * math.pi * i / n
        rc = r_in + SEAT_WALL / 2
        g = body.add_geom(name=f"ring_mold_seat{i}", type=_BOX, size=[SEAT_WALL / 2, half_t, hz],
                          pos=[rc * math.cos(phi), rc * math.sin(phi), z1 + hz],
                          quat=[math.cos(phi / 2), 0, 0, math.sin(phi / 2)], rgba=list(steel), group=GROUP_FIXTURE)
        _material(g, contact.TIGHT_FIT, contact.FIXTURE_FRICTION)
    a_max = r_out * math.cos(math.pi / n) / math.sqrt(2)
    if a_max <= r_in:
        raise ValueError("SEAT_WALL too thin for the ring's seat")
    a = (r_in + a_max) / 2
    if r_out / math.cos(math.pi / n) >= RING.ear_radius - RING.clearance:
        raise ValueError("the seat's wall reaches into the lug holes")
    for k, (x0, x1, y0, y1) in enumerate(_rect_fill(h, [(-a, a, -a, a)] + holes)):
        _box(body, f"ring_mold_top{k}", (x0, y0, z1), (x1, y1, PALLET_TOP), steel, contact.TIGHT_FIT)
    for k, (sx, sy) in enumerate(PALLET_SCREWS):  # socket-head screws holding the pallet (M5: Ø8.5)
        g = body.add_geom(name=f"ring_screw{k}", type=_CYL, size=[0.00425, 0.0025, 0],
                          pos=[sx, sy, PALLET_TOP + 0.0025], rgba=[0.2, 0.2, 0.22, 1], group=GROUP_FIXTURE)
        _material(g, contact.DEFAULT, contact.FIXTURE_FRICTION)
    body.add_site(name="ring_seat_entrance", pos=[0, 0, PALLET_TOP], size=[0.002] * 3, group=4)


RING_PALLET = Fixture("ring_pallet", "steel pallet for the copper sliding ring (A.4 §3.3): a round seat "
                      f"{RING.seat_depth * 1e3:.0f} mm deep and two lug holes, "
                      f"{RING.clearance * 1e3:.1f} mm clearance per side, top at z={PALLET_TOP:.3f} m",
                      PALLET_ORIGIN, _ring_pallet)


FIXTURES: dict[str, Fixture] = {
    "plate": Fixture("plate", "flat 30x30 cm plate, top at z=0.10 m", (0.5, 0.0, 0.10), _plate),
    "peg_board": Fixture("peg_board", "board with holes for objects A-D (A.1 Fig. 1), top at "
                         f"z={BOARD_TOP:.3f} m, holes {HOLE_DEPTH * 1e3:.0f} mm deep", BOARD_ORIGIN,
                         _peg_board),
    "lid": LID,
    "screw": SCREW,
    "wiping_surface": WIPING_SURFACE,
    "ring_pallet": RING_PALLET,
}

__all__ = ["FIXTURES", "Fixture", "FixtureRuntime", "hole_pose", "hole_size", "lever_pose", "ring_seat_pose",
           "screw_pose", "surface_height", "surface_normal", "wipe_start_pose"]
