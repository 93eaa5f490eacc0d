"""Fixtures: every task scene compiles and steps; holes have the sizes parts.py promises; the
pose helpers point at the real geometry; the screw, lid and wiping surface behave as documented.

Frames: base frame = MuJoCo world, z up, table top z = 0; metres, newtons, radians.
The robot is "teleported" by solving IK for the tool centre point and then held by a soft
joint PD with gravity compensation, so the fixture (not a controller) is under test.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pytest

from models import SceneConfig, build_workcell
from models import fixtures as fx
from models.parts import OBJECTS
from models.workcell import TASK_SCENES

ALL = ("peg_board", "lid", "screw", "wiping_surface", "plate")
GROUP0 = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # rays see fixture geoms only


def _ray(m, d, start, direction) -> float:
    gid = np.zeros(1, np.int32)
    return mujoco.mj_ray(m, d, np.asarray(start, float), np.asarray(direction, float), GROUP0, 1, -1, gid)


def _ik(m, d, p_goal, R_goal, iters=100) -> float:
    """Damped least squares on the 7 arm joints so the ``tcp`` site reaches (p_goal, R_goal)."""
    sid = m.site("tcp").id
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    quat, err_r = np.zeros(4), np.zeros(3)
    err = np.inf
    for _ in range(iters):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R = d.site_xmat[sid].reshape(3, 3)
        mujoco.mju_mat2Quat(quat, (R_goal @ R.T).ravel())
        mujoco.mju_quat2Vel(err_r, quat, 1.0)
        e = np.concatenate([p_goal - d.site_xpos[sid], err_r])
        err = float(np.linalg.norm(e))
        if err < 1e-10:
            break
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        J = np.vstack([jp, jr])[:, :7]
        d.qpos[:7] += J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
    return err


class _Cell:
    """A compiled scene with its fixture runtimes, the arm held by a soft joint PD."""

    def __init__(self, config: SceneConfig):
        self.m = build_workcell(config)
        self.d = mujoco.MjData(self.m)
        self.rt = {f: fx.FIXTURES[f].bind(self.m) for f in config.fixtures}
        mujoco.mj_resetDataKeyframe(self.m, self.d, self.m.key("home").id)
        self.q_hold = self.d.qpos[:7].copy()
        self.tool = self.m.body("tool").id
        self.step_times: list[float] = []

    def teleport(self, p, R):
        assert _ik(self.m, self.d, p, R) < 1e-6, "IK did not reach the target"
        self.q_hold = self.d.qpos[:7].copy()
        mujoco.mj_forward(self.m, self.d)

    def step(self, n=1, push=0.0, kp=60.0, kd=10.0):
        """n ticks; ``push`` N along base -z on the tool (an external hand, not the controller)."""
        m, d = self.m, self.d
        for _ in range(n):
            d.ctrl[:7] = d.qfrc_bias[:7] + kp * (self.q_hold - d.qpos[:7]) - kd * d.qvel[:7]
            d.xfrc_applied[self.tool, 2] = -push
            for r in self.rt.values():
                r.pre_step(d)
            t = time.perf_counter()
            mujoco.mj_step(m, d)
            self.step_times.append(time.perf_counter() - t)

    def state(self) -> dict[str, float]:
        out = {}
        for r in self.rt.values():
            out.update(r.state(self.d))
        return out


# ---------------------------------------------------------------------------------------------
# every scene


@pytest.mark.parametrize("task", sorted(TASK_SCENES))
def test_task_scene_compiles_and_steps(task):
    cfg = SceneConfig.for_task(task)
    cell = _Cell(cfg)
    m = cell.m
    cell.step(300)
    assert np.all(np.isfinite(cell.d.qpos)) and np.all(np.isfinite(cell.d.qvel))
    assert np.max(np.abs(cell.d.qvel)) < 0.5, "a scene at rest must stay at rest"
    for f in cfg.fixtures:
        body_ids = {i for i in range(m.nbody) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) and
                    _root_fixture_body(m, i, f)}
        groups = {int(m.geom_group[g]) for g in range(m.ngeom) if m.geom_bodyid[g] in body_ids}
        assert groups == {0}, f"{f}: fixture geoms must be in group 0, found {groups}"
    # fixture joints and actuators come after the arm's
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(7)] == [
        f"panda_joint{i}" for i in range(1, 8)]
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(7)] == [
        f"motor{i}" for i in range(1, 8)]


def _root_fixture_body(m, body_id, fixture) -> bool:
    """Is body_id the fixture's top body or below it? (Fixture top bodies hang off the world.)"""
    tops = {"peg_board": ("peg_board",), "lid": ("lid_housing",), "screw": ("screw_block",),
            "wiping_surface": ("wiping_surface",), "plate": ("plate",),
            "hca": ("vise", "hca", "tool_rack"),  # the device in its vise, and the tool rack beside it
            "ring_pallet": ("ring_pallet",)}
    top = {m.body(name).id for name in tops[fixture]}
    while body_id > 0:
        if body_id in top:
            return True
        body_id = int(m.body_parentid[body_id])
    return False


