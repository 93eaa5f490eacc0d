"""``reconcell bench serve``: does serving the dashboard disturb the 1 kHz loop?

Starts ``reconcell serve`` as a subprocess (its own GIL, like in production) on free localhost
ports, then from this process opens 10 telemetry WebSockets at 30 Hz, one viser client (a raw
WebSocket speaking viser's protocol, so the server really serialises and sends the 3D scene to
it) and sends 20 REST requests/s. Measured under that load:

* late_fraction — ticks more than 1 ms behind schedule in realtime mode (goal < 0.001); printed
  beside late_fraction_headless, the same cell alone in its own process just before, because on
  a shared machine other processes' load dominates both
* fast_rtf_ratio — real-time factor in fast mode under load / the same cell headless, without
  the server, measured in another subprocess just before (goal ≥ 0.8)
* rest_p99_ms — 99th percentile REST latency (goal < 50)
* ws_rate_hz — telemetry frames received per client and second, the slowest client (goal ≥ 28)
* viewer_update_ms_p50 / _max — the 3D view's cost per scene update, read from ``/api/health``
  every 0.5 s (the view updates at 30 Hz, so it must stay well under 33 ms)

The last line printed is one JSON object with these figures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

ROOT = Path(__file__).resolve().parent.parent
REST_PATHS = ("/api/health", "/api/state", "/api/runs?limit=10", "/api/skills", "/api/faults", "/api/cell")

_HEADLESS = """
import json, sys, time
from core.cell import Cell, CellConfig
cell = Cell(CellConfig(mode="realtime"))
cell.start()
time.sleep(0.5)
s0 = cell.snapshot().loop
time.sleep(float(sys.argv[2]))
s1 = cell.snapshot().loop
cell.set_mode("fast")
time.sleep(0.5)
t0, w0 = cell.snapshot().t, time.perf_counter()
time.sleep(float(sys.argv[1]))
t1, w1 = cell.snapshot().t, time.perf_counter()
cell.stop()
print(json.dumps({"rtf": (t1 - t0) / (w1 - w0),
                  "late_fraction": (s1.late_ticks - s0.late_ticks) / max(s1.ticks - s0.ticks, 1)}))
