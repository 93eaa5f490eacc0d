"""Features of an exception record: the F/T modality (A.4 §3.4) and the image modality per
segmented part (A.4 §3.6), concatenated as in eq. 11.

F/T (TCP axes, the EE frame eq. 1 asks for): the contact point r(α) = F×T/|F|² + α F/|F|
(eq. 1) with α chosen so that r lies on the plane of the peg tip (z_tcp = 0, where the part
touches the board at a search stop), giving (r_x, r_y) of eq. 2; r_z is then 0 by construction,
so the third component kept is the height of the line of action's closest point to the TCP
(α = 0), which a bent part or a tilted grasp moves.

Why eq. 2 at the stop alone cannot tell the magnitude here (issue 19, measured on the peg A
data set, reports/exception-context.md "r(α)"): the insertion skill wiggles (A.1 eq. 3, Table I
tilt torques a_rx, a_ry = 0.77, 0.91 N·m), and a 10 N push on a 17.5 mm half-width peg resists
only ≈ 0.17 N·m, so the wiggle rocks the peg onto one corner of its face; at the stop's instant
r(α) is that corner (±17.5, ±12.5 mm: the peg's own half-widths), whichever the wiggle's phase
picked, not the edge of the hole. There was no sign or frame mix-up (r is checked against
r × F in tests/test_exceptions_features.py, and the TCP axes are base x, −y, −z). What the
window sees is the support: over the record's last second the centre of pressure moves between
the edges the peg can rock on, and the hole's edge is one of them. So the F/T modality adds the
same eq. 1–2 over the record's F/T window (:data:`WINDOW_NAMES`): r(α) of the window's mean
wrench, and the 10th and 90th percentiles of r_x, r_y over the window's samples (every 10 ms).
The robot pose the paper records with each entry (A.4 §3.2, Fig. 7: TCP against the target
reference) joins the F/T modality: the TCP position and rotation vector relative to the nominal
task frame (task axes), m and rad.

Image (eq. 3–10), computed from each part's mask alone, in full-image pixel coordinates (the
frame's ROI offset added; x = column, y = row): the centre c from the mask's first moments
(sub-pixel: the mean of the pixel centres, not the bounding box's extremes, which the
segmentation's ±1 px boundary moves by a whole class), the extent w, h from its second central
moments (√(12 μ₂₀/μ₀₀), √(12 μ₀₂/μ₀₀): a rectangle's side lengths), the orientation φ of the first
principal component (eq. 6), the area (eq. 7), and the centre (moments) and area of the positive
difference to the mean mask of the error-free examples (eq. 8–10; the mean over the examples
that segmented the part, the difference thresholded at :data:`DIFF_MIN`). The parts of interest
are the peg, the target hole's inside, the fixture (the board) and the table beside it (the
board's edges are where the table begins: calibration features in A.4 §3.6's words, needed here
because the fault moves the board, not the robot's target). Where both are in view, the
hole's centre relative to the peg's (px) and the fixture's relative to the peg's.

Edges (issue 19, :data:`EDGE_NAMES`): the segmentation stand-in (core/cell/sensors.py) erodes or
dilates each part's whole mask by r ∈ {−1, 0, +1} px per frame, which at ≈ 2.1 px per mm of
board offset moves an edge by up to half a class, and the centre of the hole's visible sliver
(one edge the hole's wall, the other held by the peg painted over it) by a third of one
(reports/exception-context.md, "repeat noise"). Per compact part (peg, hole): its left, right,
top and bottom edges (:func:`mask_edges`: per row/column the first and one past the last pixel,
trimmed mean; sub-pixel, the ragged band averages out), and each edge plus or minus half the
perpendicular extent (w, h of eq. 4–5), which the same r grows by 2r (:func:`edge_features`):
where the edge and the extent border the background or parts painted under this one, these
do not move with r. The board's edge against the table (:func:`board_edge_features`: both masks'
edges and the gap between them). A part that is
not in view (empty mask) or a record without a frame gives NaN features (missing; the
classifier's trees route them, and the F/T part still classifies): :func:`missing_parts` names
them for the exception's words. A difference without pixels has area 0 and a NaN centre.
"""

from __future__ import annotations

