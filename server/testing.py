"""Helpers for the API/browser tests and the serve benchmark: a live server in a thread and a
tiny skill (hold still for a while, then succeed or fail) that exercises the whole run path
without depending on a real skill."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import numpy as np
import uvicorn
from websockets.sync.client import connect

from server.app import create_app
from server.services import skill_registry
from server.settings import Settings
from server.test_skills import GuidanceProbe, HoldParams, HoldProgram, TestSkill  # noqa: F401  (re-exported)


def register_test_skills() -> None:
    reg = skill_registry()
    reg["test_hold"] = TestSkill("test_hold", "Hold still for `duration` s, then end with `outcome`.")
    reg["test_guidance"] = TestSkill("test_guidance", "Stand-in guidance mode: records operator inputs.",
                                     program_cls=GuidanceProbe)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """uvicorn serving create_app(settings) in a thread; ``with LiveServer(s) as srv: srv.url``."""

    def __init__(self, settings: Settings):
        if settings.port == 0:
            from dataclasses import replace
            settings = replace(settings, port=free_port())
        self.settings = settings
        self.app = create_app(settings)
        cfg = uvicorn.Config(self.app, host=settings.host, port=settings.port, log_level="warning",
                             ws_ping_interval=None, ws_per_message_deflate=False,
                             timeout_graceful_shutdown=2,
                             # uvicorn closes a connection idle 5 s (its default): a test's client
                             # idle longer (while the simulated operator corrects) then sent its
                             # next request as the server closed it: ECONNRESET (httpx.ReadError)
                             timeout_keep_alive=600)
        self.server = uvicorn.Server(cfg)
        self.thread = threading.Thread(target=self.server.run, name="test-uvicorn", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.settings.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://{self.settings.host}:{self.settings.port}"

    @property
    def service(self):
        return self.app.state.service

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the test server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=20)
        if self.thread.is_alive():
            raise RuntimeError("the test server did not stop within 20 s")

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=10, **kw)


FINAL_STATUSES = ("succeeded", "failed", "aborted")


def wait_for(client: httpx.Client, path: str, statuses, timeout: float = 30.0, poll: float = 0.05) -> dict:
    """Poll ``GET path`` until the resource's ``status`` is one of ``statuses`` (wall ``timeout``,
    s); AssertionError naming the path, the statuses and the last answer otherwise."""
    statuses = tuple(statuses)
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(path).json()
        if r.get("status") in statuses:
            return r
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} not {'/'.join(statuses)} within {timeout} s (wall): {r}")
        time.sleep(poll)


def wait_run(client: httpx.Client, run_id: int, statuses=FINAL_STATUSES,
             timeout: float = 30.0, poll: float = 0.05) -> dict:
    """Poll ``GET /api/runs/{id}`` until its status is one of ``statuses`` (wall ``timeout``, s)."""
    return wait_for(client, f"/api/runs/{run_id}", statuses, timeout, poll)


def wait_until(pred, timeout: float = 10.0, poll: float = 0.05) -> None:
    """Poll ``pred()`` until it is true (wall ``timeout``, s); AssertionError otherwise."""
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out after {timeout} s"
        time.sleep(poll)


def guide_to(client: httpx.Client, ws_url: str, p, quat, tol: float = 0.0008, timeout: float = 30.0) -> np.ndarray:
    """As an operator's gizmo would: send the guidance run one target pose (``p`` base m, ``quat``
    wxyz) over /ws/guidance and wait until the TCP is within ``tol`` of it; returns the TCP (m)."""
    p = np.asarray(p, float)
    with connect(ws_url + "/ws/guidance") as ws:
        ws.send(json.dumps({"pose": {"position": p.tolist(), "wxyz": list(quat)}}))
        assert json.loads(ws.recv()).get("ok")
    deadline = time.monotonic() + timeout
    while True:
        now = np.asarray(client.get("/api/state").json()["p_tcp"], float)
        if np.linalg.norm(now - p) < tol:
            return now
        if time.monotonic() > deadline:
            raise AssertionError(f"the guided tool did not reach {p.tolist()} m within {timeout:g} s (at {now.tolist()})")
        time.sleep(0.05)