def test_full_cell_compiles_and_steps():
    cell = _Cell(SceneConfig(tool="none", fixtures=ALL))
    cell.step(300)
    assert np.all(np.isfinite(cell.d.qpos))
    s = cell.state()
    assert abs(s["lid_angle"]) < 1e-3 and abs(s["screw_rise"]) < 1e-4


# ---------------------------------------------------------------------------------------------
# peg board


@pytest.fixture(scope="module")
def board():
    m = build_workcell(SceneConfig(tool="none", fixtures=("peg_board",)))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


@pytest.mark.parametrize("obj", "ABCD")
def test_hole_inner_size_is_object_plus_two_clearances(board, obj):
    m, d = board
    o = OBJECTS[obj]
    want_x = o.section[0] + 2 * o.sim_clearance
    want_y = o.section[1] + 2 * o.sim_clearance
    p, _ = fx.hole_pose(obj)
    for depth in (0.002, fx.HOLE_DEPTH / 2, fx.HOLE_DEPTH - 0.002):
        c = p - [0, 0, depth]
        across_x = _ray(m, d, c, [1, 0, 0]) + _ray(m, d, c, [-1, 0, 0])
        across_y = _ray(m, d, c, [0, 1, 0]) + _ray(m, d, c, [0, -1, 0])
        assert across_x == pytest.approx(want_x, abs=1e-9)
        assert across_y == pytest.approx(want_y, abs=1e-9)
    assert _ray(m, d, p + [0, 0, 0.1], [0, 0, -1]) == pytest.approx(0.1 + fx.HOLE_DEPTH, abs=1e-9)


def test_round_holes_are_round_enough(board):
    """Between ring faces the polygon is wider; at 28 boxes at most r(1/cos(π/28) - 1)."""
    m, d = board
    assert 24 <= fx.RING_BOXES <= 32 and fx.RING_BOXES % 4 == 0  # SPEC §6; faces on ±x, ±y
    for obj in "BC":
        p, _ = fx.hole_pose(obj)
        c = p - [0, 0, 0.02]
        r_in = (OBJECTS[obj].section[0] + 2 * OBJECTS[obj].sim_clearance) / 2
        for ang in np.linspace(0, 2 * np.pi, 57):
            r = _ray(m, d, c, [math.cos(ang), math.sin(ang), 0])
            assert r_in - 1e-9 <= r <= r_in / math.cos(math.pi / fx.RING_BOXES) + 1e-9


