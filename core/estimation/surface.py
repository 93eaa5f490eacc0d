"""Surface normal and curvature from a depth point cloud (A.2 §III-B, eq. 14–16). What the UFIC
makes of them — the contact alignment monitor (eq. 17–18) and the orientation aligned to the
normal (eq. 23–27) — lives with the controller, in core.control.shaping and core.control.pose.

As in the paper, the cloud is first segmented by region growing over point normals
(core.estimation.region_growing), seeded at the contact point, and PCA runs on that segment:
the normal is the eigenvector of the smallest eigenvalue, l_s = |λ₃ / tr Σ| (0 for a plane, up
to 1/3). ``estimate_surface_patch`` is the earlier fixed patch (all hits within a radius of a
centre, no segmentation), kept to compare against: it takes in the table, the tool or anything
else within the radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.estimation.region_growing import RegionGrowingParams, grow_region
from core.observation import DepthFrame

Z_AXIS = np.array([0.0, 0.0, 1.0])  # eq. 14: the camera's optical axis, camera frame


@dataclass(frozen=True)
class SurfaceEstimate:
    """``normal_cam`` unit normal in the camera frame, oriented along the viewing direction (into
    the surface, like the tool z axis that should align with it); ``normal_base`` the same in the
    base frame (eq. 22); ``theta`` rad (eq. 15); ``curvature`` l_s (eq. 16); ``n_points`` used;
    ``mask`` (H, W) the pixels used."""

    normal_cam: np.ndarray
    normal_base: np.ndarray
    theta: float
    curvature: float
    centroid_base: np.ndarray
    n_points: int
    mask: np.ndarray | None = None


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


def _estimate(frame: DepthFrame, pts_cam: np.ndarray, mask: np.ndarray) -> SurfaceEstimate:
    n_c, l_s, c_cam = pca_normal(pts_cam, Z_AXIS)
    theta = abs(float(np.arccos(np.clip(n_c @ Z_AXIS, -1.0, 1.0))))  # eq. 15
    return SurfaceEstimate(normal_cam=n_c, normal_base=frame.R_base @ n_c, theta=theta,
                           curvature=l_s, centroid_base=frame.R_base @ c_cam + frame.pos_base,
                           n_points=len(pts_cam), mask=mask)


def organised_points_cam(frame: DepthFrame) -> np.ndarray:
    """(H, W, 3) camera-frame hits, NaN where a ray missed."""
    d = np.where(np.isfinite(frame.depth), frame.depth, np.nan)
    return frame.ray_dirs_cam * d[..., None]


def estimate_surface(frame: DepthFrame, contact_base: np.ndarray | None = None,
                     params: RegionGrowingParams = RegionGrowingParams(),
                     min_points: int = 20) -> SurfaceEstimate | None:
    """Normal and curvature (eq. 14–16) of the segment grown from the contact point
    ``contact_base`` (base frame, m, at the frame's time; None: seeded on the optical axis),
    within ``params.radius`` of it. None when there is no seed or fewer than ``min_points``."""
    pts = organised_points_cam(frame)
    c_cam = None if contact_base is None else frame.R_base.T @ (np.asarray(contact_base, float) - frame.pos_base)
    reg = grow_region(pts, c_cam, params)
    if reg is None or reg.mask.sum() < min_points:
        return None
    return _estimate(frame, pts[reg.mask], reg.mask)


def estimate_surface_patch(frame: DepthFrame, radius: float = 0.03, centre_base: np.ndarray | None = None,
                           min_points: int = 20) -> SurfaceEstimate | None:
    """The fixed patch, no segmentation: all hits within ``radius`` (m) of the optical axis (a
    cylinder around it), or, with ``centre_base``, within ``radius`` of that point (a ball).
    None when fewer than ``min_points`` hits are in it."""
    pts = organised_points_cam(frame)
    ok = np.isfinite(pts).all(axis=-1)
    if centre_base is None:
        d = np.linalg.norm(pts[..., :2], axis=-1)
    else:
        d = np.linalg.norm(pts - frame.R_base.T @ (np.asarray(centre_base, float) - frame.pos_base), axis=-1)
    with np.errstate(invalid="ignore"):
        near = ok & (d <= radius)
    if near.sum() < min_points:
        return None
    return _estimate(frame, pts[near], near)
