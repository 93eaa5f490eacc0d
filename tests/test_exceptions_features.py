"""F/T contact point (A.4 eq. 1-2) and mask features (eq. 3-10, edges), on constructed inputs."""

import math

import numpy as np
import pytest

from dataclasses import replace

from scipy import ndimage

from core.cell.sensors import SensorConfig, segment_labels
from core.exceptions.features import (FEATURE_NAMES, IMAGE_NAMES, board_edge_features, contact_point, edge_features,
                                      features, mask_edges, mean_masks, orientation, part_features)
from core.exceptions.frame import PART_ID, RecordFrame
from core.exceptions.record import ExceptionRecord


def test_contact_point_recovers_where_a_force_acts():
    # a force F at r = (0.012, -0.004, 0) on the tip plane gives T = r x F at the TCP
    r = np.array([0.012, -0.004, 0.0])
    F = np.array([1.5, -0.7, -10.0])
    rx, ry, rz0 = contact_point(np.concatenate((F, np.cross(r, F))))
    assert (rx, ry) == pytest.approx((r[0], r[1]), abs=1e-12)
    # α = 0 gives the closest point of the line of action to the TCP: perpendicular to F
    u = F / np.linalg.norm(F)
    r0 = r - (r @ u) * u
    assert rz0 == pytest.approx(r0[2], abs=1e-12)
    assert all(math.isnan(v) for v in contact_point(np.zeros(6)))  # no contact: undefined


def _mask(h=40, w=60, box=(10, 20, 5, 35)):
    m = np.zeros((h, w), bool)
    r0, r1, c0, c1 = box
    m[r0:r1, c0:c1] = True
    return m


def test_part_features_bbox_pca_area_and_positive_difference():
    m = _mask()
    f = part_features(m, None)
    assert tuple(f[:4]) == (20.0, 15.0, 30.0, 10.0)  # c_x, c_y (eq. 3), w, h (eq. 4-5)
    assert f[5] == 300  # eq. 7
    # a wide box: first principal component along x → φ = atan(-0/1) - π/2
    assert f[4] == pytest.approx(-math.pi / 2)
    tall = _mask(box=(0, 40, 10, 14))
    assert orientation(tall) == pytest.approx(0.0, abs=1e-9)  # along y; the sign rule picks (0, -1)
    mean = _mask().astype(float)
    shifted = _mask(box=(10, 20, 9, 39))  # 4 px to the right: the new 4 columns are the difference
    g = part_features(shifted, mean)
    assert g[8] == 40 and tuple(g[6:8]) == (37.0, 15.0)  # eq. 9 centre and area
    assert np.all(np.isnan(part_features(np.zeros((40, 60), bool), mean)))  # not in view: missing


def _record(parts):
    h, w = parts.shape
    fr = RecordFrame(np.ones((h, w), np.float32), np.zeros((h, w), np.int32), parts, np.zeros(3), np.eye(3), 70.0)
    z3, z6 = np.zeros(3), np.array([0.0, 0.0, -10.0, 0.02, 0.0, 0.0])
    return ExceptionRecord("insertion", {}, "search_force_limit", 1.0, np.zeros(7), np.zeros(7), z6, z6, z6,
                           np.zeros((0, 7)), z3, np.eye(3), z3, np.eye(3), z3, z3, frame=fr)


def test_missing_part_gives_nan_image_features_but_ft_features_stay():
    parts = np.zeros((40, 60), np.int8)
    parts[_mask()] = PART_ID["peg"]
    rec = _record(parts)
    means = mean_masks([rec])
    x = features(rec, means)
    assert x.shape == (len(FEATURE_NAMES),)
    hole = [i for i, n in enumerate(FEATURE_NAMES) if n.startswith("hole_")]
    peg = [i for i, n in enumerate(FEATURE_NAMES) if n.startswith("peg_") and "diff_c" not in n]
    assert np.all(np.isnan(x[hole])) and np.all(np.isfinite(x[peg]))
    assert np.isfinite(x[0]) and x[0] == pytest.approx(0.0, abs=1e-12)  # r_x: 0.02 Nm about x from F_z
    assert x[1] == pytest.approx(-0.002)  # T = r x F: T_x = r_y F_z on the tip plane
    rec.frame = None
    y = features(rec, means)
    assert np.all(np.isnan(y[len(FEATURE_NAMES) - len(IMAGE_NAMES):])) and np.isfinite(y[1])


