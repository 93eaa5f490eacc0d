"""Issue 11's REST side: learning jobs in the server (roll-outs in worker processes), their
progress on /ws/events, bad input before any roll-out, cancel and resume, learned presets that
then run, and jobs a stop or a crash interrupted found resumable after a restart.

Jobs are tiny: insertion on object A with t_max = 2 s (every roll-out times out: cost eq. 11
≈ 1 + t_exe/t_max + Φ·e^d ≈ 2.35), K = 2, one worker.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from websockets.sync.client import connect

from core.learning.store import LearningStore
from server.settings import Settings
from server.testing import LiveServer, free_port

ROOT = Path(__file__).resolve().parents[1]

TINY = {"skill": "insertion", "params": ["a_x", "a_rz"], "rollouts": 2, "updates": 2, "workers": 1,
        "fixed": {"t_max": 2.0}, "seed": 3}
FINAL = ("done", "cancelled", "failed", "interrupted")


def _settings(path):
    return Settings(port=0, viewer=False, db_url=f"sqlite:///{path}", cell_mode="fast")


def _wait(c, jid, pred, timeout=180.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = c.get(f"/api/learning/jobs/{jid}").json()
        if pred(j):
            return j
        time.sleep(0.2)
    raise AssertionError(j)


def _final_run(c, run_id, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = c.get(f"/api/runs/{run_id}").json()
        if r["status"] in ("succeeded", "failed", "aborted"):
            return r
        if r["status"] == "awaiting_operator":  # a 2 s timeout is an exception for the loop (issue 10)
            assert c.post(f"/api/runs/{run_id}/abort").status_code in (200, 202)
            return r
        time.sleep(0.1)
    raise AssertionError(r)


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    with LiveServer(_settings(tmp_path_factory.mktemp("learn") / "l.db")) as s:
        yield s


@pytest.fixture
def c(srv):
    with srv.client() as client:
        yield client


def test_bad_input_is_422_before_any_rollout(c):
    before = c.get("/api/learning/jobs").json()
    cases = [
        ({**TINY, "rollouts": 1}, "rollouts: K must be an integer ≥ 2"),
        ({**TINY, "params": ["nope"]}, "params: insertion has no parameter 'nope'; learnable: "),
        ({**TINY, "params": ["object"]}, "params: insertion.object has no finite numeric bounds"),
        ({**TINY, "params": []}, "params: give at least one parameter"),
        ({**TINY, "algorithm": "sgd"}, "algorithm: 'sgd' is not one of pibb, cmaes"),
        ({**TINY, "executor": "slurm"}, "executor: 'slurm' is not one of pool, ray"),
        ({**TINY, "failure_distance": "last"}, "failure_distance: 'last' is not one of mean, final"),
        ({**TINY, "skill": "juggling"}, "skill: "),
        ({**TINY, "workers": 999}, "workers: must be an integer in [1, "),
        ({**TINY, "fixed": {"a_rz": 99}}, "fixed: "),
        ({**TINY, "preset": "nope"}, "preset: unknown preset 'nope' of insertion; known presets: default, learned, table1"),
        ({**TINY, "address": "ray://127.0.0.1:9"}, "address: only for executor ray"),
        ({**TINY, "updates": 0}, "updates: must be an integer in [1, 10000]"),
        ({**TINY, "rollouts": 10**6}, "rollouts: K must be at most 1000"),
        ({**TINY, "typo": 1}, "typo"),
    ]
    for body, msg in cases:
        r = c.post("/api/learning/jobs", json=body)
        assert r.status_code == 422, (body, r.text)
        assert msg in r.json()["message"], (msg, r.json())
        assert r.json()["detail"]
    raw = json.dumps({**TINY, "fixed": {"t_max": 1.0}}).replace('"t_max": 1.0', '"t_max": 1e400')
    r = c.post("/api/learning/jobs", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and "fixed.t_max: must be a finite number" in r.json()["message"], r.text
    assert c.get("/api/learning/jobs").json() == before  # no job was recorded
    assert c.get("/api/learning/jobs/ffffffffffff").status_code == 404
    assert c.post("/api/learning/jobs/ffffffffffff/cancel").status_code == 404


def test_learnable_parameters_have_their_boxes(c):
    by = {s["skill"]: {p["name"]: p for p in s["params"]} for s in c.get("/api/learning/skills").json()}
    assert {"insertion", "levering"} <= set(by)
    assert "object" not in by["insertion"] and by["insertion"]["a_x"]["lower"] < by["insertion"]["a_x"]["upper"]
    assert by["levering"]["E_tank0"]["upper"] == 32.0


def test_job_runs_publishes_progress_and_becomes_a_preset_that_runs(c, srv):
    events, stop = [], threading.Event()

    def listen():
        with connect(srv.ws_url + "/ws/events") as ws:
            while not stop.is_set():
                try:
                    m = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                if m.get("type") == "learning":
                    events.append(m["job"])

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    time.sleep(0.5)
    r = c.post("/api/learning/jobs", json=TINY)
    assert r.status_code == 202, r.text
    jid = r.json()["id"]
    assert r.headers["location"] == f"/api/learning/jobs/{jid}"
    # the dashboard's cell keeps answering while the job runs
    assert c.get("/api/state").status_code == 200
    j = _wait(c, jid, lambda j: j["status"] in FINAL)
    time.sleep(0.5)
    stop.set()
    t.join(5)
    assert j["status"] == "done", j
    assert j["progress"]["update"] == 2 and len(j["curve"]) == 2
    for p in j["curve"]:
        assert p["cost_min"] <= p["cost_mean"] and p["cost_min"] >= 1.0  # every roll-out timed out: Φ = 1
    assert set(j["best_params"]) == {"a_x", "a_rz"}
    assert j["best_cost"] == min(p["cost_min"] for p in j["curve"])
    mine = [e for e in events if e["id"] == jid]
    assert any(e["status"] == "running" and e["progress"]["rollouts_done"] == 1 for e in mine), mine
    assert mine[-1]["status"] == "done" and len(mine[-1]["curve"]) == 2
    assert jid in [x["id"] for x in c.get("/api/learning/jobs").json()]

    # save as preset: listed by /api/skills with its provenance, and it runs
    r = c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "learned-a"})
    assert r.status_code == 201, r.text
    assert r.json()["params"] == {"t_max": 2.0, **j["best_params"]}
    ins = next(s for s in c.get("/api/skills").json() if s["name"] == "insertion")
    pre = next(p for p in ins["presets"] if p["name"] == "learned-a")
    assert jid in pre["description"] and pre["params"]["a_x"] == j["best_params"]["a_x"]
    assert c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "learned-a"}).status_code == 409
    clash = c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "table1"})
    assert clash.status_code == 409 and "built-in preset" in clash.json()["message"]
    assert c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "bad name!"}).status_code == 422
    run = c.post("/api/skills/insertion/runs", json={"preset": "learned-a", "params": {"a_y": 2.0}})
    assert run.status_code == 202, run.text
    out = _final_run(c, run.json()["id"])
    assert out["preset"] == "learned-a"
    assert out["params"]["a_x"] == j["best_params"]["a_x"] and out["params"]["a_y"] == 2.0
    assert out["params"]["t_max"] == 2.0

    # deleted: no longer offered nor runnable; the run that started from it keeps its record
    d = c.delete("/api/skills/insertion/presets/learned-a")
    assert d.status_code == 200, d.text
    assert d.json()["job_id"] == jid and d.json()["params"] == {"t_max": 2.0, **j["best_params"]}
    ins = next(s for s in c.get("/api/skills").json() if s["name"] == "insertion")
    assert "learned-a" not in [p["name"] for p in ins["presets"]]
    gone = c.post("/api/skills/insertion/runs", json={"preset": "learned-a"})
    assert gone.status_code == 422 and "unknown preset 'learned-a'" in gone.json()["message"]
    kept = c.get(f"/api/runs/{out['id']}").json()
    assert kept["preset"] == "learned-a" and kept["params"]["a_x"] == j["best_params"]["a_x"]


def _fake_done_job(srv, best: dict) -> str:
    """A finished job in the server's store, without roll-outs (what saving a preset reads)."""
    store = srv.service.learning.store
    jid = store.create_job("insertion", "pibb", {"skill": "insertion", "params": list(best), "updates": 1,
                                                  "rollouts": 2, "fixed": {"t_max": 2.0}})
    store.checkpoint(jid, 0, [list(best.values())] * 2, [1.1, 1.2], [{}, {}], list(best.values()), [0.1],
                     {}, 1.0, 1.1, best)
    store.set_status(jid, "done")
    return jid


