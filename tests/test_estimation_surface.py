"""Surface normal / curvature (A.2 eq. 14–16) on synthetic depth frames: PCA, and the region
growing before it (A.2 §III-B) that keeps the table, the tool and noise out of the segment."""


import numpy as np
import pytest

from core.cell.camera import CameraConfig, ray_directions
from core.estimation.region_growing import RegionGrowingParams, grow_region
from core.estimation.surface import estimate_surface, estimate_surface_patch, organised_points_cam, pca_normal
from core.observation import DepthFrame


def _rays(h=40, w=40, fov=np.radians(60)):
    f = 0.5 * w / np.tan(fov / 2)
    u, v = np.meshgrid(np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2)
    d = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _frame(depth, rays, R=np.eye(3), pos=np.zeros(3), seg=None):
    return DepthFrame(t=0.0, depth=depth, segmentation=np.zeros(depth.shape, int) if seg is None else seg,
                      pos_base=pos, R_base=R, ray_dirs_cam=rays)


def _plane_depth(rays, n, dist):
    """Depth along each ray to the plane {p : n·p = dist} (camera frame)."""
    return dist / (rays @ n)


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0, 25.0])
def test_tilted_plane_normal_and_zero_curvature(tilt_deg):
    rays = _rays()
    a = np.radians(tilt_deg)
    n_true = np.array([np.sin(a), 0.0, np.cos(a)])  # points away from the camera
    est = estimate_surface(_frame(_plane_depth(rays, n_true, 0.15), rays))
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
        est = estimate_surface(_frame(depth, rays), contact_base=np.array([0, 0, 0.15]))  # on the axis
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
    assert estimate_surface_patch(_frame(np.full((8, 8), np.inf), rays)) is None
    with pytest.raises(ValueError):
        pca_normal(np.zeros((2, 3)), np.array([0, 0, 1.0]))


# --- a scene like the wiping cell's, in the camera frame (z down the optical axis, m) ---------
# curved surface z = D - h(y), h(y) = 0.02 sin(π/0.19·y + φ) + 0.02 (A.2 §IV), for x ≤ X_EDGE;
# beyond it the table at z = D (a 0…4 cm step); optionally a tool: a vertical cylinder standing
# on the contact point, TOOL_H tall (its top face is left open: only its side is seen here).
D, K, PHI = 0.13, np.pi / 0.19, -0.6
TOOL_H = 0.04
TABLE, SURF, TOOL = 1, 2, 3


def _h(y):
    return 0.02 * np.sin(K * y + PHI) + 0.02


def _surface_normal(y):  # unit normal, into the surface (+z_cam), camera frame
    n = np.stack([np.zeros_like(y), 0.02 * K * np.cos(K * y + PHI), np.ones_like(y)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _scene(contact_xy, x_edge, tool_r=None, noise=0.0, seed=0):
    """(frame, contact point cam, true normal at it). Ray casting: fixed-point iteration for
    the height field (the slope·tan(view angle) < 1 here, so it contracts)."""
    rays = ray_directions(CameraConfig())  # the flange camera's 64×48, 45° vertical
    dx, dy, dz = rays[..., 0], rays[..., 1], rays[..., 2]
    t = np.full(dz.shape, D / 0.9)
    for _ in range(60):
        t = (D - _h(t * dy)) / dz
    seg = np.full(dz.shape, SURF)
    table = t * dx > x_edge  # the ray passes the edge above the surface, goes on to the table
    t = np.where(table, D / dz, t)
    seg[table] = TABLE
    cx, cy = contact_xy
    c = np.array([cx, cy, D - _h(cy)])
    if tool_r is not None:  # nearest root of |t·d_xy − c_xy| = r, above the contact
        a = dx ** 2 + dy ** 2
        b = -2 * (dx * cx + dy * cy)
        cc = cx ** 2 + cy ** 2 - tool_r ** 2
        disc = b * b - 4 * a * cc
        tc = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        hit = (disc > 0) & (tc > 0) & (tc * dz < c[2]) & (tc * dz > c[2] - TOOL_H) & (tc < t)
        t = np.where(hit, tc, t)
        seg[hit] = TOOL
    depth = t + noise * np.random.default_rng(seed).normal(size=t.shape)
    return _frame(depth, rays, seg=seg), c, _surface_normal(np.array(cy))


SCENES = {  # name: (contact x, y in m, camera frame; table edge x; tool radius; depth noise σ)
    "step": ((-0.02, -0.01), -0.008, None, 0.0),
    "step+tool": ((-0.02, -0.01), -0.008, 0.006, 0.0),
    "step+tool+noise": ((-0.02, -0.01), -0.008, 0.006, 3e-4),
    "tool+noise, no step in view": ((-0.02, 0.02), 0.2, 0.006, 3e-4),
}


@pytest.mark.parametrize("name", list(SCENES))
def test_region_excludes_table_and_tool_and_beats_the_fixed_patch(name):
    cxy, x_edge, tool_r, noise = SCENES[name]
    frame, c, n_true = _scene(cxy, x_edge, tool_r, noise)
    est = estimate_surface(frame, contact_base=c)  # R = I, pos = 0: base = camera frame
    assert est is not None
    seg = frame.segmentation[est.mask]
    assert (seg == SURF).all(), {k: int((seg == k).sum()) for k in (TABLE, TOOL)}  # nothing else
    # the same ball around the contact, unsegmented
    ball = estimate_surface_patch(frame, radius=RegionGrowingParams().radius, centre_base=c)
    axis = estimate_surface_patch(frame)  # the earlier skill: 3 cm around the optical axis
    # the region is a good part of the surface the camera sees within the radius (it loses a band
    # of ≈ 3 px along every edge, where the 5×5 window's normals mix the two sides)
    cover = est.mask.sum() / (ball.mask & (frame.segmentation == SURF)).sum()
    assert cover > 0.3
    # error against the true normal where the estimate looked (at its centroid: the tool hides the
    # surface right under it, so no estimate sees the contact itself), and at the contact point
    e_rg, e_ball, e_axis = (_angle_deg(x.normal_cam, _surface_normal(np.array(x.centroid_base[1])))
                            for x in (est, ball, axis))
    e_c = _angle_deg(est.normal_cam, n_true)
    print(f"{name}: normal error region {e_rg:.2f}° ({e_c:.2f}° vs the contact's), fixed ball {e_ball:.2f}°, "
          f"fixed axis patch {e_axis:.2f}°; {est.n_points} points ({100 * cover:.0f} % of the surface in the "
          f"ball), l_s {est.curvature:.4f}")
    assert e_rg < 2.0
    assert e_c < 2.0
    if name != "tool+noise, no step in view":
        # something else is in the fixed patches, and it costs them
        assert (frame.segmentation[ball.mask] != SURF).any()
        assert e_rg < 0.5 * min(e_ball, e_axis)
    else:  # only the tool is in the ball: it still biases the unsegmented patch
        assert e_rg < e_ball


def test_seed_is_on_the_surface_not_on_the_tool():
    frame, c, _ = _scene((-0.02, -0.01), 0.0, 0.008, 0.0)
    reg = grow_region(organised_points_cam(frame), c)
    assert frame.segmentation[reg.seed] == SURF
    assert reg.mask[reg.seed]


def test_no_surface_within_the_radius_returns_none():
    frame, c, _ = _scene((-0.02, -0.01), 0.0)
    assert estimate_surface(frame, contact_base=c + np.array([0.0, 0.0, -0.06])) is None  # 6 cm in the air


def test_params_validate():
    with pytest.raises(ValueError):
        RegionGrowingParams(window=4)
