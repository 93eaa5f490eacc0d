"""Shared set-up for the control tests (no tests here): the real Simulator, the wiper over the
plate, MuJoCo's own contact forces as ground truth."""

from __future__ import annotations

import mujoco
import numpy as np

from core.cell.sim import Simulator
from core.ik import solve_ik
from models import panda
from models.workcell import SceneConfig

PLATE_TOP = 0.10  # m, base z of the plate's top face
PLATE_CENTRE = np.array([0.5, 0.0, PLATE_TOP])


def make_sim(fixtures=("plate",), tool="wiper") -> Simulator:
    return Simulator(SceneConfig(tool=tool, fixtures=fixtures))


def home_rotation(sim: Simulator) -> np.ndarray:
    """TCP orientation at Q_HOME: tool z pointing down."""
    return sim.robot.compute(panda.Q_HOME, np.zeros(7)).R_tcp.copy()


def place_tcp(sim: Simulator, p, R=None) -> np.ndarray:
    """Teleport the arm so the TCP is at ``p`` (m, base) with orientation R (default: home)."""
    R = home_rotation(sim) if R is None else R
    q = solve_ik(sim.robot, np.asarray(p, dtype=float), R, panda.Q_HOME)
    sim.set_qpos(q)
    return R


def contact_normal_force(sim: Simulator, geom: str = "plate") -> float:
    """Sum of the normal forces, N, of MuJoCo's contacts involving ``geom``."""
    m, d = sim.model, sim.data
    gid = m.geom(geom).id
    f6 = np.zeros(6)
    total = 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        if c.geom1 == gid or c.geom2 == gid:
            mujoco.mj_contactForce(m, d, i, f6)
            total += f6[0]
    return total


def remove_geom(sim: Simulator, geom: str = "plate") -> None:
    """Make a geom stop colliding (the surface "disappears")."""
    gid = sim.model.geom(geom).id
    sim.model.geom_contype[gid] = 0
    sim.model.geom_conaffinity[gid] = 0


def restore_geom(sim: Simulator, geom: str = "plate") -> None:
    gid = sim.model.geom(geom).id
    sim.model.geom_contype[gid] = 1
    sim.model.geom_conaffinity[gid] = 1


def window_means(x, w: int) -> np.ndarray:
    """Means of consecutive ``w``-sample windows (the last partial window dropped)."""
    x = np.asarray(x, dtype=float)
    n = len(x) // w * w
    return x[:n].reshape(-1, w, *x.shape[1:]).mean(axis=1)
