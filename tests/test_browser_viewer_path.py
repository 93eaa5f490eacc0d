"""The inbox's 3D view in Chromium (issue 10): while a run awaits its operator, the dashboard's
viser view draws the path the skill executed (cyan, server.viewer.PATH_RGB) — seen as pixels of
that colour in the page — and they are gone once the run is aborted.

Software WebGL on a loaded machine: the checks poll screenshots with generous timeouts."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from browser_util import browser, page, wait_text  # noqa: F401  (fixtures)
from exception_loop_util import insertion_at, wait_status

from server.settings import Settings
from server.testing import LiveServer, free_port
from server.viewer import PATH_RGB


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vpath")
    # no model: every exception is unclassified and goes to the operator
    settings = Settings(port=free_port(), viser_port=free_port(), db_url=f"sqlite:///{tmp / 'v.db'}", cell_mode="fast",
                        exception_model=str(tmp / "none.joblib"))
    with LiveServer(settings) as s:
        yield s


def _path_pixels(page) -> int:
    from PIL import Image
    # the box is read each time (the inbox opening may move the view); software WebGL can hold
    # the page's main thread for tens of seconds on a loaded 2-core machine (CI 2026-12-24: the
    # default 30 s ran out), hence the timeouts of tests/test_browser.py
    box = page.locator("#viewer").bounding_box(timeout=120_000)
    png = page.screenshot(clip=box, timeout=90_000)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    # PATH_RGB (0, 200, 255) is drawn tone-mapped, ≈ (105, 205, 225): cyan, red well below the rest
    assert PATH_RGB[0] < 50 < PATH_RGB[1] and PATH_RGB[2] > 200
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r < 140) & (g > 170) & (b > 190)).sum())


def _until(page, pred, timeout: float = 90.0) -> int:
    deadline = time.monotonic() + timeout
    while True:
        n = _path_pixels(page)
        if pred(n) or time.monotonic() > deadline:
            return n
        time.sleep(1.0)


def test_the_executed_path_is_drawn_while_the_operator_is_asked(page, srv):
    page.goto(f"{srv.url}/")
    page.wait_for_selector("#skill-form input", timeout=30_000)
    page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=90_000)
    v = srv.app.state.viewer
    deadline = time.monotonic() + 60
    while not v.server.get_clients():
        assert time.monotonic() < deadline, "the page's 3D view did not connect"
        time.sleep(0.2)
    time.sleep(3.0)  # software WebGL draws its first frames
    before = _path_pixels(page)
    assert before < 20, before  # nothing of the path's colour in the scene
    with srv.client() as c:
        run = wait_status(c, insertion_at(c, 0.006, 0.0), ("awaiting_operator", "succeeded", "failed", "aborted"), 120)
        assert run["status"] == "awaiting_operator", run
        page.wait_for_selector("#inbox", state="visible", timeout=60_000)
        n = _until(page, lambda k: k > 60)
        assert n > 60, n  # a line 3 px across, from above the board down to the stop (≈ 150 px seen)
        assert c.post(f"/api/runs/{run['id']}/abort").json()["status"] == "aborted"
    # the inbox stays open with the result (issue 24) until the operator closes it
    page.wait_for_selector("#inbox-result[data-status=aborted]", timeout=60_000)
    after = _until(page, lambda k: k < 20)
    assert after < 20, after
