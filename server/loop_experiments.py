"""The exception loop's experiments through the real server and the person-like simulated
operator (issues 10, 20; A.4 §4.3). They need a live server, so they live with the server's tools
(``reconcell experiment exception-loop`` / ``exception-campaign``; server/cli.py registers them
beside core/experiments' registry, which never imports the server).

``exception-loop``: (1) a −6 mm board offset in x: the operator corrects once, the repeat is
resolved alone; (2) in teach mode corrections for −6 and −4 mm, then (autonomous) −5 mm is
resolved by LWR over both.

``exception-campaign``: the same ``trials`` faults (seed 0) under each arm — a fresh server and
knowledge base per arm, the loop's policy set over REST (server.services.strategies.POLICIES):
(a) ``retry`` the same target up to 2 more times (ReconCycle's own wrapper); (b) ``search`` the
same target with probes ±2 mm along x and y; (c) ``context`` the classifier's magnitude, no stored
correction (with the probes); (d) ``full`` the loop; (e) ``no_probes`` the loop without the probes.
The arms that learn nothing — a, b, c keep no state from one fault to the next — run only on the
last 20 faults, where their figure is read. ``--hard`` (the default) draws offsets in x and y
together (the main axis 1–10 mm, the other ±1 mm), and the part shifted in the gripper by up to
±0.3 mm per axis; object A, or (``--objects A,D``) A and D drawn per fault, each classified by
its own shipped context model (report ``…-AD``). Fixture yaw is not injected: the fault API moves
fixtures in x and y only, and the insertion absorbs no yaw the issue asks for (A fails at ±0.5°, D
at ±2°: tests/test_insertion_yaw_tolerance.py), so yaw needs a rotational correction first.

Per fault: resolved alone (succeeded without the operator), operator corrections and their wall
time (from noticing to finish), attempts (skill starts), the strategy's end error against the
ground truth. At the end of the ``full`` arm, the study of the knowledge base: for every
strategy use, the end predicted by LWR over the latest 1, 2, 4, 8 corrections of its class, by
the nearest single correction and by the latest one, against the ground truth (the same queries).

Simulation deviation stated with every number: the simulated hole's clearance is 0.1 mm (peg A),
no chamfer; the insertion's wiggle finds the hole only within ±0.1 mm, so a resumed attempt runs
a spiral search out to 1.2 mm (core/skills/spiral_search.py) — the stand-in for the paper's more
forgiving parts. Timings: exception → robot holding (sim s) and classification → strategy start
(wall ms) are read from the exception records and the run telemetry.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import httpx
import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import binomtest

from core.exceptions.cli import D_MODEL, DEFAULT_MODEL
from core.exceptions.labels import goal_base
from core.exceptions.strategy import class_axis, classifier_offset_base, propose
from core.experiments.report import git_commit
from server.db import ExceptionRow
from server.operator import PROFILES, SimulatedOperator
from server.services.strategies import context_of, exception_pose
from server.settings import Settings
from server.testing import LiveServer, wait_run

FINAL = ("succeeded", "failed", "aborted")
ARMS = ("retry", "search", "context", "full", "no_probes")
LEARNING_ARMS = ("full", "no_probes")  # the others keep nothing from one fault to the next
ARM_NAMES = {"retry": "(a) retry without context, ≤ 2 retries", "search": "(b) search only: zero shift + probes",
             "context": "(c) context only: the classifier's aim, no correction", "full": "(d) full loop",
             "no_probes": "(e) full loop without probes"}
GRASP_MAX = 0.0003  # m per axis, the hard campaign's random part offset in the gripper (per fault)
MINOR_MAX = 0.001  # m, the hard campaign's board offset along the other axis (per fault)
#: m, tool x and y: ``--batch``'s systematic part offset in the gripper — a batch of parts from a
#: magazine mounted off its taught place, so every grasp holds the part the same 1.5 mm off the
#: gripper's centre along its x (base x: across the fault's axis for y faults, along it for x
#: faults), plus the random ±GRASP_MAX. The context model was trained on centred grasps: its
#: magnitude says where the board is, not where the peg must go; a person guiding the peg into the
#: hole corrects it without knowing it. It is the cell's error that only the operator's
#: corrections carry (issue 20: "faults whose fix is not the classifier's magnitude"). What the
#: model makes of it, measured live (2026-12-24; board ±0.3 mm across): y+3, y+6, y+9 labelled
#: right within 0.2 mm and flagged novel; y−3 (as y−2), y−6, y−9 right and known; x+6.7 right,
#: x−6 right and novel, x+3, x+8.7, x−3, x−9 as 'y / y+ / y+1', novel. Other sizes measured:
#: 1.0 mm along x changed no label; along the gripper's y, 1.5 mm toward the hole's −y side left
#: x+6 right while 1.5 mm the other way made it x−1, and 1.2 mm with the board ±1 mm across made
#: x+6.73 x−1 and x+8.72 y+1 (that model's data set had offsets along one axis only). The model
#: trained on the cell protocol since (core/exceptions/dataset.py, version 4: ≤ 1 mm across, the
#: peg ≤ 2 mm off centre) names all 50 of this campaign's faults right at level 2 when simulated
#: offline (37/50 before; tests/test_exceptions_model_guard.py).
GRASP_BIAS = (0.0015, 0.0)
HTTP_TIMEOUT = 60.0  # s: a loaded 2-core machine answers a 10 s telemetry read slowly


def _model() -> str:
    p = Path(os.environ.get("RECONCELL_EXCEPTION_MODEL") or DEFAULT_MODEL)
    if not p.exists():
        raise ValueError(f"the exception-context model {p} is missing: run `reconcell exceptions train` "
                         f"(or set RECONCELL_EXCEPTION_MODEL)")
    return str(p)


def _hold_time(c, rid: int, t_exc: float) -> dict | None:
    """How the robot stops: the cell installs its hold in the failing tick (0 ms by
    construction); measured here from the run's telemetry: the TCP's largest speed and travel
    in the 50 ms after the exception, and the first time after it below 1 mm/s (sim s)."""
    tel = c.get(f"/api/runs/{rid}/telemetry", params={"fields": "v_tcp,p_tcp", "rate": 1000}).json()
    t = np.asarray(tel["t"])
    if not len(t):
        return None
    v = np.linalg.norm(np.asarray(tel["series"]["v_tcp"], float)[:, :3], axis=1)
    p = np.asarray(tel["series"]["p_tcp"], float)
    win = np.flatnonzero((t >= t_exc - 1e-9) & (t <= t_exc + 0.05))
    if not len(win):
        return None
    slow = [i for i in np.flatnonzero(t >= t_exc - 1e-9) if v[i] < 0.001]
    return {"v_max_50ms": float(v[win].max()), "travel_50ms": float(np.linalg.norm(p[win] - p[win[0]], axis=1).max()),
            "below_1mm_s": float(t[slow[0]] - t_exc) if slow else None}


# ---- faults ---------------------------------------------------------------------------------------
def simple_faults(n: int, seed: int = 0) -> list[dict]:
    """Issue 10's campaign: a board offset in x or y, 1–10 mm (whole mm), either sign."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        mag = int(rng.integers(1, 11)) * 1e-3 * (1 if rng.random() < 0.5 else -1)
        dx, dy = (mag, 0.0) if rng.random() < 0.5 else (0.0, mag)
        out.append({"dx": dx, "dy": dy, "grasp_dx": 0.0, "grasp_dy": 0.0})
    return out


