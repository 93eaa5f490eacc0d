"""Transfer (A.1 §III-C, Fig. 5–6): the policy learned on object A (reports/learning-insertion.json)
run zero-shot on B, C and D, BT vs FSM, then fine-tuned from A on each object.

- **Zero-shot**: the paper runs "the policies learned from Object A" 100 times per object. Here
  the policy is the final PI^BB distribution N(ξ, Σ) of A (the repeat whose learned mean cost
  least), and each run draws its parameters from it (clipped, eq. 10) with the run's seed, so
  the runs differ as the paper's do (there, the real robot's noise). The object's own defaults
  (depth goal, tilt scale, approach height; core/skills/insertion_params.py) stay.
- **Fine-tuning**: PI^BB from A's learned mean (σ₀ as in learning-insertion) on B, C and D (the
  paper gives numbers for B and D);
  two measures of convergence: the first update whose mean roll-out cost is below the success
  boundary J = 1 (:func:`convergence_update`), and the first from which the mean cost stays
  within :data:`SETTLE_TOL` of where the run ends (:func:`settled_update`: the learning of the
  time, after every roll-out already succeeds). Variance as the paper's Fig. 6 ("the experiment
  is conducted five times, … the shaded area indicating the variance"): of the mean cost per
  update across the repeats, averaged over the updates; the within-update spread of the last
  update is reported beside it. Paper: B converges 33.3 % faster with the BT and −49.4 %
  variance; D 1.7× faster, −66.2 % variance (5 repeats).

Run: ``reconcell experiment transfer [--trials RUNS] [--workers W]`` (RUNS zero-shot runs per
object and method, paper 100; fine-tuning sizes from ``RECONCELL_LEARN_UPDATES``/``_ROLLOUTS``
and ``RECONCELL_LEARN_REPEATS``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.cell.sensors import describe_sensing, sensor_seed
from core.experiments import REPORTS_DIR
from core.experiments.learning_common import Runner, size, t_insert
from core.experiments.learning_insertion import METHODS, OFFSET, PARAMS, START, job_config
from core.experiments.report import fmt, git_commit, mcnemar_exact, stats, wilson, write
from core.learning.pibb import rollout_rng
from core.learning.rollout import RolloutSpec
from core.learning.space import make_space

NAME = "transfer"
SEED = 20240530
OBJECTS = ("B", "C", "D")
#: fine-tuned objects: all three, as the paper (it gives numbers for B and D; C "consistently outperforms")
FINE_OBJECTS = ("B", "C", "D")
PAPER_RUNS = 100
UPDATES, ROLLOUTS, REPEATS = 10, 10, 5  # the paper's fine-tuning: 5 runs per object
#: relative band around the median of the last three updates' mean cost that a run has "settled" into
SETTLE_TOL = 0.1
PAPER = {"success_gain_overall": 0.227, "B_faster": 0.333, "B_var": -0.494, "D_faster": 1.7, "D_var": -0.662}


def learned_policy(method: str, source: Path) -> dict:
    """A's learned mean and σ for ``method`` from learning-insertion's JSON (its best repeat)."""
    d = json.loads(source.read_text())
    reps = d["runs"][f"A_{method}"]
    if not reps:
        raise ValueError(f"{source} has no finished repeat of A_{method}")
    best = min(reps, key=lambda r: float(np.mean([e["cost"] for e in r["eval"]])))
    ev = best["eval"]
    return {"mean": best["mean"], "repeat": best["repeat"],
            "final": {"cost": float(np.mean([e["cost"] for e in ev])),
                      "success": sum(e["outcome"] == "succeeded" for e in ev) / len(ev), "n": len(ev)},
            "sd": best.get("sd") or None}


def zero_shot_specs(policy: dict, obj: str, method: str, n: int) -> list[RolloutSpec]:
    space = make_space("insertion", PARAMS)
    mu = np.array([policy["mean"][p] for p in PARAMS])
    sd = np.array(policy["sd"]) if policy.get("sd") else 0.05 * space.span()
    out = []
    for i in range(n):
        x = space.clip(mu + sd * rollout_rng(SEED, ord(obj), i).standard_normal(len(PARAMS)))
        # seed: the run's sensor noise (core.learning.rollout), shared by BT and FSM like the parameters
        # the scene perturbed as in learning-insertion (board offset, sensor noise), run i's the
        # same for BT and FSM: a paired comparison
        out.append(RolloutSpec("insertion", {**START, "object": obj, "method": method, **space.as_dict(x)},
                               seed=sensor_seed(SEED, 1000 * ord(obj) + i), k=i, offset_half_range=OFFSET))
    return out


def convergence_update(cost_means: list[float]) -> int | None:
    """1-based index of the first update with mean cost < 1 (the success boundary), or None."""
    for i, c in enumerate(cost_means):
        if c < 1.0:
            return i + 1
    return None


def settled_update(cost_means: list[float], tol: float = SETTLE_TOL) -> int:
    """1-based index of the first update from which every mean cost is within ``tol`` (relative)
    of the run's final level, the median of its last three updates (all of them when fewer)."""
    level = float(np.median(cost_means[-3:]))
    at = len(cost_means)
    for i in range(len(cost_means) - 1, -1, -1):
        if abs(cost_means[i] - level) > tol * level:
            break
        at = i + 1
    return at