def test_delete_a_learned_preset_but_not_a_builtin_or_unknown_one(c, srv):
    jid = _fake_done_job(srv, {"a_x": 2.5})
    assert c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "to-delete"}).status_code == 201
    assert c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "kept.1"}).status_code == 201
    ins = next(s for s in c.get("/api/skills").json() if s["name"] == "insertion")
    flags = {p["name"]: p["learned"] for p in ins["presets"]}
    assert flags["default"] is False and flags["table1"] is False
    assert flags["to-delete"] is True and flags["kept.1"] is True
    for builtin in ("default", "learned", "table1"):  # `learned`: learning-insertion's policy per object
        r = c.delete(f"/api/skills/insertion/presets/{builtin}")
        assert r.status_code == 409, r.text
        assert (f"preset: '{builtin}' is a built-in preset of insertion and cannot be deleted "
                f"(built-in: default, learned, table1)") in r.json()["message"]
    r = c.delete("/api/skills/levering/presets/default")  # a skill with the default preset only
    assert r.status_code == 409 and "(built-in: default)" in r.json()["message"]
    r = c.delete("/api/skills/juggling/presets/to-delete")
    assert r.status_code == 404 and "skill 'juggling' not found; known skills: " in r.json()["message"]
    r = c.delete("/api/skills/insertion/presets/nope")
    assert r.status_code == 404
    assert "preset: insertion has no learned preset 'nope'; learned presets: " in r.json()["message"]
    assert "to-delete" in r.json()["message"]
    r = c.delete("/api/skills/insertion_fsm/presets/to-delete")  # presets belong to one skill
    assert r.status_code == 404, r.text

    r = c.delete("/api/skills/insertion/presets/to-delete")
    assert r.status_code == 200 and r.json()["name"] == "to-delete" and r.json()["job_id"] == jid
    assert c.delete("/api/skills/insertion/presets/to-delete").status_code == 404
    names = [p["name"] for p in next(s for s in c.get("/api/skills").json() if s["name"] == "insertion")["presets"]]
    assert "to-delete" not in names and {"default", "table1", "kept.1"} <= set(names)
    assert "to-delete" not in [p["name"] for p in c.get("/api/learning/presets").json()]
    # the name is free again
    assert c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "to-delete"}).status_code == 201
    for name in ("to-delete", "kept.1"):  # the module's other tests see the built-ins only
        assert c.delete(f"/api/skills/insertion/presets/{name}").status_code == 200
    op = c.get("/openapi.json").json()["paths"]["/api/skills/{name}/presets/{preset}"]["delete"]
    assert {"200", "404", "409"} <= set(op["responses"])
    assert op["responses"]["409"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorOut")


def test_cancel_finishes_the_update_then_resume_goes_on(c):
    r = c.post("/api/learning/jobs", json={**TINY, "updates": 40})
    jid = r.json()["id"]
    # cancel mid-update (a cancel before the first update would stop the job with none done)
    _wait(c, jid, lambda j: j["progress"]["rollouts_done"] >= 1 or j["progress"]["update"] >= 1)
    busy = c.post("/api/learning/jobs", json=TINY)
    assert busy.status_code == 409 and jid in busy.json()["message"]
    assert c.post(f"/api/learning/jobs/{jid}/resume").status_code == 409  # it is running
    r = c.post(f"/api/learning/jobs/{jid}/cancel")
    assert r.status_code == 202 and r.json()["cancel_requested"]
    j = _wait(c, jid, lambda j: j["status"] in FINAL)
    assert j["status"] == "cancelled" and 1 <= j["progress"]["update"] < 40
    assert len(j["curve"]) == j["progress"]["update"]  # the update in flight was checkpointed
    assert c.post(f"/api/learning/jobs/{jid}/cancel").status_code == 409
    n = j["progress"]["update"]
    assert c.post(f"/api/learning/jobs/{jid}/resume").status_code == 202
    _wait(c, jid, lambda j: j["progress"]["update"] > n)
    c.post(f"/api/learning/jobs/{jid}/cancel")
    j = _wait(c, jid, lambda j: j["status"] in FINAL)
    assert j["status"] == "cancelled" and [p["update"] for p in j["curve"]] == list(range(j["progress"]["update"]))


def test_a_learned_task_energy_is_a_preset_a_run_uses_inside_the_tank(c, srv):
    """A job that learned only E_tank0 (D3.3 §3) saves it as a preset of the skill; a run with the
    preset goes inside the task-energy tank with that energy (its result says how much is left),
    and a task energy given directly must be a number in (0, 32] J."""
    store = srv.service.learning.store
    jid = store.create_job("levering", "cmaes", {"skill": "levering", "params": ["E_tank0"], "updates": 1,
                                                  "rollouts": 2, "fixed": {}})
    store.checkpoint(jid, 0, [[20.0], [3.0]], [0.4, 1.2], [{}, {}], [20.0], [0.5], {}, 1.0, 0.4, {"E_tank0": 20.0})
    store.set_status(jid, "done")
    r = c.post(f"/api/learning/jobs/{jid}/preset", json={"name": "energy"})
    assert r.status_code == 201, r.text
    assert r.json()["params"] == {"E_tank0": 20.0}
    lev = next(s for s in c.get("/api/skills").json() if s["name"] == "levering")
    assert "E_tank0 = 20 J" in next(p for p in lev["presets"] if p["name"] == "energy")["description"]
    r = c.post("/api/skills/levering/runs", json={"preset": "energy"})
    assert r.status_code == 202, r.text
    run = _final_run(c, r.json()["id"], timeout=120.0)
    assert run["status"] == "succeeded", run
    assert run["params"]["E_tank0"] == 20.0
    res = run["result"]
    assert res["tank_e0"] == 20.0 and 0.05 < res["tank_final"] < 20.0 and res["tank_min"] <= res["tank_final"]
    for bad in (40.0, 0.0, "lots", True):
        r = c.post("/api/skills/levering/runs", json={"params": {"E_tank0": bad}})
        assert r.status_code == 422 and "task energy in (0, 32] J" in r.json()["message"], (bad, r.text)
    assert c.delete("/api/skills/levering/presets/energy").status_code == 200


def test_stopped_or_crashed_jobs_are_interrupted_after_a_restart(tmp_path):
    db = tmp_path / "restart.db"
    with LiveServer(_settings(db)) as srv, srv.client() as c:
        jid = c.post("/api/learning/jobs", json={**TINY, "updates": 40}).json()["id"]
        _wait(c, jid, lambda j: j["progress"]["update"] >= 1)
    # what a kill -9 leaves behind: a job still marked running
    store = LearningStore(f"sqlite:///{db}")
    crashed = store.create_job("insertion", "pibb", store.job(jid).config)
    store.set_status(crashed, "running")
    store.close()
    with LiveServer(_settings(db)) as srv, srv.client() as c:
        stopped = c.get(f"/api/learning/jobs/{jid}").json()
        assert stopped["status"] == "interrupted" and "resume" in stopped["error"], stopped
        n = stopped["progress"]["update"]
        assert n >= 1 and len(stopped["curve"]) == n
        lost = c.get(f"/api/learning/jobs/{crashed}").json()
        assert lost["status"] == "interrupted" and "found at restart" in lost["error"]
        assert c.post(f"/api/learning/jobs/{jid}/resume").status_code == 202
        j = _wait(c, jid, lambda j: j["progress"]["update"] > n)
        assert j["curve"][:n] == stopped["curve"]  # the checkpoints before the stop are kept
        c.post(f"/api/learning/jobs/{jid}/cancel")
        assert _wait(c, jid, lambda j: j["status"] in FINAL)["status"] == "cancelled"


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (Linux /proc)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p}
        todo += list(kids - out)
        out |= kids
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_kill_9_mid_job_leaves_no_workers_and_the_job_resumes(tmp_path):
    db = tmp_path / "kill.db"
    port, vport = free_port(), free_port()
    code = f"from server.app import serve; serve(port={port}, viser_port={vport}, db_url='sqlite:///{db}')"
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/api/health", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                assert proc.poll() is None and time.monotonic() < deadline, "server did not start"
                time.sleep(0.1)
        with httpx.Client(base_url=url, timeout=10) as c:
            jid = c.post("/api/learning/jobs", json={**TINY, "updates": 40}).json()["id"]
            _wait(c, jid, lambda j: j["progress"]["update"] >= 1 and j["progress"]["rollouts_done"] >= 1)
        kids = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    # the cell process, the forkserver and its roll-out workers end by themselves
    deadline = time.monotonic() + 60
    while any(_alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [p for p in kids if _alive(p)], "processes left behind by the killed server"
    with LiveServer(_settings(db)) as srv, srv.client() as c:
        j = c.get(f"/api/learning/jobs/{jid}").json()
        assert j["status"] == "interrupted" and "found at restart" in j["error"], j
        n = j["progress"]["update"]
        assert n >= 1 and len(j["curve"]) == n
        assert c.post(f"/api/learning/jobs/{jid}/resume").status_code == 202
        _wait(c, jid, lambda x: x["progress"]["update"] > n)
        c.post(f"/api/learning/jobs/{jid}/cancel")
        assert _wait(c, jid, lambda x: x["status"] in FINAL)["status"] == "cancelled"


def test_the_live_cell_runs_a_skill_while_a_two_worker_job_learns(c, srv):
    """Roll-outs run in worker processes, never in the live cell: while a 2-worker job learns, an
    insertion of A in the live cell succeeds, the cell answers, and the job goes on."""
    r = c.post("/api/learning/jobs", json={**TINY, "updates": 40, "workers": 2})
    assert r.status_code == 202, r.text
    jid = r.json()["id"]
    _wait(c, jid, lambda j: j["progress"]["rollouts_done"] >= 1 or j["progress"]["update"] >= 1)
    assert c.post("/api/faults", json={"kind": "reset", "task": "insertion_A"}).status_code == 201
    run = c.post("/api/skills/insertion/runs", json={"params": {"object": "A"}})
    assert run.status_code == 202, run.text
    t0 = time.monotonic()
    run = _final_run(c, run.json()["id"], timeout=180.0)
    assert run["status"] == "succeeded", run
    assert c.get("/api/state").status_code == 200
    j = c.get(f"/api/learning/jobs/{jid}").json()
    print(f"insertion during the job: {time.monotonic() - t0:.1f} s wall, t_exe {run['result']['t_exe']:.2f} s; "
          f"job at update {j['progress']['update']}/40, {j['progress']['rollouts_per_min']} roll-outs/min")
    assert j["status"] == "running"  # the job did not wait for the cell, nor the cell for the job
    assert c.post(f"/api/learning/jobs/{jid}/cancel").status_code == 202
    assert _wait(c, jid, lambda j: j["status"] in FINAL)["status"] == "cancelled"