def hard_faults(n: int, seed: int = 0, bias: bool = False, objects: tuple[str, ...] = ("A",)) -> list[dict]:
    """Issue 20's campaign: the main axis 1–10 mm (continuous), either sign, the other axis
    ±MINOR_MAX, the part offset in the gripper GRASP_BIAS (``bias``) ± GRASP_MAX per axis (m).
    ``objects`` more than one: each fault's insertion object drawn among them, from a stream of
    its own (the offsets are the same as with A alone)."""
    rng = np.random.default_rng(seed)
    pick = np.random.default_rng([seed, 5]).choice(len(objects), size=n) if len(objects) > 1 else np.zeros(n, int)
    out = []
    for i in range(n):
        main = rng.uniform(0.001, 0.010) * (1 if rng.random() < 0.5 else -1)
        minor = rng.uniform(-MINOR_MAX, MINOR_MAX)
        dx, dy = (main, minor) if rng.random() < 0.5 else (minor, main)
        g = rng.uniform(-GRASP_MAX, GRASP_MAX, 2) + (np.asarray(GRASP_BIAS) if bias else 0.0)
        out.append({"dx": round(dx, 6), "dy": round(dy, 6), "grasp_dx": round(float(g[0]), 6), "grasp_dy": round(float(g[1]), 6)})
        if len(objects) > 1:
            out[-1]["object"] = objects[int(pick[i])]
    return out


def _inject(c, f: dict) -> None:
    deadline = time.monotonic() + 300  # a cell still compiling its kernels on a loaded machine answers 409/503
    task = f"insertion_{f.get('object', 'A')}"  # the object's peg and the board: the run's scene
    while (r := c.post("/api/faults", json={"kind": "reset", "task": task})).status_code in (409, 503) \
            and time.monotonic() < deadline:
        time.sleep(1.0)
    assert r.status_code == 201, r.text
    if f.get("grasp_dx") or f.get("grasp_dy"):
        r = c.post("/api/faults", json={"kind": "tool_fault", "dx": f["grasp_dx"], "dy": f["grasp_dy"]})
        assert r.status_code == 201, r.text
    r = c.post("/api/faults", json={"kind": "perturb_fixture", "fixture": "peg_board", "dx": f["dx"], "dy": f["dy"]})
    assert r.status_code == 201, r.text


def _truth(f: dict, R_tcp: np.ndarray) -> np.ndarray:
    """Where the TCP must go across, relative to the nominal target (base, m): the board's
    offset less the part's offset in the gripper (tool axes → base by the TCP's rotation)."""
    return goal_base((f["dx"], f["dy"]), (f.get("grasp_dx", 0.0), f.get("grasp_dy", 0.0)), R_tcp)


# ---- one fault ------------------------------------------------------------------------------------
def one_fault(c, op, f: dict) -> dict:
    """Run insertion under fault ``f``; the operator answers every exception awaiting one."""
    _inject(c, f)
    params = {"object": f["object"]} if f.get("object", "A") != "A" else {}
    rid = c.post("/api/skills/insertion/runs", json={"params": params}).json()["id"]
    op_time, corrections, gave_up = 0.0, 0, False
    t0 = time.monotonic()
    while True:
        r = wait_run(c, rid, ("awaiting_operator", *FINAL), timeout=600.0)
        if r["status"] in FINAL:
            break
        exc = c.get(f"/api/exceptions/{r['exception_id']}").json()
        if op is None:  # no operator in this arm (_run_arm): the hand-over ends the fault
            c.post(f"/api/runs/{rid}/abort")
            corrections += 1
            continue
        try:
            rep = op.correct(exc)
        except TimeoutError as e:  # the operator gave up on this one: the fault counts as not resolved
            print(json.dumps({"fault_run": rid, "operator_gave_up": str(e)}), flush=True)
            c.post(f"/api/runs/{rid}/abort")
            corrections += 1
            gave_up = True
            continue
        op_time += rep.wall_s
        corrections += 1
        if not rep.finished:
            c.post(f"/api/runs/{rid}/abort")
    excs = [c.get(f"/api/exceptions/{e}").json() for e in r["exception_ids"] or []]
    first = excs[0] if excs else None
    res = (first or {}).get("resolution") or {}
    probes = [e for e in excs if (e.get("resolution") or {}).get("search_probe_of") is not None]
    last_strategy = next((e for e in reversed(excs) if (e.get("resolution") or {}).get("use_id") is not None
                          and (e.get("resolution") or {}).get("search_probe_of") is None), None)
    lres = (last_strategy or {}).get("resolution") or {}
    end = lres.get("end_rel_target_base")
    return {**f, "run_id": rid, "status": r["status"], "exceptions": len(excs),
            "attempts": len(excs) + (r["status"] == "succeeded"),
            "labels": [e["label_path"] for e in excs], "by": [((e.get("resolution") or {}).get("by")) for e in excs],
            "first_exception_id": first["id"] if first else None,
            "search_probes": len(probes), "strategy_uses": sum(1 for e in excs if (e.get("resolution") or {}).get("by") == "strategy"),
            "strategy_end_rel_target": end,
            "strategy_end_error": (None if end is None or last_strategy is None else
                                   _end_error(end, f, last_strategy, _R_tcp(c))),
            "resolved_alone": r["status"] == "succeeded" and corrections == 0 and bool(excs),
            "operator_corrections": corrections, "operator_gave_up": gave_up, "operator_wall_s": round(op_time, 2),
            "fault_wall_s": round(time.monotonic() - t0, 1),
            "strategy_start_ms": res.get("strategy_start_ms"), "classify_ms": (first or {}).get("classify_ms"),
            "hold_s": _hold_time(c, rid, first["t"]) if first else None,
            "resumed_shift_base": res.get("resumed_shift_base")}