def test_key_slot_has_the_ridge_groove_on_base_minus_y(board):
    m, d = board
    o = OBJECTS["D"]
    w, t, c = o.section[0], o.section[1], o.sim_clearance
    p, _ = fx.hole_pose("D")
    at_groove = p + [w / 4, 0, -0.02]
    assert _ray(m, d, at_groove, [0, -1, 0]) == pytest.approx(t / 2 + 0.002 + c, abs=1e-9)
    assert _ray(m, d, at_groove, [0, 1, 0]) == pytest.approx(t / 2 + c, abs=1e-9)
    away = p + [-w / 4, 0, -0.02]
    assert _ray(m, d, away, [0, -1, 0]) == pytest.approx(t / 2 + c, abs=1e-9)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.03, -0.02)])
def test_hole_pose_points_at_the_hole(offset):
    m = build_workcell(SceneConfig(tool="none", fixtures=("peg_board",), fixture_offsets={"peg_board": offset}))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for obj in "ABCD":
        p, R = fx.hole_pose(obj, offset)
        np.testing.assert_allclose(p, d.site_xpos[m.site(f"hole_{obj}_entrance").id], atol=1e-12)
        np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]))
        # straight down the axis: open to the floor; 5 mm beyond the hole's edge: the board top
        assert _ray(m, d, p + [0, 0, 0.1], [0, 0, -1]) == pytest.approx(0.1 + fx.HOLE_DEPTH, abs=1e-9)
        beside = fx.hole_size(obj)[1] / 2 + 0.005
        assert _ray(m, d, p + [0, beside, 0.1], [0, 0, -1]) == pytest.approx(0.1, abs=1e-9)
        assert _ray(m, d, p + [0.03, 0, 0.1], [0, 0, -1]) == pytest.approx(0.1, abs=1e-9)


def test_free_peg_c_enters_its_hole_and_a_fat_one_does_not():
    """A free 0.2 kg cylinder pressed down with 10 N (SPEC §6's setting) slides into hole C to
    the floor and, tipped, tilts by the play the walls allow (c/L to 2c/L); 0.2 mm fatter it
    stays out."""
    o = OBJECTS["C"]
    results = {}
    for extra in (0.0, 2e-4):
        spec = mujoco.MjSpec()
        spec.option.timestep = 0.001
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.noslip_iterations = 10
        fx.FIXTURES["peg_board"].build(spec, np.zeros(2))
        p, _ = fx.hole_pose("C")
        body = spec.worldbody.add_body(name="peg", pos=list(p + [0, 0, o.length / 2 + 0.0005]))
        body.add_freejoint()
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[o.section[0] / 2 + extra, o.length / 2, 0],
                          mass=0.2)
        g.solref, g.solimp = list(fx.contact.TIGHT_FIT.solref), list(fx.contact.TIGHT_FIT.solimp)
        g.friction = [fx.contact.TOOL_FRICTION, 0.005, 0.0001]
        m = spec.compile()
        d = mujoco.MjData(m)
        peg = m.body("peg").id
        d.xfrc_applied[peg, :] = [0, 0, -10.0, 0, 0, 0]
        for _ in range(800):
            mujoco.mj_step(m, d)
        bottom = float(d.xpos[peg][2] - o.length / 2)
        d.xfrc_applied[peg, 4] = 0.2  # then a 0.2 N·m tipping torque: the walls limit the tilt
        for _ in range(400):
            mujoco.mj_step(m, d)
        results[extra] = (bottom, math.acos(min(1.0, d.xmat[peg].reshape(3, 3)[2, 2])))
    bottom, tilt = results[0.0]
    print(f"peg C in hole C: tilt {tilt * 1e3:.2f} mrad, fat peg bottom {results[2e-4][0]:.4f} m")
    assert bottom == pytest.approx(p[2] - fx.HOLE_DEPTH, abs=1e-5)
    # 45 mm engaged: tipping about a bottom edge that stays centred (floor friction) the top
    # meets the wall after c; with the bottom slid to the far wall after 2c
    c_over_l = o.sim_clearance / fx.HOLE_DEPTH
    assert 0.9 * c_over_l < tilt < 2.2 * c_over_l
    assert results[2e-4][0] > p[2] - 1e-4, "a peg wider than the hole must not get in"


