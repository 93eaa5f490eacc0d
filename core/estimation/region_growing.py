"""Region growing on an organised depth image (A.2 §III-B: "the region growing method clusters
the surface normals within similar orientations to segment the point clouds", after PCL's
RegionGrowing / Westfechtel et al.), so that the PCA of eq. 14–16 sees only the surface under
the tool and not the table, the tool or other objects in view.

The image is a grid, so neighbours are pixels (4-connectivity) and everything is vectorised
numpy over the image: per-pixel normals and curvature from box-filtered moments, one boolean per neighbour
pair (edge) for "consistent", and the component containing the seed from one
``scipy.ndimage.label`` on a doubled grid whose odd cells are the edges (scipy comes with
scikit-learn). PCL semantics: a pixel joins when its edge to a region pixel is consistent — range
jump ≤ ``jump_rel``·r, each on the other's tangent plane within ``plane_tol`` and angle between
the two normals ≤ ``smooth_angle`` — and the region only
grows on from pixels whose local curvature is ≤ ``curvature_max`` (smooth pixels are seeds,
others only join). Geometry only: the segmentation image is never read.

Cost of ``estimate_surface`` (region growing + PCA) per 64×48 frame on this VM (2 shared cores):
median 0.75–0.8 ms on frames of the wiping run (``reconcell bench skill``, beside 0.25 ms for the
fixed patch), 1.1–1.2 ms on the synthetic step + tool + noise frame of
tests/test_estimation_surface.py; budget 2 ms. Only the bounding box of the ball around the
contact is processed (the whole image: ≈ 1.8–1.9 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class RegionGrowingParams:
    """Thresholds of the region growing. Angles rad, lengths m."""

    window: int = 5  # px, box for the per-pixel moments (normal, curvature); odd
    smooth_angle: float = math.radians(8.0)  # largest angle between the normals of two neighbours
    curvature_max: float = 0.02  # pixels with a local l (eq. 16 over the window) above this join, never grow
    jump_rel: float = 0.04  # largest range jump between neighbours, relative to the range (-)
    # largest distance of a neighbour from the pair's tangent plane: a step the range test passes
    # at oblique views; ≈ 3σ of the difference of two depths with 0.3 mm depth noise (the synthetic
    # tests' σ, an assumed sensor figure; the simulator's ray casting has no noise)
    plane_tol: float = 0.0012
    # segment points lie within this of the contact point: the normal at the contact is wanted, and
    # the flange camera sees the contact at its image border, so the ball is cut there and a
    # one-sided patch of a curved surface tilts its PCA normal (∝ radius; in the wiping run
    # median 0.6 / 0.9 / 1.3° at 1.5 / 2 / 3 cm)
    radius: float = 0.02
    seed_plane_tol: float = 0.003  # the contact point lies within this of the seed pixel's tangent plane

    def __post_init__(self):
        if self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"window must be odd and ≥ 3, got {self.window}")


@dataclass(frozen=True)
class Region:
    """``mask`` (H, W) the grown segment; ``seed`` its (row, col); ``normals_cam`` (H, W, 3) per-pixel
    unit normals (camera frame, along the viewing direction; NaN where undefined); ``curvature``
    (H, W) per-pixel l; ``points_cam`` (H, W, 3) the organised cloud (NaN: no hit)."""

    mask: np.ndarray
    seed: tuple[int, int]
    normals_cam: np.ndarray
    curvature: np.ndarray
    points_cam: np.ndarray


def _box_mean(x: np.ndarray, k: int) -> np.ndarray:
    return ndimage.uniform_filter(x, size=(k, k) + (1,) * (x.ndim - 2), mode="constant")


def pixel_normals(points_cam: np.ndarray, valid: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(normals, curvature, full_window) per pixel. Normal: cross product of the central
    differences of the box-smoothed point image (batched 3×3 eigh costs ≈ 4.5 ms for 3072 pixels
    here, too much); curvature: the Rayleigh quotient nᵀΣn / tr Σ of the window's covariance —
    eq. 16 over the window, as PCL's per-point curvature — with that normal standing in for the
    smallest eigenvector."""
    v = valid.astype(float)
    p = np.where(valid[..., None], points_cam, 0.0)
    if valid.any():
        p = np.where(valid[..., None], p - p[valid].mean(axis=0), 0.0)  # centred: less cancellation in Σ
    n_w = _box_mean(v, k)
    full = valid & (n_w > 1.0 - 1e-9)
    inv = 1.0 / np.maximum(n_w, 1e-12)[..., None]
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # the 3 first and 6 distinct second moments in one filter call (p is 0 where invalid)
    mom = _box_mean(np.stack((x, y, z, x * x, y * y, z * z, x * y, x * z, y * z), axis=-1), k) * inv
    m1 = mom[..., :3]
    cxx, cyy, czz = (mom[..., 3 + i] - m1[..., i] ** 2 for i in range(3))
    cxy = mom[..., 6] - m1[..., 0] * m1[..., 1]
    cxz = mom[..., 7] - m1[..., 0] * m1[..., 2]
    cyz = mom[..., 8] - m1[..., 1] * m1[..., 2]
    s = np.where(valid[..., None], m1, np.nan)  # smoothed points (centred: only differences are used)
    tx = np.full_like(s, np.nan)
    ty = np.full_like(s, np.nan)
    tx[:, 1:-1] = s[:, 2:] - s[:, :-2]
    ty[1:-1] = s[2:] - s[:-2]
    n = np.cross(tx, ty)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    # along the viewing direction (into the surface), the convention of SurfaceEstimate
    n *= np.where(np.sum(n * points_cam, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    a, b, c = n[..., 0], n[..., 1], n[..., 2]
    quad = a * a * cxx + b * b * cyy + c * c * czz + 2.0 * (a * b * cxy + a * c * cxz + b * c * cyz)
    l = np.abs(quad) / np.maximum(cxx + cyy + czz, 1e-18)
    return n, np.where(full, l, np.nan), full


def grow_region(points_cam: np.ndarray, contact_cam: np.ndarray | None,
                p: RegionGrowingParams = RegionGrowingParams()) -> Region | None:
    """Grow the segment under the tool. ``points_cam`` (H, W, 3), NaN/inf where no hit;
    ``contact_cam`` the contact point (camera frame, m); None: the hit nearest to the optical axis
    stands in for it. None when there is no seed within ``radius`` of it."""
    valid_all = np.isfinite(points_cam).all(axis=-1)
    if valid_all.sum() < 3:
        return None
    pts_all = np.where(valid_all[..., None], points_cam, np.nan)
    if contact_cam is None:  # the hit nearest to the optical axis stands in for the contact point
        with np.errstate(invalid="ignore"):
            c = pts_all.reshape(-1, 3)[np.nanargmin(np.linalg.norm(pts_all[..., :2] / pts_all[..., 2:], axis=-1))]
    else:
        c = np.asarray(contact_cam, float)
    with np.errstate(invalid="ignore"):
        ball_all = valid_all & (np.linalg.norm(pts_all - c, axis=-1) <= p.radius)
    if ball_all.sum() < 3:
        return None
    # only the ball's bounding box (+ the window and the tangents' reach) is needed: ≈ half the cost
    rows, cols = np.flatnonzero(ball_all.any(axis=1)), np.flatnonzero(ball_all.any(axis=0))
    m = p.window // 2 + 1
    box = np.s_[max(rows[0] - m, 0):rows[-1] + m + 1, max(cols[0] - m, 0):cols[-1] + m + 1]
    valid, pts, ball = valid_all[box], pts_all[box], ball_all[box]
    n, l, full = pixel_normals(pts, valid, p.window)
    r = np.linalg.norm(pts, axis=-1)
    cos_s = math.cos(p.smooth_angle)

    def edge(a, b):  # consistent neighbour pair: no range jump, on each other's tangent plane, similar normals
        ra, rb = r[a], r[b]
        off_plane = np.abs(np.sum(0.5 * (n[a] + n[b]) * (pts[b] - pts[a]), axis=-1))
        return valid[a] & valid[b] & (np.abs(ra - rb) <= p.jump_rel * np.minimum(ra, rb)) & \
            (off_plane <= p.plane_tol) & (np.sum(n[a] * n[b], axis=-1) >= cos_s)

    H, W = valid.shape
    left, right, up, down = np.s_[:, :-1], np.s_[:, 1:], np.s_[:-1, :], np.s_[1:, :]
    with np.errstate(invalid="ignore"):
        ok_h = edge(left, right)  # (H, W-1)
        ok_v = edge(up, down)  # (H-1, W)
        smooth = full & (l <= p.curvature_max) & np.isfinite(n).all(axis=-1)
        # seed: the smooth pixel nearest to the contact point whose tangent plane holds it — a
        # pixel on the tool's side is as near but its plane misses the contact point by the tool radius
        d = pts - c
        on_plane = np.abs(np.sum(n * d, axis=-1)) <= p.seed_plane_tol
        # … and whose four edges are consistent: a pixel at the tool's silhouette can pass the
        # window tests and still be cut off from the rest
        inner = np.zeros_like(valid)
        inner[1:-1, 1:-1] = ok_h[1:-1, :-1] & ok_h[1:-1, 1:] & ok_v[:-1, 1:-1] & ok_v[1:, 1:-1]
        score = np.where(smooth & on_plane & ball & inner, np.linalg.norm(d, axis=-1), np.inf)
    i = int(np.argmin(score))
    if not np.isfinite(score.flat[i]):
        return None
    seed = divmod(i, W)
    grow = ball & smooth
    # doubled grid: (2i, 2j) pixel (i, j); (2i, 2j+1) / (2i+1, 2j) the edge to its right / lower
    # neighbour; 4-connected labelling of it is region growing along consistent edges only
    g = np.zeros((2 * H - 1, 2 * W - 1), bool)
    g[0::2, 0::2] = grow
    g[0::2, 1::2] = ok_h & grow[left] & grow[right]
    g[1::2, 0::2] = ok_v & grow[up] & grow[down]
    lab, _ = ndimage.label(g)
    core = lab[0::2, 0::2] == lab[2 * seed[0], 2 * seed[1]]
    # non-smooth pixels in the ball join through a consistent edge to the core (PCL), not grow
    mask = core.copy()
    mask[right] |= core[left] & ok_h
    mask[left] |= core[right] & ok_h
    mask[down] |= core[up] & ok_v
    mask[up] |= core[down] & ok_v
    mask &= ball
    full_mask = np.zeros(valid_all.shape, bool)
    full_mask[box] = mask
    n_all = np.full(points_cam.shape, np.nan)
    n_all[box] = n
    l_all = np.full(valid_all.shape, np.nan)
    l_all[box] = l
    return Region(mask=full_mask, seed=(seed[0] + box[0].start, seed[1] + box[1].start), normals_cam=n_all,
                  curvature=l_all, points_cam=pts_all)
