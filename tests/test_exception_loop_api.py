"""The exception loop through a real server (issue 10), in fast cell mode: a −6 mm board offset
is corrected once by the simulated operator (REST + /ws/guidance only) and the repeat is resolved
alone by the knowledge base's strategy; an operator's report stops a running skill; the bad
inputs (start when not awaiting, finish when not recording, too short, a target out of reach)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from exception_loop_util import (FINAL, STRATEGY_TRIES, describe_exceptions, first_exception, handed_over, insertion_at,
                                 loop_settings, resolved_alone, wait_status)

from core.exceptions.correction import summarise
from core.exceptions.knowledge import FLAG_AFTER_FAILURES
from core.exceptions.strategy import LWRParams
from server.operator import SimulatedOperator
from server.services.episode import MAX_EXCEPTIONS
from server.services.strategies import JAM_DEPTH
from server.testing import LiveServer


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    with LiveServer(loop_settings(tmp_path_factory.mktemp("loop"), "loop")) as s:
        yield s


@pytest.fixture(autouse=True)
def _no_run_left_active(srv):
    """A test that fails mid-run leaves its run holding (awaiting an operator): abort it, so the
    module's next test starts on an idle cell and fails only for its own reasons."""
    yield
    with srv.client() as c:
        rid = c.get("/api/health").json().get("active_run")
        if rid is not None:
            c.post(f"/api/runs/{rid}/abort")
            wait_status(c, rid, FINAL)


def _operator_resolves(srv, c, rid: int, exc: dict, seed: int) -> dict:
    """The simulated operator (expert) corrects ``exc``; the run then ends succeeded (returned).
    Seeds 1 and 5 draw judgement errors of (+0.17, −0.65) and (−0.12, +0.21) mm (within the
    resumed search's 1.2 mm): these tests check the loop's mechanics, the campaign the person's."""
    op = SimulatedOperator(srv.url, profile="expert", seed=seed)
    rep = op.correct(exc)
    op.close()
    assert rep.finished, rep
    r = wait_status(c, rid, FINAL)
    assert r["status"] == "succeeded", r
    return r


def test_minus_6mm_corrected_once_then_resolved_alone(srv):
    with srv.client() as c:
        rid = insertion_at(c, -0.006, 0.0)
        r = wait_status(c, rid, ("awaiting_operator", *FINAL))
        assert r["status"] == "awaiting_operator", r
        eid = r["exception_id"]
        e = c.get(f"/api/exceptions/{eid}").json()
        assert e["status"] == "awaiting_operator" and e["label_path"].startswith("x / x-")
        assert "no related correction" in e["resolution"]["waiting_because"]
        r = _operator_resolves(srv, c, rid, e, seed=1)
        assert first_exception(c, r)["id"] == eid
        e = c.get(f"/api/exceptions/{eid}").json()
        assert e["status"] == "resolved" and e["resolution"]["by"] == "operator"
        cid = e["resolution"]["correction_id"]
        corr = c.get(f"/api/corrections/{cid}", params={"samples": True}).json()
        assert corr["status"] == "finished" and corr["rate_hz"] >= 100
        assert corr["displacement_base"][0] == pytest.approx(-0.006, abs=8e-4)
        phases = {row[20] for row in corr["samples"]}
        assert phases == {0.0, 1.0}  # retraced, then free

        # the same fault again: resolved alone, the operator not asked (STRATEGY_TRIES)
        r2, k = resolved_alone(c, -0.006, 0.0)
        e2 = first_exception(c, r2)
        assert e2["status"] == "resolved" and e2["resolution"]["by"] == "strategy"
        assert e2["resolution"]["correction_ids"] == [cid]
        st = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}
        # every repeat used the one correction's strategy; the ones handed over count as failed
        assert st["x-"]["n_corrections"] == 1 and st["x-"]["uses"] == k and st["x-"]["succeeded"] == 1


