"""What the robot senses: the simulator's exact signals passed through models of real sensors.

Applied in :meth:`core.cell.sim.Simulator.observe` (joints, wrist F/T, joint torques), when
the flange camera publishes a frame (depth), and to the exception record's one frame
(core.exceptions.frame: depth, and part masks standing in for an instance-segmentation network). On by default (``SimOptions.sensors``);
:meth:`SensorConfig.ideal` switches every effect off, for tests that need the exact signal.

Every figure and its source, in one place (σ: standard deviation of white noise per sample):

======================  ================  =========================================================
parameter               default           source
======================  ================  =========================================================
ft_force_noise          0.0625 N          ATI Mini45 (SI-145-5) datasheet: force resolution 1/16 N,
                                          which ATI states as the noise-limited resolution
ft_torque_noise         0.00133 Nm        same datasheet: torque resolution 1/752 Nm
ft_force_walk           0.02 N/√s         assumption (no datasheet gives a random-walk figure): a
                                          zero drift of ≈ 0.15 N RMS over a 60 s skill, the order
                                          of a strain-gauge sensor's thermal zero shift after taring
ft_torque_walk          0.0005 Nm/√s      assumption, the same drift relative to the torque range
ft_force_bias           0.1 N             assumption: residual offset after taring the sensor with
                                          the tool (σ per axis, drawn once)
ft_rate_hz              1000 Hz           the loop's rate (ATI Net F/T streams up to 7 kHz)
tau_noise               0.03 Nm           assumption: Franka does not publish a per-joint noise
                                          figure for τ_J; a few hundredths of a Nm
q_resolution            1.2e-5 rad        assumption: one step of a 19-bit absolute encoder
                                          (2π/2^19); Franka does not publish its encoder resolution
dq_noise                5e-4 rad/s        assumption: the encoder's steps differentiated at 1 kHz
                                          and low-pass filtered (q step / dt ≈ 0.012 rad/s raw)
depth_baseline          0.018 m           Intel RealSense D405 datasheet: stereo baseline 18 mm
depth_focal_px          674 px            D405: 87° horizontal FOV at 1280 px, 640 / tan(43.5°)
depth_subpixel          0.08 px           Intel's D400 depth-quality white paper: subpixel RMS
                                          0.08 px typical; depth RMS σ_z = z² · subpixel / (f · b)
depth_min_range         0.07 m            D405 datasheet: ideal range 7–50 cm; nearer is no data
D435I (cell camera)     b 0.050 m,        Intel RealSense D400 series datasheet (D435i): stereo
                        f 674 px,         baseline 50 mm; depth FOV 87° × 58° at 1280 × 720, so
                        min 0.28 m        f = 640 / tan(43.5°); Min-Z ≈ 0.28 m at 1280 × 720.
                                          Same subpixel figure and grazing dropouts as above
depth_grazing_deg       (70°, 85°)        assumption: stereo matching fails on surfaces seen edge
                                          on; dropout probability ramps from 0 to 1 over this
                                          range of incidence angle (ray to surface normal)
seg_boundary_px         1 px              YOLACT (Bolya et al., ICCV 2019) assembles masks from
                                          138×138 prototypes for a 550×550 input: one prototype
                                          pixel ≈ 4 input pixels, ≈ 1 pixel of the 160×120 record
                                          frame. Each part's mask is eroded or dilated by a radius
                                          drawn uniformly from {−1, 0, +1} px per frame
seg_boundary_flip       0.1               assumption: ragged edges; each pixel within 1 px of a
                                          mask's boundary flips with this probability. YOLACT's
                                          COCO mask AP falls from 48.5 at IoU 0.5 to 31.2 at IoU
                                          0.75 (ResNet-101, 550 px): its errors are at boundaries
seg_miss                0.02              assumption: probability per part and frame that the
                                          network misses the part (empty mask); a detector
                                          fine-tuned on five classes of clearly visible parts, as
                                          A.4 §3.5, misses rarely; no figure for it is published
======================  ================  =========================================================

The segmentation figures act only on the exception record's part masks (the stream camera's
geom ids are not used to decide). With these, at the wiping camera's ≈ 0.10 m range σ_z ≈ 0.07 mm, at 0.5 m 1.6 mm. The F/T bias
starts at its residual offset when the simulator starts (the sensor was tared with the tool)
and then walks. Noise is drawn in blocks of ``BLOCK`` ticks from one seeded generator, so a run
is deterministic in step-N and a tick pays only for an index and a few additions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from core.jit import kernel
from core.robot_model import ModelMismatch
from models.panda import JOINT_FRICTION_DEFAULT, JOINT_FRICTION_IDENTIFIED

LOOP_RATE_HZ = 1000.0


@dataclass(frozen=True)
class DepthSpec:
    """A stereo depth camera's figures: baseline m, depth focal length px, nearest range m."""

    baseline: float
    focal_px: float
    min_range: float