def test_peg_c_resting_in_hole_step_cost():
    """The insertion_C scene with the peg 30 mm down hole C, pushed with 10 N: still at the
    target, and a step costs well under the 1 ms period (the measured figure is printed)."""
    cell = _Cell(SceneConfig.for_task("insertion_C"))
    p, R = fx.hole_pose("C")
    cell.teleport(p - [0, 0, 0.03], R)
    cell.step(1000, push=10.0, kp=400.0, kd=20.0)
    tcp = cell.d.site_xpos[cell.m.site("tcp").id]
    assert np.linalg.norm(tcp[:2] - p[:2]) < OBJECTS["C"].sim_clearance + 1e-5
    cost = float(np.median(cell.step_times[500:]))
    print(f"insertion_C, peg 30 mm in hole C: mj_step median {cost * 1e6:.0f} us")
    assert cost < 1e-3


# ---------------------------------------------------------------------------------------------
# screw


@pytest.mark.parametrize("push,turns", [(6.0, False), (25.0, True)])
def test_screw_turns_only_while_pushed_above_trigger(push, turns):
    cell = _Cell(SceneConfig.for_task("unscrewing"))
    p, R = fx.screw_pose()
    cell.teleport(p, R)  # bit face on the head top
    for k in range(1500):  # ramp the push in over 0.3 s, then hold it
        cell.step(push=push * min(1.0, k / 300))
    s = cell.state()
    if turns:
        assert s["screw_rise"] > 0.003
        assert s["screw_turns"] == pytest.approx(s["screw_rise"] / fx.SCREW_PITCH, rel=0.02)
    else:
        assert s["screw_push"] == pytest.approx(push, rel=0.1)  # the bit did press on the head
        assert s["screw_rise"] < 1e-4 and abs(s["screw_turns"]) < 0.01


