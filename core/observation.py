"""What the 1 kHz loop hands to controllers and skills each tick."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from core.robot_model import Dynamics


@dataclass(frozen=True, slots=True)
class DepthFrame:
    """One flange-camera image. ``depth`` in m along each ray (inf: no hit), ``segmentation`` the
    MuJoCo geom id hit (-1: none). ``pos_base``/``R_base`` is the camera pose when it was taken;
    ``ray_dirs_cam`` (H, W, 3) the unit ray directions in the camera frame (z = optical axis)."""

    t: float
    depth: np.ndarray
    segmentation: np.ndarray
    pos_base: np.ndarray
    R_base: np.ndarray
    ray_dirs_cam: np.ndarray

    def points_base(self) -> np.ndarray:
        """(N, 3) point cloud of the hits, base frame, m."""
        ok = np.isfinite(self.depth)
        rays = self.ray_dirs_cam[ok] * self.depth[ok][:, None]
        return rays @ self.R_base.T + self.pos_base


@dataclass(slots=True)  # read-only by convention: a frozen dataclass's __init__ costs 1 µs more per tick
class Observation:
    """State at the start of a tick. Base-frame vectors, SI units. Treat as read-only: it is
    shared by the program, the guard, the telemetry and the snapshots.

    Everything but ``fixture_state`` is what the robot senses (core.cell.sensors: noise, bias,
    encoder steps) and its controllers' model computes from that (``dyn``, core.robot_model).
    ``wrench_ext`` is the wrench the environment exerts on the tool, at the TCP, base axes
    [f (N); m (Nm)], from the wrist F/T sensor with the tool's weight (as the model believes it)
    removed; the tool's inertial forces are not removed. ``depth`` is the latest frame of the
    camera stream the running program asked for (None without one).
    ``fixture_state`` holds ground-truth readouts of the fixtures (e.g. ``lid_angle`` rad,
    ``screw_rise`` m) for the dashboard and for judging outcomes only: no skill, estimator or
    controller reads it (tests/test_skills_constrained.py checks their sources).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    #: (14,) [q; q̇], of which ``q`` and ``dq`` are views (the null-space term reads it whole)
    q_dq: np.ndarray
    tau_measured: np.ndarray
    wrench_ext: np.ndarray
    dyn: Dynamics
    fixture_state: Mapping[str, float] = field(default_factory=dict)
    depth: DepthFrame | None = None