#: the flange camera's (SensorConfig's defaults) and the fixed cell camera's (module table)
D405 = DepthSpec(0.018, 674.0, 0.07)
D435I = DepthSpec(0.050, 674.0, 0.28)
BLOCK = 1000  # ticks of noise drawn at once


@dataclass(frozen=True)
class SensorConfig:
    """Sensor model parameters (units in the names' docs; sources in the module table)."""

    ft_force_noise: float = 0.0625  # N, σ per axis
    ft_torque_noise: float = 0.00133  # Nm, σ per axis
    ft_force_walk: float = 0.02  # N/√s, bias random walk
    ft_torque_walk: float = 0.0005  # Nm/√s
    ft_force_bias: float = 0.1  # N, σ of the initial offset per axis
    ft_torque_bias: float = 0.002  # Nm
    ft_rate_hz: float = 1000.0  # Hz, sample-and-hold below the loop's rate
    tau_noise: float = 0.03  # Nm, σ per joint
    tau_rate_hz: float = 1000.0  # Hz
    q_resolution: float = 2 * math.pi / 2 ** 19  # rad, quantisation step (0: none)
    dq_noise: float = 5e-4  # rad/s, σ per joint
    depth_baseline: float = 0.018  # m
    depth_focal_px: float = 674.0  # px
    depth_subpixel: float = 0.08  # px RMS (0: no depth noise)
    depth_min_range: float = 0.07  # m, nearer: no data
    depth_grazing_deg: tuple[float, float] = (70.0, 85.0)  # incidence angles, deg: dropout 0 → 1
    seg_boundary_px: int = 1  # px, largest erosion/dilation of a part mask (0: exact boundaries)
    seg_boundary_flip: float = 0.1  # probability a pixel on a mask's 1 px boundary band flips
    seg_miss: float = 0.02  # probability per part and frame of an empty mask
    seed: int = 0

    def __post_init__(self):
        nonneg = ("ft_force_noise", "ft_torque_noise", "ft_force_walk", "ft_torque_walk", "ft_force_bias",
                  "ft_torque_bias", "tau_noise", "q_resolution", "dq_noise", "depth_subpixel", "depth_min_range")
        for name in nonneg:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1e3):
                raise ValueError(f"sensor parameter {name} must be a finite number within [0, 1000], got {v!r}")
        for name in ("ft_rate_hz", "tau_rate_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 1.0 <= v <= LOOP_RATE_HZ):
                raise ValueError(f"sensor parameter {name} must be within [1, {LOOP_RATE_HZ:g}] Hz (the loop's "
                                 f"rate is the most a sensor can be read at), got {v!r}")
        for name in ("depth_baseline", "depth_focal_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"sensor parameter {name} must be a finite number > 0, got {v!r}")
        lo, hi = self.depth_grazing_deg
        if not 0.0 <= lo <= hi <= 90.0:
            raise ValueError(f"sensor parameter depth_grazing_deg must be (lo, hi) with 0 ≤ lo ≤ hi ≤ 90 deg, "
                             f"got {self.depth_grazing_deg!r}")
        if not (isinstance(self.seg_boundary_px, int) and 0 <= self.seg_boundary_px <= 5):
            raise ValueError(f"sensor parameter seg_boundary_px must be an integer within [0, 5] px, "
                             f"got {self.seg_boundary_px!r}")
        for name in ("seg_boundary_flip", "seg_miss"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"sensor parameter {name} must be a probability within [0, 1], got {v!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"sensor parameter seed must be an integer ≥ 0, got {self.seed!r}")

    @classmethod
    def ideal(cls) -> "SensorConfig":
        """Every sensor exact: no noise, bias, drift, quantisation or dropout, perfect part masks."""
        zero = {f.name: 0.0 for f in fields(cls) if f.name.endswith(("_noise", "_walk", "_bias"))}
        return cls(**zero, q_resolution=0.0, depth_subpixel=0.0, depth_min_range=0.0,
                   depth_grazing_deg=(90.0, 90.0), seg_boundary_px=0, seg_boundary_flip=0.0, seg_miss=0.0)

    def with_seed(self, seed: int) -> "SensorConfig":
        return replace(self, seed=seed)

    @property
    def is_ideal(self) -> bool:
        return self == SensorConfig.ideal().with_seed(self.seed)


#: SensorModel.state's layout: the noise block's next row, ticks read so far, the F/T and τ_J
#: holds (ticks), the encoder step (rad, 0: exact) and its inverse, then [F/T; τ_J] (13,) as
#: last sampled. One float array, so that the tick passes one argument for all of it.
_ROW, _TICKS, _HOLD_FT, _HOLD_TAU, _STEP, _INV, _HELD = range(7)


@kernel
def sense_kernel(q_true, dq_true, ft_tau, noise, state, out):
    """Sensed [q; q̇; F/T; τ_J] into ``out`` (27,) from the exact q, q̇ (7,) and [F/T; τ_J] (13,):
    q to the encoder's step, q̇ + white noise, F/T and τ_J + noise (the F/T bias folded in)
    sampled when the tick count is a multiple of their hold and held in between. ``noise``: the
    block's (BLOCK, 27) draws; ``state``: see _ROW. True when the block is used up (the caller
    draws the next before the next tick). The numpy operations this replaced, one by one."""
    i, k = int(state[_ROW]), state[_TICKS]
    step, inv = state[_STEP], state[_INV]
    for j in range(7):
        out[j] = np.rint(q_true[j] * inv) * step if step > 0.0 else q_true[j]
        out[7 + j] = dq_true[j] + noise[i, 7 + j]
    if k % state[_HOLD_FT] == 0.0:
        for j in range(6):
            state[_HELD + j] = ft_tau[j] + noise[i, 14 + j]
    if k % state[_HOLD_TAU] == 0.0:
        for j in range(6, 13):
            state[_HELD + j] = ft_tau[j] + noise[i, 14 + j]
    for j in range(13):
        out[14 + j] = state[_HELD + j]
    state[_ROW] = i + 1
    state[_TICKS] = k + 1.0
    return i + 1 >= noise.shape[0]


class SensorModel:
    """Applies a :class:`SensorConfig` to the simulator's exact signals, one tick at a time.

    ``sense(q, dq, ft_tau)`` is called once per tick (1 kHz); ``depth(...)`` once per camera
    frame. Frames: the F/T part of ``ft_tau`` is [f; m] in the F/T site frame (the sensor's own),
    so the noise and bias are the sensor's and turn with it. The loop calls
    :func:`sense_kernel` inside its own kernel with ``noise`` and ``state``, and :meth:`refill`
    when it says so."""

    def __init__(self, cfg: SensorConfig, dt: float):
        self.cfg = c = cfg
        self.dt = dt
        self._rng = np.random.default_rng(c.seed)
        self._depth_rng = np.random.default_rng([c.seed, 1])  # frames do not shift the tick noise
        self._record_frames = 0  # exception-record frames drawn so far (their own generators)
        self._white = np.concatenate(([0.0] * 7, [c.dq_noise] * 7, [c.ft_force_noise] * 3,
                                      [c.ft_torque_noise] * 3, [c.tau_noise] * 7))
        self._walk = np.array([c.ft_force_walk] * 3 + [c.ft_torque_walk] * 3) * math.sqrt(dt)
        self._bias = self._rng.normal(size=6) * np.array([c.ft_force_bias] * 3 + [c.ft_torque_bias] * 3)
        self._bias0 = self._bias.copy()  # the initial offset, which restart returns to
        self._exact = c.is_ideal  # every draw would be scaled by 0: none is drawn
        step = c.q_resolution
        self.state = np.zeros(_HELD + 13)
        self.state[[_HOLD_FT, _HOLD_TAU, _STEP, _INV]] = (max(1, round(1.0 / (c.ft_rate_hz * dt))),
                                                          max(1, round(1.0 / (c.tau_rate_hz * dt))),
                                                          step, 1.0 / step if step > 0 else 0.0)
        self.noise = np.zeros((BLOCK, 27))
        self.refill()

    def refill(self) -> None:
        """Draw the next BLOCK ticks of noise; the F/T bias walk is folded into the F/T columns."""
        self._prev_bias = self._bias
        if self._exact:
            self._bias_block = np.zeros((BLOCK, 6))
        else:
            noise = self._rng.normal(size=(BLOCK, 27)) * self._white
            steps = self._rng.normal(size=(BLOCK, 6)) * self._walk
            self._bias_block = self._bias + np.cumsum(steps, axis=0)
            self._bias = self._bias_block[-1].copy()
            noise[:, 14:20] += self._bias_block
            # columns 0–6 (q: no white noise, only steps) are drawn and not used: the stream of
            # numbers stays the one earlier runs drew
            self.noise = noise
        self.state[_ROW] = 0

    def restart(self, index: int) -> None:
        """Draw the tick noise from here on from its own stream, (seed, ``index``), with the F/T
        bias back at its initial offset (the drift since the scene was built is dropped, as a
        tare before a skill would): the live cell calls it when its ``index``-th program since
        the last reset starts, so a run's noise does not depend on how many idle ticks the wall
        clock let pass before it (a loaded machine's REST round trips), only on the scene, the
        seed and the run's place in the sequence."""
        if self._exact:
            return
        self._rng = np.random.default_rng([self.cfg.seed, 3, int(index)])
        self._bias = self._bias0.copy()
        self.refill()

    @property
    def ft_bias(self) -> np.ndarray:
        """F/T bias [f (N); m (Nm)] of the last tick read (before the first: the initial
        offset), sensor frame."""
        i = int(self.state[_ROW])
        return self._bias_block[i - 1] if i else self._prev_bias

    def sense(self, q_true: np.ndarray, dq_true: np.ndarray, ft_tau_true: np.ndarray) -> np.ndarray:
        """One tick: sensed [q; q̇; F/T; τ_J] (27,), a new array, from the exact joint angles
        ``q_true`` (7,) rad, velocities ``dq_true`` (7,) rad/s and ``ft_tau_true`` (13,)
        [f_s (N); m_s (Nm); τ_J (Nm)] (the simulator's sensordata has them adjacent)."""
        out = np.empty(27)
        if sense_kernel(q_true, dq_true, ft_tau_true, self.noise, self.state, out):
            self.refill()
        return out

    # ---- depth --------------------------------------------------------------------------------
    def record_frame_rng(self) -> np.random.Generator:
        """A generator for the next exception-record frame: seeded from the sensor seed and the
        frame's count, so a record's frame noise neither shifts the stream's nor depends on it."""
        self._record_frames += 1
        return np.random.default_rng([self.cfg.seed, 2, self._record_frames])

    def depth(self, dist: np.ndarray, cos_ray: np.ndarray, cos_incidence: np.ndarray,
              rng: np.random.Generator | None = None, spec: DepthSpec | None = None) -> np.ndarray:
        """Sensed range along each ray (m, inf: no data) from the exact one. ``cos_ray``: cosine of
        each ray to the optical axis (z-depth = range · cos_ray); ``cos_incidence``: |cos| of the
        angle between ray and surface normal at the hit. ``rng``: default the stream's. ``spec``:
        another camera's baseline, focal length and nearest range (default the config's, the
        flange D405's); the config's subpixel figure and dropouts apply to both, and an ideal
        config (no minimum range) keeps every range."""
        c = self.cfg
        rng = self._depth_rng if rng is None else rng
        base, focal = (c.depth_baseline, c.depth_focal_px) if spec is None else (spec.baseline, spec.focal_px)
        near = c.depth_min_range if spec is None or c.depth_min_range == 0.0 else spec.min_range
        out = dist.copy()
        hit = np.isfinite(out)
        z = out * cos_ray
        if c.depth_subpixel > 0.0:
            sigma_z = z[hit] ** 2 * (c.depth_subpixel / (focal * base))
            out[hit] += sigma_z / cos_ray[hit] * rng.normal(size=int(hit.sum()))
        lost = hit & (z < near)
        lo, hi = (math.radians(a) for a in c.depth_grazing_deg)
        if lo < math.pi / 2:
            ang = np.arccos(np.clip(cos_incidence, 0.0, 1.0))
            p = np.clip((ang - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
            lost |= hit & (rng.random(out.shape) < p)
        out[lost] = np.inf
        return out

    def segmentation(self, labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sensed part labels from the true ones (H, W ints, 0: none): per part (label > 0) a miss
        with ``seg_miss``, else its mask eroded or dilated by a radius in ±``seg_boundary_px`` and
        its boundary band's pixels flipped with ``seg_boundary_flip``. Parts are painted back in
        label order (a higher label over a lower one where grown masks overlap), unlabelled
        pixels are 0."""
        return segment_labels(labels, self.cfg, rng)


def segment_labels(labels: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """:meth:`SensorModel.segmentation` for a config (also usable without a SensorModel)."""
    from scipy import ndimage

    out = np.zeros_like(labels)
    cross = ndimage.generate_binary_structure(2, 1)
    for k in np.unique(labels):
        if k <= 0:
            continue
        # draws in a fixed order per part, so a part's noise does not depend on the others' pixels
        miss, r, u = rng.random(), int(rng.integers(-cfg.seg_boundary_px, cfg.seg_boundary_px + 1)), \
            rng.random(labels.shape)
        if miss < cfg.seg_miss:
            continue
        m = labels == k
        if r > 0:
            m = ndimage.binary_dilation(m, cross, iterations=r)
        elif r < 0:
            m = ndimage.binary_erosion(m, cross, iterations=-r, border_value=1)
        if cfg.seg_boundary_flip > 0.0 and m.any():
            band = ndimage.binary_dilation(m, cross) & ~ndimage.binary_erosion(m, cross, border_value=1)
            m = m ^ (band & (u < cfg.seg_boundary_flip))
        out[m] = k
    return out


def sensor_seed(base_seed: int, index: int) -> int:
    """The sensor noise seed of run ``index`` under ``base_seed`` (trial ``index`` of an experiment
    seeded ``base_seed``, core.experiments.trial; a learning roll-out's own seed with index 0,
    core.learning.rollout): one SeedSequence draw, so neighbouring indices do not give correlated
    generators."""
    return int(np.random.SeedSequence([int(base_seed) & 0xFFFFFFFF, int(index) & 0xFFFFFFFF])
               .generate_state(1)[0] & 0x7FFFFFFF)


def describe_sensing(sensors: SensorConfig | None = None, mismatch=None, per_trial: bool = False,
                     per_rollout: bool = False) -> str:
    """One paragraph for a report: which sensor model and model mismatch a run used (defaults:
    the Simulator's, i.e. SimOptions(), whose joint friction is $RECONCELL_JOINT_FRICTION's at
    the time of the call). ``per_trial``: the noise is seeded per trial
    (core.experiments.trial), ``per_rollout``: per learning roll-out
    (core.learning.rollout.rollout_sensor_seed), not with ``sensors.seed``."""

    s = sensors or SensorConfig()
    mm = mismatch or ModelMismatch()
    if s.is_ideal:
        sens = "ideal sensors (SensorConfig.ideal(): exact signals)"
    else:
        seed = ("its noise seeded per trial from the experiment's seed and the trial's index, "
                "`sensor_seed` in each trial's record" if per_trial else
                "its noise seeded per roll-out from the roll-out's own seed, which a job derives from "
                "its seed, the update and k; `sensor_seed` in each roll-out's result" if per_rollout else
                f"seed {s.seed}")
        sens = (f"the default sensor model (core/cell/sensors.py, {seed}): wrist F/T white noise "
                f"σ {s.ft_force_noise:g} N / {s.ft_torque_noise:g} N·m with a bias random walk of "
                f"{s.ft_force_walk:g} N/√s after a {s.ft_force_bias:g} N residual offset, joint torque noise "
                f"σ {s.tau_noise:g} N·m, encoder steps {s.q_resolution:.2g} rad, joint velocity noise "
                f"σ {s.dq_noise:g} rad/s, depth noise σ_z = z²·{s.depth_subpixel:g} px/({s.depth_focal_px:g} px · "
                f"{1e3 * s.depth_baseline:g} mm) (RealSense D405 figures), no depth nearer than "
                f"{100 * s.depth_min_range:g} cm, dropouts at {s.depth_grazing_deg[0]:g}–{s.depth_grazing_deg[1]:g}° "
                f"incidence, the camera seeing the robot and tool where they are in view; the exception record's part "
                f"masks (the YOLACT stand-in) missed with {s.seg_miss:g} per part, else their boundary moved by up to "
                f"{s.seg_boundary_px} px and {s.seg_boundary_flip:g} of its 1 px band flipped")
    fr = max(mm.joint_friction) / max(JOINT_FRICTION_IDENTIFIED.max(), 1e-12)
    mis = (f"the controllers' model has the tool mass {100 * mm.tool_mass_error:+g} % and its centre of mass "
           f"{1e3 * float(np.linalg.norm(mm.tool_com_error)):g} mm off (the F/T load compensation uses the same "
           f"model); joint friction of the simulated robot, which the model lacks: "
           + ("none (a frictionless arm)" if fr == 0 else
              f"{fr:g} × the identified Panda terms ({min(mm.joint_friction):.3g}–{max(mm.joint_friction):.3g} N·m"
              + (", the default residual, models/CONTACT.md §8)" if abs(fr - JOINT_FRICTION_DEFAULT) < 1e-9 else ")")))
    return f"Sensing: {sens}; {mis}. Skills decide on these sensed signals only; true values judge them."