def _end_error(end, f: dict, exc: dict, R_tcp: np.ndarray) -> list[float]:
    """The strategy's end (relative to its attempt's target) less the truth there (m, x y)."""
    params = exc.get("params") or {}
    truth = _truth(f, R_tcp) - [params.get("target_dx", 0.0), params.get("target_dy", 0.0)]
    return (np.asarray(end, float)[:2] - truth).round(6).tolist()


def _R_tcp(c) -> np.ndarray:
    """The TCP's rotation now (base; the insertion holds it while it searches), from /api/state."""
    w, x, y, z = c.get("/api/state").json()["quat_tcp"]
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def _server(tmp: Path, name: str = "loop", objects: tuple[str, ...] = ("A",)):
    """A live server without the 3D view; ``objects`` beyond A load their shipped context models
    beside A's (server/services/exceptions.py picks an exception's by its object)."""
    extra = (str(D_MODEL),) if "D" in objects else ()  # run_campaign admits A and D only
    return LiveServer(Settings(port=0, viewer=False, db_url=f"sqlite:///{tmp / f'{name}.db'}", cell_mode="fast",
                               exception_model=_model(), exception_models=extra))


# ---- exception-loop -------------------------------------------------------------------------------
def run_loop(trials: int | None, workers: int, out_dir: Path, profile: str = "expert") -> dict:
    out_dir = Path(out_dir)
    tmp = Path(tempfile.mkdtemp(prefix="reconcell-exception-"))  # a fresh database each time
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    steps = []

    def at(dx):
        return {"dx": dx, "dy": 0.0, "grasp_dx": 0.0, "grasp_dy": 0.0}
    with _server(tmp) as srv, httpx.Client(base_url=srv.url, timeout=HTTP_TIMEOUT) as c:
        op = SimulatedOperator(srv.url, profile=profile, seed=0, http_timeout=HTTP_TIMEOUT)
        steps.append({"step": "1a: -6 mm, first time", **one_fault(c, op, at(-0.006))})
        steps.append({"step": "1b: -6 mm again", **one_fault(c, op, at(-0.006))})
        # step 2 starts from an empty knowledge base: teach −6 and −4, then −5 alone
        for cid in [x["id"] for s in c.get("/api/strategies").json()["items"] for x in s["corrections"]]:
            c.delete(f"/api/corrections/{cid}")
        c.put("/api/strategies/autonomy", json={"autonomous": False})
        steps.append({"step": "2a: -6 mm, taught", **one_fault(c, op, at(-0.006))})
        steps.append({"step": "2b: -4 mm, taught", **one_fault(c, op, at(-0.004))})
        c.put("/api/strategies/autonomy", json={"autonomous": True})
        steps.append({"step": "2c: -5 mm by LWR", **one_fault(c, op, at(-0.005))})
        last = c.get(f"/api/runs/{steps[-1]['run_id']}").json()
        ex = c.get(f"/api/exceptions/{last['exception_ids'][0]}").json() if last["exception_ids"] else {}
        steps[-1]["lwr_correction_ids"] = (ex.get("resolution") or {}).get("correction_ids")
        steps[-1]["lwr_weights"] = (ex.get("resolution") or {}).get("weights")
        for s in steps:  # what the operator demonstrated: the corrections' displacement
            ids = [e for e in (c.get(f"/api/runs/{s['run_id']}").json()["exception_ids"] or [])]
            s["correction_ids"] = [c.get(f"/api/exceptions/{e}").json()["resolution"].get("correction_id") for e in ids]
            s["correction_ids"] = [x for x in s["correction_ids"] if x is not None]
            s["correction_displacement_base"] = [c.get(f"/api/corrections/{x}").json()["displacement_base"]
                                                 for x in s["correction_ids"]]
        kb = c.get("/api/strategies").json()
        op.close()
    out = {"profile": profile, "operator": PROFILES[profile].__dict__, "steps": steps, "strategies": kb,
           "wall_s": round(time.monotonic() - t0, 1), "load": [load0, os.getloadavg()[0]]}
    _write(out_dir, "exception-loop", out, _loop_md(out))
    return out


# ---- exception-campaign ---------------------------------------------------------------------------
def campaign_name(batch: bool, objects: tuple[str, ...] = ("A",)) -> str:
    """The report's name: ``exception-campaign``, ``-batch`` with the batch's grasp offset, and the
    objects (``-AD``) when more than A."""
    return ("exception-campaign-batch" if batch else "exception-campaign") + \
        (f"-{''.join(objects)}" if tuple(objects) != ("A",) else "")