def between_repeat_variance(reps: list[dict]) -> float | None:
    """Variance of the mean cost per update across the repeats (ddof 1), averaged over the
    updates all repeats have; None with fewer than two repeats."""
    if len(reps) < 2:
        return None
    n = min(len(r["cost_mean"]) for r in reps)
    c = np.array([r["cost_mean"][:n] for r in reps], dtype=float)
    return float(np.mean(np.var(c, axis=0, ddof=1)))


def _relative(bt: float | None, fsm: float | None) -> float | None:
    return (bt - fsm) / fsm if bt is not None and fsm else None


def run(trials: int | None = None, workers: int = 2, out_dir: Path | None = None,
        source: Path | None = None) -> dict:
    n = trials or PAPER_RUNS
    updates, k, repeats = size("UPDATES", UPDATES), size("ROLLOUTS", ROLLOUTS), size("REPEATS", REPEATS)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    source = Path(source or REPORTS_DIR / "learning-insertion.json")
    if not source.exists():
        raise ValueError(f"transfer needs A's learned policy: run `reconcell experiment learning-insertion` first "
                         f"({source} is missing)")
    policies = {m: learned_policy(m, source) for m in METHODS}
    runner = Runner(workers)
    zero: dict = {}
    fine: dict = {}
    try:
        for obj in OBJECTS:
            for m in METHODS:
                res = runner.evaluate(zero_shot_specs(policies[m], obj, m, n))
                ok = [r for r in res if r["outcome"] == "succeeded"]
                print(f"  zero-shot {obj} {m}: {len(ok)}/{n} succeeded", flush=True)
                zero[f"{obj}_{m}"] = {"runs": n, "succeeded": len(ok), "ci95": list(wilson(len(ok), n)),
                                      "ok": [r["outcome"] == "succeeded" for r in res],
                                      "t_exe": stats(r["t_exe"] for r in ok),
                                      "t_insert": stats(t_insert(r) for r in ok),
                                      "failures": [r.get("failure_reason") for r in res if r["outcome"] != "succeeded"]}
        for obj in FINE_OBJECTS:
            for m in METHODS:
                reps = []
                for rep in range(repeats):
                    start = {p: policies[m]["mean"][p] for p in PARAMS}
                    cfg = job_config(obj, m, SEED + 10 * rep + ord(obj), updates, k, workers, start=start)
                    s = runner.learn(cfg, f"fine-tune {obj}_{m} #{rep}")
                    cm = [h["cost_mean"] for h in s["history"]]
                    reps.append({"cost_mean": cm, "cost_sd_last": s["history"][-1]["cost_sd"],
                                 "converged_at": convergence_update(cm), "settled_at": settled_update(cm),
                                 "mean": s["mean"]})
                fine[f"{obj}_{m}"] = reps
    finally:
        runner.close()
    data = {"policies": policies, "zero_shot": zero, "fine_tuning": fine, "timing": runner.timing(), "commit": git_commit(),
            "sizes": {"zero_shot_runs": n, "updates": updates, "rollouts": k, "repeats": repeats},
            "summary": summarise(zero, fine)}
    write(out_dir, NAME, _md(data), data)
    return data