def test_operator_report_bad_inputs_and_abort(srv):
    with srv.client() as c:
        # teach mode: the report goes to the operator even if the classifier calls it a known context
        assert c.put("/api/strategies/autonomy", json={"autonomous": False}).json() == {"autonomous": False}
        rid = insertion_at(c, 0.0, 0.0)
        wait_status(c, rid, ("running", *FINAL))
        # let the approach move the tool (a path to retrace): 0.5 s of wall was not enough on a
        # loaded machine (load 30: the report came before the tool had moved 1 mm)
        p0 = np.asarray(c.get("/api/state").json()["p_tcp"])
        deadline = time.monotonic() + 60
        while np.linalg.norm(np.asarray(c.get("/api/state").json()["p_tcp"]) - p0) < 0.005 and time.monotonic() < deadline:
            time.sleep(0.05)
        r = c.post(f"/api/runs/{rid}/exceptions", json={"note": "looks wrong"})
        assert r.status_code == 202, r.text
        r = wait_status(c, rid, ("awaiting_operator", *FINAL))
        assert r["status"] == "awaiting_operator", r
        eid = r["exception_id"]
        e = c.get(f"/api/exceptions/{eid}").json()
        assert e["reason"] == "operator: looks wrong"
        # a second report while it waits: nothing runs to stop
        r = c.post(f"/api/runs/{rid}/exceptions", json={"note": "again"})
        assert r.status_code == 409 and "awaiting_operator" in r.json()["message"]
        # paused: the recording stays empty (fast mode would record 0.5 s before the next request)
        assert c.put("/api/cell", json={"mode": "paused"}).status_code == 200
        r = c.post(f"/api/exceptions/{eid}/corrections", json={})
        assert r.status_code == 201, r.text
        cid = r.json()["id"]
        assert c.post(f"/api/exceptions/{eid}/corrections", json={}).status_code == 409  # already correcting
        # a target 0.2 m away is clamped to the reach, and the operator told
        p = e["p_tcp_base"]
        r = c.post(f"/api/corrections/{cid}/guidance",
                   json={"pose": {"position": [p[0] + 0.2, p[1], p[2]], "wxyz": [0, 1, 0, 0]}})
        assert r.status_code == 200 and "clamped" in r.json()["notice"]
        # finishing at once: too short, refused, still recording, nothing finished
        r = c.post(f"/api/corrections/{cid}/finish")
        msg = r.json()["message"]
        assert r.status_code == 422 and ("too short" in msg or "no samples" in msg), msg
        assert c.get(f"/api/corrections/{cid}").json()["status"] == "recording"
        assert c.put("/api/cell", json={"mode": "fast"}).status_code == 200
        r = c.post(f"/api/corrections/{cid}/discard")
        assert r.status_code == 200 and r.json()["status"] == "discarded"
        r = c.post(f"/api/corrections/{cid}/finish")
        assert r.status_code == 409 and "discarded" in r.json()["message"]
        assert c.get(f"/api/runs/{rid}").json()["status"] == "awaiting_operator"
        # abort while awaiting an operator
        r = c.post(f"/api/runs/{rid}/abort")
        assert r.status_code == 200 and r.json()["status"] == "aborted", r.text
        r = c.post(f"/api/exceptions/{eid}/corrections", json={})
        assert r.status_code == 409 and "not awaiting an operator" in r.json()["message"]
        assert c.get(f"/api/exceptions/{eid}").json()["status"] == "unresolved"
        assert c.get("/api/corrections/999999").status_code == 404
        assert c.post(f"/api/runs/{rid}/exceptions", json={"note": "x" * 501}).status_code == 422
        assert c.put("/api/strategies/autonomy", json={"autonomous": True}).status_code == 200
        assert c.get(f"/api/exceptions/{eid}").json()["resolution"]["waiting_because"].startswith("correction")


def test_a_strategy_that_misses_tries_the_classifiers_own_aim_next(srv):
    """The −2 mm fault and the wrong strategy of the next test (the magnitude prior off: it aims
    ≈ −6 mm), with the classifier's own aim on (the default, CLASSIFIER_AIM_MIN): the attempt at
    the strategy's end misses, the next one aims where the classifier alone would (its magnitude,
    ≈ −2 mm: 4 mm from the strategy's end, along x) and finds the hole — no operator."""
    kb = srv.service.kb
    kb.lwr = LWRParams(magnitude_prior=False)
    try:
        with srv.client() as c:
            rid = insertion_at(c, -0.002, 0.0)
            r = wait_status(c, rid, FINAL, timeout=400)
            assert r["status"] == "succeeded", describe_exceptions(c, r)
            first, second, *_ = (c.get(f"/api/exceptions/{e}").json() for e in r["exception_ids"])
            assert first["resolution"]["by"] == "strategy", describe_exceptions(c, r)
            assert second["resolution"]["search_probe_of"] == first["id"]
            off = second["resolution"]["probe_offset_m"]
            assert off[0] == pytest.approx(0.004, abs=1.2e-3) and abs(off[1]) < 1e-3, off
    finally:
        kb.lwr = LWRParams()


