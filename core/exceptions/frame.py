"""The one camera frame of an exception record: depth + segmentation of the outcome at the stop.

Two cameras, chosen by the scene (:func:`record_camera`):

- **The cell camera** (:data:`CELL_D435I`, models/cell_camera.py), where the scene has one (the
  peg board's sensor module, A.4 §3.1): a fixed D435i-like camera, 1280 × 720, f = 938 px (its
  colour sensor's 42° vertical field of view), of which a fixed 320 × 240 region of interest is
  cast, centred on the projection of the skill's *nominal* task frame origin (the ROI does not
  move with a fault: the board moves inside it). Pixel coordinates in features are full-image
  ones (ROI offset added), so they do not depend on the ROI. Depth through the sensor model with
  the D435i's figures (core.cell.sensors.D435I: 50 mm baseline, 674 px depth focal length, no data
  nearer than 0.28 m).
- **The flange camera** otherwise (scenes without a cell camera: wiping, levering, …): its
  position, optical axis turned to the TCP, 160 × 120 at 70°, the D405 figures.

Cost (bench/bench_exceptions.py, 2026-12-23, load 24 on 2 cores): one 320 × 240 ROI on the
peg board is ≈ 140 ms of CPU (mj_multiRay ≈ 1.8 µs a ray against the arm's meshes at that load;
the flange's 160 × 120 beside it 31 ms), far over a 1 ms tick. :class:`FrameCast` therefore only
copies the joint positions in the failing tick (0.4 ms measured at that load), sets up in the next
(its own MjData, ``mj_kinematics``, the ROI's cached rays: 1.9 ms) and casts
:data:`CHUNK_RAYS` rays a tick after that (core.cell.cell does this in the live loop; the image
is still of the failing instant); :func:`cast_frame` casts it all at once (data sets, tests).

The depth goes through the cell's sensor model (core.cell.sensors.SensorModel.depth), drawn from
a generator seeded from the cell's sensor seed and the record frame's count
(:meth:`SensorModel.record_frame_rng`), so a run's frames reproduce and the stream's noise is
not shifted. With ideal sensors (no SensorModel) the depth is exact.

Segmentation: MuJoCo geom ids per pixel, and the true *part* label image derived from them:
``peg`` (the tool's part geoms), ``tool`` (the rest of the tool), ``fixture`` (fixture
surfaces), ``hole`` (the fixture seen below its top within 50 mm of the task frame origin: the
inside of the target hole), ``table``; in the ring's scene (A.4 §3.3) the named parts of
:data:`NAMED_PARTS` over those: ``gripper``, ``mold`` (the pallet), ``screws``, ``ring_base``,
``wings``, ``ears`` (the lugs: in view only while the ring is not seated). Both are ground truth (``segmentation``,
``parts_true``): they judge, they never decide. What the classifier reads is ``parts`` (and
:meth:`RecordFrame.mask`), the stand-in for the paper's YOLACT instance masks (A.4 §3.5): the
true labels through :meth:`core.cell.sensors.SensorModel.segmentation` (each part missed with
a small probability, else its boundary moved by up to 1 px and ragged; figures and sources in
core/cell/sensors.py), drawn from the same seeded generator as the frame's depth. With ideal
sensors ``parts`` equals ``parts_true``. Frames: ``pos_base``/``R_base`` the camera pose in the
base frame, camera z the optical axis, x right, y down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from core.cell.camera import CAMERA_GEOMGROUP
from core.cell.sensors import D405, D435I, DepthSpec, SensorModel
from models import cell_camera
from models.tools import GROUP_TOOL
from models.workcell import CAMERA_SITE

#: part label values of :attr:`RecordFrame.parts`: the peg-in-hole's, then the copper ring's (A.4
#: Fig. 8: gripper, mold, screws, ring base, wings, ears), appended so that stored frames keep theirs
PARTS = ("none", "table", "fixture", "hole", "peg", "tool", "gripper", "mold", "screws", "ring_base", "wings", "ears")
PART_ID = {name: i for i, name in enumerate(PARTS)}
#: geom name prefix → part, over the labels above (the ring's gripper, pallet and part, models/)
NAMED_PARTS = (("ring_gripper", "gripper"), ("ring_mold", "mold"), ("ring_screw", "screws"),
               ("ring_base", "ring_base"), ("ring_wing", "wings"), ("ring_ear", "ears"))
#: the stream camera's groups plus the tool's
RECORD_GEOMGROUP = CAMERA_GEOMGROUP.copy()
RECORD_GEOMGROUP[GROUP_TOOL] = 1
HOLE_BELOW = 1e-3  # m below the task frame origin's height that counts as inside the hole
HOLE_RADIUS = 0.05  # m around the task frame origin (one peg-board cell)
MAX_RANGE = 2.0  # m
#: rays per chunk of a :class:`FrameCast`: measured 0.74 ms CPU a chunk of 400 on the peg board at load 24
#: (bench exceptions, 2026-12-23), so 250 (≈ 0.45 ms)
CHUNK_RAYS = 250


@dataclass(frozen=True)
class RecordCamera:
    """A record camera: ``name`` (a model trained on one camera refuses another's frames),
    full image ``width`` × ``height`` px, focal length ``f_px`` (square pixels, principal point at
    the centre), the cast region of interest ``roi`` (w, h) px (None: the full image), ``fixed``
    (the site's axes are the camera's) or turned towards the TCP (the flange camera), the depth
    sensor's figures."""

    name: str
    site: str
    width: int
    height: int
    f_px: float
    roi: tuple[int, int] | None
    fixed: bool
    depth: DepthSpec

    @property
    def fov_y_deg(self) -> float:
        return math.degrees(2 * math.atan(self.height / 2 / self.f_px))


CELL_D435I = RecordCamera("cell_d435i", cell_camera.CELL_CAMERA_SITE, cell_camera.WIDTH, cell_camera.HEIGHT,
                          cell_camera.F_PX, (320, 240), True, D435I)
FLANGE = RecordCamera("flange_160x120", CAMERA_SITE, 160, 120, 60.0 / math.tan(math.radians(35.0)), None, False, D405)
RECORD_CAMERAS = {c.name: c for c in (CELL_D435I, FLANGE)}


def record_camera(m: mujoco.MjModel) -> RecordCamera:
    """The cell camera where the scene has one, else the flange camera."""
    return CELL_D435I if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, CELL_D435I.site) >= 0 else FLANGE


