"""The sensor model (core/cell/sensors.py): refused configurations, the ideal signal by name,
noise of the stated size, deterministic in step-N, and the depth camera's range noise/dropouts."""

import math

import numpy as np
import pytest

from core.cell.camera import CameraConfig
from core.cell.sensors import SensorConfig, SensorModel, describe_sensing, segment_labels
from core.cell.sim import SimOptions, Simulator
from core.ik import R_down, solve_ik
from core.robot_model import ModelMismatch
from models.panda import Q_HOME
from models.workcell import CAMERA_SITE, SceneConfig

PLATE_TOP = 0.10  # m, models.fixtures "plate"


@pytest.mark.parametrize("kw, name", [
    ({"ft_force_noise": -0.1}, "ft_force_noise"),
    ({"tau_noise": float("nan")}, "tau_noise"),
    ({"ft_rate_hz": 2000.0}, "ft_rate_hz"),
    ({"tau_rate_hz": 0.0}, "tau_rate_hz"),
    ({"depth_baseline": 0.0}, "depth_baseline"),
    ({"depth_grazing_deg": (80.0, 70.0)}, "depth_grazing_deg"),
    ({"seed": -1}, "seed"),
    ({"seg_boundary_px": 1.5}, "seg_boundary_px"),
    ({"seg_boundary_px": 6}, "seg_boundary_px"),
    ({"seg_boundary_flip": 1.2}, "seg_boundary_flip"),
    ({"seg_miss": -0.01}, "seg_miss"),
])
def test_out_of_range_configuration_is_refused_by_name(kw, name):
    with pytest.raises(ValueError, match=name) as e:
        SensorConfig(**kw)
    assert any(w in str(e.value) for w in ("within", ">", "≤", "≥"))


def _held(sensors: SensorConfig, n: int = 1000, tool="none"):
    sim = Simulator(SceneConfig(tool=tool), SimOptions(sensors=sensors, mismatch=ModelMismatch.none()))
    q_true, ft, q_meas = [], [], []
    for _ in range(n):
        obs = sim.tick()
        q_meas.append(obs.q.copy())
        ft.append(obs.wrench_ext.copy())
        q_true.append(sim.data.qpos[:7].copy())
    return sim, np.array(q_true), np.array(q_meas), np.array(ft)


def test_ideal_signals_are_exact_and_the_default_is_not():
    _, qt, qm, ft = _held(SensorConfig.ideal(), 200)
    assert np.array_equal(qt[:-1], qm[1:]) or np.abs(qt[:-1] - qm[1:]).max() == 0.0  # obs precedes the step
    assert np.abs(ft[50:, :3]).max() < 0.05  # at rest: the exact wrench is the tool's (removed) weight only
    sim, qt, qm, ft = _held(SensorConfig(), 1000)
    assert SimOptions().sensors == SensorConfig() and sim.sensors is not None  # on by default
    step = SensorConfig().q_resolution
    assert np.allclose(qm / step, np.round(qm / step), atol=1e-6)  # encoder steps
    f = ft[:, :3] - ft[:, :3].mean(axis=0)
    assert 0.04 < f.std() < 0.09  # white F/T noise of σ 0.0625 N (the bias walks slowly)


def test_noise_is_deterministic_in_step_n():
    a = _held(SensorConfig(), 300)[3]
    b = _held(SensorConfig(), 300)[3]
    c = _held(SensorConfig(seed=7), 300)[3]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_ft_bias_walks_like_a_random_walk():
    cfg = SensorConfig(ft_force_noise=0.0, ft_force_bias=0.0, ft_torque_bias=0.0)
    finals = []
    for seed in range(20):
        sm = SensorModel(cfg.with_seed(seed), 1e-3)
        for _ in range(4000):
            sm.sense(np.zeros(7), np.zeros(7), np.zeros(13))
        finals.append(sm.ft_bias[:3])
    spread = np.array(finals).std()
    expect = cfg.ft_force_walk * math.sqrt(4.0)  # σ after 4 s
    assert 0.6 * expect < spread < 1.5 * expect


def test_sample_and_hold_below_the_loop_rate():
    sm = SensorModel(SensorConfig(ft_rate_hz=250.0), 1e-3)
    out = [sm.sense(np.zeros(7), np.zeros(7), np.zeros(13))[14:20] for _ in range(12)]
    changes = sum(not np.array_equal(out[i], out[i - 1]) for i in range(1, 12))
    assert changes == 2  # new samples at ticks 4 and 8 only


def _plate_sim(height, sensors, tilt_deg=0.0):
    sim = Simulator(SceneConfig(tool="none", fixtures=("plate",)),
                    SimOptions(camera=CameraConfig(rate_hz=10.0), sensors=sensors))
    a = math.radians(tilt_deg)
    R = R_down() @ np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    sim.set_qpos(solve_ik(sim.robot, np.array([0.45, 0.0, PLATE_TOP + height]), R, Q_HOME))
    return sim


def test_depth_noise_grows_with_range_as_the_stereo_formula():
    """σ_z = z² · subpixel / (f · b) (D405 figures): measured on a plate at two heights."""
    cfg = SensorConfig()
    for h in (0.15, 0.45):
        sim = _plate_sim(h, cfg)
        sim.run(20)
        f = sim.depth
        cam_z = sim.data.site_xpos[sim.model.site(CAMERA_SITE).id][2]
        plate = (f.segmentation == sim.model.geom("plate").id) & np.isfinite(f.depth)
        z = (f.depth * f.ray_dirs_cam[..., 2])[plate]
        zt = cam_z - PLATE_TOP
        expect = zt ** 2 * cfg.depth_subpixel / (cfg.depth_focal_px * cfg.depth_baseline)
        assert abs(z.mean() - zt) < 3 * expect / math.sqrt(len(z)) + 1e-6
        assert 0.8 * expect < z.std() < 1.2 * expect, (h, z.std(), expect)