def test_a_strategy_that_fails_hands_over_to_the_operator(srv):
    """After the −6 mm correction (first test), a −2 mm fault is related (x−); with the knowledge
    base's magnitude prior off (LWRParams.magnitude_prior: a strategy wrong as one from a single
    demonstration was before it), the strategy aims 6 mm: the resumed skill's spiral search
    (1.2 mm) does not reach the hole 4 mm away, nor do the strategy's probes along x (±2 mm from
    where it aimed, each with its own spiral), and the operator is asked; their correction
    resolves it."""
    kb = srv.service.kb
    kb.lwr = LWRParams(magnitude_prior=False)
    srv.service.strategies.classifier_aim = False  # the classifier's own −2 mm would find the hole
    try:
        _strategy_fails_then_operator(srv)
    finally:
        kb.lwr = LWRParams()
        srv.service.strategies.classifier_aim = True


def _strategy_fails_then_operator(srv):
    with srv.client() as c:
        before = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
        rid = insertion_at(c, -0.002, 0.0)
        r = wait_status(c, rid, ("awaiting_operator", *FINAL), timeout=400)
        assert r["status"] == "awaiting_operator", r
        first, *probes, last = (c.get(f"/api/exceptions/{e}").json() for e in r["exception_ids"])
        assert first["resolution"]["by"] == "strategy" and first["status"] == "unresolved"
        assert first["reason"].startswith("search_force_limit")
        assert len(probes) == 2 and all(p["resolution"]["search_probe_of"] == first["id"] for p in probes)
        assert all(p["reason"].startswith("search_exhausted") for p in probes + [last])
        aims = np.array([p["resolution"]["probe_aim_base"] for p in probes])
        # each probe aims from where the strategy aimed, along x only: +2, −2 mm
        np.testing.assert_allclose(aims[1, :2] - aims[0, :2], [-0.004, 0.0], atol=1e-9)
        assert last["resolution"]["waiting_because"] == "the strategy just failed"
        after = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
        assert after["uses"] == before["uses"] + 1 and after["failed"] == before["failed"] + 1
        # the operator takes over: the rail of the last attempt runs through its spiral, which
        # the retrace passes as one corner (core.control.retrace.RetraceParams.tangle_spacing)
        _operator_resolves(srv, c, rid, last, seed=5)
        # the correction answers the run's first exception: filed under its context (the last
        # one was classified from a resumed, searching approach), its end measured from the first
        # attempt's target — where the −2 mm hole is, within the operator's judgement and the
        # resumed search (1.2 mm)
        cid = c.get(f"/api/exceptions/{last['id']}").json()["resolution"]["correction_id"]
        assert c.get(f"/api/corrections/{cid}").json()["label"] == first["label_path"]
        demo = next(d for d in srv.service.kb.demonstrations("x-") if d.correction_id == cid)
        end = demo.stop_offset_base + summarise(demo.samples).p_end_rel_base
        assert end[:2] == pytest.approx([-0.002, 0.0], abs=1.3e-3), end


