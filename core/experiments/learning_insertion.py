"""Learning the insertion skill (A.1 §III-B, Fig. 4): PI^BB (eq. 10–16, cost eq. 11) on objects
A and C, with the behavior tree and with the FSM baseline, repeated, from the paper's start.

- **Start**: A.1 Table I exactly (a_rz = 3.228 N·m, which jams peg A in this simulation:
  bt-vs-fsm-table1), so there is something to learn; σ₀ = 10 % of each box width; t_max = 15 s.
- **What is learned**: the wiggle amplitudes and the push (a_x, a_y, a_z, a_rx, a_ry, a_rz) and
  the insertion stiffness K_xyz — 7 of Table I's 18 (phases and frequencies stay at Table I).
- **Scenes perturbed per roll-out**, as a real cell's are: the peg board offset uniformly in
  ±:data:`OFFSET` (x, y) and the sensor model's noise, both from the roll-out's seed
  (core/learning/rollout.py), so a learned policy is robust, not tuned to one scene. BT and FSM
  of one repeat share the job seed, hence the same scenes at the same (update, k).
- **Curves** (Fig. 4): per update, the mean roll-out cost over the K roll-outs, mean ± sd over
  the repeats, for the whole task (eq. 11: J = t_exe/t_max + Φ·e^d) and for the insertion phase
  (the same with t_exe replaced by the insertion-phase time, first contact → done).
- **Evaluation**: Table I and every repeat's learned mean run on the same :data:`N_EVAL` perturbed
  scenes (seeds :data:`EVAL_SEED` + i). Paired tests: BT vs FSM over the repeats (per repeat the
  learned mean's insertion-phase time and success rate over the scenes; paired t-test and
  Wilcoxon signed-rank), and start → learned per method over (repeat, scene) pairs (McNemar for
  success, Wilcoxon for the insertion-phase time where both succeed).

Checkpointed: each finished job (one repeat of one object × method) and the start's evaluation
are appended to ``<out_dir>/.learning-insertion.partial.jsonl`` (keyed by the sizes and
:data:`PROTOCOL`), and the report is rewritten after each, so a run stopped early leaves a
report of what finished (it says which size ran) and a rerun continues where it stopped.

Run (paper size, the defaults): ``reconcell experiment learning-insertion --trials 10 --workers 2``
(``--trials``: repeats); updates and K from ``RECONCELL_LEARN_UPDATES`` / ``RECONCELL_LEARN_ROLLOUTS``.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats as sps

from core.cell.sensors import describe_sensing
from core.experiments import REPORTS_DIR
from core.experiments.learning_common import Runner, size, t_insert
from core.experiments.report import clearance_md, fmt, git_commit, mcnemar_exact, stats, write
from core.learning.cost import eq11_cost
from core.learning.job import JobConfig
from core.learning.rollout import RolloutSpec
from core.skills.learned import write_learned
from core.skills.presets import TABLE1

NAME = "learning-insertion"
SEED = 20240529
EVAL_SEED = 20240601
PARAMS = ["K_xyz", "a_x", "a_y", "a_z", "a_rx", "a_ry", "a_rz"]
T_MAX = 15.0  # s per roll-out (bt-vs-fsm's)
#: A.4 §3.2's 10 N stop while searching is the exception loop's trigger, not part of A.1's skill:
#: with it Table I stops on A at ≈ 8 s in every evaluation scene (search_force_limit, 5 of 5),
#: before the wiggle can work; at its maximum, 100 N, a failure is the paper's timeout
START = {**TABLE1, "t_max": T_MAX, "f_search_stop": 100.0}
OBJECTS = ("A", "C")
METHODS = ("bt", "fsm")
PAPER_REPEATS = 10
UPDATES, ROLLOUTS = 10, 10  # the paper's K = 10; its number of updates is not published
SD0 = 0.1  # of each box width: the job default (JobConfig.sd0_frac), so a_rz can leave Table I in a few updates
#: m, fixture offset half-range per roll-out (x and y). Not the issue's ±0.5 mm: in this
#: simulator the pressed peg A does not slide under the wiggle (models/CONTACT.md §8's joint
#: friction, the board's μ), so a fresh insertion absorbs ≈ 0.1 mm only. Measured 2026-12-24, t_max
#: 15 s, no search stop, sensor seed 1: a_rz = 0.5 N·m succeeds at 0, (±0.05, −0.05), (+0.05,
#: +0.05), +0.1 x, ±0.1 y mm and times out at depth 0 at (−0.05, +0.05), −0.1 x, ±0.2–0.3 mm x
#: and ±0.3 mm y; with ±0.5 mm every roll-out of a 5-update job timed out at the rim, whatever
#: its parameters, so eq. 11 was the same for all and there was nothing to learn from
OFFSET = 0.00005
#: eq. 11's d on failure: where the roll-out ended (core.learning.cost: the run's mean is mostly
#: its approach, and PI^BB learned from that)
FAILURE_DISTANCE = "final"
N_EVAL = 10  # perturbed scenes each learned mean (and Table I) is evaluated on
PAPER = {"A": 0.529, "C": 0.456}  # how much faster the BT's insertion phase is
#: changes when what a checkpointed job means changes (start, learned set, perturbation, eval)
PROTOCOL = "table1-start/offset0.05mm/sd0.1/no-search-stop/d-final/v3"


def job_config(obj: str, method: str, seed: int, updates: int, k: int, workers: int,
               start: dict | None = None, offset: float = OFFSET) -> JobConfig:
    return JobConfig("insertion", list(PARAMS), algorithm="pibb", updates=updates, rollouts=k, seed=seed,
                     fixed={**START, **(start or {}), "object": obj, "method": method}, sd0_frac=SD0,
                     offset_half_range=offset, workers=workers, failure_distance=FAILURE_DISTANCE)


def insertion_cost(r: dict, t_max: float = T_MAX) -> float:
    """eq. 11 of the insertion phase alone: its time (first contact → end; the whole time when
    no contact was made) over t_max, plus Φ·e^d on failure, capped as eq11_cost."""
    t = r.get("t_exe")
    if t is not None and r.get("t_contact") is not None:
        t = float(t) - float(r["t_contact"])
    return eq11_cost({**r, "t_exe": t}, t_max, FAILURE_DISTANCE)


def eval_specs(obj: str, method: str, params: dict, n: int = N_EVAL) -> list[RolloutSpec]:
    """``params`` on the N evaluation scenes: scene i has seed EVAL_SEED + i (offset and sensor
    noise), the same for every method, repeat and parameter set (paired)."""
    return [RolloutSpec("insertion", {**START, "object": obj, "method": method, **params}, seed=EVAL_SEED + i,
                        offset_half_range=OFFSET) for i in range(n)]


def _eval_rows(results: list[dict]) -> list[dict]:
    return [{"outcome": r["outcome"], "t_exe": r.get("t_exe"), "t_insert": t_insert(r), "cost": eq11_cost(r, T_MAX, FAILURE_DISTANCE),
             "failure_reason": r.get("failure_reason"), "offset": r.get("offset")} for r in results]


class Checkpoint:
    """Finished pieces of a run, one JSON line each, valid only for the same sizes and protocol."""

    def __init__(self, path: Path, key: dict):
        self.path, self.fp = path, hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
        self.done: dict[str, dict] = {}
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:  # a line cut by a kill mid-write
                    continue
                if rec.get("fp") == self.fp:
                    self.done[rec["id"]] = rec["data"]

    def add(self, rid: str, data: dict) -> None:
        self.done[rid] = data
        with self.path.open("a") as f:
            f.write(json.dumps({"fp": self.fp, "id": rid, "data": data}) + "\n")


def run(trials: int | None = None, workers: int = 2, out_dir: Path | None = None) -> dict:
    repeats = trials or PAPER_REPEATS
    updates, k = size("UPDATES", UPDATES), size("ROLLOUTS", ROLLOUTS)
    n_eval = size("EVAL", N_EVAL)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sizes = {"repeats": repeats, "updates": updates, "rollouts": k, "params": PARAMS, "sd0_frac": SD0,
             "start": START, "offset_half_range_m": OFFSET, "n_eval": n_eval, "t_max": T_MAX}
    ck = _checkpoint(out_dir, updates, k, n_eval)
    runner = Runner(workers)
    wall_before = sum(v.get("wall_time_s", 0.0) for v in ck.done.values())
    t0 = time.perf_counter()

    def save() -> dict:
        t = runner.timing()
        t["wall_time_s_all_sessions"] = wall_before + (time.perf_counter() - t0)
        t["rollouts_all_sessions"] = sum(v.get("rollouts_used", 0) for v in ck.done.values())
        return _write(out_dir, ck, sizes, t)

    try:
        for obj in OBJECTS:
            for method in METHODS:
                rid = f"start/{obj}_{method}"
                if rid not in ck.done:
                    ts = time.perf_counter()
                    res = runner.evaluate(eval_specs(obj, method, {}, n_eval))
                    ck.add(rid, {"eval": _eval_rows(res), "rollouts_used": len(res),
                                 "wall_time_s": time.perf_counter() - ts})
        for rep in range(repeats):  # repeat-major: a partial run has every arm at the same size
            for obj in OBJECTS:
                for method in METHODS:
                    rid = f"job/{obj}_{method}/{rep}"
                    if rid in ck.done:
                        continue
                    ts, n0 = time.perf_counter(), runner.rollouts
                    cfg = job_config(obj, method, SEED + 100 * rep, updates, k, workers)
                    s = runner.learn(cfg, f"{obj}_{method} #{rep}")
                    mean = {p: s["mean"][p] for p in PARAMS}
                    ev = _eval_rows(runner.evaluate(eval_specs(obj, method, mean, n_eval)))
                    ck.add(rid, {"repeat": rep, "costs": [h["costs"] for h in s["history"]],
                                 "insertion_costs": [[insertion_cost(r) for r in u] for u in s["rollouts"]],
                                 "success": [[r["outcome"] == "succeeded" for r in u] for u in s["rollouts"]],
                                 "mean": mean, "sd": s["history"][-1]["sd"], "best_cost": s["best_cost"],
                                 "best_params": s["best_params"], "eval": ev,
                                 "rollouts_used": runner.rollouts - n0, "wall_time_s": time.perf_counter() - ts})
                    print(f"  {obj}_{method} #{rep} done in {time.perf_counter() - ts:.0f} s", file=sys.stderr,
                          flush=True)
                    save()
    finally:
        runner.close()
    return save()


def _checkpoint(out_dir: Path, updates: int, k: int, n_eval: int) -> Checkpoint:
    return Checkpoint(out_dir / f".{NAME}.partial.jsonl",
                      {"protocol": PROTOCOL, "updates": updates, "rollouts": k, "n_eval": n_eval, "seed": SEED})


def _write(out_dir: Path, ck: Checkpoint, sizes: dict, timing: dict) -> dict:
    """The report, its figure and the ``learned`` preset (core/skills/learned.py) from what the
    checkpoint holds; only a report in the reports folder writes the preset."""
    data = _assemble(ck.done, sizes, timing)
    _plot(data, out_dir / f"{NAME}.png")
    write(out_dir, NAME, _md(data), data)
    if Path(out_dir).resolve() == REPORTS_DIR.resolve() and any(data["runs"].values()):
        write_learned(data)
    return data


def rebuild(out_dir: Path, repeats: int, workers: int = 2) -> dict:
    """The report from the checkpoint alone (a run stopped early), with the sizes of the
    environment as :func:`run`; the wall time and roll-outs summed over the checkpointed pieces."""
    updates, k, n_eval = size("UPDATES", UPDATES), size("ROLLOUTS", ROLLOUTS), size("EVAL", N_EVAL)
    ck = _checkpoint(Path(out_dir), updates, k, n_eval)
    sizes = {"repeats": repeats, "updates": updates, "rollouts": k, "params": PARAMS, "sd0_frac": SD0,
             "start": START, "offset_half_range_m": OFFSET, "n_eval": n_eval, "t_max": T_MAX}
    wall = sum(v.get("wall_time_s", 0.0) for v in ck.done.values())
    n = sum(v.get("rollouts_used", 0) for v in ck.done.values())
    t = {"rollouts": n, "workers": workers, "wall_time_s": wall, "sim_time_s": float("nan"),
         "wall_time_s_all_sessions": wall, "rollouts_all_sessions": n}
    return _write(Path(out_dir), ck, sizes, t)


def _assemble(done: dict, sizes: dict, timing: dict) -> dict:
    runs: dict = {f"{o}_{m}": [] for o in OBJECTS for m in METHODS}
    start: dict = {}
    for rid, v in done.items():
        kind, arm = rid.split("/")[:2]
        if kind == "start":
            start[arm] = v["eval"]
        elif arm in runs and v["repeat"] < sizes["repeats"]:
            runs[arm].append(v)
    for arm in runs:
        runs[arm].sort(key=lambda r: r["repeat"])
    return {"runs": runs, "start_eval": start, "sizes": {**sizes, "repeats_done": _repeats_done(runs)},
            "timing": timing, "summary": summarise(runs, start), "commit": git_commit()}


def _repeats_done(runs: dict) -> int:
    """Repeats every arm finished (the size that ran)."""
    sets = [{r["repeat"] for r in reps} for reps in runs.values()]
    return len(set.intersection(*sets)) if sets else 0


def _per_repeat(rep: dict) -> tuple[float | None, float]:
    """(mean insertion-phase time over the successful evaluation scenes, s; success rate)."""
    ti = [e["t_insert"] for e in rep["eval"] if e["t_insert"] is not None]
    return (float(np.mean(ti)) if ti else None), sum(e["outcome"] == "succeeded" for e in rep["eval"]) / len(rep["eval"])


def _paired(a: list[float], b: list[float]) -> dict:
    """Paired tests of a vs b (two-sided): t-test and Wilcoxon signed-rank; None below 2 pairs."""
    n = len(a)
    out: dict = {"n": n, "mean_a": float(np.mean(a)) if n else None, "mean_b": float(np.mean(b)) if n else None}
    d = np.asarray(a, float) - np.asarray(b, float)
    out["mean_diff"] = float(d.mean()) if n else None
    out["t_p"] = float(sps.ttest_rel(a, b).pvalue) if n >= 2 and np.any(d != d[0]) else None
    out["wilcoxon_p"] = float(sps.wilcoxon(a, b).pvalue) if n >= 2 and np.any(d != 0) else None
    return out


def summarise(runs: dict, start: dict | None = None) -> dict:
    start = start or {}
    out: dict = {}
    for key, reps in runs.items():
        if not reps:
            continue
        n_up = min(len(r["costs"]) for r in reps)
        per_update = np.array([[np.mean(c) for c in r["costs"][:n_up]] for r in reps])  # repeats × updates
        ins = [r.get("insertion_costs") for r in reps]
        ins_u = np.array([[np.mean(c) for c in x[:n_up]] for x in ins]) if all(ins) else None
        succ = [r.get("success") for r in reps]
        per = [_per_repeat(r) for r in reps]
        ev = [e for r in reps for e in r["eval"]]
        out[key] = {"repeats": len(reps), "cost_mean": per_update.mean(0).tolist(),
                    "cost_sd_over_repeats": per_update.std(0).tolist(),
                    "insertion_cost_mean": None if ins_u is None else ins_u.mean(0).tolist(),
                    "insertion_cost_sd_over_repeats": None if ins_u is None else ins_u.std(0).tolist(),
                    "rollout_success_per_update": (np.array([[np.mean(x) for x in s[:n_up]] for s in succ]).mean(0).tolist()
                                                   if all(succ) else None),
                    "final_success": sum(e["outcome"] == "succeeded" for e in ev) / len(ev),
                    "final_t_insert": stats(e["t_insert"] for e in ev),
                    "final_t_insert_per_repeat": [p[0] for p in per], "final_success_per_repeat": [p[1] for p in per],
                    "final_cost": stats(e["cost"] for e in ev)}
        st = start.get(key)
        if st:
            out[key]["start_success"] = sum(e["outcome"] == "succeeded" for e in st) / len(st)
            out[key]["start_t_insert"] = stats(e["t_insert"] for e in st)
            out[key]["start_to_learned"] = _start_vs_learned(st, reps)
    for obj in OBJECTS:
        b, f = runs.get(f"{obj}_bt") or [], runs.get(f"{obj}_fsm") or []
        if not b or not f:
            continue
        fb, ff = {r["repeat"]: _per_repeat(r) for r in b}, {r["repeat"]: _per_repeat(r) for r in f}
        both = sorted(set(fb) & set(ff))
        tp = [rp for rp in both if fb[rp][0] is not None and ff[rp][0] is not None]
        t_test = _paired([fb[rp][0] for rp in tp], [ff[rp][0] for rp in tp])
        s_test = _paired([fb[rp][1] for rp in both], [ff[rp][1] for rp in both])
        tb, tf = t_test["mean_a"], t_test["mean_b"]
        out[f"{obj}_bt_vs_fsm"] = {"t_insert": t_test, "success": s_test, "repeats_paired": len(both),
                                   "repeats_paired_t_insert": len(tp)}
        out[f"{obj}_bt_faster_final"] = None if tb is None or not tf else (tf - tb) / tf
        bs, fs = out[f"{obj}_bt"]["start_t_insert"]["mean"] if "start_t_insert" in out[f"{obj}_bt"] else None, \
            out[f"{obj}_fsm"]["start_t_insert"]["mean"] if "start_t_insert" in out[f"{obj}_fsm"] else None
        out[f"{obj}_bt_faster_start"] = None if bs is None or not fs else (fs - bs) / fs
    return out


def _start_vs_learned(st: list[dict], reps: list[dict]) -> dict:
    """Table I → learned mean, paired over (repeat, scene): McNemar on success, Wilcoxon on the
    insertion-phase time of the pairs where both succeed."""
    gain = lose = 0
    ta, tb = [], []
    for r in reps:
        for s0, s1 in zip(st, r["eval"]):
            ok0, ok1 = s0["outcome"] == "succeeded", s1["outcome"] == "succeeded"
            gain += ok1 and not ok0
            lose += ok0 and not ok1
            if ok0 and ok1:
                ta.append(s1["t_insert"])
                tb.append(s0["t_insert"])
    t = _paired(ta, tb)
    return {"pairs": sum(min(len(st), len(r["eval"])) for r in reps), "now_succeed": gain, "now_fail": lose,
            "mcnemar_p": mcnemar_exact(gain, lose), "t_insert_both_succeed": t}


def _plot(d: dict, path: Path) -> None:
    import matplotlib  # noqa: I001 - matplotlib only when a figure is drawn (0.4 s import)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(OBJECTS), figsize=(10, 6.6), dpi=110, squeeze=False)
    for col, obj in enumerate(OBJECTS):
        for row, (mkey, sdkey, what) in enumerate((("cost_mean", "cost_sd_over_repeats", "whole task"),
                                                   ("insertion_cost_mean", "insertion_cost_sd_over_repeats",
                                                    "insertion phase"))):
            ax = axes[row][col]
            for method, c in (("bt", "b"), ("fsm", "r")):
                s = d["summary"].get(f"{obj}_{method}")
                if not s or s.get(mkey) is None:
                    continue
                m, sd = np.array(s[mkey]), np.array(s[sdkey])
                u = np.arange(1, len(m) + 1)
                ax.plot(u, m, c + "-o", ms=3, label=f"{method.upper()} (mean ± sd over {s['repeats']} repeats)")
                ax.fill_between(u, m - sd, m + sd, color=c, alpha=0.2)
            ax.axhline(1.0, color="k", ls=":", lw=1, label="success boundary J = 1")
            ax.set_title(f"object {obj}: {what}", fontsize=9)
            ax.set_xlabel("update")
            ax.set_ylabel("mean roll-out cost J (eq. 11)" if row == 0 else "insertion-phase cost")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _p(x) -> str:
    return "–" if x is None else (f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}")


def _start_cell(v: dict) -> str:
    if "start_success" not in v:
        return "–"
    return f"{100 * v['start_success']:.0f} %, {fmt(v['start_t_insert']['mean'])}"


def _not_reproduced(s: dict) -> list[str]:
    """For each object where the BT's learned insertion phase is not faster than the FSM's at
    p < 0.05: what the figures above say about why, from the same summary."""
    L: list[str] = []
    for obj in OBJECTS:
        c = s.get(f"{obj}_bt_vs_fsm")
        if c is None or (c["t_insert"]["t_p"] is not None and c["t_insert"]["t_p"] < 0.05
                         and (s.get(f"{obj}_bt_faster_final") or 0) > 0):
            continue
        b, f = s[f"{obj}_bt"], s[f"{obj}_fsm"]
        if "start_success" not in b or "start_success" not in f:
            continue
        db = (b.get("start_to_learned") or {}).get("t_insert_both_succeed", {}).get("mean_diff")
        df = (f.get("start_to_learned") or {}).get("t_insert_both_succeed", {}).get("mean_diff")
        b0 = s.get(f"{obj}_bt_faster_start")
        L += ["", f"**{obj}: the paper's {100 * PAPER[obj]:.1f} % is not reproduced** (t-test p = {_p(c['t_insert']['t_p'])}). "
              f"From Table I, {obj} already succeeds in {100 * b['start_success']:.0f} % (BT) and "
              f"{100 * f['start_success']:.0f} % (FSM) of the evaluation scenes, and the BT's insertion phase is already "
              f"{'–' if b0 is None else f'{100 * b0:.1f} %'} shorter than the FSM's "
              f"({fmt(b['start_t_insert']['mean'])} s vs {fmt(f['start_t_insert']['mean'])} s). Learning then shortened "
              f"the FSM's by {fmt(-df if df is not None else None)} s and the BT's by {fmt(-db if db is not None else None)} s "
              "(scenes both succeed on, Table I → learned)"
              + (", so the two end close together: here the contact-state estimator's advantage is in the start, not "
                 "in what learning adds." if b0 is not None and b0 > 0 and df is not None and db is not None and df < db
                 else ".") + (_clearance_tried() if obj == "C" else "")]
    return L


def _clearance_tried(source: Path | None = None) -> str:
    """What clearance-c measured at the paper's 0.025 mm (read from its JSON, not quoted)."""
    try:
        rows = json.loads(Path(source or REPORTS_DIR / "clearance-c.json").read_text())["rows"]
        r = next(r for r in rows if r["clearance_mm"] == 0.025 and r["timestep_ms"] == 1.0)
    except (OSError, ValueError, KeyError, StopIteration):
        return " The paper's 0.025 mm clearance: see reports/clearance-c.md."
    return (f" Tried besides: the paper's own 0.025 mm clearance (reports/clearance-c.md): at the cell's 1 ms step the "
            f"simulated peg overlaps the walls by {100 * r['overlap_of_clearance']:.0f} % of that gap, so C stays at "
            "0.05 mm (×2).")