def summarise(zero: dict, fine: dict) -> dict:
    tot = {m: sum(zero[f"{o}_{m}"]["succeeded"] for o in OBJECTS) for m in METHODS}
    runs = {m: sum(zero[f"{o}_{m}"]["runs"] for o in OBJECTS) for m in METHODS}
    out = {"zero_shot_success": {m: tot[m] / runs[m] for m in METHODS}}
    out["zero_shot_gain"] = out["zero_shot_success"]["bt"] - out["zero_shot_success"]["fsm"]
    # McNemar over the (object, run) pairs: run i of an object has the same scene for BT and FSM
    pairs = [(b, f) for o in OBJECTS if "ok" in zero[f"{o}_bt"]
             for b, f in zip(zero[f"{o}_bt"]["ok"], zero[f"{o}_fsm"]["ok"])]
    only_bt, only_fsm = sum(b and not f for b, f in pairs), sum(f and not b for b, f in pairs)
    out["zero_shot_pairs"] = {"n": len(pairs), "only_bt": only_bt, "only_fsm": only_fsm,
                              "mcnemar_p": mcnemar_exact(only_bt, only_fsm)}
    for o in FINE_OBJECTS:
        reps = {m: fine[f"{o}_{m}"] for m in METHODS}
        conv = {m: [r["converged_at"] for r in reps[m]] for m in METHODS}
        settled = {m: [r.get("settled_at") or settled_update(r["cost_mean"]) for r in reps[m]] for m in METHODS}
        settled_mean = {m: float(np.mean(settled[m])) for m in METHODS}
        var = {m: float(np.mean([r["cost_sd_last"] ** 2 for r in reps[m]])) for m in METHODS}
        between = {m: between_repeat_variance(reps[m]) for m in METHODS}
        out[o] = {"converged_at": conv, "settled_at": settled, "settled_mean": settled_mean,
                  # > 0: the BT settles that fraction of the FSM's updates sooner (paper: B 33.3 %)
                  "settled_faster": 1.0 - settled_mean["bt"] / settled_mean["fsm"],
                  "between_repeat_var": between, "between_var_change": _relative(between["bt"], between["fsm"]),
                  "last_cost_var": var, "var_change": _relative(var["bt"], var["fsm"])}
    return out