def test_a_resumed_attempt_that_jams_in_the_hole_is_retried_alone_then_handed_over(srv):
    """With a 20 N force limit (peg A needs ≈ 30 N to reach its 40 mm goal: at 20 N it stops
    15-17 mm down, measured with and without the wiggle), a strategy's resumed attempt that finds
    the hole stops on the force limit down it: no context exception, so the loop retries alone
    (``by: retry``, aiming where the jammed attempt found the hole) and the exception it was
    resumed for is resolved. When the retry jams as deep again, the limit is what stops it: the
    cell holds and hands the run to the operator saying so (it used to retry until MAX_EXCEPTIONS
    and end failed). At 20 N a resumed attempt may also stop before the hole (then the loop goes
    on as after any failed strategy): up to three runs, until one jams."""
    with srv.client() as c:
        before = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
        for attempt in range(3):
            assert c.post("/api/faults", json={"kind": "reset", "task": "insertion_A"}).status_code == 201
            assert c.post("/api/faults", json={"kind": "perturb_fixture", "fixture": "peg_board",
                                               "dx": -0.006, "dy": 0.0}).status_code == 201
            r = c.post("/api/skills/insertion/runs", json={"params": {"force_limit": 20.0}})
            assert r.status_code == 202, r.text
            rid = r.json()["id"]
            r = wait_status(c, rid, ("awaiting_operator", *FINAL), timeout=300)
            excs = [c.get(f"/api/exceptions/{e}").json() for e in r["exception_ids"]]
            k = next((i for i, x in enumerate(excs) if (x["resolution"] or {}).get("by") == "retry"), None)
            if k is not None:
                break
            if r["status"] == "awaiting_operator":
                assert c.post(f"/api/runs/{rid}/abort").json()["status"] == "aborted"
        assert k is not None, f"no jam in 3 runs: {[(x['reason'], x['resolution']) for x in excs]}"
        assert excs[0]["reason"].startswith("search_force_limit") and excs[0]["resolution"]["by"] == "strategy"
        # the exception the jammed attempt was resumed for (the strategy's, or the one its probe
        # answered) is resolved: the attempt reached the hole
        assert any(x["status"] == "resolved" and "reached the hole" in (x["resolution"] or {}).get("outcome", "")
                   for x in excs[:k]), excs[:k]
        retried = [x for x in excs[k:] if (x["resolution"] or {}).get("by") == "retry"]
        assert all(j["reason"].startswith("force_limit") for j in retried)
        assert all(j["features"]["pose_dz"] > JAM_DEPTH for j in retried)  # down the hole
        # each retry aims where the jammed attempt found the hole: its resumed shift is that
        # attempt's re-centred target less the run's nominal one, within the spiral's radius of the fault
        shifts = np.array([j["resolution"]["resumed_shift_base"] for j in retried])
        assert np.abs(shifts - [-0.006, 0.0]).max() < 1.5e-3, shifts
        after = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
        assert after["uses"] >= before["uses"] + 1
        # the retry either got down (the run succeeded) or jammed as deep again: then the run
        # waits for the operator, told that the force limit stops it, and never ends failed
        assert r["status"] in ("succeeded", "awaiting_operator"), describe_exceptions(c, r)
        if r["status"] == "awaiting_operator":
            last = excs[-1]
            why = last["resolution"]["waiting_because"]
            if why == "the strategy just failed":
                # at 20 N the retried attempt may stop before the hole, as any resumed attempt
                # may (CI, 2026-12-24): it stopped on its search, not down the hole, after a retry
                # and with the strategy's probes used up, and the loop handed over as after any
                # failed strategy
                assert last["reason"].startswith(("search_force_limit", "search_exhausted")) or \
                    float(last["features"]["pose_dz"]) <= JAM_DEPTH, last["reason"]
                assert (excs[-2]["resolution"] or {}).get("by") in ("retry", "strategy"), describe_exceptions(c, r)
                assert len(excs) <= MAX_EXCEPTIONS, [x["reason"] for x in excs]  # the loop did not give up
                assert c.post(f"/api/runs/{rid}/abort").json()["status"] == "aborted"
                return
            assert why.startswith("jammed again") and "20 N" in why and "force_limit" in why, why
            depths = last["resolution"]["jam_depths_m"]
            # as deep as one of the run's earlier jams (2 mm: JAM_REPEAT_TOL)
            assert len(depths) >= 2 and min(abs(depths[-1] - d) for d in depths[:-1]) <= 0.002, depths
            assert len(excs) <= 1 + 2 + len(depths), [x["reason"] for x in excs]  # no retry storm
            assert c.post(f"/api/runs/{rid}/abort").json()["status"] == "aborted"


