"""Flange depth + segmentation camera by ray casting (``mj_multiRay``).

A frame is captured from a frozen copy of the scene (its own MjData, positions copied at the
capture tick) and its rays are cast in chunks over the following ticks, so no single tick pays
for a whole image (64×48 ≈ 1.5-2.3 ms at once) and the image is still one instant:
deterministic in step-N and fast mode. The frame is published when its last chunk is done,
``chunks`` ticks after capture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from core.observation import DepthFrame
from models.workcell import CAMERA_SITE

#: geom groups the camera sees: 0 (fixtures, table) and 3 (markers); robot (1) and tool (2) not
CAMERA_GEOMGROUP = np.array([1, 0, 0, 1, 0, 0], dtype=np.uint8)


@dataclass(frozen=True)
class CameraConfig:
    width: int = 64
    height: int = 48
    rate_hz: float = 10.0  # 0 switches the camera off
    fov_y_deg: float = 45.0
    max_range: float = 2.0  # m
    #: a frame's rays are cast in this many chunks, one per tick. mj_multiRay has a fixed cost
    #: per call (64×48 on the peg board: 1.5 ms in one call, 4.3 ms in 50 calls), so few large
    #: chunks: 8 keeps each well under a tick (≤ 0.3 ms) at the default resolution.
    chunks: int = 8

    def __post_init__(self):
        if not (4 <= self.width <= 640 and 4 <= self.height <= 480):
            raise ValueError(f"camera resolution must be within 4..640 x 4..480, got {self.width}x{self.height}")
        if not 0.0 <= self.rate_hz <= 100.0:
            raise ValueError(f"camera rate_hz must be within [0, 100], got {self.rate_hz}")
        if not 1.0 <= self.fov_y_deg <= 150.0:
            raise ValueError(f"camera fov_y_deg must be within [1, 150], got {self.fov_y_deg}")
        if not 1 <= self.chunks <= 100:
            raise ValueError(f"camera chunks must be within 1..100, got {self.chunks}")
        if self.rate_hz > 0 and self.chunks * 1e-3 > 1.0 / self.rate_hz:
            raise ValueError(f"{self.chunks} chunks (one per 1 ms tick) do not fit in a frame period "
                             f"of {1e3 / self.rate_hz:.1f} ms")


def ray_directions(cfg: CameraConfig) -> np.ndarray:
    """(H, W, 3) unit rays in the camera frame: x right, y down, z the optical axis."""
    f = (cfg.height / 2) / math.tan(math.radians(cfg.fov_y_deg) / 2)
    u = (np.arange(cfg.width) + 0.5 - cfg.width / 2) / f
    v = (np.arange(cfg.height) + 0.5 - cfg.height / 2) / f
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


class RayCamera:
    """Owns the camera's frozen MjData; ``tick(m, d, t)`` does at most one chunk of rays."""

    def __init__(self, m: mujoco.MjModel, cfg: CameraConfig):
        self.cfg = cfg
        self.site = m.site(CAMERA_SITE).id
        self.rays_cam = ray_directions(cfg)
        self.n = cfg.width * cfg.height
        self.enabled = cfg.rate_hz > 0
        self.period = 1.0 / cfg.rate_hz if self.enabled else math.inf
        self.chunk = math.ceil(self.n / cfg.chunks)
        self._d = mujoco.MjData(m)
        self._next_t = 0.0
        self._pos = np.zeros(3)
        self._R = np.eye(3)
        self._vec = np.zeros((self.n, 3))
        self._dist = np.full(self.n, -1.0)
        self._geom = np.full(self.n, -1, dtype=np.int32)
        self._cursor = -1  # -1: no frame in progress
        self._t_frame = 0.0
        self.latest: DepthFrame | None = None

    def tick(self, m: mujoco.MjModel, d: mujoco.MjData, t: float) -> bool:
        """Advance the camera by one tick; True when a new frame was published."""
        if not self.enabled:
            return False
        if self._cursor < 0:
            if t + 1e-9 < self._next_t:
                return False
            self._capture(m, d, t)
            return False
        lo, hi = self._cursor, min(self._cursor + self.chunk, self.n)
        mujoco.mj_multiRay(m, self._d, self._pos, self._vec[lo:hi].reshape(-1), CAMERA_GEOMGROUP, True, -1,
                           self._geom[lo:hi], self._dist[lo:hi], None, hi - lo, self.cfg.max_range)
        self._cursor = hi
        if hi < self.n:
            return False
        self._publish()
        return True

    def _capture(self, m, d, t):
        self._d.qpos[:] = d.qpos
        mujoco.mj_kinematics(m, self._d)
        self._pos = self._d.site_xpos[self.site].copy()
        self._R = self._d.site_xmat[self.site].reshape(3, 3).copy()
        self._vec = np.ascontiguousarray(self.rays_cam.reshape(-1, 3) @ self._R.T)
        self._t_frame = t
        self._next_t = max(self._next_t + self.period, t)
        self._cursor = 0

    def _publish(self):
        h, w = self.cfg.height, self.cfg.width
        dist = self._dist.reshape(h, w).copy()
        seg = self._geom.reshape(h, w).copy()
        dist[seg < 0] = np.inf
        self.latest = DepthFrame(t=self._t_frame, depth=dist, segmentation=seg, pos_base=self._pos,
                                 R_base=self._R, ray_dirs_cam=self.rays_cam)
        self._cursor = -1