def test_depth_drops_out_near_and_at_grazing_angles():
    cfg = SensorConfig()
    near = _plate_sim(0.04, cfg)  # camera ≈ 5 cm above the plate: below the D405's 7 cm
    near.run(20)
    assert not np.isfinite(near.depth.depth).any()
    # from far above at a steep tilt, the image's far side sees the plate/table nearly edge on
    ideal = _plate_sim(0.1, SensorConfig.ideal(), tilt_deg=60.0)
    noisy = _plate_sim(0.1, cfg, tilt_deg=60.0)
    ideal.run(20)
    noisy.run(20)
    hit_ideal = np.isfinite(ideal.depth.depth)
    hit_noisy = np.isfinite(noisy.depth.depth)
    assert hit_ideal.mean() > 0.8  # the rest is sky beyond the 2 m range
    lost = hit_ideal & ~hit_noisy
    assert 0.01 < lost.mean() < 0.6  # some rays lost: the grazing ones
    # those are the ones that meet the surface at the steepest angle: the farthest
    assert np.median(ideal.depth.depth[lost]) > np.median(ideal.depth.depth[hit_noisy])


def test_joint_friction_is_on_by_default_and_set_by_environment(monkeypatch):
    from models.panda import JOINT_FRICTION_DEFAULT, JOINT_FRICTION_ENV, JOINT_FRICTION_IDENTIFIED

    monkeypatch.delenv(JOINT_FRICTION_ENV, raising=False)
    assert JOINT_FRICTION_DEFAULT > 0  # model mismatch on by default (models/CONTACT.md §8)
    assert np.allclose(ModelMismatch().joint_friction, JOINT_FRICTION_DEFAULT * JOINT_FRICTION_IDENTIFIED)
    sim = Simulator(SceneConfig(tool="none"))
    assert np.allclose(sim.model.dof_frictionloss[:7], JOINT_FRICTION_DEFAULT * JOINT_FRICTION_IDENTIFIED)
    assert "the default residual" in describe_sensing()
    monkeypatch.setenv(JOINT_FRICTION_ENV, "0.25")
    assert np.allclose(ModelMismatch().joint_friction, 0.25 * JOINT_FRICTION_IDENTIFIED)
    sim = Simulator(SceneConfig(tool="none"))
    assert np.allclose(sim.model.dof_frictionloss[:7], 0.25 * JOINT_FRICTION_IDENTIFIED)
    monkeypatch.setenv(JOINT_FRICTION_ENV, "0")
    assert ModelMismatch().joint_friction == (0.0,) * 7
    assert "frictionless" in describe_sensing()
    for bad in ("2", "-0.1", "lots"):
        monkeypatch.setenv(JOINT_FRICTION_ENV, bad)
        with pytest.raises(ValueError, match=JOINT_FRICTION_ENV):
            ModelMismatch()


def _squares() -> np.ndarray:
    """Two parts: a 30×30 square (label 1) with a 10×10 one (label 2) in front of it."""
    lab = np.zeros((60, 80), np.int8)
    lab[10:40, 10:40] = 1
    lab[20:30, 25:35] = 2
    return lab


def test_segmentation_is_exact_only_by_name_and_imperfect_by_default():
    lab = _squares()
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(segment_labels(lab, SensorConfig.ideal(), rng), lab)
    cfg = SensorConfig()
    ious, empty = {1: [], 2: []}, {1: 0, 2: 0}
    n = 2000
    for _ in range(n):
        out = segment_labels(lab, cfg, rng)
        for k in (1, 2):
            a, b = out == k, lab == k
            if not a.any():
                empty[k] += 1
                continue
            ious[k].append((a & b).sum() / (a | b).sum())
            # no pixel of a part further than 2 px (1 px grown + 1 px band) from its true mask
            from scipy import ndimage
            assert not (a & ~ndimage.binary_dilation(b, iterations=2)).any()
    for k in (1, 2):
        assert abs(empty[k] / n - cfg.seg_miss) < 0.01  # the stated miss probability
        v = np.array(ious[k])
        assert np.all(v < 1.0)  # a boundary is never kept exact
        assert 0.6 < np.median(v) < 0.99, np.median(v)
    # the small part suffers more from a 1 px boundary error than the large one
    assert np.median(ious[2]) < np.median(ious[1])


def test_segmentation_is_deterministic_in_its_generator():
    lab = _squares()
    a = segment_labels(lab, SensorConfig(), np.random.default_rng([3, 2, 1]))
    b = segment_labels(lab, SensorConfig(), np.random.default_rng([3, 2, 1]))
    c = segment_labels(lab, SensorConfig(), np.random.default_rng([4, 2, 1]))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_restart_makes_the_noise_independent_of_the_ticks_before():
    """SensorModel.restart(i): the same stream and bias after any number of earlier ticks."""
    cfg = SensorConfig().with_seed(11)
    q, dq, ft = np.zeros(7), np.zeros(7), np.zeros(13)
    outs = []
    for idle in (0, 1234):
        m = SensorModel(cfg, 0.001)
        for _ in range(idle):
            m.sense(q, dq, ft)
        m.restart(2)
        outs.append(np.array([m.sense(q, dq, ft) for _ in range(3000)]))
    np.testing.assert_array_equal(outs[0], outs[1])
    m = SensorModel(cfg, 0.001)
    m.restart(3)  # another run's place: other noise
    assert not np.allclose(np.array([m.sense(q, dq, ft) for _ in range(3000)]), outs[0])
