"""The exception data set of A.4 §3.2, generated in simulation, and its one load function.

Peg-in-hole with one object (A by default): the peg board is moved by −10…10 mm in x *or* y
(base axes) in 1 mm steps — the fault's axis, which the labels name —; each of the 40 offsets is
tried 3 times, plus 60 runs without offset: 180 entries. Since version 4 an offset entry also
moves the board across the fault's axis by U(−1, 1) mm (at most half the offset along it, so the
class stays the larger axis) and holds the peg off the gripper's centre by U(−2, 2) mm per tool
axis: real faults are never on one axis only, and a part picked from a magazine sits where the
pick left it. Without them a model trained here named an x fault with +0.5 mm across and the
peg 1.5 mm off in the gripper ``y / y+ / y+1`` (issue 20's campaign: 12 of its 50 faults). The insertion skill aims at the nominal hole and stops on the A.4 10 N search stop
(``f_search_stop``); every run leaves an :class:`core.exceptions.record.ExceptionRecord`
(successes too: the "no error" class). Skill parameters: Table I with ``a_rz`` = 0.5 N·m (the
simulation-feasible wiggle, tests/test_skills_insertion.py). Repeats differ as real ones do:

- start pose: each attempt starts from the home joint angles + N(0, 2 mrad) per joint, so the
  approach, the moment of contact and the wiggle's phase at the stop differ;
- grasp jitter: the peg sits in the tool shifted by N(0, 15 µm) in x and y and turned by
  N(0, 0.5 mrad) about z (a models.tools.ToolFault the skill does not know about), on top of
  an offset entry's grasp offset above. Error-free entries keep only the jitter: A's clearance
  is 0.1 mm per side, and larger jitter turns them into failures (measured: at 40 µm / 1 mrad,
  2 of 6 error-free runs failed on the search stop);
- sensing: the cell's own sensor model (core/cell/sensors.py: wrist F/T white noise and bias
  drift, joint-torque noise, encoder steps; its figures and sources are there), seeded per
  attempt, and the controllers' model mismatch; nothing is added on top. The record's frame
  goes through the same model (core/exceptions/frame.py: the D405 depth noise and dropouts, and
  the segmentation stand-in's imperfect part masks, which the features read); the true part
  labels are kept beside them (``frame_parts_true``) to judge, not to decide.

Besides the 180 entries, ``novel`` entries hold exceptions of kinds the classifier is not
trained on: a grasp offset (peg shifted 2–4 mm or turned 0.05–0.12 rad) and a deformed part (lower
half bent 0.06–0.15 rad), without fixture offset.

The copper ring (A.4 §3.3; ``--task ring``, object name ``ring``): the ``ring_insertion`` skill
(core/skills/ring_insertion.py) aims at the pallet's seat plus a target error of −10…10 mm in x
*or* y (base axes, 1 mm steps; the paper's 1–3 mm widened to the peg-in-hole's range), each tried
:data:`RING_REPEATS` times, plus :data:`RING_SUCCESSES` runs without error and
:data:`RING_BAD_PARTS` with a bad (deformed) ring — one lug bent outward by 0.12–0.3 rad
(models/tools.py ``ring_builder``), the level-1 class ``bad_part``. Repeats differ by the same
start-pose jitter, the ring's grasp jitter in the gripper (``GRASP_JITTER_*``) and the sensor
model, as above. The record's task frame is the skill's (wrong) target: the robot does not know
its error. No novel kinds for the ring.

Format (version 2): ``DIR/exceptions_<object>.parquet``, one row per entry, frames as flat
arrays (``frame_h`` × ``frame_w``), ``label_l1/l2/l3`` the hierarchy's classes ("" below a leaf);
the Parquet schema metadata holds ``reconcell.version``, the seed and the noise. Load it with
:func:`load_dataset`. Reproducible: entry k's random draws come from SeedSequence(seed).spawn.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from core.cell.camera import CameraConfig
from core.cell.sensors import SensorConfig
from core.cell.sim import SimOptions, Simulator
from core.exceptions.frame import RecordFrame
from core.exceptions.labels import Labels, labels_for_offset
from core.exceptions.record import ExceptionRecord, make_record
from core.skills.registry import get_skill, parse_params
from models.tools import ToolFault
from models.workcell import SceneConfig

DATASET_VERSION = 4  # 2: the frame's depth and part masks through the sensor model, true parts kept;
# 3: the frame from the fixed cell camera (its name, ROI offset and focal length kept);
# 4: offset entries moved across their axis and grasped off centre (ACROSS_MAX_M, GRASP_OFFSET_M)
OFFSETS_MM = [v for v in range(-10, 11) if v != 0]
REPEATS = 3
SUCCESSES = 60
GRASP_JITTER_M = 1.5e-5
GRASP_JITTER_RAD = 5e-4
START_Q_JITTER_RAD = 2e-3
ACROSS_MAX_M = 1e-3  # an offset entry's board offset across its axis: U(−1, 1) mm, ≤ half the offset along
GRASP_OFFSET_M = 2e-3  # an offset entry's peg offset in the gripper: U(−2, 2) mm per tool axis
MAX_ATTEMPTS = 3
SKILL_PARAMS = {"a_rz": 0.5, "f_search_stop": 10.0}
RING = "ring"  # the object name of the copper ring's data set
TRAIN_KINDS = ("offset", "success", "bad_part")
RING_REPEATS = 3
RING_SUCCESSES = 30
RING_BAD_PARTS = 30
RING_BEND_RAD = (0.12, 0.3)  # 0.08 rad still goes in (measured): not a bad part for the skill
RING_SKILL_PARAMS = {"f_search_stop": 10.0}


@dataclass(frozen=True)
class Case:
    index: int
    object: str
    kind: str  # "offset" | "success" | "grasp" | "deformed" | "bad_part" (the ring)
    dx: float  # board offset, base x, m
    dy: float
    repeat: int
    seed: int
    grasp: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)  # dx dy rx ry rz (m, rad, tool)
    bend: float = 0.0
    axis: str = ""  # an offset entry's fault axis ("x" | "y"), the one its labels name


PROTOCOLS = ("cell", "paper")


def plan(obj: str = "A", seed: int = 0, novel: int = 12, protocol: str = "cell") -> list[Case]:
    """The 180 cases of A.4 §3.2 and ``novel`` cases of unseen kinds, in a fixed order (``obj``
    ``ring``: the ring's cases, :func:`plan_ring`). ``protocol`` "cell": offset entries moved
    across their axis and grasped off centre (module docstring, version 4); "paper": on their
    axis only, grasped at the centre (A.4 §3.2 as written; the same seeds)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"--protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    if obj == RING:
        return plan_ring(seed)
    ss = np.random.SeedSequence(seed)
    cases: list[tuple] = []
    # the across-axis and grasp offsets from their own stream (spawn key 2), so the cases' seeds,
    # the novel kinds and the error-free entries are those of version 3
    rng_off = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    for axis in ("x", "y"):
        for mm in OFFSETS_MM:
            for r in range(REPEATS):
                d = mm * 1e-3
                across = float(rng_off.uniform(-1.0, 1.0) * min(ACROSS_MAX_M, 0.5 * abs(d)))
                g = (*(float(v) for v in rng_off.uniform(-GRASP_OFFSET_M, GRASP_OFFSET_M, 2)), 0.0, 0.0, 0.0)
                if protocol == "paper":
                    across, g = 0.0, (0.0,) * 5
                cases.append(("offset", d if axis == "x" else across, d if axis == "y" else across, r, g, 0.0, axis))
    for r in range(SUCCESSES):
        cases.append(("success", 0.0, 0.0, r, (0,) * 5, 0.0, ""))
    rng = np.random.default_rng(ss.spawn(1)[0])
    for r in range(novel):
        if r % 2 == 0:
            sign = rng.choice([-1, 1], size=2)
            if rng.random() < 0.5:
                g = (float(sign[0] * rng.uniform(2e-3, 4e-3)), float(sign[1] * rng.uniform(0, 2e-3)), 0.0, 0.0, 0.0)
            else:
                g = (0.0, 0.0, float(sign[0] * rng.uniform(0.05, 0.12)), float(sign[1] * rng.uniform(0, 0.05)), 0.0)
            cases.append(("grasp", 0.0, 0.0, r, g, 0.0, ""))
        else:
            cases.append(("deformed", 0.0, 0.0, r, (0,) * 5, float(rng.choice([-1, 1]) * rng.uniform(0.06, 0.15)), ""))
    seeds = ss.spawn(len(cases) + 1)[1:]
    return [Case(i, obj, k, dx, dy, r, int(s.generate_state(1)[0]), g, b, a)
            for i, ((k, dx, dy, r, g, b, a), s) in enumerate(zip(cases, seeds))]


def plan_ring(seed: int = 0) -> list[Case]:
    """The copper ring's cases (module docstring), in a fixed order."""
    ss = np.random.SeedSequence([seed, 3])
    cases: list[tuple] = []
    for axis in ("x", "y"):
        for mm in OFFSETS_MM:
            for r in range(RING_REPEATS):
                d = mm * 1e-3
                cases.append(("offset", d if axis == "x" else 0.0, d if axis == "y" else 0.0, r, 0.0))
    for r in range(RING_SUCCESSES):
        cases.append(("success", 0.0, 0.0, r, 0.0))
    rng = np.random.default_rng(ss.spawn(1)[0])
    for r in range(RING_BAD_PARTS):  # which lug (the sign) and how far it is bent
        cases.append(("bad_part", 0.0, 0.0, r, float(rng.choice([-1, 1]) * rng.uniform(*RING_BEND_RAD))))
    seeds = ss.spawn(len(cases) + 1)[1:]
    return [Case(i, RING, k, dx, dy, r, int(s.generate_state(1)[0]), bend=b)
            for i, ((k, dx, dy, r, b), s) in enumerate(zip(cases, seeds))]


def run_case(case: Case) -> dict:
    """Simulate one case; returns its Parquet row (a dict). An attempt whose outcome contradicts
    its kind (an error-free run that fails, an offset run that succeeds) is repeated with new
    jitter, up to MAX_ATTEMPTS in all, as the paper counts 60 *successful* error-free attempts;
    the row keeps the last attempt and how many it took (``attempts``)."""
    for k in range(MAX_ATTEMPTS):
        seed = case.seed if k == 0 else int(np.random.SeedSequence([case.seed, k]).generate_state(1)[0])
        row = _attempt(case, seed)
        want = "succeeded" if case.kind == "success" else "failed"
        if case.kind not in ("offset", "success", "bad_part") or row["outcome"] == want:
            break
    row["attempts"] = k + 1
    return row


def _attempt(case: Case, seed: int) -> dict:
    return _row(case, *simulate_case(case, seed))


def simulate_case(case: Case, seed: int) -> tuple[ExceptionRecord, Labels, str, float]:
    """One attempt of ``case`` with the random draws of ``seed``: its record, labels, outcome
    ("succeeded" | "failed") and the simulation's CPU time, s."""

    rng = np.random.default_rng(seed)
    jit = rng.normal(0.0, [GRASP_JITTER_M, GRASP_JITTER_M, GRASP_JITTER_RAD])
    q_jit = rng.normal(0.0, START_Q_JITTER_RAD, size=7)
    g = case.grasp
    ring = case.object == RING
    deformed = case.kind in ("deformed", "bad_part")
    fault = ToolFault(dx=float(jit[0] + g[0]), dy=float(jit[1] + g[1]), rx=g[2], ry=g[3], rz=float(jit[2] + g[4]),
                      part="deformed" if deformed else "nominal", bend=case.bend)
    if ring:  # the robot's target is wrong, not the pallet's place (A.4 §3.3)
        scene = SceneConfig.for_task("ring")
        skill, params = "ring_insertion", {**RING_SKILL_PARAMS, "target_dx": case.dx, "target_dy": case.dy}
    else:
        scene = SceneConfig.for_task(f"insertion_{case.object}").with_offset("peg_board", case.dx, case.dy)
        skill, params = "insertion", {"object": case.object, **SKILL_PARAMS}
    scene = scene.with_tool_fault(fault)
    sensors = SensorConfig().with_seed(int(rng.integers(2**31)))  # this attempt's own sensor noise
    sim = Simulator(scene, SimOptions(camera=CameraConfig(rate_hz=0), sensors=sensors, record_telemetry=False))
    sim.set_qpos(sim.data.qpos[:7] + q_jit)
    prog = get_skill(skill).make_program(parse_params(skill, params))
    sim.set_program(prog)
    w0 = time.process_time()
    n_max = int((prog.t_max + 1.0) / sim.dt)
    for _ in range(n_max):
        sim.tick()
        if prog.status() != "running" or sim.fault is not None:
            break
    cpu = time.process_time() - w0
    outcome = prog.status()
    reason = "succeeded" if outcome == "succeeded" else (prog.failure_reason or (sim.fault.reason if sim.fault else "timeout"))
    faults = None
    if ring:  # the injected target error, beside the scene's (ground truth, as the peg's fixture offset)
        sc = sim.scene
        faults = {"fixture_offsets": {}, "target_error": [case.dx, case.dy], "tool_fault": sc.tool_fault.to_dict()}
    rec = make_record(sim, prog, reason=reason, faults=faults)
    lab = labels_for_offset(case.dx, case.dy, case.axis or None) if case.kind in ("offset", "success") \
        else Labels(case.kind, "", "")
    return rec, lab, outcome, cpu


def _row(case: Case, rec: ExceptionRecord, lab: Labels, outcome: str, cpu: float) -> dict:
    fr = rec.frame
    return {
        "index": case.index, "object": case.object, "kind": case.kind, "dx": case.dx, "dy": case.dy,
        "axis": case.axis, "grasp_dx": case.grasp[0], "grasp_dy": case.grasp[1], "repeat": case.repeat, "seed": case.seed, "label_l1": lab.l1, "label_l2": lab.l2, "label_l3": lab.l3,
        "outcome": outcome, "reason": rec.reason, "skill": rec.skill, "t": rec.t, "cpu_time": cpu,
        "params_json": json.dumps(rec.params), "faults_json": json.dumps(rec.faults),
        **{k: np.asarray(getattr(rec, k), float).reshape(-1).tolist() for k in (
            "q", "dq", "wrench_base", "wrench_tcp", "wrench_task", "ft_history_base", "p_tcp_base", "R_tcp_base",
            "p_task_base", "R_task_base", "dp_tcp_task", "drot_tcp_task")},
        "frame_h": fr.depth.shape[0], "frame_w": fr.depth.shape[1], "frame_fov_y_deg": fr.fov_y_deg,
        "frame_camera": fr.camera, "frame_roi_x0": fr.roi_x0, "frame_roi_y0": fr.roi_y0, "frame_f_px": fr.f_px,
        "frame_depth": fr.depth.reshape(-1), "frame_segmentation": fr.segmentation.reshape(-1),
        "frame_parts": fr.parts.reshape(-1), "frame_parts_true": fr.parts_true.reshape(-1), "frame_pos_base": fr.pos_base.tolist(),
        "frame_R_base": fr.R_base.reshape(-1).tolist(),
    }


def generate(out_dir: str | Path, obj: str = "A", seed: int = 0, workers: int = 2, novel: int = 12,
             limit: int | None = None, progress: bool = True, protocol: str = "cell") -> Path:
    """Run every case (``limit``: only the first n, for tests) in ``workers`` processes and write
    ``out_dir/exceptions_<obj>.parquet``; returns its path."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    if obj not in ("A", "B", "C", "D", RING):
        raise ValueError(f"--object must be one of A, B, C, D, got {obj!r}")
    if workers < 1:
        raise ValueError(f"--workers must be ≥ 1, got {workers}")
    cases = plan(obj, seed, novel, protocol)
    if limit is not None:
        if limit < 1:
            raise ValueError(f"--limit must be ≥ 1, got {limit}")
        cases = cases[:limit]
    rows: list[dict | None] = [None] * len(cases)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    bar = tqdm(total=len(cases), desc=f"exceptions {obj}", unit="run", disable=not progress)
    if workers == 1:
        for i, c in enumerate(cases):
            rows[i] = run_case(c)
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork")) as ex:
            futs = {ex.submit(run_case, c): i for i, c in enumerate(cases)}
            for f in as_completed(futs):
                rows[futs[f]] = f.result()
                bar.update()
    bar.close()
    wall = time.perf_counter() - t0
    table = pa.Table.from_pylist(rows)
    meta = {"reconcell.version": str(DATASET_VERSION), "reconcell.object": obj, "reconcell.seed": str(seed),
            "reconcell.wall_time_s": f"{wall:.1f}", "reconcell.workers": str(workers),
            # the machine is shared: what else ran shows in the load (1-min average, start / end)
            "reconcell.load_avg": f"{load0:.1f} / {os.getloadavg()[0]:.1f}",
            "reconcell.cpu_time_s": f"{sum(r.get('cpu_time', 0.0) for r in rows):.1f}",
            "reconcell.noise": json.dumps({"start_q_jitter_rad": START_Q_JITTER_RAD, "grasp_jitter_m": GRASP_JITTER_M, "grasp_jitter_rad": GRASP_JITTER_RAD,
                                           "across_max_m": ACROSS_MAX_M, "grasp_offset_m": GRASP_OFFSET_M,
                                           "sensors": "core.cell.sensors.SensorConfig(), seeded per attempt"}),
            "reconcell.skill_params": json.dumps(RING_SKILL_PARAMS if obj == RING else SKILL_PARAMS),
            "reconcell.task": RING if obj == RING else f"insertion_{obj}",
            "reconcell.protocol": "ring" if obj == RING else protocol}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"exceptions_{obj}.parquet"
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)  # never a half-written file under the real name
    return path


@dataclass
class Dataset:
    records: list[ExceptionRecord]
    labels: list[Labels]
    kind: list[str]
    offsets_m: np.ndarray  # (n, 2) board offset dx, dy
    outcome: list[str]
    meta: dict[str, str]
    sha256: str

    def select(self, mask) -> "Dataset":
        idx = np.flatnonzero(np.asarray(mask))
        return Dataset([self.records[i] for i in idx], [self.labels[i] for i in idx],
                       [self.kind[i] for i in idx], self.offsets_m[idx], [self.outcome[i] for i in idx],
                       self.meta, self.sha256)

    def __len__(self) -> int:
        return len(self.records)

    @property
    def task(self) -> str:
        """The scene task the entries ran (``insertion_A`` …, ``ring``)."""
        return self.meta.get("reconcell.task") or f"insertion_{self.meta.get('reconcell.object', 'A')}"

    def train_set(self) -> "Dataset":
        """The entries of the kinds a model is trained on (not the novel kinds)."""
        return self.select([k in TRAIN_KINDS for k in self.kind])


def load_dataset(path: str | Path) -> Dataset:
    """Read a data set file (or ``DIR`` holding exactly one ``exceptions_*.parquet``)."""
    import hashlib

    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        found = sorted(p.glob("exceptions_*.parquet"))
        if len(found) != 1:
            raise ValueError(f"{p}: expected one exceptions_*.parquet, found {len(found)}; run "
                             f"`reconcell dataset exceptions --out {p}`")
        p = found[0]
    if not p.exists():
        raise ValueError(f"data set {p} not found; run `reconcell dataset exceptions --out {p.parent}`")
    t = pq.read_table(p)
    meta = {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items() if k.startswith(b"reconcell.")}
    if meta.get("reconcell.version") != str(DATASET_VERSION):
        raise ValueError(f"{p}: data set version {meta.get('reconcell.version')!r}, this code reads "
                         f"{DATASET_VERSION}; regenerate it with `reconcell dataset exceptions`")
    sha = hashlib.sha256(p.read_bytes()).hexdigest()
    n = t.num_rows

    def arr(name, dtype=float, shape=None):
        """A list column as one (n, ...) array (list columns per row would cost minutes in Python)."""
        col = t.column(name).combine_chunks()
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(dtype)
        return flat.reshape((n,) + shape if shape else (n, -1))

    h, w = t.column("frame_h").to_pylist(), t.column("frame_w").to_pylist()
    if len(set(h)) > 1 or len(set(w)) > 1:
        raise ValueError(f"{p}: frames of different resolutions in one file")
    hw = (h[0], w[0]) if n else (0, 0)
    cols = {k: arr(k) for k in ("q", "dq", "wrench_base", "wrench_tcp", "wrench_task", "p_tcp_base", "R_tcp_base",
                                "p_task_base", "R_task_base", "dp_tcp_task", "drot_tcp_task", "frame_pos_base",
                                "frame_R_base")}
    ftc = t.column("ft_history_base").combine_chunks()
    ft_off = ftc.offsets.to_numpy()
    ft_flat = ftc.flatten().to_numpy(zero_copy_only=False)
    ft = [ft_flat[ft_off[i]:ft_off[i + 1]] for i in range(n)]
    depth, seg, parts = arr("frame_depth", np.float32, hw), arr("frame_segmentation", np.int32, hw), \
        arr("frame_parts", np.int8, hw)
    parts_true = arr("frame_parts_true", np.int8, hw)
    py = {k: t.column(k).to_pylist() for k in ("skill", "reason", "t", "params_json", "faults_json", "label_l1",
                                                 "label_l2", "label_l3", "kind", "dx", "dy", "outcome",
                                                 "frame_fov_y_deg", "frame_camera", "frame_roi_x0",
                                                 "frame_roi_y0", "frame_f_px")}
    recs = []
    for i in range(n):
        fr = RecordFrame(depth[i], seg[i], parts[i], cols["frame_pos_base"][i], cols["frame_R_base"][i].reshape(3, 3),
                         float(py["frame_fov_y_deg"][i]), parts_true[i], py["frame_camera"][i],
                         int(py["frame_roi_x0"][i]), int(py["frame_roi_y0"][i]), float(py["frame_f_px"][i]))
        recs.append(ExceptionRecord(
            skill=py["skill"][i], params=json.loads(py["params_json"][i]), reason=py["reason"][i], t=py["t"][i],
            q=cols["q"][i], dq=cols["dq"][i], wrench_base=cols["wrench_base"][i], wrench_tcp=cols["wrench_tcp"][i],
            wrench_task=cols["wrench_task"][i], ft_history_base=np.asarray(ft[i], float).reshape(-1, 7),
            p_tcp_base=cols["p_tcp_base"][i], R_tcp_base=cols["R_tcp_base"][i].reshape(3, 3),
            p_task_base=cols["p_task_base"][i], R_task_base=cols["R_task_base"][i].reshape(3, 3),
            dp_tcp_task=cols["dp_tcp_task"][i], drot_tcp_task=cols["drot_tcp_task"][i], frame=fr,
            faults=json.loads(py["faults_json"][i])))
    labs = [Labels(a, b, c) for a, b, c in zip(py["label_l1"], py["label_l2"], py["label_l3"])]
    return Dataset(recs, labs, py["kind"], np.array([py["dx"], py["dy"]], float).T.reshape(-1, 2), py["outcome"],
                   meta, sha)


def main(args) -> int:
    """CLI entry (``reconcell dataset exceptions``); ``--task ring`` makes the ring's data set."""
    task = getattr(args, "task", "peg")
    if task == RING:
        if args.object not in (None, ""):
            raise ValueError("--object is for the peg-in-hole task; the ring's data set (--task ring) has no object")
        if args.novel not in (None, 0):
            raise ValueError("--novel: the ring's data set has no novel kinds; leave --novel out with --task ring")
        t0 = time.perf_counter()
        path = generate(args.out, RING, seed=args.seed, workers=args.workers, novel=0, limit=args.limit)
        print(f"wrote {path} in {time.perf_counter() - t0:.1f} s")
        return 0
    objs = [o.strip() for o in (args.object or "A").split(",") if o.strip()]
    for o in objs:
        t0 = time.perf_counter()
        path = generate(args.out, o, seed=args.seed, workers=args.workers,
                        novel=12 if args.novel is None else args.novel, limit=args.limit,
                        protocol=getattr(args, "protocol", "cell"))
        print(f"wrote {path} in {time.perf_counter() - t0:.1f} s")
    return 0