import math

import numpy as np

from core.exceptions.record import ExceptionRecord

#: the parts of interest S_int (A.4 §3.6); core.exceptions.frame.PARTS names
IMAGE_PARTS = ("peg", "hole", "fixture", "table")
#: eq. 2 at the stop (the knowledge base's continuous context reads these three)
FT_STOP_NAMES = ("ft_rx", "ft_ry", "ft_rz0")
#: eq. 1–2 over the record's F/T window (module docstring)
WINDOW_NAMES = ("ftw_rx", "ftw_ry", "ftw_rx_p10", "ftw_rx_p90", "ftw_ry_p10", "ftw_ry_p90")
POSE_NAMES = ("pose_dx", "pose_dy", "pose_dz", "pose_rx", "pose_ry", "pose_rz")
FT_NAMES = FT_STOP_NAMES + WINDOW_NAMES + POSE_NAMES
_PART_FEATURES = ("cx", "cy", "w", "h", "phi", "area", "diff_cx", "diff_cy", "diff_area")
REL_NAMES = ("rel_hole_dx", "rel_hole_dy", "rel_fixture_dx", "rel_fixture_dy")
#: the compact parts whose edges are measured (:func:`edge_features`)
EDGE_PARTS = ("peg", "hole")
_EDGE_FEATURES = ("el", "er", "et", "eb", "el_inv", "er_inv", "et_inv", "eb_inv")
#: the board's edge against the table (:func:`board_edge_features`)
BOARD_EDGE_NAMES = ("edge_table_x", "edge_fixture_x", "edge_gap")
EDGE_NAMES = tuple(f"{p}_{f}" for p in EDGE_PARTS for f in _EDGE_FEATURES) + BOARD_EDGE_NAMES
IMAGE_NAMES = tuple(f"{p}_{f}" for p in IMAGE_PARTS for f in _PART_FEATURES) + REL_NAMES + EDGE_NAMES
FEATURE_NAMES = FT_NAMES + IMAGE_NAMES
#: bumped when a feature's definition changes: a model of another version is refused at load
FEATURE_VERSION = 3  # 3: the edge features (EDGE_NAMES)
F_MIN = 0.5  # N: below this the contact point is undefined (no contact): NaN
WINDOW_STRIDE = 10  # samples (10 ms at 1 kHz) between the window's contact points
#: eq. 9 keeps pixels where the mask exceeds the mean mask by more than this; the paper's 0 keeps
#: every pixel some error-free mask missed (the segmentation's ragged boundary: the whole band),
#: 0.5: pixels the part covers now and covered in fewer than half the error-free examples
DIFF_MIN = 0.5
#: rows (columns) with fewer mask pixels than this do not give an edge (a ragged boundary's
#: stray pixels, a part's thin tip)
EDGE_MIN_RUN = 3
EDGE_TRIM = 0.1  # fraction of the rows' (columns') edge positions trimmed at each end


def contact_point(wrench_tcp: np.ndarray) -> tuple[float, float, float]:
    """(r_x, r_y) of eq. 1 on the tip plane z = 0, and r_z at α = 0; TCP axes, m."""
    f, m = np.asarray(wrench_tcp[:3], float), np.asarray(wrench_tcp[3:], float)
    fn2 = float(f @ f)
    if fn2 < F_MIN * F_MIN:
        return (math.nan,) * 3
    r0 = np.cross(f, m) / fn2  # eq. 1 at α = 0: the line of action's point closest to the TCP
    u = f / math.sqrt(fn2)
    if abs(u[2]) < 1e-3:  # line of action parallel to the tip plane
        return math.nan, math.nan, float(r0[2])
    r = r0 - (r0[2] / u[2]) * u  # α = −r0_z / u_z puts r on z = 0
    return float(r[0]), float(r[1]), float(r0[2])