def run_campaign(trials: int | None, workers: int, out_dir: Path, arms: tuple[str, ...] = ARMS,
                 profile: str = "expert", hard: bool = True, last: int = 20, baseline_operator: bool = True,
                 batch: bool = False, seed: int = 0, objects: tuple[str, ...] = ("A",)) -> dict:
    """Each arm on the same faults (module doc); the report collects the arms run so far (an arm
    run again replaces its earlier row), so arms may be run one at a time. ``batch``: the hard
    faults with every part held GRASP_BIAS off in the gripper (report exception-campaign-batch).
    ``seed``: the faults' seed; another seed's arms go into the same report as a replicate
    (keys ``arm/profile/seedS``), for the paired test over all the seeds run. ``objects``: the
    insertion objects the faults are drawn among (A, D; report ``…-AD``)."""
    n = trials or 50
    out_dir = Path(out_dir)
    bad = [a for a in arms if a not in ARMS]
    if bad or profile not in PROFILES:
        raise ValueError(f"arms must be among {', '.join(ARMS)} and profile one of {', '.join(PROFILES)}; "
                         f"got {arms}, {profile!r}")
    if batch and not hard:
        raise ValueError("--batch draws the hard faults with the batch's grasp offset: it cannot go with --simple")
    objects = tuple(objects)
    if not objects or len(set(objects)) != len(objects) or not set(objects) <= {"A", "D"} or "A" not in objects:
        raise ValueError(f"--objects must be A, or A with D (the objects with a shipped context model), "
                         f"each once; got {','.join(objects) or 'none'}")
    if len(objects) > 1 and not hard:
        raise ValueError("--objects beyond A goes with the hard faults, not --simple")
    name = campaign_name(batch, objects)
    if seed < 0:
        raise ValueError(f"--seed must be ≥ 0, got {seed}")
    faults = hard_faults(n, seed=seed, bias=batch, objects=objects) if hard else simple_faults(n, seed=seed)
    path = out_dir / f"{name}.json"
    prev = json.loads(path.read_text()) if path.exists() else {}
    same = prev.get("n") == n and prev.get("hard") == hard and "arms" in prev
    fault_model = {"minor_max_m": MINOR_MAX, "grasp_max_m": GRASP_MAX,
                   "grasp_bias_m": list(GRASP_BIAS) if batch else [0.0, 0.0],
                   **({"objects": list(objects)} if len(objects) > 1 else {})} if hard else None
    same = same and prev.get("fault_model") == fault_model
    out = prev if same else {"n": n, "hard": hard, "seed": 0, "fault_model": fault_model, "name": name, "arms": {}}
    for arm in arms:
        key = f"{arm}/{profile}" + (f"/seed{seed}" if seed else "")
        learning = arm in LEARNING_ARMS
        res = _run_arm(arm, profile, faults, learning=learning, last=last, operator=learning or baseline_operator,
                       objects=objects)
        res["seed"] = seed
        out["arms"][key] = res
        if arm == "full" and profile == "expert" and not seed:  # the index's headline figures
            out.update({k: res[k] for k in ("no_exception", "n_last", "resolved_alone_last20", "resolved_alone_all")})
            out["faults"] = res["faults"]
            out["lwr_study"] = res.get("lwr_study")
        _write(out_dir, name, out, _campaign_md(out))
        _campaign_plot(out_dir, out)
    return out


def _run_arm(arm: str, profile: str, faults: list[dict], learning: bool, last: int = 20,
             operator: bool = True, objects: tuple[str, ...] = ("A",)) -> dict:
    """One arm on ``faults`` (all of them if it learns, else the last ``last``). ``operator``
    False: an exception the arm hands over is not corrected — the run is aborted there and
    counted as an intervention without a time (for the arms that learn nothing, where the
    correction changes nothing later: it saves the machine the correction's realtime minutes)."""
    tmp = Path(tempfile.mkdtemp(prefix=f"reconcell-campaign-{arm}-"))  # a fresh database each arm
    commit = git_commit()  # the arms of one report may come from different runs
    first = 0 if learning else max(0, len(faults) - last)
    rows = []
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    with _server(tmp, arm, objects) as srv, httpx.Client(base_url=srv.url, timeout=HTTP_TIMEOUT) as c:
        assert c.put("/api/strategies/policy", json={"policy": arm}).status_code == 200
        op = SimulatedOperator(srv.url, profile=profile, seed=1, http_timeout=HTTP_TIMEOUT)
        for k in range(first, len(faults)):
            per_class = {s["level2"]: s["n_corrections"] for s in c.get("/api/strategies").json()["items"]}
            row = {"fault": k, "corrections_in_kb": sum(per_class.values()), "corrections_per_class": per_class,
                   **one_fault(c, op if operator else None, faults[k])}
            rows.append(row)
            print(json.dumps({"arm": arm, "profile": profile, **row}, default=str), flush=True)
        op.close()
        kb = c.get("/api/strategies").json()
        try:
            study = lwr_study(srv.service.kb, srv.service.db, srv.service.strategies._stop_offset, rows) \
                if learning else None
        except Exception as e:  # the arm's rows stand without it; the error goes into the report
            study = {"error": repr(e)}
    res = summarise(rows)
    res.update({"arm": arm, "profile": profile, "first_fault": first, "faults": rows, "strategies": kb, "commit": commit,
                "operator": operator,
                "lwr_study": study, "wall_s": round(time.monotonic() - t0, 1), "load": [load0, os.getloadavg()[0]]})
    return res


def summarise(rows: list[dict]) -> dict:
    """Fractions resolved alone, over the faults that raised an exception (one the skill's own
    search absorbs raises none: counted apart), operator figures, attempts."""
    exc = [r for r in rows if r["exceptions"] > 0]
    last = exc[-20:]
    def frac(rs):
        return float(np.mean([r["resolved_alone"] for r in rs])) if rs else float("nan")
    return {"n_faults": len(rows), "no_exception": len(rows) - len(exc), "n_last": len(last),
            "resolved_alone_last20": frac(last), "resolved_alone_all": frac(exc),
            "resolved_alone_last20_count": int(sum(r["resolved_alone"] for r in last)),
            "succeeded_all": float(np.mean([r["status"] == "succeeded" for r in exc])) if exc else float("nan"),
            "operator_interventions": int(sum(r["operator_corrections"] for r in rows)),
            "operator_wall_s": round(float(sum(r["operator_wall_s"] for r in rows)), 1),
            "mean_attempts": float(np.mean([r["attempts"] for r in exc])) if exc else float("nan")}


#: the study's predictors: name → (what, LWRParams overrides or None for the classifier alone)
PREDICTORS = {"all": "LWR over all the class's corrections (the loop's)",
              "context": "the classifier alone: sign · magnitude along; across its estimate (0 before ccca4cd) (baseline c's aim)",
              "nearest": "the nearest single correction", "latest": "the latest single correction",
              "lwr_1": "LWR, latest 1", "lwr_2": "LWR, latest 2", "lwr_4": "LWR, latest 4", "lwr_8": "LWR, latest 8"}