def _md(d: dict) -> list[str]:
    t, sz, s = d["timing"], d["sizes"], d["summary"]
    done = sz.get("repeats_done", sz["repeats"])
    n_eval = sz.get("n_eval", N_EVAL)
    wall = t.get("wall_time_s_all_sessions", t["wall_time_s"])
    n_roll = t.get("rollouts_all_sessions") or t["rollouts"]
    paper = done >= PAPER_REPEATS and sz["updates"] >= 10 and sz["rollouts"] >= 10
    L = ["# Learning the insertion skill by PI^BB from Table I (A.1 §III-B, Fig. 4)", "",
         f"Command: `RECONCELL_LEARN_UPDATES={sz['updates']} RECONCELL_LEARN_ROLLOUTS={sz['rollouts']} reconcell "
         f"experiment learning-insertion --trials {sz['repeats']} --workers {t['workers']}` (seeds from {SEED}, "
         f"evaluation scenes from {EVAL_SEED}, commit {d.get('commit') or git_commit()}). Wall time {wall:.0f} s for "
         f"{n_roll} roll-outs ({60 * n_roll / max(wall, 1e-9):.1f} roll-outs/min) on {t['workers']} worker "
         f"process{'es' if t['workers'] != 1 else ''}, 2 cores shared with other jobs (niced).", "",
         ("**Paper size**" if paper else f"**Size that ran: {done} of {sz['repeats']} repeats**") +
         f" of {sz['updates']} updates × K = {sz['rollouts']} roll-outs (paper: 10 repeats, K = 10, updates not "
         f"published), learning {', '.join(sz['params'])} (7 of Table I's 18) from Table I exactly, σ₀ = "
         f"{100 * sz['sd0_frac']:.0f} % of each box. Every roll-out's peg board is offset uniformly in "
         f"±{1e3 * sz.get('offset_half_range_m', OFFSET):g} mm (x, y), sensor model on, both from the roll-out's seed "
         "(not ±0.5 mm: below).", "",
         "Jobs finished per object × method: " + ", ".join(f"{k} {len(v)}" for k, v in d["runs"].items()) + ".", "",
         "![cost per update](learning-insertion.png)", "",
         f"Evaluation: Table I and each repeat's learned mean on the same {n_eval} perturbed scenes.", "",
         "| Table I (no learning) | " + " | ".join(d.get("start_eval", {})) + " |",
         "|---|" + "---|" * len(d.get("start_eval", {})),
         "| succeeded | " + " | ".join(f"{sum(e['outcome'] == 'succeeded' for e in v)}/{len(v)} "
                                       f"({', '.join(sorted({str(e['failure_reason']) for e in v if e['outcome'] != 'succeeded'})) or '–'})"
                                       for v in d.get("start_eval", {}).values()) + " |", "",
         "| object | method | repeats | mean cost, first → last update (sd over repeats, last) | insertion-phase cost, first → last | Table I: success, insertion phase [s] | learned mean: success, insertion phase [s] | Table I → learned: success (McNemar p), insertion phase (Wilcoxon p) |",
         "|---|---|---|---|---|---|---|---|"]
    for key, v in s.items():
        if not isinstance(v, dict) or "cost_mean" not in v:
            continue
        obj, method = key.split("_")
        ic = v.get("insertion_cost_mean")
        st = v.get("start_to_learned")
        st_t = st["t_insert_both_succeed"] if st else None
        L.append(f"| {obj} | {method.upper()} | {v['repeats']} | {v['cost_mean'][0]:.3f} → {v['cost_mean'][-1]:.3f} "
                 f"({v['cost_sd_over_repeats'][-1]:.3f}) | "
                 f"{'–' if ic is None else f'{ic[0]:.3f} → {ic[-1]:.3f}'} | "
                 f"{_start_cell(v)} | "
                 f"{100 * v['final_success']:.0f} %, {fmt(v['final_t_insert']['mean'])} ± {fmt(v['final_t_insert']['sd'])} "
                 f"(n = {v['final_t_insert']['n']}) | "
                 + ("–" if not st else f"+{st['now_succeed']} / −{st['now_fail']} of {st['pairs']} (p = {_p(st['mcnemar_p'])}), "
                    f"{fmt(st_t['mean_diff'], '+.2f')} s over {st_t['n']} pairs (p = {_p(st_t['wilcoxon_p'])})") + " |")
    L += ["", "BT vs FSM after learning, paired over the repeats (same job seed, so the same scenes per roll-out; "
          "per repeat: the learned mean's insertion-phase time averaged over the evaluation scenes it succeeded on, "
          "and its success rate):", "",
          "| object | BT's insertion phase faster than the FSM's | repeats paired | t-test p | Wilcoxon p | success BT vs FSM | Wilcoxon p (success) | at Table I (no learning) | paper |",
          "|---|---|---|---|---|---|---|---|---|"]
    for obj in OBJECTS:
        a, c = s.get(f"{obj}_bt_faster_final"), s.get(f"{obj}_bt_vs_fsm")
        if c is None:
            L.append(f"| {obj} | not run yet | | | | | | | {100 * PAPER[obj]:.1f} % |")
            continue
        ti, su = c["t_insert"], c["success"]
        b0 = s.get(f"{obj}_bt_faster_start")
        L.append(f"| {obj} | {'–' if a is None else f'{100 * a:+.1f} %'} | {ti['n']} | {_p(ti['t_p'])} | "
                 f"{_p(ti['wilcoxon_p'])} | {fmt(100 * su['mean_a'], '.0f')} % vs {fmt(100 * su['mean_b'], '.0f')} % | "
                 f"{_p(su['wilcoxon_p'])} | {'–' if b0 is None else f'{100 * b0:+.1f} %'} | {100 * PAPER[obj]:.1f} % |")
    L += _not_reproduced(s)
    L += ["", "What the repeats learned: the learned mean of each parameter, mean ± sd over the repeats, beside Table I; "
          "and the repeats whose learned mean succeeded on no evaluation scene (they are left out of the paired "
          "insertion-phase test above).", "",
          "| arm | " + " | ".join(PARAMS) + " | repeats failing every evaluation scene |",
          "|---|" + "---|" * (len(PARAMS) + 1),
          "| Table I | " + " | ".join(f"{TABLE1[p]:g}" for p in PARAMS) + " | |"]
    for arm, reps in d["runs"].items():
        if not reps:
            continue
        vals = {p: [r["mean"][p] for r in reps if p in r.get("mean", {})] for p in PARAMS}
        dead = [r for r in reps if not any(e["outcome"] == "succeeded" for e in r["eval"])]
        why = ", ".join(f"#{r['repeat']} ({sum(map(sum, r['success']))} of {sum(map(len, r['success']))} roll-outs "
                        f"succeeded while learning)" for r in dead) or "none"
        L.append(f"| {arm} | " + " | ".join(f"{np.mean(v):.3g} ± {np.std(v):.2g}" if v else "–" for v in vals.values()) + f" | {why} |")
    L += ["", "With n repeats the exact two-sided Wilcoxon p is at least 2/2ⁿ (0.25 for n = 3, 0.0625 for n = 5, "
          "0.002 for n = 10): below 5 repeats only the t-test can reach p < 0.05.", "",
          "## Simulation settings that change these numbers", "",
          "- Start: Table I exactly; with its a_rz = 3.228 N·m the welded box A jams or times out in this simulation "
          "(bt-vs-fsm-table1, and every Table I evaluation of A above), so there is something to learn. The learned "
          "means did not mainly lower a_rz (it stays near 3 N·m): the table of learned values says what moved.",
          "- A.4 §3.2's 10 N stop while searching is off (f_search_stop = 100 N, its maximum): it is the exception "
          "loop's trigger, not part of A.1's skill, and with it Table I stopped on A at ≈ 8 s in 5 of 5 evaluation "
          "scenes (search_force_limit) before the wiggle could work (measured in a first run of this protocol).",
          "- eq. 11 counts a failure at t_max (J = 1 + e^d), however early a guard ended it (core/learning/cost.py): "
          "with t_exe/t_max the first run's PI^BB learned to fail sooner (a_z 4.9 → 8.5 N in 6 updates).",
          "- eq. 11's d of a failure is the distance to the goal **where the roll-out ended** (`d_final`, m), not the "
          "run's mean distance: the mean is mostly the approach (76 mm for a peg that never entered the hole), and "
          "from Table I PI^BB learned from that (K_xyz 524 → 10 N/m in 5 updates, measured 2026-12-24) instead of "
          "how deep the peg got (core/learning/cost.py).",
          "- The board offset is ±0.05 mm, not ±0.5 mm: the pressed peg A does not slide under the wiggle in this "
          "simulator, so a fresh insertion absorbs ≈ 0.1 mm only (measured at a_rz = 0.5 N·m: 0, (±0.05, −0.05), "
          "(+0.05, +0.05) mm, +0.1 mm in x and ±0.1 mm in y succeed; (−0.05, +0.05), −0.1 mm in x and ±0.2–0.3 mm "
          "time out at the rim); at ±0.5 mm every roll-out of a 5-update job timed out at the rim whatever its "
          "parameters, so every cost was the same and nothing could be learned (OFFSET in "
          "core/experiments/learning_insertion.py).",
          "", *clearance_md(OBJECTS), "",
          "- B and C scale a_rx, a_ry by their simulated clearance over A's and stop the approach 20 mm above the "
          "hole (core/skills/insertion_params.py).",
          f"- t_max = {T_MAX:g} s per roll-out; d is in m, so a failure costs 2.0–2.04 (40 mm left: 2.041) and PI^BB's "
          "normalised costs (eq. 13) rank failures by how deep the peg got.",
          "- The insertion-phase time is chaotic to ±0.1 s (core/skills/README.md), so small differences are noise.",
          f"- {describe_sensing(per_rollout=True)}",
          "- The learned means become the preset `learned` of insertion (core/skills/learned_insertion.json, per "
          "object and method: the repeat whose evaluation cost least; objects without a job of their own get A's).",
          ""]
    return L