def contact_points(wrench_tcp: np.ndarray) -> np.ndarray:
    """(n, 2) eq. 1–2's (r_x, r_y) on the tip plane of n wrenches (n, 6), TCP axes, m; NaN rows
    where |F| < F_MIN or F lies in the tip plane."""
    w = np.atleast_2d(np.asarray(wrench_tcp, float))
    f, m = w[:, :3], w[:, 3:]
    fn2 = np.einsum("ij,ij->i", f, f)
    ok = fn2 >= F_MIN * F_MIN
    r0 = np.cross(f, m) / np.where(ok, fn2, 1.0)[:, None]
    uz = f[:, 2] / np.sqrt(np.where(ok, fn2, 1.0))
    ok &= np.abs(uz) >= 1e-3
    u = f / np.sqrt(np.where(ok, fn2, 1.0))[:, None]
    r = r0 - (r0[:, 2] / np.where(ok, uz, 1.0))[:, None] * u
    r[~ok] = math.nan
    return r[:, :2]


def window_features(rec: ExceptionRecord) -> np.ndarray:
    """:data:`WINDOW_NAMES` from the record's F/T window (base axes, rotated into the TCP's axes
    at the stop; the wiggle turns the TCP by mrad over it)."""
    h = np.asarray(rec.ft_history_base, float)
    out = np.full(len(WINDOW_NAMES), math.nan)
    if len(h) < 2:
        return out
    R = np.asarray(rec.R_tcp_base, float)
    w = np.concatenate((h[:, 1:4] @ R, h[:, 4:7] @ R), axis=1)  # rows: (Rᵀ f, Rᵀ m)
    out[:2] = contact_points(w.mean(axis=0))[0]
    r = contact_points(w[::-WINDOW_STRIDE])
    r = r[np.isfinite(r[:, 0])]
    if len(r) >= 3:
        out[2:4] = np.percentile(r[:, 0], [10, 90])
        out[4:6] = np.percentile(r[:, 1], [10, 90])
    return out


def ft_features(rec: ExceptionRecord) -> np.ndarray:
    rx, ry, rz0 = contact_point(rec.wrench_tcp)
    return np.array([rx, ry, rz0, *window_features(rec), *rec.dp_tcp_task, *rec.drot_tcp_task], dtype=float)


def moments(mask: np.ndarray, x0: float = 0.0, y0: float = 0.0) -> tuple[float, float, float, float, float]:
    """(c_x, c_y, w, h, a) of a non-empty mask from its image moments, px: the centre of its pixel
    centres (+ ``x0``, ``y0``: the ROI's place in the full image), the side lengths of the
    rectangle with the same second central moments, the area (eq. 3–5, 7 by moments)."""
    ys, xs = np.nonzero(mask)
    a = float(len(xs))
    cx, cy = xs.mean(), ys.mean()
    mu20, mu02 = ((xs - cx) ** 2).mean(), ((ys - cy) ** 2).mean()
    return (float(cx) + 0.5 + x0, float(cy) + 0.5 + y0, math.sqrt(12.0 * mu20 + 1.0) if a > 0 else 0.0,
            math.sqrt(12.0 * mu02 + 1.0) if a > 0 else 0.0, a)


def orientation(mask: np.ndarray) -> float:
    """eq. 6: φ = atan(−y / x) − π/2 of the first principal component (x, y) of the mask's pixel
    coordinates, rad; the component's sign is fixed by x ≥ 0, so φ ∈ [−π, 0)."""
    ys, xs = np.nonzero(mask)
    if len(xs) < 2:
        return math.nan
    pts = np.column_stack((xs, ys)).astype(float)
    pts -= pts.mean(axis=0)
    w, v = np.linalg.eigh(pts.T @ pts)
    ex, ey = v[:, np.argmax(w)]
    if ex < 0 or (ex == 0 and ey > 0):
        ex, ey = -ex, -ey
    return math.atan2(-ey, ex) - math.pi / 2


