"""The flange camera: depth against a plane at a known distance, segmentation against geoms."""

import mujoco
import numpy as np

from core.cell.camera import CameraConfig
from core.cell.sim import SimOptions, Simulator
from core.ik import R_down, solve_ik
from models.panda import Q_HOME
from models.workcell import CAMERA_SITE, SceneConfig

PLATE_TOP = 0.10  # m, models.fixtures "plate"


def _sim_above_plate(height: float, cfg: CameraConfig) -> Simulator:
    sim = Simulator(SceneConfig(tool="none", fixtures=("plate",)), SimOptions(camera=cfg))
    sim.set_qpos(solve_ik(sim.robot, np.array([0.45, 0.0, PLATE_TOP + height]), R_down(), Q_HOME))
    return sim


def test_depth_of_a_plane_at_known_distance():
    cfg = CameraConfig(width=32, height=24, rate_hz=10.0)
    sim = _sim_above_plate(0.15, cfg)
    sim.run(20)  # one frame is captured at t=0 and cast over the next 8 ticks
    frame = sim.depth
    assert frame is not None and frame.depth.shape == (24, 24 * 32 // 24)
    cam_z = sim.data.site_xpos[sim.model.site(CAMERA_SITE).id][2]
    # z-depth of each ray = range × cos(angle to the optical axis) = camera height above plate
    z_depth = frame.depth * frame.ray_dirs_cam[..., 2]
    plate_px = frame.segmentation == sim.model.geom("plate").id
    assert plate_px.mean() > 0.9
    assert np.allclose(z_depth[plate_px], cam_z - PLATE_TOP, atol=2e-4)
    pts = frame.points_base()
    assert np.allclose(pts[plate_px[np.isfinite(frame.depth)]][:, 2], PLATE_TOP, atol=1e-6)


def test_segmentation_names_the_geoms_seen():
    cfg = CameraConfig(width=64, height=48, rate_hz=10.0, fov_y_deg=90.0)
    sim = _sim_above_plate(0.05, cfg)
    # from 5 cm with a 90° view, the plate edge is out of view: all plate
    sim.run(60)
    seg = sim.depth.segmentation
    ids = set(np.unique(seg).tolist())
    assert ids == {sim.model.geom("plate").id}
    # the robot and tool (groups 1-2) are never in the image
    robot_geoms = {i for i in range(sim.model.ngeom) if sim.model.geom_group[i] in (1, 2)}
    assert not ids & robot_geoms


def test_camera_rate_and_spread():
    cfg = CameraConfig(width=64, height=48, rate_hz=10.0)
    sim = _sim_above_plate(0.2, cfg)
    times = set()
    for _ in range(1000):
        sim.tick()
        if sim.depth is not None:
            times.add(round(sim.depth.t, 6))
    assert len(times) == 10  # 10 Hz over 1 s
    off = _sim_above_plate(0.2, CameraConfig(rate_hz=0))
    off.run(300)
    assert off.depth is None