@dataclass(frozen=True)
class RecordFrame:
    """``depth`` (H, W) sensed m along each ray (inf: no hit or no data); ``segmentation`` (H, W)
    true geom id (-1: none); ``parts`` (H, W) int8 index into :data:`PARTS`, the sensed masks;
    camera pose in the base frame; ``parts_true`` the true part labels (None: not kept, as in
    records made before the segmentation model). ``camera``: the :class:`RecordCamera`'s name;
    ``roi_x0``/``roi_y0``: where the (H, W) region sits in the full image, px; ``f_px`` its focal
    length (0: unknown, an old record)."""

    depth: np.ndarray
    segmentation: np.ndarray
    parts: np.ndarray
    pos_base: np.ndarray
    R_base: np.ndarray
    fov_y_deg: float
    parts_true: np.ndarray | None = None
    camera: str = "flange_160x120"
    roi_x0: int = 0
    roi_y0: int = 0
    f_px: float = 0.0

    def mask(self, part: str) -> np.ndarray:
        """(H, W) bool sensed mask of one part (A.4 §3.6's M_s): what the robot decides on."""
        return self.parts == _part_id(part)

    def mask_true(self, part: str) -> np.ndarray:
        """(H, W) bool true mask of one part, to judge the sensed one (tests, experiments)."""
        if self.parts_true is None:
            raise ValueError("this frame kept no true part labels")
        return self.parts_true == _part_id(part)


def _part_id(part: str) -> int:
    if part not in PART_ID:
        raise ValueError(f"unknown part {part!r}; known: {', '.join(PARTS)}")
    return PART_ID[part]