def lwr_study(kb, db, stop, rows: list[dict]) -> dict:
    """For every fault whose first exception a strategy answered: the end (relative to the
    attempt's target, along the class's axis and across) that LWR over the latest k of the
    corrections it drew on (k = 1, 2, 4, 8, all), the nearest single one (in the kernel's
    magnitude), the latest single one, and the classifier alone predict, less the ground truth — the same queries. ``kb``, ``db``: the arm's knowledge base
    and store (a finished arm's files can be studied again); ``stop``: the exception-record
    lookup of stop offsets for corrections stored without one."""
    per: dict[str, list] = {}
    for r in rows:
        if r["first_exception_id"] is None or (r["by"] or [None])[0] != "strategy":
            continue
        with db.read() as s:
            ex = s.get(ExceptionRow, r["first_exception_id"])
            ctx = context_of(ex)
            res = ex.resolution or {}
            _, R, _ = exception_pose(ex)
        ids = res.get("correction_ids") or []
        demos = {d.correction_id: d if d.stop_offset_base is not None else replace(d, stop_offset_base=stop(d.exception_id))
                 for d in kb.demonstrations(ctx.level2)}
        avail = [demos[i] for i in ids if i in demos]
        if not avail or any(d.stop_offset_base is None for d in avail):
            continue
        truth = _truth(r, R)  # the run's first exception: its attempt aimed at the nominal target
        alone = classifier_offset_base(ctx.level2, ctx.magnitude_m, ctx.across_m)  # the classifier alone
        if alone is None:  # a class not named axis + sign: no axis to measure along
            continue
        axis = class_axis(ctx.level2)

        def err(ds):
            st = propose(ctx, ds, kb.lwr)
            if st is None or st.end_rel_target_base is None:
                return None
            e = np.asarray(st.end_rel_target_base[:2]) - truth
            return [float(e[axis]), float(e[1 - axis])]
        nearest = min(avail, key=lambda d: abs(d.context.magnitude_m - ctx.magnitude_m))
        entry = {"fault": r["fault"], "n_available": len(avail), "nearest": err([nearest]), "latest": err([avail[-1]]),
                 "all": err(avail),
                 "context": [float((alone - truth)[axis]), float((alone - truth)[1 - axis])]}
        for k in (1, 2, 4, 8):
            entry[f"lwr_{k}"] = err(avail[-k:]) if len(avail) >= k else None
        per.setdefault(ctx.level2, []).append(entry)
    flat = [e for v in per.values() for e in v]

    def rms(key, comp=0, sel=None):
        v = [e[key][comp] for e in (sel if sel is not None else flat) if e.get(key) is not None]
        return (round(float(np.sqrt(np.mean(np.square(v)))) * 1e3, 3), len(v)) if v else (None, 0)

    def within(key, sel=None):  # the resumed search's reach: both components inside its 1.2 mm spiral
        v = [np.hypot(*e[key]) <= 0.0012 for e in (sel if sel is not None else flat) if e.get(key) is not None]
        return round(float(np.mean(v)), 3) if v else None
    table = {}
    for key in PREDICTORS:
        (a, n), (b, _) = rms(key, 0), rms(key, 1)
        table[key] = {"rms_along_mm": a, "rms_across_mm": b, "n": n, "within_search": within(key)}
    # the same queries for all: those with at least 8 corrections available
    deep = [e for e in flat if e["n_available"] >= 8]
    same = {key: {"rms_along_mm": rms(key, 0, deep)[0], "rms_across_mm": rms(key, 1, deep)[0], "n": len(deep),
                  "within_search": within(key, deep)} for key in PREDICTORS}
    return {"per_class": per, "rms": table, "rms_same_queries_8plus": same}


def _write(out_dir: Path, name: str, data: dict, md: str) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.json").write_text(json.dumps(data, indent=1, default=str))
    (out_dir / f"{name}.md").write_text(md)


def rewrite_campaign_report(out_dir: Path, name: str = "exception-campaign") -> None:
    """Rebuild the campaign report's .md / .png from its JSON."""
    out_dir = Path(out_dir)
    out = json.loads((out_dir / f"{name}.json").read_text())
    out.setdefault("name", name)
    _write(out_dir, name, out, _campaign_md(out))
    _campaign_plot(out_dir, out)


_DEV = ("Simulation: peg A in its board, 0.1 mm clearance, no chamfer; the default joint friction (10 % of the "
        "Panda's) and the insertion's integral action. The insertion's own search (the wiggle) finds the hole only "
        "within ±0.1 mm of where Contact puts the peg (fresh runs). So every resumed attempt runs a spiral search out "
        "to 1.2 mm around where the correction or strategy put the hole (core/skills/spiral_search.py; "
        "core/skills/insertion_params.py RESUME_SEARCH_RADIUS) and, if a strategy's attempt exhausts it, the "
        "strategy probes ±2 mm along the fault's axis, each with its own spiral, before the operator is asked: the "
        "stand-in for the paper's skill search absorbing the strategy's residual. Sensing: the cell's sensor model "
        "(core/cell/sensors.py), the exception's frame through the same model. Fast cell mode, realtime while a "
        "correction records. Classifier: the shipped PCT ensemble (core/exceptions/data/context_A.joblib).")


def _operator_text(profile: str) -> str:
    p = PROFILES[profile]
    return (f"Operator: the person-like simulated operator, profile **{profile}** (server/operator.py, figures and "
            f"sources there): the goal judged from the fault's ground truth with an error N(0, "
            f"({p.judgement_sigma * 1e3:.1f} mm)²) per axis drawn per correction, reaction + decision "
            f"≈ {p.reaction_s + p.decide_s:.1f} s, tremor {p.tremor_rms * 1e6:.0f} µm RMS at 8–12 Hz, "
            f"guidance at ≈ {p.speed * 1e3:.0f} mm/s, lets go once the tool looks within "
            f"{p.see_tol * 1e3:.1f} mm of its judged goal.")


def _speed(rows: list[dict], load=None) -> str:
    hold = [r["hold_s"] for r in rows if r.get("hold_s")]
    st = [r["strategy_start_ms"] for r in rows if r.get("strategy_start_ms") is not None]
    s = ""
    if hold:
        below = [h["below_1mm_s"] for h in hold if h["below_1mm_s"] is not None]
        s += (f"- exception → robot holding: the hold is installed in the failing tick (0 ms sim); in the 50 ms "
              f"after, the TCP moved at most {max(h['travel_50ms'] for h in hold) * 1e3:.3f} mm, at most "
              f"{max(h['v_max_50ms'] for h in hold) * 1e3:.1f} mm/s; below 1 mm/s after median "
              f"{np.median(below) * 1e3 if below else float('nan'):.0f} ms sim ({len(hold)} exceptions; goal < 50 ms)\n")
    if st:
        s += (f"- classification → strategy start (wall, from the classified exception reaching the loop to the "
              f"replay submitted): median {np.median(st):.0f} ms, max {max(st):.0f} ms over {len(st)} strategy uses "
              f"(goal < 200 ms; {_load_text(load)})\n")
    return s