def test_screw_comes_out_by_its_full_travel_and_stops():
    """A 1 kg pusher carrying a bit like the screwdriver's (geom ``driver_bit``) on a vertical
    slide keeps 20 N on the head: after 20 turns the screw is out by 25 mm and stays there."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    fx.FIXTURES["screw"].build(spec, np.zeros(2))
    p, _ = fx.screw_pose()
    pusher = spec.worldbody.add_body(name="pusher", pos=list(p + [0, 0, 0.01]))
    pusher.add_joint(name="pusher_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    pusher.add_geom(name="driver_bit", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.0025, 0.01, 0], mass=1.0)
    m = spec.compile()
    d = mujoco.MjData(m)
    rt = fx.FIXTURES["screw"].bind(m)
    dof = m.joint("pusher_z").dofadr[0]
    lost = 0
    for k in range(3000):
        d.qfrc_applied[dof] = 9.81 - 20.0 * min(1.0, k / 300)  # weight compensated, 20 N push
        rt.pre_step(d)
        mujoco.mj_step(m, d)
        lost += k > 500 and rt.push_force(d) < fx.RELEASE_FORCE
    s = rt.state(d)
    assert s["screw_rise"] == pytest.approx(fx.SCREW_TRAVEL, abs=1e-4)
    assert s["screw_turns"] == pytest.approx(fx.SCREW_TRAVEL / fx.SCREW_PITCH, abs=0.01)
    assert lost == 0, "the bit must stay on the turning head"
    with pytest.raises(ValueError):
        fx.screw_pose((0.1, 0.2, 0.3))


# ---------------------------------------------------------------------------------------------
# lid


@pytest.mark.parametrize("torque,opens", [(0.12, False), (0.22, True)])
def test_lid_latch_holds_below_threshold_and_opens_above(torque, opens):
    cell = _Cell(SceneConfig.for_task("levering"))
    lid = cell.m.body("lid").id
    cell.d.xfrc_applied[lid, 3:] = [0.0, -torque, 0.0]  # about -y: the opening direction
    top = 0.0
    for _ in range(800):
        cell.step()
        cell.d.xfrc_applied[lid, 3:] = [0.0, -torque, 0.0]
        top = max(top, cell.state()["lid_angle"])
    if opens:
        assert cell.state()["lid_angle"] > fx.LID_OPEN_ANGLE
    else:
        assert top < fx.LATCH_ANGLE and cell.state()["lid_latched"] == 1.0


def test_lever_pose_is_on_the_tail_across_the_sweep():
    m = build_workcell(SceneConfig.for_task("levering"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    p, R, _ = fx.lever_pose()
    for s in (-0.049, 0.0, 0.049):  # A.3's ±40 mm sweep along tool y, plus half the blade
        at = p + s * R[:, 1]
        assert _ray(m, d, at + [0, 0, 0.1], [0, 0, -1]) == pytest.approx(0.1, abs=1e-9)
    # and the push point really is on the lid's tail, not on the housing
    gid = np.zeros(1, np.int32)
    mujoco.mj_ray(m, d, p + [0, 0, 0.1], np.array([0, 0, -1.0]), GROUP0, 1, -1, gid)
    assert m.geom(gid[0]).name == "lid_tail"


def test_lever_tip_pushing_the_tail_opens_the_lid():
    """The lever tool at lever_pose, moved along the levering direction by 15 mm (IK, 2 s)."""
    cell = _Cell(SceneConfig.for_task("levering"))
    p, R, u = fx.lever_pose()
    np.testing.assert_allclose(u, [0, 0, -1])
    cell.teleport(p - 0.002 * u, R)
    shadow = mujoco.MjData(cell.m)
    for k in range(100):
        shadow.qpos[:] = cell.d.qpos
        shadow.qpos[:7] = cell.q_hold
        _ik(cell.m, shadow, p + 0.015 * u * min(1.0, k / 80), R, iters=10)
        cell.q_hold = shadow.qpos[:7].copy()
        cell.step(20, kp=300.0, kd=20.0)
    assert cell.state()["lid_angle"] > fx.LID_OPEN_ANGLE


# ---------------------------------------------------------------------------------------------
# wiping surface


def test_surface_height_matches_formula_and_ray_casts():
    m = build_workcell(SceneConfig.for_task("wiping"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    x0, y0, _ = fx.SURFACE_ORIGIN
    for xl in (0.01, 0.13, 0.25):
        for yl in np.linspace(0.003, 0.507, 23):
            z_formula = 0.02 * math.sin(math.pi / 0.19 * yl + 0.44) + 0.02
            assert fx.surface_height(x0 + xl, y0 + yl) == pytest.approx(z_formula, abs=1e-12)
            z_ray = 1.0 - _ray(m, d, [x0 + xl, y0 + yl, 1.0], [0, 0, -1])
            assert z_ray == pytest.approx(z_formula, abs=5e-6)


def test_surface_normal_and_wipe_start():
    x0, y0, _ = fx.SURFACE_ORIGIN
    x, y, h = x0 + 0.1, y0 + 0.3, 1e-6
    n = fx.surface_normal(x, y)
    slope = (fx.surface_height(x, y + h) - fx.surface_height(x, y - h)) / (2 * h)
    np.testing.assert_allclose(n, np.array([0, -slope, 1]) / math.hypot(1, slope), atol=1e-8)
    p, R = fx.wipe_start_pose()
    assert p[2] == pytest.approx(fx.surface_height(p[0], p[1]), abs=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], -fx.surface_normal(p[0], p[1]), atol=1e-12)
    with pytest.raises(ValueError):
        fx.surface_height(x0 - 0.01, y0 + 0.1)
    with pytest.raises(ValueError):
        fx.surface_height(x0 + 0.1, y0 + 0.52)


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match="unknown insertion object"):
        fx.hole_pose("E")
    with pytest.raises(ValueError, match="offset_xy"):
        fx.hole_pose("A", (0.0, float("nan")))
    with pytest.raises(ValueError, match="offset_xy"):
        fx.lever_pose((0.1,))