def test_an_unplayable_strategy_hands_over_with_its_reason_then_is_flagged_and_retired(srv, monkeypatch):
    """Last in the module (it retires x−). A strategy the replay refuses (as a 145 s correction
    once was: core.control.replay refused > 120 s and the run failed with the error only in the
    log) hands the run to the operator with the reason on the exception, counts as a failed
    use; three in a row flag the class, and retiring it over REST sends the next x− exception to
    the operator as a new context."""
    import server.services.strategies as strategies

    def refuse(*a, **kw):
        raise ValueError("duration must be within (0, 120] s, got 145.0")
    monkeypatch.setattr(strategies, "StrategyReplay", refuse)
    with srv.client() as c:
        # the module's earlier tests may leave failed uses of x− in a row (a strategy handed over,
        # a jam's run that failed): count from the streak this test starts on
        x0 = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
        n0 = x0["consecutive_failures"]
        assert x0["flagged"] is (n0 >= FLAG_AFTER_FAILURES)
        for k in range(max(FLAG_AFTER_FAILURES - n0, 1)):
            rid = insertion_at(c, -0.006, 0.0)
            r = wait_status(c, rid, ("awaiting_operator", *FINAL))
            assert r["status"] == "awaiting_operator", (r, describe_exceptions(c, r))
            res = c.get(f"/api/exceptions/{r['exception_id']}").json()["resolution"]
            assert "could not be played" in res["waiting_because"] and "145.0" in res["waiting_because"], res
            assert res["strategy_error"].startswith("duration must be within")
            x = {s["level2"]: s for s in c.get("/api/strategies").json()["items"]}["x-"]
            n = n0 + k + 1  # each refused strategy one more failed use in a row
            assert x["consecutive_failures"] == n and x["flagged"] is (n >= FLAG_AFTER_FAILURES), (n0, k, x)
            assert c.post(f"/api/runs/{rid}/abort").json()["status"] == "aborted"
        assert x["flagged"]
        ids = [cc["id"] for cc in x["corrections"]]
        assert c.post("/api/strategies/y%2B%2B/retire").status_code == 404  # no such class
        r = c.post("/api/strategies/x-/retire")
        assert r.status_code == 200 and sorted(r.json()["retired_correction_ids"]) == sorted(ids), r.text
        assert all(c.get(f"/api/corrections/{i}").json()["status"] == "retired" for i in ids)
        r2 = c.post("/api/strategies/x-/retire")
        assert r2.status_code == 404 and "no finished corrections" in r2.json()["message"]
        rid = insertion_at(c, -0.006, 0.0)
        r = wait_status(c, rid, ("awaiting_operator", *FINAL))
        assert r["status"] == "awaiting_operator"
        res = c.get(f"/api/exceptions/{r['exception_id']}").json()["resolution"]
        assert "no related correction" in res["waiting_because"], res
        assert c.post(f"/api/runs/{rid}/abort").json()["status"] == "aborted"


def _grasp_fault_run(c, grasp_dx: float, dy: float) -> int:
    """The part held ``grasp_dx`` m off along the gripper's x, the board ``dy`` m off in y; starts
    an insertion run (its id)."""
    assert c.post("/api/faults", json={"kind": "reset", "task": "insertion_A"}).status_code == 201
    assert c.post("/api/faults", json={"kind": "tool_fault", "dx": grasp_dx}).status_code == 201
    r = c.post("/api/faults", json={"kind": "perturb_fixture", "fixture": "peg_board", "dx": 0.0, "dy": dy})
    assert r.status_code == 201, r.text
    r = c.post("/api/skills/insertion/runs", json={"params": {}})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def test_a_grasp_offset_batch_is_corrected_once_then_resolved_alone(srv):
    """A batch of parts held 1.5 mm off along the gripper's x (base x, across the fault's axis),
    the board 6 mm off in y: the classifier names y+ and about the magnitude, but its own aim
    misses by the grasp offset, beyond the resumed search, and (measured live, 2026-12-24) it
    flags such exceptions novel. The operator corrects the first; a repeat is resolved alone by
    the strategy drawn on that correction — of a novel kind if the first was novel (a novel
    context learns from novel ones only), within STRATEGY_TRIES runs."""
    with srv.client() as c:
        rid = _grasp_fault_run(c, 0.0015, 0.006)
        r = wait_status(c, rid, ("awaiting_operator", *FINAL))
        assert r["status"] == "awaiting_operator", describe_exceptions(c, r)
        e = c.get(f"/api/exceptions/{r['exception_id']}").json()
        assert e["label_path"].startswith("y / y+"), e["label_path"]
        _operator_resolves(srv, c, rid, e, seed=1)
        cid = c.get(f"/api/exceptions/{e['id']}").json()["resolution"]["correction_id"]
        demo = next(d for d in srv.service.kb.demonstrations("y+") if d.correction_id == cid)
        assert demo.context.novel == e["novel"]
        for _ in range(STRATEGY_TRIES):
            rid = _grasp_fault_run(c, 0.0015, 0.006)
            r = wait_status(c, rid, ("awaiting_operator", *FINAL), timeout=300)
            first = c.get(f"/api/exceptions/{r['exception_ids'][0]}").json()
            assert first["resolution"].get("by") == "strategy", describe_exceptions(c, r)
            assert cid in first["resolution"]["correction_ids"]
            if r["status"] == "succeeded":
                break
            handed_over(c, r)
        assert r["status"] == "succeeded", describe_exceptions(c, r)
