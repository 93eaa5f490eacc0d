"""The dashboard's task card (issue 22) in Chromium: its button runs the HCA task; the steps show
as a strip with the current one highlighted, each with its tool and status; bad input is shown."""

from __future__ import annotations

import httpx

from core.tasks import hca
from models.devices.hca import DeviceConfig
from server.testing import guide_to

from browser_util import browser, open_dashboard, page, srv, wait_text  # noqa: F401  (fixtures)


def test_task_card_runs_the_task_from_its_button_and_follows_the_steps(page, srv):
    open_dashboard(page, srv)
    page.wait_for_function("document.querySelectorAll('#task-strip li').length === 4", timeout=20_000)
    steps = page.eval_on_selector_all("#task-strip li", "els => els.map(e => e.dataset.step)")
    assert steps == ["gap", "pin", "lever", "battery"]
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        assert c.put("/api/cell", json={"mode": "fast"}).status_code == 200  # the same run, sooner
        try:
            page.fill("#task-seed", "-1")
            page.click("#task-run")
            wait_text(page, "#task-msg", "seed")
            page.fill("#task-seed", "2")
            page.click("#task-run")
            page.wait_for_selector("#task-strip li.current.running", timeout=60_000)  # the step being run
            wait_text(page, "#task-status", "succeeded", timeout=240_000)
            classes = page.eval_on_selector_all("#task-strip li", "els => els.map(e => e.className)")
            assert all("succeeded" in k for k in classes), classes
            assert "battery out: yes" in page.inner_text("#task-status")
            tid = c.get("/api/task-runs?limit=1").json()["items"][0]["id"]
            assert c.get(f"/api/task-runs/{tid}").json()["status"] == "succeeded"
            assert "HCA" in page.inner_text("#scene-label")  # the device is the scene's
        finally:
            c.put("/api/cell", json={"mode": "realtime"})


def test_a_missed_gap_is_shown_by_hand_from_the_task_card(page, srv):
    """The device 7 mm off in the vise (injected from the card: bad input named, then 7 mm): the gap step misses it and the card offers the guided
    correction. "Guide by hand" starts a guidance run; the tool is guided over the pin (here over
    /ws/guidance, as the 3D view's gizmo sends it; the test plays the person who sees the pin);
    "Use the tool's place" ends the guidance and the step, aimed there, succeeds."""
    open_dashboard(page, srv)
    page.wait_for_function("document.querySelectorAll('#task-strip li').length === 4", timeout=20_000)
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        page.click("#task-fault-btn")
        wait_text(page, "#task-msg", "pick a device fault")
        page.select_option("#task-fault", "misplaced")
        page.fill("#task-fault-dx", "13")
        page.click("#task-fault-btn")
        wait_text(page, "#task-msg", "within ±12")
        page.fill("#task-fault-dx", "7")
        page.click("#task-fault-btn")
        wait_text(page, "#task-msg", "injected")
        wait_text(page, "#fault-list", "device fault misplaced (step gap), (7.0, 0.0) mm")
        wait_text(page, "#scene-label", "misplaced")
        f = c.get("/api/faults").json()["items"][0]
        assert f["kind"] == "device_fault" and f["detail"]["step"] == "gap" and f["detail"]["dx"] == 0.007, f
        assert c.put("/api/cell", json={"mode": "fast"}).status_code == 200
        try:
            page.fill("#task-seed", "4")
            page.click("#task-run")
            wait_text(page, "#task-status", "awaiting_operator", timeout=120_000)
            assert page.is_visible("#task-guide-btn") and page.is_visible("#task-from-tool-btn")
            run = c.get("/api/task-runs?limit=1").json()["items"][0]
            dev = DeviceConfig(**{k: (tuple(v) if k == "misplaced" else v) for k, v in run["device"].items() if k != "faults"})
            pin = hca.target_point("gap", dev.variant, dev)
            page.click("#task-guide-btn")
            wait_text(page, "#task-msg", "guidance run")
            quat = c.get("/api/state").json()["quat_tcp"]
            here = c.get("/api/state").json()["p_tcp"]
            guide_to(c, srv.ws_url, [here[0], here[1], here[2] + 0.03], quat)
            guide_to(c, srv.ws_url, pin + [0.0, 0.0, 0.03], quat)
            guide_to(c, srv.ws_url, pin + [0.0, 0.0, 0.003], quat)
            page.click("#task-from-tool-btn")
            wait_text(page, "#task-msg", "aimed where you put the tool")
            wait_text(page, "#task-status", "succeeded", timeout=240_000)
            gap = c.get(f"/api/task-runs/{run['id']}").json()["steps"][0]
            assert gap["resolution"] == "operator" and gap["attempts"][-1]["params"]["aim_dx"] > 0.005
            assert "resolved by operator" in page.inner_text("#task-strip li[data-step='gap']")
        finally:
            c.put("/api/cell", json={"mode": "realtime"})
            c.delete(f"/api/faults/{f['id']}")
