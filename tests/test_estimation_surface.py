"""Surface normal / curvature by PCA (A.2 eq. 14–16) on synthetic depth frames."""

import numpy as np
import pytest

from core.estimation.surface import estimate_surface, pca_normal
from core.observation import DepthFrame


def _rays(h=40, w=40, fov=np.radians(60)):
    f = 0.5 * w / np.tan(fov / 2)
    u, v = np.meshgrid(np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2)
    d = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _frame(depth, rays, R=np.eye(3), pos=np.zeros(3)):
    return DepthFrame(t=0.0, depth=depth, segmentation=np.zeros(depth.shape, int), pos_base=pos,
                      R_base=R, ray_dirs_cam=rays)


def _plane_depth(rays, n, dist):
    """Depth along each ray to the plane {p : n·p = dist} (camera frame)."""
    return dist / (rays @ n)


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0, 25.0])
def test_tilted_plane_normal_and_zero_curvature(tilt_deg):
    rays = _rays()
    a = np.radians(tilt_deg)
    n_true = np.array([np.sin(a), 0.0, np.cos(a)])  # points away from the camera
    est = estimate_surface(_frame(_plane_depth(rays, n_true, 0.15), rays), radius=0.03)
    assert est is not None
    np.testing.assert_allclose(est.normal_cam, n_true, atol=1e-9)
    assert est.theta == pytest.approx(a, abs=1e-9)
    assert est.curvature < 1e-12


def test_sphere_patch_curvature_grows_with_1_over_R():
    rays = _rays()
    ls = []
    for R in (0.3, 0.1, 0.05):
        c = np.array([0, 0, 0.15 + R])  # sphere surface 0.15 m ahead, convex towards the camera
        b = rays @ c
        disc = b * b - (c @ c - R * R)
        depth = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)  # nearest hit
        est = estimate_surface(_frame(depth, rays), radius=0.03)
        assert est.theta < np.radians(1)  # facing the camera
        ls.append(est.curvature)
    assert 0 < ls[0] < ls[1] < ls[2] < 1 / 3


def test_normal_rotated_to_base_and_noise_tolerance():
    rng = np.random.default_rng(0)
    rays = _rays()
    depth = _plane_depth(rays, np.array([0, 0, 1.0]), 0.15) + 2e-4 * rng.normal(size=(40, 40))
    depth[:5, :] = np.inf  # some rays miss
    R = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1.0]])  # camera looking down
    est = estimate_surface(_frame(depth, rays, R=R, pos=np.array([0.5, 0, 0.4])))
    np.testing.assert_allclose(est.normal_base, [0, 0, -1], atol=0.02)
    assert est.centroid_base[2] == pytest.approx(0.25, abs=0.005)


def test_too_few_points_returns_none():
    rays = _rays(8, 8)
    assert estimate_surface(_frame(np.full((8, 8), np.inf), rays)) is None
    with pytest.raises(ValueError):
        pca_normal(np.zeros((2, 3)), np.array([0, 0, 1.0]))