def _scene(hole_left=20):
    """A fixture (label 2) with a hole (3) whose far wall is at column ``hole_left``, a peg (4)
    painted over the hole's right part, and the table (1) left of column 8."""
    parts = np.full((60, 90), PART_ID["fixture"], np.int8)
    parts[:, :8] = PART_ID["table"]
    parts[20:44, hole_left:60] = PART_ID["hole"]
    parts[5:45, 34:70] = PART_ID["peg"]
    return parts


def _grow(parts, part, r):
    """``part``'s mask eroded (r < 0) or dilated (r > 0) by |r| px, painted back in label order
    (the segmentation stand-in's boundary error without its ragged flips)."""
    m = parts == PART_ID[part]
    cross = ndimage.generate_binary_structure(2, 1)
    if r > 0:
        m = ndimage.binary_dilation(m, cross, iterations=r)
    elif r < 0:
        m = ndimage.binary_erosion(m, cross, iterations=-r, border_value=1)
    out = np.where(parts == PART_ID[part], 0, parts)
    out[m & (out < PART_ID[part])] = PART_ID[part]
    return out


def test_mask_edges_are_the_first_and_one_past_the_last_pixel():
    assert mask_edges(_mask()) == (5.0, 35.0, 10.0, 20.0)
    thin = np.zeros((40, 60), bool)
    thin[10, 5:30] = True  # one row: no column has EDGE_MIN_RUN pixels
    assert all(math.isnan(v) for v in mask_edges(thin))


def test_hole_far_edge_made_insensitive_to_erosion_and_dilation():
    """el + h/2 (eq. 4-5's extent from moments) stays where the hole's far wall is when the mask
    grows or shrinks by a pixel, and moves with the wall: the feature that tells x− magnitudes."""
    inv, raw = [], []
    for r in (-1, 0, 1):
        f = edge_features(_grow(_scene(), "hole", r) == PART_ID["hole"])
        raw.append(f[0])
        inv.append(f[4])
    assert raw == pytest.approx([21.0, 20.0, 19.0])  # the plain left edge moves by −r
    assert max(inv) - min(inv) < 0.1, inv  # el_inv does not (the cross-shaped dilation rounds corners)
    moved = edge_features(_scene(hole_left=16) == PART_ID["hole"])[4]
    assert moved == pytest.approx(inv[1] - 4.0, abs=0.1)  # 4 px further: 4 px less
    # through the segmentation stand-in itself (ragged boundary too), over many draws: el_inv
    # spreads far less than the plain edge (measured ≈ 0.1 vs ≈ 0.8 px)
    cfg = SensorConfig(seg_miss=0.0)
    f = np.array([edge_features(segment_labels(_scene(), cfg, np.random.default_rng(k)) == PART_ID["hole"])
                  for k in range(40)])
    assert np.std(f[:, 4]) < 0.5 * np.std(f[:, 0]), (np.std(f[:, 4]), np.std(f[:, 0]))


def _board(parts):
    return parts == PART_ID["table"], parts == PART_ID["fixture"]


def test_board_edge_and_its_gap():
    parts = _scene()
    assert tuple(board_edge_features(*_board(parts), x0=100)) == (108.0, 108.0, 0.0)
    eroded = _grow(_grow(parts, "table", -1), "fixture", -1)  # both shrink: a 2 px gap between them
    assert tuple(board_edge_features(*_board(eroded))) == (7.0, 9.0, 2.0)
    assert np.all(np.isnan(board_edge_features(*_board(np.full((60, 90), PART_ID["fixture"], np.int8)))))


def test_edge_features_missing_when_the_part_is_not_in_view():
    rec = _record(_scene())
    x = features(rec, None)
    names = list(FEATURE_NAMES)
    assert np.isfinite(x[names.index("hole_el_inv")]) and np.isfinite(x[names.index("edge_table_x")])
    parts = _scene()
    parts[parts == PART_ID["hole"]] = PART_ID["fixture"]
    y = features(replace(rec, frame=replace(rec.frame, parts=parts)), None)
    assert all(math.isnan(y[names.index(f"hole_{k}")]) for k in ("el", "er", "et", "eb", "el_inv", "eb_inv"))