def _load_text(load) -> str:
    if not load:
        return "load not recorded"
    return (f"{os.cpu_count()} cores shared with other jobs; 1-min load average {load[0]:.1f} at the start, "
            f"{load[1]:.1f} at the end (os.getloadavg)")


def _loop_md(out: dict) -> str:
    lines = ["# exception-loop (A.4 §4.3, issues 10 and 20)", "", _DEV, "", _operator_text(out["profile"]), "",
             "| step | status | exceptions (labels) | handled by | operator corrections | corrections' displacement (mm) | operator wall s | resumed shift (mm) |",
             "|---|---|---|---|---|---|---|---|"]
    for s in out["steps"]:
        sh = s.get("resumed_shift_base")
        disp = "; ".join(f"{d[0] * 1e3:+.2f}, {d[1] * 1e3:+.2f}" for d in s.get("correction_displacement_base") or [] if d)
        lines.append(f"| {s['step']} | {s['status']} | {s['exceptions']} ({'; '.join(str(x) for x in s['labels'])}) | "
                     f"{', '.join(str(b) for b in s['by'])} | {s['operator_corrections']} | {disp} | {s['operator_wall_s']} | "
                     f"{'' if not sh else f'{sh[0] * 1e3:.2f}, {sh[1] * 1e3:.2f}'} |")
    last = out["steps"][-1]
    lines += ["", f"-5 mm by LWR from corrections {last.get('lwr_correction_ids')} with weights {last.get('lwr_weights')}.",
              "", "Speed:", _speed(out["steps"], out.get("load")),
              f"Wall time {out['wall_s']} s. Command: `reconcell experiment exception-loop`."]
    return "\n".join(lines) + "\n"


def _load_cell(load) -> str:
    return "–" if not load else f"{load[0]:.1f}, {load[1]:.1f}"


def _pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.0f} %"


def _objects_text(fm: dict) -> str:
    objs = fm.get("objects") or ["A"]
    if len(objs) == 1:
        return "object A (B and C have no shipped context model; D runs in exception-campaign-batch-AD)."
    return (f"objects {' and '.join(objs)}, each fault's drawn at random (its own stream: the offsets are those of "
            f"A alone), each classified by its own context model (context_A, context_D: server/services/"
            f"exceptions.py). One knowledge base for both: its classes are the board's offset (x−, y+, …), and a "
            f"board offset moves A's hole and D's slot alike, so a correction taught on one object is drawn on for "
            f"the other (LWR weighs them by the context's magnitude and F/T features).")


def _objects_md(arms: dict) -> list[str]:
    """Per object, each arm's faults resolved alone over its last 20 (the faults with an object)."""
    objs = sorted({r.get("object") for a in arms.values() for r in a.get("faults", []) if r.get("object")})
    if len(objs) < 2:
        return []
    lines = ["", "Per object, over each arm's last 20 faults that raised an exception:", "",
             "| arm | " + " | ".join(f"object {o}" for o in objs) + " |", "|---|" + "---|" * len(objs)]
    for key, a in sorted(arms.items()):
        last = [r for r in a["faults"] if r["exceptions"] > 0][-20:]
        cells = []
        for o in objs:
            rs = [r for r in last if r.get("object") == o]
            cells.append(f"{sum(r['resolved_alone'] for r in rs)}/{len(rs)}" if rs else "–")
        lines.append(f"| {ARM_NAMES[a['arm']]}, {a['profile']}" + (f", seed {a['seed']}" if a.get("seed") else "")
                     + " | " + " | ".join(cells) + " |")
    full = arms.get("full/expert")
    if full:  # how near the strategy's end must come for each object's resumed search (its spiral)
        lines += ["", "The full loop's strategy end error (the larger of x, y, against the ground truth) by whether the "
                      "fault was then resolved alone, per object — the reach of each object's resumed search:", "",
                  "| object | resolved: uses, largest error (mm) | not resolved: uses, smallest error (mm) |", "|---|---|---|"]
        for o in objs:
            err = [(max(abs(v) for v in r["strategy_end_error"]) * 1e3, r["resolved_alone"]) for r in full["faults"]
                   if r.get("object") == o and r.get("strategy_end_error")]
            ok, bad = [e for e, k in err if k], [e for e, k in err if not k]
            lines.append(f"| {o} | {len(ok)}, {max(ok):.2f} | " if ok else f"| {o} | 0, – | ")
            lines[-1] += f"{len(bad)}, {min(bad):.2f} |" if bad else "0, – |"
    return lines


