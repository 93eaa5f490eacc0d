"""Task runs over the API (issue 22): the HCA task on the real app and cell, no mocks.

The default run (no body, a fresh server in its default realtime mode) must take the battery out;
bad input gets a 4xx naming what is allowed; an abort leaves the robot holding with the device's
state recorded; a glued battery is handed to the operator, whose correction resumes the task from
that step and goes into the knowledge base.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from core.tasks import hca
from models.devices.hca import DeviceConfig
from server.settings import Settings
from server.testing import LiveServer, guide_to, wait_for

FINAL = {"succeeded", "failed", "aborted"}


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    db = tmp_path_factory.mktemp("db") / "tasks.db"
    with LiveServer(Settings(port=0, viewer=False, db_url=f"sqlite:///{db}")) as s:
        yield s


def wait_task(c, tid, statuses, timeout=240.0):
    return wait_for(c, f"/api/task-runs/{tid}", statuses, timeout=timeout, poll=0.2)


def test_a_default_run_takes_the_battery_out_on_a_fresh_server(client):
    tasks = client.get("/api/tasks").json()
    hca = next(t for t in tasks if t["name"] == "hca")
    assert [s["name"] for s in hca["steps"]] == ["gap", "pin", "lever", "battery"]
    assert set(hca["rack"]) == {"lever", "pusher", "suction"} and {v["name"] for v in hca["variants"]} == {"A", "B"}
    r = client.post("/api/tasks/hca/runs")
    assert r.status_code == 202, r.text
    tid = r.json()["id"]
    out = wait_task(client, tid, FINAL)
    assert out["status"] == "succeeded", out
    assert [s["status"] for s in out["steps"]] == ["succeeded"] * 4
    assert out["device_state"]["battery_out"] == 1.0 and out["device_state"]["damaged"] == 0.0
    for s in out["steps"]:  # every step's attempt is an ordinary skill run
        run = client.get(f"/api/runs/{s['attempts'][0]['run_id']}").json()
        assert run["skill"] == s["skill"] and run["status"] == "succeeded"
    assert out["cycle_time"] > 0 and out["finished_at"] is not None


def test_bad_input_names_what_is_allowed(client):
    r = client.post("/api/tasks/toaster/runs")
    assert r.status_code == 404 and "hca" in r.json()["message"]
    r = client.post("/api/tasks/hca/runs", json={"variant": "C"})
    assert r.status_code == 422 and "A" in r.text and "B" in r.text
    r = client.post("/api/tasks/hca/runs", json={"tools": {"lever": "wiper"}})
    assert r.status_code == 422 and "not on the rack" in r.json()["message"] and "suction" in r.json()["message"]
    r = client.post("/api/tasks/hca/runs", json={"params": {"cut": {"f_d": 3}}})
    assert r.status_code == 422 and "gap, pin, lever, battery" in r.json()["message"]
    r = client.post("/api/tasks/hca/runs", json={"params": {"lever": {"f_d": 400}}})
    assert r.status_code == 422 and "f_d" in r.json()["message"]
    r = client.post("/api/faults", json={"kind": "device_fault", "step": "cut", "fault": "latch_stuck"})
    assert r.status_code == 422 and "gap, pin, lever, battery" in r.json()["message"]
    r = client.post("/api/faults", json={"kind": "device_fault", "step": "pin", "fault": "latch_stuck"})
    assert r.status_code == 422 and "pin_jammed" in r.json()["message"]
    r = client.post("/api/faults", json={"kind": "device_fault", "step": "gap", "fault": "misplaced", "dx": 0.05})
    assert r.status_code == 422 and "0.012" in r.text
    assert client.get("/api/task-runs/999999").status_code == 404
    assert client.get("/api/task-runs").status_code == 200


def test_abort_mid_step_holds_and_records_the_device(srv, client):
    assert client.put("/api/cell", json={"mode": "fast"}).status_code == 200
    try:
        with connect(srv.ws_url + "/ws/events") as ws:
            tid = client.post("/api/tasks/hca/runs", json={"variant": "B", "seed": 3}).json()["id"]
            deadline = time.monotonic() + 30
            seen = []
            while time.monotonic() < deadline:  # task events on /ws/events, the steps with them
                m = json.loads(ws.recv(timeout=30))
                if m.get("type") == "task_run" and m["task_run"]["id"] == tid:
                    seen.append(m["task_run"]["status"])
                    if m["task_run"]["steps"]:
                        break
            assert seen and seen[-1] in ("queued", "running")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            r = client.get(f"/api/task-runs/{tid}").json()
            prog = client.get("/api/state").json().get("program") or {}
            if r["steps"] and r["steps"][0]["status"] == "running" and prog.get("name") == "hca_gap":
                break
            time.sleep(0.05)
        out = client.post(f"/api/task-runs/{tid}/abort")
        assert out.status_code == 200, out.text
        out = out.json()
        assert out["status"] == "aborted" and out["finished_at"] is not None
        assert "pin_travel" in out["device_state"]  # the device as the abort left it
        run = client.get(f"/api/runs/{out['steps'][0]['attempts'][-1]['run_id']}").json() if out["steps"][0]["attempts"] else None
        assert run is None or run["status"] == "aborted"
        st = client.get("/api/state").json()
        assert st.get("fault") is None and (st.get("program") or {}).get("name") == "hold"  # holding where it stopped
        assert client.post(f"/api/task-runs/{tid}/abort").status_code == 409
    finally:
        client.put("/api/cell", json={"mode": "realtime"})


def test_a_glued_battery_goes_to_the_operator_and_the_task_resumes(srv, client):
    f = client.post("/api/faults", json={"kind": "device_fault", "step": "battery", "fault": "battery_glued"})
    assert f.status_code == 201, f.text
    assert "battery_glued" in client.get("/api/faults").json()["scene"]["device"]  # the scene label
    assert client.put("/api/cell", json={"mode": "fast"}).status_code == 200
    try:
        tid = client.post("/api/tasks/hca/runs", json={"seed": 5}).json()["id"]
        out = wait_task(client, tid, FINAL | {"awaiting_operator"})
        assert out["status"] == "awaiting_operator" and out["current_step"] == "battery", out
        bat = out["steps"][3]
        assert bat["exceptions"] == ["battery_stuck"]
        assert client.post(f"/api/task-runs/{tid}/correction", json={"params": {"nope": 1}}).status_code == 422
        r = client.post(f"/api/task-runs/{tid}/correction", json={"params": {"t_hold": 6.0}, "operator": "test"})
        assert r.status_code == 200, r.text
        out = wait_task(client, tid, FINAL)
        assert out["status"] == "succeeded", out
        bat = out["steps"][3]
        assert bat["resolution"] == "operator" and [a["resolution"] for a in bat["attempts"]] == [None, "operator"]
        assert out["device_state"]["battery_out"] == 1.0
        stored = srv.service.tasks.kb.corrections("battery", "battery_stuck")
        assert [c.params for c in stored] == [{"t_hold": 6.0}] and stored[0].operator == "test"
    finally:
        client.put("/api/cell", json={"mode": "realtime"})
        client.delete(f"/api/faults/{f.json()['id']}")


def test_a_missed_gap_is_shown_by_hand_and_the_task_resumes_aimed_there(srv, client):
    """A guided demonstration (CorrectionIn.from_tool): the device is 7 mm off in the vise, the gap
    step misses it and waits; the operator starts a guidance run, guides the tool over the pin
    (here: the test plays the person and puts the tool where the pin truly is) and answers "use
    the tool's place": the step aims at the tool's offset from the pin's nominal place, succeeds,
    the task goes on, and the aim is stored as the gap's correction."""
    f = client.post("/api/faults", json={"kind": "device_fault", "step": "gap", "fault": "misplaced", "dx": 0.007, "dy": 0.0})
    assert f.status_code == 201, f.text
    assert client.put("/api/cell", json={"mode": "fast"}).status_code == 200
    try:
        tid = client.post("/api/tasks/hca/runs", json={"seed": 7}).json()["id"]
        out = wait_task(client, tid, FINAL | {"awaiting_operator"})
        assert out["status"] == "awaiting_operator" and out["current_step"] == "gap", out
        dev = DeviceConfig(**{k: (tuple(v) if k == "misplaced" else v) for k, v in out["device"].items() if k != "faults"})
        pin = hca.target_point("gap", dev.variant, dev)  # truth: the test plays the person who sees the pin

        r = client.post(f"/api/task-runs/{tid}/correction", json={})
        assert r.status_code == 422 and "from_tool" in r.text
        r = client.post(f"/api/task-runs/{tid}/correction", json={"from_tool": True, "params": {"aim_dx": 0.001}})
        assert r.status_code == 422 and "leave them out" in r.text

        run = client.post("/api/skills/guidance/runs", json={"params": {}}).json()
        wait_for(client, f"/api/runs/{run['id']}", {"running"}, timeout=30, poll=0.05)
        quat = client.get("/api/state").json()["quat_tcp"]

        here = np.asarray(client.get("/api/state").json()["p_tcp"])
        guide_to(client, srv.ws_url, here + [0.0, 0.0, 0.03], quat)  # up, clear of the housing
        r = client.post(f"/api/task-runs/{tid}/correction", json={"from_tool": True})
        assert r.status_code == 422 and "within ±10 mm of its height" in r.json()["message"], r.text
        assert client.get(f"/api/runs/{run['id']}").json()["status"] == "running"  # still guiding
        guide_to(client, srv.ws_url, pin + [0.0, 0.0, 0.03], quat)
        at = guide_to(client, srv.ws_url, pin + [0.0, 0.0, 0.003], quat)  # just above the pin's top, in the gap
        r = client.post(f"/api/task-runs/{tid}/correction", json={"from_tool": True, "operator": "guide-test"})
        assert r.status_code == 200, r.text
        assert client.get(f"/api/runs/{run['id']}").json()["status"] == "succeeded"  # the guidance ended
        out = wait_task(client, tid, FINAL)
        assert out["status"] == "succeeded", out
        gap = out["steps"][0]
        assert [a["resolution"] for a in gap["attempts"]] == [None, "operator"]
        aim = gap["attempts"][1]["params"]
        nominal = hca.target_point("gap", dev.variant)
        assert aim["aim_dx"] == pytest.approx(at[0] - nominal[0], abs=5e-4) and aim["aim_dx"] > 0.005
        stored = srv.service.tasks.kb.corrections("gap", "gap_missed")
        assert stored[-1].operator == "guide-test" and stored[-1].variant == dev.variant
        assert stored[-1].params["aim_dx"] == pytest.approx(aim["aim_dx"])
    finally:
        client.put("/api/cell", json={"mode": "realtime"})
        client.delete(f"/api/faults/{f.json()['id']}")