def part_features(mask: np.ndarray, mean_mask: np.ndarray | None, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    """eq. 10 for one part: [c_x, c_y, w, h, φ, a, c_diff_x, c_diff_y, a_diff], full-image px
    (``x0``, ``y0``: the ROI's offset)."""
    out = np.full(len(_PART_FEATURES), math.nan)
    if mask is None or not mask.any():
        return out
    cx, cy, w, h, a = moments(mask, x0, y0)
    out[:4] = cx, cy, w, h
    out[4] = orientation(mask)
    out[5] = a
    if mean_mask is not None:
        diff = mask.astype(float) - mean_mask > DIFF_MIN  # eq. 9 (DIFF_MIN: see there)
        out[8] = float(diff.sum())
        if out[8] > 0:
            out[6], out[7] = moments(diff, x0, y0)[:2]
    return out


def _trimmed_mean(v: np.ndarray) -> float:
    v = np.sort(np.asarray(v, float))
    k = int(EDGE_TRIM * len(v))
    return float(v[k:len(v) - k].mean())


def mask_edges(mask: np.ndarray) -> tuple[float, float, float, float]:
    """(left, right, top, bottom) edges of a mask, px of its own array (pixel boundaries: a mask
    covering columns 5…9 has left 5, right 10): the first and one past the last mask pixel of
    every row (column) with at least :data:`EDGE_MIN_RUN` pixels, trimmed-mean over those rows
    (columns). Sub-pixel, and a ragged boundary's flipped pixels average out. NaN where fewer
    than 3 rows or columns qualify."""
    rows = np.flatnonzero(mask.sum(axis=1) >= EDGE_MIN_RUN)
    cols = np.flatnonzero(mask.sum(axis=0) >= EDGE_MIN_RUN)
    if len(rows) < 3 or len(cols) < 3:
        return (math.nan,) * 4
    r, c = mask[rows], mask[:, cols]
    left, right = r.argmax(axis=1), mask.shape[1] - r[:, ::-1].argmax(axis=1)
    top, bottom = c.argmax(axis=0), mask.shape[0] - c[::-1].argmax(axis=0)
    return _trimmed_mean(left), _trimmed_mean(right), _trimmed_mean(top), _trimmed_mean(bottom)


def edge_features(mask: np.ndarray, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    """:data:`_EDGE_FEATURES` of one part, full-image px: its edges (:func:`mask_edges`) and the
    same edges made insensitive to the segmentation's erosion or dilation of the whole mask by r
    px (core/cell/sensors.py): that moves the left edge by −r, the top by −r, the right and bottom
    by +r and both extents w, h (eq. 4–5, from moments) by +2r, so left + h/2, right − h/2,
    top + w/2 and bottom − w/2 do not move. Each holds where that edge and the perpendicular
    extent's two edges border the background or a part painted under this one (the hole's far
    wall beside the peg: left + h/2 at x−, right − h/2 at x+; the neighbouring hole's back wall,
    top + w/2, at y+); an edge against a part painted over it (the peg over the hole) moves with
    that part instead. NaN when the part is not in view."""
    out = np.full(len(_EDGE_FEATURES), math.nan)
    if mask is None or mask.sum() < 3 * EDGE_MIN_RUN:
        return out
    left, right, top, bottom = mask_edges(mask)
    _, _, w, h, _ = moments(mask)
    left, right, top, bottom = left + x0, right + x0, top + y0, bottom + y0
    out[:] = (left, right, top, bottom, left + h / 2, right - h / 2, top + w / 2, bottom - w / 2)
    return out


def board_edge_features(table: np.ndarray, fixture: np.ndarray, x0: float = 0.0) -> np.ndarray:
    """:data:`BOARD_EDGE_NAMES` from the ``table`` and ``fixture`` (the board) masks, (H, W) bool:
    where the board begins right of the table, full-image px, over the rows that have both: the table's last pixel + 1 and the fixture's first
    pixel beside it, trimmed-mean over rows, and the mean gap between them (px; the segmentation
    leaves one where both masks were eroded). NaN where fewer than 3 rows have both."""
    T, F = np.asarray(table, bool), np.asarray(fixture, bool)
    has_t = T.any(axis=1)
    t_end = np.where(has_t, T.shape[1] - T[:, ::-1].argmax(axis=1), 0)  # one past the table's last pixel
    cols = np.arange(F.shape[1])
    after = F & (cols[None, :] >= (t_end - 2)[:, None])  # the fixture from 2 px left of it on
    has_f = after.any(axis=1)
    ok = has_t & has_f
    if ok.sum() < 3:
        return np.full(len(BOARD_EDGE_NAMES), math.nan)
    f_start = after[ok].argmax(axis=1)
    te = t_end[ok]
    return np.array([_trimmed_mean(te) + x0, _trimmed_mean(f_start) + x0, float(np.mean(np.maximum(f_start - te, 0)))])


def mean_masks(records: list[ExceptionRecord], parts: tuple[str, ...] = IMAGE_PARTS) -> dict[str, np.ndarray]:
    """eq. 8: element-wise mean mask per part over error-free examples with a frame, over the
    examples in which the part was segmented (a missed detection says nothing of where the part
    is; with it, no pixel's mean is 1 and eq. 9 would keep every pixel of the mask)."""
    frames = [r.frame for r in records if r.frame is not None]
    if not frames:
        raise ValueError("mean masks need at least one error-free example with a camera frame")
    shape = frames[0].parts.shape
    if any(f.parts.shape != shape for f in frames):
        raise ValueError("error-free frames differ in resolution; mean masks need one resolution")
    out = {}
    for p in parts:
        seen = [m for m in (f.mask(p) for f in frames) if m.any()]
        out[p] = np.mean(seen, axis=0) if seen else np.zeros(shape)
    return out


def missing_parts(rec: ExceptionRecord, parts: tuple[str, ...] = IMAGE_PARTS) -> list[str]:
    """The parts of interest not in view in the record's frame (all of them without a frame)."""
    fr = rec.frame
    if fr is None:
        return list(parts)
    return [p for p in parts if not fr.mask(p).any()]


def _per_part(fr, parts: tuple[str, ...], means: dict[str, np.ndarray] | None) -> list[np.ndarray]:
    """eq. 3–10 for each of ``parts`` in frame ``fr`` (the difference to the mean error-free mask
    where ``means`` has one of this frame's resolution; another resolution: those features are
    missing, the rest stay)."""
    out = []
    for p in parts:
        mm = None if means is None else means.get(p)
        if mm is not None and mm.shape != fr.parts.shape:
            mm = None
        out.append(part_features(fr.mask(p), mm, fr.roi_x0, fr.roi_y0))
    return out


def image_features(rec: ExceptionRecord, means: dict[str, np.ndarray] | None) -> np.ndarray:
    fr = rec.frame
    if fr is None:
        return np.full(len(IMAGE_NAMES), math.nan)
    out = _per_part(fr, IMAGE_PARTS, means)
    peg, hole, fix = out[:3]
    rel = np.array([hole[0] - peg[0], hole[1] - peg[1], fix[0] - peg[0], fix[1] - peg[1]])  # NaN if either is missing
    edges = [edge_features(fr.mask(p), fr.roi_x0, fr.roi_y0) for p in EDGE_PARTS]
    return np.concatenate(out + [rel] + edges + [board_edge_features(fr.mask("table"), fr.mask("fixture"), fr.roi_x0)])


#: columns of the eq. 8–10 difference features (the only ones that depend on the mean masks)
DIFF_IDX = np.array([i for i, n in enumerate(FEATURE_NAMES) if "_diff_" in n])


def diff_features(rec: ExceptionRecord, means: dict[str, np.ndarray],
                  parts: tuple[str, ...] = IMAGE_PARTS) -> np.ndarray:
    """The :data:`DIFF_IDX` columns of :func:`features` alone (cross-validation computes the rest
    once and these per fold, whose error-free examples give the mean masks)."""
    out = np.full(3 * len(parts), math.nan)
    fr = rec.frame
    if fr is None:
        return out
    for k, p in enumerate(parts):
        mask, mm = fr.mask(p), means.get(p)
        if not mask.any() or mm is None or mm.shape != mask.shape:
            continue
        diff = mask.astype(float) - mm > DIFF_MIN
        out[3 * k + 2] = float(diff.sum())
        if out[3 * k + 2] > 0:
            out[3 * k:3 * k + 2] = moments(diff, fr.roi_x0, fr.roi_y0)[:2]
    return out


def features(rec: ExceptionRecord, means: dict[str, np.ndarray] | None) -> np.ndarray:
    """eq. 11: [f_FT, f_peg, f_hole, f_fixture, f_rel], names in :data:`FEATURE_NAMES`."""
    return np.concatenate((ft_features(rec), image_features(rec, means)))


def feature_matrix(records: list[ExceptionRecord], means: dict[str, np.ndarray] | None) -> np.ndarray:
    return np.array([features(r, means) for r in records]).reshape(len(records), len(FEATURE_NAMES))


# ---------------------------------------------------------------------------------------------
# the copper sliding ring (A.4 §3.3, §3.6): the parts of interest S_int are "the gripper, ring,
# wings, and ear"; the mold (pallet) and its screws are in view too and are kept as the
# calibration features §3.6 mentions (with the fixed camera they barely move; the target error
# moves the ring against them). Per part eq. 3–10 (:func:`part_features`), each of the four parts'
# centre relative to the mold's, and the edges (:func:`edge_features`) of the ring base and the
# wings. The lugs (ears) are in view only while the ring is not seated (A.4 Fig. 8): their
# features are then NaN (missing), which says as much as their values.

RING_IMAGE_PARTS = ("gripper", "ring_base", "wings", "ears", "mold", "screws")
RING_REL_PARTS = ("gripper", "ring_base", "wings", "ears")
RING_REL_NAMES = tuple(f"rel_{p}_{a}" for p in RING_REL_PARTS for a in ("dx", "dy"))
RING_EDGE_PARTS = ("ring_base", "wings")
RING_EDGE_NAMES = tuple(f"{p}_{f}" for p in RING_EDGE_PARTS for f in _EDGE_FEATURES)
RING_IMAGE_NAMES = tuple(f"{p}_{f}" for p in RING_IMAGE_PARTS for f in _PART_FEATURES) + RING_REL_NAMES + \
    RING_EDGE_NAMES


def ring_image_features(rec: ExceptionRecord, means: dict[str, np.ndarray] | None) -> np.ndarray:
    fr = rec.frame
    if fr is None:
        return np.full(len(RING_IMAGE_NAMES), math.nan)
    out = _per_part(fr, RING_IMAGE_PARTS, means)
    mold = out[RING_IMAGE_PARTS.index("mold")]
    rel = np.concatenate([out[RING_IMAGE_PARTS.index(p)][:2] - mold[:2] for p in RING_REL_PARTS])
    edges = [edge_features(fr.mask(p), fr.roi_x0, fr.roi_y0) for p in RING_EDGE_PARTS]
    return np.concatenate(out + [rel] + edges)


class FeatureSet:
    """One task's features (eq. 11): the F/T modality (:data:`FT_NAMES`, the same for every task)
    and an image modality over its parts of interest; ``names`` in column order. The peg-in-hole's
    is the module's functions above (:data:`PEG_FEATURES`), the ring's :data:`RING_FEATURES`."""

    def __init__(self, name: str, image_parts: tuple[str, ...], image_names: tuple[str, ...], image_fn):
        self.name, self.image_parts, self.image_names, self.image_fn = name, image_parts, image_names, image_fn
        self.ft_names = FT_NAMES
        self.names = FT_NAMES + image_names
        # the eq. 8–10 difference columns, per part (cx, cy, area) in image_parts' order
        self.diff_idx = np.array([self.names.index(f"{p}_{f}") for p in image_parts
                                  for f in ("diff_cx", "diff_cy", "diff_area")])

    def features(self, rec: ExceptionRecord, means: dict[str, np.ndarray] | None) -> np.ndarray:
        return np.concatenate((ft_features(rec), self.image_fn(rec, means)))

    def matrix(self, records: list[ExceptionRecord], means: dict[str, np.ndarray] | None) -> np.ndarray:
        return np.array([self.features(r, means) for r in records]).reshape(len(records), len(self.names))

    def mean_masks(self, records: list[ExceptionRecord]) -> dict[str, np.ndarray]:
        return mean_masks(records, self.image_parts)

    def missing_parts(self, rec: ExceptionRecord) -> list[str]:
        return missing_parts(rec, self.image_parts)

    def diff_features(self, rec: ExceptionRecord, means: dict[str, np.ndarray]) -> np.ndarray:
        return diff_features(rec, means, self.image_parts)


PEG_FEATURES = FeatureSet("peg", IMAGE_PARTS, IMAGE_NAMES, image_features)
RING_FEATURES = FeatureSet("ring", RING_IMAGE_PARTS, RING_IMAGE_NAMES, ring_image_features)
