"""Immutable snapshots of the cell, published by the loop for the server, viser and the store."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np


@dataclass(frozen=True)
class LoopStats:
    mode: str
    ticks: int
    rtf: float  # real-time factor (sim time / wall time) over the last ≥ 0.5 s
    late_ticks: int  # ticks more than 1 ms behind schedule (realtime mode)
    tick_us: dict  # mean cost per tick phase, µs


@dataclass(frozen=True)
class Snapshot:
    """All in the base frame, SI units. ``quat_tcp`` is (w, x, y, z)."""

    t: float
    q: tuple
    dq: tuple
    tau: tuple
    tau_measured: tuple
    p_tcp: tuple
    quat_tcp: tuple
    v_tcp: tuple
    wrench_ext: tuple
    contacts: tuple  # ({"pos": (x,y,z), "force": N, "geoms": (a, b)}, ...)
    body_poses: dict  # body name -> (x, y, z, qw, qx, qy, qz), for the 3D view
    fixture_state: dict
    program: dict  # {"name", "run_id", "status", "info"}
    fault: dict | None  # {"reason", "t", "frozen"} while the robot is stopped
    scene: dict
    loop: LoopStats

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _t(a) -> tuple:
    return tuple(float(x) for x in a)


def contacts_of(m: mujoco.MjModel, d: mujoco.MjData, limit: int = 32) -> tuple:
    out = []
    f6 = np.zeros(6)
    for i in range(min(d.ncon, limit)):
        c = d.contact[i]
        mujoco.mj_contactForce(m, d, i, f6)
        out.append({"pos": _t(c.pos), "normal_force": float(f6[0]),
                    "geoms": (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom1) or str(c.geom1),
                              mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom2) or str(c.geom2))})
    return tuple(out)


def body_poses_of(m: mujoco.MjModel, d: mujoco.MjData) -> dict:
    return {m.body(i).name: _t(np.concatenate((d.xpos[i], d.xquat[i]))) for i in range(1, m.nbody)}