"""


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc), s."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def headless(fast_seconds: float, realtime_seconds: float) -> dict:
    """The same cell without the server, in its own process: fast-mode RTF and the realtime late
    fraction this machine gives right now (other processes on it make both move a lot)."""
    out = subprocess.run([sys.executable, "-c", _HEADLESS, str(fast_seconds), str(realtime_seconds)], cwd=ROOT,
                         capture_output=True, text=True, timeout=fast_seconds + realtime_seconds + 120)
    if out.returncode:
        raise RuntimeError(f"headless cell failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


class Load:
    """The clients. Counters are read between phases."""

    def __init__(self, base: str, ws_base: str, viser_url: str, n_ws: int, ws_rate: float, rest_rate: float):
        self.base, self.ws_base, self.viser_url = base, ws_base, viser_url
        self.n_ws, self.ws_rate, self.rest_rate = n_ws, ws_rate, rest_rate
        self.frames = [0] * n_ws
        self.viser_bytes = 0
        self.viser_msgs = 0
        self.latencies: list[float] = []
        self.errors: list[str] = []
        self.stop = asyncio.Event()

    async def ws_client(self, i: int):
        url = f"{self.ws_base}/ws/telemetry?rate={self.ws_rate:g}"
        async with websockets.connect(url, max_size=None) as ws:
            while not self.stop.is_set():
                msg = await ws.recv()
                if msg.startswith('{"error"'):
                    self.errors.append(msg)
                self.frames[i] += 1

    async def viser_client(self):
        import viser
        async with websockets.connect(self.viser_url, subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=None) as ws:
            while not self.stop.is_set():
                msg = await ws.recv()
                self.viser_msgs += 1
                self.viser_bytes += len(msg)

    async def rest_client(self):
        async with httpx.AsyncClient(base_url=self.base, timeout=10) as c:
            k = 0
            period = 1.0 / self.rest_rate
            nxt = time.perf_counter()
            while not self.stop.is_set():
                path = REST_PATHS[k % len(REST_PATHS)]
                k += 1
                t0 = time.perf_counter()
                r = await c.get(path)
                self.latencies.append((time.perf_counter() - t0) * 1e3)
                if r.status_code != 200:
                    self.errors.append(f"{path}: {r.status_code}")
                nxt += period
                await asyncio.sleep(max(0.0, nxt - time.perf_counter()))

    def tasks(self, viser: bool = True):
        return ([asyncio.create_task(self.ws_client(i)) for i in range(self.n_ws)]
                + ([asyncio.create_task(self.viser_client())] if viser else [])
                + ([asyncio.create_task(self.rest_client())] if self.rest_rate > 0 else []))


async def _get(c: httpx.AsyncClient, path: str) -> dict:
    r = await c.get(path)
    r.raise_for_status()
    return r.json()


async def run(args) -> dict:
    port, vport = _free_port(), _free_port()
    base, ws_base = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
    db = Path(tempfile.mkdtemp(prefix="reconcell-bench-")) / "bench.db"
    ref_rt = min(args.duration, 10.0)
    print(f"headless reference: realtime {ref_rt:g} s, fast {args.fast_seconds:g} s …", flush=True)
    ref = headless(args.fast_seconds, ref_rt)
    rtf_headless = ref["rtf"]
    code = ("from server.app import serve; "
            f"serve(host='127.0.0.1', port={port}, viser_port={vport}, db_url='sqlite:///{db}', log_level='warning')")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env)
    try:
        async with httpx.AsyncClient(base_url=base, timeout=10) as c:
            deadline = time.monotonic() + 90
            while True:
                try:
                    if (await c.get("/api/health")).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("the server did not start")
                await asyncio.sleep(0.2)
            load = Load(base, ws_base, f"ws://127.0.0.1:{vport}", args.clients, args.ws_rate, args.rest_rate)
            tasks = load.tasks(viser=not args.no_viser)
            await asyncio.sleep(2.0)  # connections up, viser's initial scene sent
            # ---- realtime under load --------------------------------------------------------
            s0 = (await _get(c, "/api/state"))["loop"]
            f0, l0, w0, c0 = list(load.frames), len(load.latencies), time.perf_counter(), _cpu_seconds(proc.pid)
            print(f"realtime under load ({args.duration:g} s) …", flush=True)
            viewer_ms = []  # the 3D view's scene-update cost, sampled from /api/health
            while time.perf_counter() - w0 < args.duration:
                await asyncio.sleep(0.5)
                ms = (await _get(c, "/api/health")).get("viewer_update_ms")
                if ms:
                    viewer_ms.append(ms)
            s1 = (await _get(c, "/api/state"))["loop"]
            w1, c1 = time.perf_counter(), _cpu_seconds(proc.pid)
            frames = np.array(load.frames) - np.array(f0)
            ws_rates = frames / (w1 - w0)
            ticks = s1["ticks"] - s0["ticks"]
            late = s1["late_ticks"] - s0["late_ticks"]
            lat_rt = load.latencies[l0:] or [float("nan")]
            # ---- fast mode under load -------------------------------------------------------
            print(f"fast mode under load ({args.fast_seconds:g} s) …", flush=True)
            (await c.put("/api/cell", json={"mode": "fast"})).raise_for_status()
            await asyncio.sleep(0.5)
            t0, wf0 = (await _get(c, "/api/state"))["t"], time.perf_counter()
            await asyncio.sleep(args.fast_seconds)
            t1, wf1 = (await _get(c, "/api/state"))["t"], time.perf_counter()
            (await c.put("/api/cell", json={"mode": "realtime"})).raise_for_status()
            rtf_loaded = (t1 - t0) / (wf1 - wf0)
            load.stop.set()
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
    finally:
        proc.terminate()  # SIGTERM: the server's clean shutdown path
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = "killed"
    lat = np.array(load.latencies or [float("nan")])
    return {
        "duration_s": args.duration, "server_cpu": (c1 - c0) / (w1 - w0), "ticks": ticks, "late_ticks": late,
        "late_fraction": late / max(ticks, 1), "late_fraction_headless": ref["late_fraction"],
        "rtf_realtime": ticks * 1e-3 / (w1 - w0),
        "rtf_fast_headless": rtf_headless, "rtf_fast_loaded": rtf_loaded,
        "fast_rtf_ratio": rtf_loaded / rtf_headless,
        "rest_requests": int(len(lat)), "rest_p50_ms": float(np.percentile(lat, 50)),
        "rest_p99_ms": float(np.percentile(lat, 99)), "rest_p99_ms_realtime": float(np.percentile(lat_rt, 99)),
        "ws_clients": args.clients, "ws_rate_hz": float(ws_rates.min()) if len(ws_rates) else float("nan"),
        "ws_rate_hz_mean": float(ws_rates.mean()) if len(ws_rates) else float("nan"),
        "viewer_update_ms_p50": float(np.median(viewer_ms)) if viewer_ms else float("nan"),
        "viewer_update_ms_max": float(np.max(viewer_ms)) if viewer_ms else float("nan"),
        "viser_msgs": load.viser_msgs, "viser_kB": load.viser_bytes / 1e3,
        "errors": len(load.errors), "server_exit": rc,
    }


GOALS = {"late_fraction": ("<", 0.001), "fast_rtf_ratio": (">=", 0.8), "rest_p99_ms": ("<", 50.0),
         "ws_rate_hz": (">=", 28.0)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reconcell bench serve", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of realtime load (default 60)")
    ap.add_argument("--fast-seconds", type=float, default=10.0, help="seconds of each fast-mode measurement")
    ap.add_argument("--clients", type=int, default=10, help="telemetry WebSockets (default 10)")
    ap.add_argument("--ws-rate", type=float, default=30.0, help="frames/s each client asks for")
    ap.add_argument("--rest-rate", type=float, default=20.0, help="REST requests/s")
    ap.add_argument("--no-viser", action="store_true", help="leave the viser client out (to split the cost)")
    args = ap.parse_args(argv)
    res = asyncio.run(run(args))
    print(f"\n{'figure':<24}{'value':>12}  goal")
    for k, v in res.items():
        goal = GOALS.get(k)
        g = f"{goal[0]} {goal[1]:g}  " + ("ok" if (v < goal[1] if goal[0] == "<" else v >= goal[1]) else "MISSED") if goal else ""
        print(f"{k:<24}{v:>12.4g}  {g}" if isinstance(v, float) else f"{k:<24}{v!s:>12}  {g}")
    print(json.dumps({k: res[k] for k in ("late_fraction", "fast_rtf_ratio", "rest_p99_ms", "ws_rate_hz")}
                     | {"duration_s": res["duration_s"], "late_fraction_headless": res["late_fraction_headless"],
                        "rtf_fast_headless": res["rtf_fast_headless"],
                        "rtf_fast_loaded": res["rtf_fast_loaded"], "errors": res["errors"],
                        "viewer_update_ms_p50": res["viewer_update_ms_p50"],
                        "viewer_update_ms_max": res["viewer_update_ms_max"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