def look_at(pos: np.ndarray, target: np.ndarray, R_site: np.ndarray) -> np.ndarray:
    """Camera axes (columns x, y, z in base) with z from ``pos`` to ``target``, x as close to the
    site's x as possible."""
    z = target - pos
    z = z / np.linalg.norm(z)
    x = R_site[:, 0] - (R_site[:, 0] @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = R_site[:, 1] - (R_site[:, 1] @ z) * z
    x = x / np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


_PEG_GEOMS: dict[tuple[int, int], np.ndarray] = {}  # (id(model), ngeom) → bool per geom: a part geom


def _peg_geoms(m: mujoco.MjModel) -> np.ndarray:
    key = (id(m), m.ngeom)
    if key not in _PEG_GEOMS:
        if len(_PEG_GEOMS) > 8:
            _PEG_GEOMS.clear()
        _PEG_GEOMS[key] = np.array([m.geom(i).name.startswith("peg") for i in range(m.ngeom)])
    return _PEG_GEOMS[key]


_NAMED: dict[tuple[int, int], np.ndarray] = {}  # (id(model), ngeom) → part id per geom by name (0: none)


def _named_parts(m: mujoco.MjModel) -> np.ndarray:
    key = (id(m), m.ngeom)
    if key not in _NAMED:
        if len(_NAMED) > 8:
            _NAMED.clear()
        out = np.zeros(m.ngeom, dtype=np.int8)
        for i in range(m.ngeom):
            name = m.geom(i).name
            for prefix, part in NAMED_PARTS:
                if name.startswith(prefix):
                    out[i] = PART_ID[part]
                    break
        _NAMED[key] = out
    return _NAMED[key]


def _part_labels(m: mujoco.MjModel, geom: np.ndarray, points_base: np.ndarray,
                 task_origin: np.ndarray | None) -> np.ndarray:
    labels = np.zeros(geom.shape, dtype=np.int8)
    hit = geom >= 0
    gid = np.where(hit, geom, 0)
    group = m.geom_group[gid]
    body = m.geom_bodyid[gid]
    is_tool = hit & (group == GROUP_TOOL)
    is_peg = is_tool & _peg_geoms(m)[gid]
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    is_table = hit & (geom == table)
    is_fixture = hit & ~is_tool & ~is_table & (body != 0) & (group == 0)
    labels[is_table] = PART_ID["table"]
    labels[is_fixture] = PART_ID["fixture"]
    if task_origin is not None:
        below = points_base[:, 2] < task_origin[2] - HOLE_BELOW
        near = np.linalg.norm(points_base[:, :2] - task_origin[:2], axis=1) < HOLE_RADIUS
        labels[is_fixture & below & near] = PART_ID["hole"]
    labels[is_tool] = PART_ID["tool"]
    labels[is_peg] = PART_ID["peg"]
    named = np.where(hit, _named_parts(m)[gid], 0)
    labels[named > 0] = named[named > 0]
    return labels


def _rays(cam: RecordCamera, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """(h, w, 3) unit rays in the camera frame of pixels [x0, x0+w) × [y0, y0+h) of the full image."""
    u = (np.arange(x0, x0 + w) + 0.5 - cam.width / 2) / cam.f_px
    v = (np.arange(y0, y0 + h) + 0.5 - cam.height / 2) / cam.f_px
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def project(cam: RecordCamera, pos: np.ndarray, R: np.ndarray, p_base: np.ndarray) -> tuple[float, float]:
    """Full-image pixel (x, y) of a base-frame point; camera pose (``pos``, ``R``) in base."""
    v = R.T @ (np.asarray(p_base, float) - pos)
    return cam.f_px * v[0] / v[2] + cam.width / 2, cam.f_px * v[1] / v[2] + cam.height / 2


_RAYS: dict[tuple, np.ndarray] = {}  # (camera, x0, y0, w, h) → (n, 3) camera-frame rays: the ROI is fixed


def _roi_rays(cam: RecordCamera, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    key = (cam.name, x0, y0, w, h)
    if key not in _RAYS:
        if len(_RAYS) > 16:
            _RAYS.clear()
        _RAYS[key] = np.ascontiguousarray(_rays(cam, x0, y0, w, h).reshape(-1, 3))
    return _RAYS[key]


class FrameCast:
    """One record frame, snapshotted now and cast in chunks: :meth:`step` sets the cast up the
    first time (the snapshot's MjData, its kinematics and the ROI; ≈ 1–2 ms once the ROI's rays
    are cached) and then casts the next ``CHUNK_RAYS`` rays (True when the frame is complete),
    :meth:`finish` the rest at once, :meth:`frame` the :class:`RecordFrame`. The constructor
    only copies the joint positions (µs): the failing tick pays for nothing else.
    ``look_target`` (base, m): where the flange camera turns to (the fixed camera ignores it);
    ``task_origin``: the nominal task frame's origin (the cell camera's ROI is centred on it;
    the hole label is around it)."""

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, look_target: np.ndarray,
                 task_origin: np.ndarray | None, sensors: SensorModel | None = None,
                 cam: RecordCamera | None = None, chunk: int = CHUNK_RAYS):
        self.m, self.cam = m, cam if cam is not None else record_camera(m)
        self.sensors, self.task_origin, self.chunk = sensors, task_origin, chunk
        self._qpos = d.qpos.copy()  # the failing instant
        self._look = np.asarray(look_target, float).copy()
        self.cursor = -1  # -1: not set up yet
        self.n = 0

    def _setup(self) -> None:
        m, c = self.m, self.cam
        self._d = mujoco.MjData(m)
        self._d.qpos[:] = self._qpos
        mujoco.mj_kinematics(m, self._d)
        site = m.site(c.site).id
        self.pos = self._d.site_xpos[site].copy()
        R_site = self._d.site_xmat[site].reshape(3, 3).copy()
        self.R = R_site if c.fixed else look_at(self.pos, self._look, R_site)
        if c.roi is None:
            self.x0 = self.y0 = 0
            self.w, self.h = c.width, c.height
        else:
            self.w, self.h = c.roi
            centre = self.task_origin if self.task_origin is not None else self._look
            cx, cy = project(c, self.pos, self.R, centre)
            self.x0 = int(np.clip(round(cx - self.w / 2), 0, c.width - self.w))
            self.y0 = int(np.clip(round(cy - self.h / 2), 0, c.height - self.h))
        self.rays_cam = _roi_rays(c, self.x0, self.y0, self.w, self.h)
        n = self.n = len(self.rays_cam)
        self.vec = np.empty((n, 3))  # base-frame rays, filled a chunk at a time
        self.geom = np.full(n, -1, dtype=np.int32)
        self.dist = np.full(n, -1.0)
        self.normal = np.zeros((n, 3))
        self.cursor = 0

    @property
    def done(self) -> bool:
        return self.cursor >= 0 and self.cursor >= self.n

    def step(self) -> bool:
        """Set the cast up (the first call) or cast the next chunk of rays; True when all are cast."""
        if self.cursor < 0:
            self._setup()
        elif not self.done:
            self._cast(self.cursor, min(self.cursor + self.chunk, self.n))
        return self.done

    def finish(self) -> "RecordFrame":
        if self.cursor < 0:
            self._setup()
        if not self.done:
            self._cast(self.cursor, self.n)
        return self.frame()

    def _cast(self, lo: int, hi: int) -> None:
        self.vec[lo:hi] = self.rays_cam[lo:hi] @ self.R.T
        mujoco.mj_multiRay(self.m, self._d, self.pos, self.vec[lo:hi].reshape(-1), RECORD_GEOMGROUP, 1, -1,
                           self.geom[lo:hi], self.dist[lo:hi], self.normal[lo:hi].reshape(-1), hi - lo, MAX_RANGE)
        self.cursor = hi

    def frame(self) -> RecordFrame:
        if not self.done:
            raise RuntimeError("the frame is not cast yet; call step() until it returns True, or finish()")
        dist = self.dist.copy()
        dist[self.geom < 0] = np.inf
        pts = self.pos + self.vec * np.where(np.isfinite(dist), dist, 0.0)[:, None]
        h, w = self.h, self.w
        parts_true = _part_labels(self.m, self.geom, pts, self.task_origin).reshape(h, w)
        parts = parts_true
        if self.sensors is not None:
            rng = self.sensors.record_frame_rng()
            cos_inc = np.abs(np.einsum("ij,ij->i", self.vec, self.normal))
            dist = self.sensors.depth(dist, self.rays_cam[:, 2], cos_inc, rng, spec=self.cam.depth)
            parts = self.sensors.segmentation(parts_true, rng)
        return RecordFrame(dist.reshape(h, w).astype(np.float32), self.geom.reshape(h, w).copy(), parts,
                           self.pos, self.R, self.cam.fov_y_deg, parts_true, self.cam.name, self.x0, self.y0,
                           self.cam.f_px)


def cast_frame(m: mujoco.MjModel, d: mujoco.MjData, look_target: np.ndarray,
               task_origin: np.ndarray | None, sensors: SensorModel | None = None,
               cam: RecordCamera | None = None) -> RecordFrame:
    """Cast one full frame now (all rays at once); ``sensors``: the cell's sensor model (None:
    exact depth); ``cam``: default the scene's :func:`record_camera`."""
    return FrameCast(m, d, look_target, task_origin, sensors, cam).finish()


def capture_frame(sim, look_target: np.ndarray, task_origin: np.ndarray | None) -> RecordFrame:
    """The record's frame from a :class:`core.cell.sim.Simulator`, through its sensor model
    (``sim.sensors``; None with SensorConfig.ideal())."""
    return cast_frame(sim.model, sim.data, look_target, task_origin, sensors=sim.sensors)