def _campaign_md(out: dict) -> str:
    arms = out.get("arms", {})
    n = out["n"]
    fm = out.get("fault_model") or {}
    bias = fm.get("grasp_bias_m")
    what = (f"{n} faults (seed 0): board offset 1–10 mm along x or y, either sign, with ±{fm.get('minor_max_m', MINOR_MAX) * 1e3:.1f} mm "
            f"along the other axis; the part offset in the gripper "
            + (f"by a systematic ({bias[0] * 1e3:+.1f}, {bias[1] * 1e3:+.1f}) mm in tool x, y (the batch's pegs from a "
               f"magazine off its taught place: base x here, across the fault's axis for y faults, along it for x "
               f"faults; the context model labels the board's offset, not where the peg must go — since the cell "
               f"protocol's data set (grasps ≤ 2 mm off centre) it does so despite the grasp —, and a person guiding "
               f"the peg corrects the difference unknowingly: server/loop_experiments.py GRASP_BIAS) "
               if bias and any(bias) else "")
            + f"± {fm.get('grasp_max_m', GRASP_MAX) * 1e3:.1f} mm per axis at random; " + _objects_text(fm)
            + " Not injected: fixture yaw (the fault API moves fixtures in x and y only). Measured, the insertion "
              "alone absorbs less yaw than the issue's ±3°: A fails at ±0.5° (its corners move 0.15 mm, more than the "
              "0.1 mm clearance), D goes in at ±1° and fails at ±2° (tests/test_insertion_yaw_tolerance.py), so a "
              "yawed fixture needs a rotational correction the loop does not yet carry (a target yaw in the skill, "
              "the strategy's end yaw, the operator turning the tool)." if out.get("hard") else
            f"{n} faults (seed 0): board offset x or y, 1–10 mm, either sign.")
    title = (f"# {out.get('name', 'exception-campaign')} (issues 10 and 20)" + (
        ": a batch of parts held off in the gripper" if "-batch" in str(out.get("name", "")) else "")
        + (f", objects {' and '.join(fm['objects'])}" if fm.get("objects") else ""))
    lines = [title, "", _DEV, "", what, "",
             "Arms on the same faults, a fresh server and knowledge base each; the arms that learn nothing "
             "(a, b, c) run only the last faults (they keep nothing from one fault to the next: 'faults run' says "
             "which), so their 'overall' is those; where their row says 'not corrected', the run was aborted at the "
             "hand-over instead of corrected (a correction there changes nothing later; it saved the loaded machine "
             "its realtime minutes). 'Resolved alone': the run succeeded without the operator, over the faults that "
             "raised an exception; 'mean attempts': skill starts per fault (each exception ends one).", "",
             "| arm | operator | faults run | resolved alone, last 20 | resolved alone, overall | succeeded (with operator) | "
             "operator interventions | operator wall s | mean attempts per fault | wall s | load (start, end) | code |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, a in sorted(arms.items(), key=lambda kv: (kv[1].get("seed", 0), ARMS.index(kv[1]["arm"]), kv[1]["profile"])):
        seed = f", seed {a['seed']}" if a.get("seed") else ""
        lines.append(f"| {ARM_NAMES[a['arm']]} | {a['profile']} | {a['n_faults']} (from {a['first_fault']}{seed}) | "
                     f"**{_pct(a['resolved_alone_last20'])}** ({a['resolved_alone_last20_count']}/{a['n_last']}) | "
                     f"{_pct(a['resolved_alone_all'])} | {_pct(a['succeeded_all']) if a.get('operator', True) else '– (aborted at the hand-over)'} | "
                     f"{a['operator_interventions']} | "
                     f"{a['operator_wall_s'] if a.get('operator', True) else 'not corrected'} | {a['mean_attempts']:.2f} | {a['wall_s']} | "
                     f"{_load_cell(a.get('load'))} | {a.get('commit', '–')} |")
    notes = [f"- {ARM_NAMES[a['arm']]}: {a['note']}" for a in arms.values() if a.get("note")]
    if out.get("not_run"):
        notes.append(f"- Not run: {out['not_run']}.")
    lines += [""] + notes if notes else []
    full = arms.get("full/expert")
    base = [a for k, a in arms.items() if a["arm"] in ("retry", "search", "context") and k.endswith("/expert")]
    if full and base:
        best = max(base, key=lambda a: a["resolved_alone_last20"])
        gap = 100 * (full["resolved_alone_last20"] - best["resolved_alone_last20"])
        lines += ["", f"Full loop (expert) over the last 20: {_pct(full['resolved_alone_last20'])} against the best "
                      f"baseline, {ARM_NAMES[best['arm']]}: {_pct(best['resolved_alone_last20'])} — "
                      f"{gap:+.0f} percentage points (goals: ≥ 90 % and ≥ +20 points)."]
        same = [r for r in full["faults"] if r["fault"] >= best["first_fault"] and r["exceptions"] > 0]
        if same and best["first_fault"] > 0:
            lines += [f"On the baselines' own faults ({best['first_fault']}–{same[-1]['fault']}): full loop "
                      f"{sum(r['resolved_alone'] for r in same)}/{len(same)}, {ARM_NAMES[best['arm']]} "
                      f"{best['resolved_alone_last20_count']}/{best['n_last']}."]
    lines += _objects_md(arms)
    for what, summaries in (out.get("earlier") or {}).items():  # the same faults under earlier code
        lines += ["", f"The same faults {what}: " + "; ".join(
            f"{ARM_NAMES[k.split('/')[0]]} {b['resolved_alone_last20_count']}/{b['n_last']} over the last 20, "
            f"{_pct(b['resolved_alone_all'])} overall, {b['operator_interventions']} interventions (code {b['commit']})"
            for k, b in sorted(summaries.items())) + "."]
    lines += _paired_md(arms)
    for key in sorted(arms):
        a = arms[key]
        if a.get("lwr_study"):
            seed = f", seed {a['seed']}" if a.get("seed") else ""
            lines += ["", f"### The knowledge base, {ARM_NAMES[a['arm']]}, {a['profile']}{seed}", "",
                      _operator_text(a["profile"]), "", _curve_text(a), "", _study_md(a["lwr_study"]), "",
                      "Corrections per class at the end: " + ", ".join(
                          f"{s['level2']} {s['n_corrections']} (uses {s['uses']}, succeeded {s['succeeded']})"
                          for s in a["strategies"]["items"]) + "."]
    if full:
        lines += ["", "### Per fault, full loop, expert", "",
                  "| fault | object | dx, dy (mm) | grasp (mm) | corrections in KB before | status | alone | attempts | "
                  "strategy end error (mm) | probes | operator corrections | operator wall s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in full["faults"]:
            err = r.get("strategy_end_error")
            lines.append(f"| {r['fault']} | {r.get('object', 'A')} | {r['dx'] * 1e3:+.2f}, {r['dy'] * 1e3:+.2f} | "
                         f"{r['grasp_dx'] * 1e3:+.2f}, {r['grasp_dy'] * 1e3:+.2f} | {r['corrections_in_kb']} | "
                         f"{r['status']} | {'yes' if r['resolved_alone'] else 'no'} | {r['attempts']} | "
                         f"{'' if not err else f'{err[0] * 1e3:+.2f}, {err[1] * 1e3:+.2f}'} | "
                         f"{r.get('search_probes', '')} | {r['operator_corrections']} | {r['operator_wall_s']} |")
        lines += ["", "Speed:", _speed(full["faults"], full.get("load"))]
    name = out.get("name", "exception-campaign")
    lines += [f"![campaign]({name}.png)", "",
              "Command: `reconcell experiment exception-campaign --trials 50 [--arms full,no_probes,retry,search,"
              f"context] [--profile expert|novice] {'--batch' if '-batch' in name else '[--simple]'}"
              f"{' --objects ' + ','.join(fm['objects']) if fm.get('objects') else ''} [--seed S]` "
              "(each arm's wall time and load in its row)."]
    return "\n".join(lines) + "\n"


def paired(arms: dict, baseline: str, profile: str = "expert") -> dict | None:
    """The full loop against ``baseline`` on the same faults (the baseline's, which raised an
    exception), pooled over every seed both ran: faults resolved alone by only one of them, and
    the exact McNemar test (two-sided binomial on those discordant faults)."""
    only_full = only_base = n = 0
    seeds = []
    for key, b in arms.items():
        parts = key.split("/")
        if parts[0] != baseline or parts[1] != profile:
            continue
        suffix = "/" + parts[2] if len(parts) > 2 else ""
        full = arms.get(f"full/{profile}{suffix}")
        if not full:
            continue
        fa = {r["fault"]: r["resolved_alone"] for r in full["faults"] if r["exceptions"] > 0}
        for r in b["faults"]:
            if r["exceptions"] > 0 and r["fault"] in fa:
                n += 1
                only_full += bool(fa[r["fault"]] and not r["resolved_alone"])
                only_base += bool(r["resolved_alone"] and not fa[r["fault"]])
        seeds.append(b.get("seed", 0))
    if not n:
        return None
    k = only_full + only_base
    p = float(binomtest(only_full, k, 0.5).pvalue) if k else 1.0
    return {"n": n, "seeds": sorted(seeds), "only_full": only_full, "only_baseline": only_base, "mcnemar_p": p}


def _paired_md(arms: dict) -> list[str]:
    out = []
    for b in ("context", "search", "retry"):
        t = paired(arms, b)
        if t:
            out.append(f"- against {ARM_NAMES[b]}: {t['n']} paired faults (seeds {', '.join(map(str, t['seeds']))}); "
                       f"resolved alone only by the full loop {t['only_full']}, only by the baseline "
                       f"{t['only_baseline']}; exact McNemar p = {t['mcnemar_p']:.3g}")
    return ["", "Paired on the same faults (the baselines' last 20 per seed, expert):", ""] + out if out else []


def _curve(a: dict) -> list[tuple[int, float, float, int]]:
    """Strategy end error along the fault's axis vs corrections in the fault's class before it:
    (n corrections bucket, RMS mm, fraction resolved alone, count)."""
    out = []
    buckets = ((1, 1), (2, 2), (3, 4), (5, 8), (9, 10**6))
    for lo, hi in buckets:
        sel = []
        for r in a["faults"]:
            err = r.get("strategy_end_error")
            if not err or not r["labels"]:
                continue
            l2 = str(r["labels"][0]).split(" / ")[1] if " / " in str(r["labels"][0]) else None
            n = (r.get("corrections_per_class") or {}).get(l2, 0)
            if lo <= n <= hi:
                axis = 0 if l2 and l2[0] == "x" else 1
                sel.append((err[axis], r["resolved_alone"]))
        if sel:
            e = np.array([s[0] for s in sel])
            out.append((f"{lo}" if lo == hi else f"{lo}–{hi if hi < 10**6 else '…'}",
                        float(np.sqrt(np.mean(e ** 2))) * 1e3, float(np.mean([s[1] for s in sel])), len(sel)))
    return out


def _curve_text(a: dict) -> str:
    rows = _curve(a)
    if not rows:
        return "No strategy was used."
    return ("Resolution error along the fault's axis (the strategy's end less the ground truth) and success, by the "
            "corrections the fault's class held before it:\n\n| corrections in the class | RMS error along the axis (mm) | "
            "resolved alone | strategy uses |\n|---|---|---|---|\n" +
            "\n".join(f"| {b} | {e:.2f} | {_pct(s)} | {k} |" for b, e, s, k in rows))


def _study_md(st: dict) -> str:
    if "rms" not in st:
        return f"The study of the knowledge base did not run: {st.get('error')}"
    lines = ["The same queries answered by each predictor (every strategy use; its class's corrections at that "
             "time): RMS of the predicted end less the ground truth, mm.", "",
             "| predictor | along the axis, all uses | across, all uses | within the search's 1.2 mm | uses | "
             "along, uses with ≥ 8 corrections | across, ≥ 8 | uses ≥ 8 |", "|---|---|---|---|---|---|---|---|"]
    names = PREDICTORS
    for k, name in names.items():
        a, b = st["rms"].get(k), st["rms_same_queries_8plus"].get(k)
        if a is None or b is None:  # a study from before this predictor
            continue
        lines.append(f"| {name} | {a['rms_along_mm']} | {a['rms_across_mm']} | {_pct(a.get('within_search'))} | {a['n']} | "
                     f"{b['rms_along_mm']} | {b['rms_across_mm']} | {b['n']} |")
    return "\n".join(lines)


def _campaign_plot(out_dir: Path, out: dict) -> None:
    import matplotlib  # here: matplotlib only for the figure, after the campaign
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for key, a in sorted(out.get("arms", {}).items()):
        rows = a["faults"]
        alone = np.array([r["resolved_alone"] for r in rows], float)
        had = np.array([r["exceptions"] > 0 for r in rows], float)
        ax[0].plot([r["fault"] for r in rows], np.cumsum(alone) / np.maximum(np.cumsum(had), 1), "o-", ms=3,
                   label=f"{a['arm']} / {a['profile']}")
        cur = _curve(a) if a["arm"] in LEARNING_ARMS else []
        if cur:
            ax[1].plot(range(len(cur)), [c[1] for c in cur], "o-", label=f"{a['arm']} / {a['profile']}")
            ax[1].set_xticks(range(len(cur)), [str(c[0]) for c in cur])
    ax[0].set_xlabel("fault")
    ax[0].set_ylabel("fraction resolved alone (cumulative)")
    ax[0].legend(fontsize=7)
    ax[1].set_xlabel("corrections in the fault's class before it")
    ax[1].set_ylabel("strategy end error along the axis, RMS mm")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / f"{out.get('name', 'exception-campaign')}.png", dpi=110)
    plt.close(fig)
