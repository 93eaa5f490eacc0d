"""Surface normal and curvature from a depth point cloud (A.2 §III-B, eq. 14–16). What the UFIC
makes of them — the contact alignment monitor (eq. 17–18) and the orientation aligned to the
normal (eq. 23–27) — lives with the controller, in core.control.shaping and core.control.pose.

The paper segments the cloud by region growing over point normals and runs PCA per segment;
here the segment is the patch in front of the tool: the points within ``radius`` of the optical
axis (a cylinder around it), which is the segment the tool is heading for. PCA of that patch gives the normal
(eigenvector of the smallest eigenvalue) and l_s = |λ₃ / tr Σ| (0 for a plane, up to 1/3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.observation import DepthFrame

Z_AXIS = np.array([0.0, 0.0, 1.0])  # eq. 14: the camera's optical axis, camera frame


@dataclass(frozen=True)
class SurfaceEstimate:
    """``normal_cam`` unit normal in the camera frame, oriented along the viewing direction (into
    the surface, like the tool z axis that should align with it); ``normal_base`` the same in the
    base frame (eq. 22); ``theta`` rad (eq. 15); ``curvature`` l_s (eq. 16); ``n_points`` used."""

    normal_cam: np.ndarray
    normal_base: np.ndarray
    theta: float
    curvature: float
    centroid_base: np.ndarray
    n_points: int


def pca_normal(points: np.ndarray, view_dir: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """(normal, l_s, centroid) of an (N, 3) cloud; the normal is flipped to have n·view_dir ≥ 0."""
    if len(points) < 3:
        raise ValueError(f"PCA needs at least 3 points, got {len(points)}")
    c = points.mean(axis=0)
    cov = (points - c).T @ (points - c) / len(points)  # Σ (3×3)
    lam, vec = np.linalg.eigh(cov)  # ascending: λ₃ (smallest) first
    n = vec[:, 0]
    if n @ view_dir < 0:
        n = -n
    tr = float(np.trace(cov))
    l_s = abs(lam[0] / tr) if tr > 0 else 0.0  # eq. 16
    return n, float(l_s), c


def estimate_surface(frame: DepthFrame, radius: float = 0.03, min_points: int = 20) -> SurfaceEstimate | None:
    """Normal and curvature of the patch within ``radius`` (m) of the optical axis.

    Returns None when the camera sees too little (fewer than ``min_points`` hits in the patch).
    """
    ok = np.isfinite(frame.depth)
    if ok.sum() < min_points:
        return None
    pts_cam = frame.ray_dirs_cam[ok] * frame.depth[ok][:, None]
    near = np.linalg.norm(pts_cam[:, :2], axis=1) <= radius  # within radius of the optical axis
    if near.sum() < min_points:
        return None
    n_c, l_s, c_cam = pca_normal(pts_cam[near], Z_AXIS)
    theta = abs(float(np.arccos(np.clip(n_c @ Z_AXIS, -1.0, 1.0))))  # eq. 15
    return SurfaceEstimate(normal_cam=n_c, normal_base=frame.R_base @ n_c, theta=theta,
                           curvature=l_s, centroid_base=frame.R_base @ c_cam + frame.pos_base,
                           n_points=int(near.sum()))