def _md(d: dict) -> list[str]:
    t, sz, s = d["timing"], d["sizes"], d["summary"]
    L = ["# Transfer from object A to B, C, D (A.1 §III-C, Fig. 5–6)", "",
         f"Command: `RECONCELL_LEARN_UPDATES={sz['updates']} RECONCELL_LEARN_ROLLOUTS={sz['rollouts']} "
         f"RECONCELL_LEARN_REPEATS={sz['repeats']} reconcell experiment transfer --trials {sz['zero_shot_runs']} "
         f"--workers {t['workers']}` (seed {SEED}, commit {d.get('commit') or git_commit()}). Wall time {t['wall_time_s']:.0f} s for "
         f"{t['rollouts']} roll-outs ({t['sim_time_s']:.0f} s simulated) on {t['workers']} worker process{'es' if t['workers'] != 1 else ''} "
         "(2 cores shared with other jobs).", "",
         (f"**Reduced size**: {sz['zero_shot_runs']} zero-shot runs per object and method (paper 100), fine-tuning "
          f"{sz['repeats']} repeat(s) of {sz['updates']} updates × K = {sz['rollouts']} on {', '.join(FINE_OBJECTS)} (paper 5 repeats on B, C, D). Full: "
          "`RECONCELL_LEARN_REPEATS=5 RECONCELL_LEARN_ROLLOUTS=10 reconcell experiment transfer --trials 100`."
          if sz["zero_shot_runs"] < PAPER_RUNS or sz["repeats"] < REPEATS or sz["rollouts"] < ROLLOUTS else
          f"**The paper's size**: {sz['zero_shot_runs']} zero-shot runs per object and method, fine-tuning {sz['repeats']} "
          f"repeats of {sz['updates']} updates × K = {sz['rollouts']} on {', '.join(FINE_OBJECTS)} (the paper does not "
          "publish its number of updates)."), "",
         "A's policies (reports/learning-insertion.json, the repeat whose learned mean cost least): "
         + "; ".join(f"{m.upper()}: " + ", ".join(f"{k} = {v:.3g}" for k, v in d["policies"][m]["mean"].items())
                     for m in METHODS), "",
         ]
    space = make_space("insertion", PARAMS)
    at = [f"{p} (BT {d['policies']['bt']['mean'][p]:.3g}, FSM {d['policies']['fsm']['mean'][p]:.3g})"
          for p, lo, hi in zip(space.names, space.lower, space.upper)
          if all(p in d["policies"][m]["mean"] for m in METHODS)
          and all(min(abs(d["policies"][m]["mean"][p] - lo), abs(d["policies"][m]["mean"][p] - hi)) < 0.01 * (hi - lo)
                 for m in METHODS)]
    if at:
        L += [f"At a bound of its box (eq. 10) in both policies: {', '.join(at)}.", ""]
    L += ["## Zero-shot", "", "| object | BT success | FSM success | BT t_exe [s] | FSM t_exe [s] | failures BT / FSM |",
          "|---|---|---|---|---|---|"]

    def fails(z):
        c: dict = {}
        for r in z["failures"]:
            c[r] = c.get(r, 0) + 1
        return ", ".join(f"{k} × {v}" for k, v in c.items()) or "none"

    for o in OBJECTS:
        b, f = d["zero_shot"][f"{o}_bt"], d["zero_shot"][f"{o}_fsm"]
        L.append(f"| {o} | {b['succeeded']}/{b['runs']} | {f['succeeded']}/{f['runs']} | {fmt(b['t_exe']['mean'])} | "
                 f"{fmt(f['t_exe']['mean'])} | {fails(b)} / {fails(f)} |")
    zs = s["zero_shot_success"]
    L += ["", f"Overall: BT {100 * zs['bt']:.0f} %, FSM {100 * zs['fsm']:.0f} %: {100 * s['zero_shot_gain']:+.1f} "
          f"points (paper: +{100 * PAPER['success_gain_overall']:.1f} %)" + _pairs_text(s.get("zero_shot_pairs")) + ".", "",
          "## Fine-tuning from A", "",
          "| object | method | mean cost per update | first update with mean cost < 1 | settled from update | cost variance, last update |",
          "|---|---|---|---|---|---|"]
    for o in FINE_OBJECTS:
        for m in METHODS:
            for r in d["fine_tuning"][f"{o}_{m}"]:
                L.append(f"| {o} | {m.upper()} | {', '.join(f'{c:.3f}' for c in r['cost_mean'])} | "
                         f"{r['converged_at'] if r['converged_at'] is not None else 'not within the run'} | "
                         f"{r.get('settled_at') or settled_update(r['cost_mean'])} | {r['cost_sd_last'] ** 2:.4f} |")
    L += ["", f"Settled: the first update from which the mean cost stays within {100 * SETTLE_TOL:.0f} % of the median of "
          "the run's last three updates. Variance across repeats: of the mean cost per update, averaged over the updates "
          "(the paper's Fig. 6 shades the variance over its five runs).", "",
          "| object | settled from update, BT / FSM (mean) | BT settles sooner by | variance across repeats, BT / FSM | "
          "change | within-update variance, last update, change |", "|---|---|---|---|---|---|"]
    for o in FINE_OBJECTS:
        so = s[o]
        sm, bv = so.get("settled_mean"), so.get("between_repeat_var") or {}
        L.append(f"| {o} | {fmt(sm['bt']) if sm else '–'} / {fmt(sm['fsm']) if sm else '–'} | {_pct(so.get('settled_faster'))} | "
                 f"{fmt(bv.get('bt'), '.4f')} / {fmt(bv.get('fsm'), '.4f')} | {_pct(so.get('between_var_change'))} | {_pct(so['var_change'])} |")
    L += ["", "Paper: B converges 33.3 % faster with the BT, −49.4 % variance; D 1.7× faster, −66.2 % variance.", ""]
    L += ["", "## Simulation settings that change these numbers", "",
          "- Object C's clearance is simulated at 0.05 mm (paper 0.025 mm); B and C scale a_rx, a_ry by 0.5 and stop "
          "the approach 20 mm above the hole (per-object defaults from geometry; the paper publishes none).",
          "- The zero-shot runs draw their parameters from A's final PI^BB distribution (the paper's runs vary by "
          f"the real robot's noise); each run's board is offset in ±{1e3 * OFFSET:g} mm and meets its own seeded "
          "sensor noise, the same for BT and FSM.",
          f"- {describe_sensing(per_rollout=True)}",
          "- A's policies were learned from Table I (learning-insertion); the other parameters are learning-insertion's "
          f"start (Table I, A.4's search stop off); t_max = 15 s: {_b_nominal()}, so a timeout (J ≥ 1) is B's usual "
          "failure here.", ""]
    return L


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:+.1f} %"


def _pairs_text(p: dict | None) -> str:
    if not p:
        return ""
    return (f"; paired over {p['n']} (object, run) scenes: {p['only_bt']} only the BT, {p['only_fsm']} only the FSM "
            f"succeeded, McNemar p = {p['mcnemar_p']:.2g}")


def _b_nominal(source: Path | None = None) -> str:
    """Object B's nominal run with the skill's defaults, as insertion-objects last measured it
    (read from its JSON, not quoted: it changes with the simulation's settings)."""
    try:
        d = json.loads(Path(source or REPORTS_DIR / "insertion-objects.json").read_text())
        r = next(t for t in d["trials"] if t["label"] == "B:nominal")
    except (OSError, ValueError, KeyError, StopIteration):
        return "object B's nominal run with the skill's defaults is the slowest of the objects (reports/insertion-objects.md)"
    if r["outcome"] != "succeeded":
        return f"object B's nominal run with the skill's defaults {r['outcome']} (reports/insertion-objects.md)"
    return (f"object B's nominal run with the skill's defaults takes {r['t_exe']:.1f} s of its {r['t_max']:g} s "
            "(reports/insertion-objects.md)")
