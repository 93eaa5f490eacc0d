"""A person-like simulated operator (issues 10, 20): a client that uses a running server the way a
person at the dashboard does — REST and /ws/guidance only, nothing a person could not do — for
tests, experiments and demos (``reconcell operator --url URL --profile expert``).

For each exception awaiting an operator it: notices it (reaction time) and reads the inbox
(decision time); starts a correction; retraces by dragging the gizmo ≈ 1 cm above the exception
pose (the retrace projects it onto the executed path); switches to free; moves the gizmo by a
minimum-jerk profile (Flash & Hogan 1985) at a person's guidance speed toward where *it judges*
the goal to be, with hand tremor on every target; watches the tool in the 3D view and nudges its
hand until the tool looks on its goal; holds, and finishes.

Where the goal is — the judgement error model. A person judges the hole's position from the
camera frame and the 3D view; this operator reads the injected fault's ground truth (the moved
fixture's offset, the part's offset in the gripper) and adds a judgement error drawn once per
correction, N(0, σ²) per lateral axis, σ from the profile (0.5 mm expert, 1.0 mm novice: the
issue's stated range for what a person sees of a 0.1 mm-clearance hole at 1–2 m from the cell).
The ground truth enters nowhere else; "on the goal" is judged from the tool's position as the 3D
view shows it, within what a person can resolve there (``see_tol``).

The human figures (facts carried over; the rest are this model's assumptions, named as such):

- reaction time: simple visual reaction time ≈ 190–250 ms in healthy adults, choice reaction
  time ≈ 350–450 ms (Welford 1980, *Reaction Times*; Hick's law, Hick 1952). Drawn per exception
  from a normal around the profile's mean (expert 0.22 s, σ 0.03 s; novice 0.40 s, σ 0.06 s).
  The time to read the inbox and decide to correct is an assumption (expert 1 s, novice 3 s,
  lognormal, σ_log 0.3).
- hand tremor: physiological tremor peaks at 8–12 Hz (Elble 2003, *Handbook of Clinical
  Neurophysiology* vol. 1 ch. 22; Lakie et al. 2015, J. Physiol. 593: 6–12 Hz); its RMS
  amplitude at a hand-held tool is 50–200 µm (Riviere, Rader & Khosla 1997, "Characteristics of
  hand motion of eye surgeons": 49 µm RMS holding still, 133 µm while moving; Becker et al.
  2014, PMC3989364: 144 µm 3-D RMS pointing error of vitreoretinal surgeons). Expert 50 µm,
  novice 150 µm RMS per axis, at a frequency drawn in 8–12 Hz per correction, on every 50 Hz
  gizmo target; the guidance spring low-passes it, as an arm does a hand's. Voluntary motion is
  below 2 Hz (Riviere et al. 1997: 98.9 % of its power): the nudges are slower than that.
- guidance speed: the tool is limited to 0.25 m/s (core.control.guidance, ISO/TS 15066); a
  person aligning to a millimetre moves far slower: mean 10 mm/s expert, 6 mm/s novice
  (assumption), each correction's speed scaled by a factor drawn in [0.8, 1.25].
- what a person resolves in the 3D view: the tool within 0.2 mm (expert) / 0.4 mm (novice) of
  where they want it (assumption; the view is zoomed on the tool).

So corrections differ from each other as people's do: a different judged goal, speed, tremor
frequency, retrace height (8–12 mm) and timing each time, seeded (``seed``) for repeatability.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, field

import httpx
import numpy as np
from scipy.spatial.transform import Rotation
from websockets.sync.client import connect

from core.exceptions.labels import goal_base

SEND_HZ = 50.0  # gizmo targets per second (a browser's drag events, rate-limited)
RETRACE_UP = (0.008, 0.012)  # m above the exception pose the gizmo is dragged to (drawn per correction)


@dataclass(frozen=True)
class OperatorProfile:
    """How a person corrects (module doc: each figure and where it comes from). SI units."""

    name: str
    judgement_sigma: float  # m, σ per lateral axis of where the person judges the goal (per correction)
    reaction_s: float  # mean reaction time to the inbox's alert, s
    reaction_sd: float  # s
    decide_s: float  # median time to read the inbox and decide, s (lognormal, σ_log 0.3)
    tremor_rms: float  # m RMS per axis of the hand's tremor
    tremor_hz: tuple[float, float]  # band the tremor's frequency is drawn in, Hz
    speed: float  # m/s, mean speed of the correcting move
    see_tol: float  # m: how close the tool must look to the judged goal in the 3D view
    hold_s: float = 0.3  # s the hand is held on the goal before finishing

    def __post_init__(self):
        for k, lo, hi in (("judgement_sigma", 0.0, 0.005), ("tremor_rms", 0.0, 0.001), ("reaction_s", 0.0, 5.0),
                          ("reaction_sd", 0.0, 1.0), ("decide_s", 0.0, 60.0), ("see_tol", 1e-5, 0.003),
                          ("speed", 0.001, 0.1), ("hold_s", 0.0, 5.0)):
            v = getattr(self, k)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{k} must be within [{lo}, {hi}] (SI units), got {v!r}")
        f0, f1 = self.tremor_hz
        if not 0.0 < f0 <= f1 < SEND_HZ / 2:
            raise ValueError(f"tremor_hz must be a band within (0, {SEND_HZ / 2}) Hz, got {self.tremor_hz}")


PROFILES: dict[str, OperatorProfile] = {
    "expert": OperatorProfile("expert", judgement_sigma=0.0005, reaction_s=0.22, reaction_sd=0.03, decide_s=1.0,
                              tremor_rms=5e-5, tremor_hz=(8.0, 12.0), speed=0.010, see_tol=2e-4),
    "novice": OperatorProfile("novice", judgement_sigma=0.0010, reaction_s=0.40, reaction_sd=0.06, decide_s=3.0,
                              tremor_rms=1.5e-4, tremor_hz=(8.0, 12.0), speed=0.006, see_tol=4e-4),
}


def min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


class Tremor:
    """A hand's physiological tremor: per axis a sinusoid of RMS ``rms`` m at ``hz``, its phase
    wandering (a random walk of 0.5 rad/√s) so that the tremor is narrow-band, not a pure tone."""

    def __init__(self, rms: float, hz: float, rng: np.random.Generator):
        self.amp, self.w, self.rng = rms * math.sqrt(2.0), 2 * math.pi * hz, rng
        self.phase = rng.uniform(0, 2 * math.pi, 3)
        self.t = 0.0

    def sample(self, dt: float) -> np.ndarray:
        """The tremor's displacement (3,) m after another ``dt`` s."""
        self.t += dt
        self.phase += self.rng.normal(0.0, 0.5 * math.sqrt(dt), 3)
        return self.amp * np.sin(self.w * self.t + self.phase)


@dataclass
class OperatorReport:
    exception_id: int
    correction_id: int | None
    goal_shift_base: list[float]  # the true shift (ground truth, for judging only)
    judged_shift_base: list[float]  # where the operator thought the goal was
    wall_s: float  # from noticing the exception to "finish" returned, s
    finished: bool
    message: str = ""
    notices: list[str] = field(default_factory=list)
    reaction_s: float = 0.0
    profile: str = ""


class SimulatedOperator:
    def __init__(self, url: str, token: str | None = None, profile: str | OperatorProfile = "expert",
                 seed: int = 0, timeout: float = 60.0, http_timeout: float = 10.0):
        """``timeout`` s a step of the correction may take before the person gives up;
        ``http_timeout`` s per request."""
        if isinstance(profile, str):
            if profile not in PROFILES:
                raise ValueError(f"profile must be one of {', '.join(PROFILES)}, got {profile!r}")
            profile = PROFILES[profile]
        self.profile = profile
        self.url = url.rstrip("/")
        self.headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.url, headers=self.headers, timeout=http_timeout)
        self.timeout = timeout
        self.rng = np.random.default_rng(seed)

    def close(self) -> None:
        self.http.close()

    # ---- what a person sees ---------------------------------------------------------------------
    def waiting(self) -> list[dict]:
        r = self.http.get("/api/exceptions", params={"status": "awaiting_operator", "limit": 20})
        r.raise_for_status()
        return r.json()["items"]

    def wait_for_exception(self, timeout: float | None = None) -> dict | None:
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while time.monotonic() < deadline:
            items = self.waiting()
            if items:
                return items[-1]  # the oldest first
            time.sleep(0.1)
        return None

    def _tcp(self) -> tuple[np.ndarray, list[float]]:
        s = self.http.get("/api/state").json()
        return np.asarray(s["p_tcp"], float), list(s["quat_tcp"])

    # ---- what a person judges -------------------------------------------------------------------
    def judge(self, true_shift: np.ndarray) -> np.ndarray:
        """Where this person thinks the goal is (dx, dy) m, base: the truth plus the judgement
        error, N(0, σ²) per axis, drawn once per correction."""
        return np.asarray(true_shift, float)[:2] + self.rng.normal(0.0, self.profile.judgement_sigma, 2)

    def reaction(self) -> float:
        """Seconds from the exception on screen to the first action: reaction + reading the inbox."""
        p = self.profile
        return max(0.1, self.rng.normal(p.reaction_s, p.reaction_sd)) + p.decide_s * math.exp(self.rng.normal(0, 0.3))

    # ---- what a person does ---------------------------------------------------------------------
    def correct(self, exc: dict, react: bool = True) -> OperatorReport:
        """Correct exception ``exc`` (an item of /api/exceptions). ``react``: wait the person's
        reaction and decision time first (False where a test only needs the correction)."""
        p = self.profile
        t0 = time.monotonic()
        wait = self.reaction() if react else 0.0
        time.sleep(wait)
        d = self.http.get(f"/api/exceptions/{exc['id']}").json()
        _, quat = self._tcp()
        truth = self.goal_shift(d, quat)
        goal = self.judge(truth)
        r = self.http.post(f"/api/exceptions/{exc['id']}/corrections", json={"operator": f"simulated-{p.name}"})
        if r.status_code != 201:
            return OperatorReport(exc["id"], None, truth.tolist(), goal.tolist(), time.monotonic() - t0, False,
                                  _message(r), reaction_s=wait, profile=p.name)
        cid = r.json()["id"]
        p_exc = np.asarray(d["p_tcp_base"], float)
        notices: list[str] = []
        tremor = Tremor(p.tremor_rms, self.rng.uniform(*p.tremor_hz), self.rng)
        speed = p.speed * self.rng.uniform(0.8, 1.25)
        up_by = self.rng.uniform(*RETRACE_UP)
        ws_url = self.url.replace("http", "ws", 1) + "/ws/guidance"
        with connect(ws_url, additional_headers=self.headers) as ws:
            def send(x):
                ws.send(json.dumps({"pose": {"position": [float(v) for v in x], "wxyz": quat}}))
                reply = json.loads(ws.recv(timeout=5))
                if reply.get("notice"):
                    notices.append(reply["notice"])

            def shaky(x):
                return x + tremor.sample(1.0 / SEND_HZ)

            # 1. drag the gizmo up: the retrace carries the tool back up the executed path, until
            # the drawn height or, where the path is shorter (a resumed attempt starts a few mm
            # above the board), until it stops rising (the path's start: the end of the rail)
            up = p_exc + [0.0, 0.0, up_by]
            self._hold_until(send, lambda: shaky(up), _risen_or_stalled(p_exc[2], up_by - 0.0015), what="the retrace")
            # 2. leave the path; 3. a minimum-jerk move with tremor toward the judged goal
            self.http.post(f"/api/corrections/{cid}/phase", json={"phase": "free"}).raise_for_status()
            p_start, _ = self._tcp()
            p_task = np.asarray(d.get("p_task_base") or p_start, float)  # the skill's target, shown in the 3D view
            target = np.array([p_task[0] + goal[0], p_task[1] + goal[1], p_start[2]])
            T = max(1.0, float(np.linalg.norm(target - p_start)) / speed)
            ts = time.monotonic()
            while (u := (time.monotonic() - ts) / T) < 1.0:
                send(shaky(p_start + min_jerk(u) * (target - p_start)))
                time.sleep(1.0 / SEND_HZ)
            # 4. watch the tool (the 3D view) and nudge the hand until the tool looks on the judged
            # goal: guidance's soft spring leaves the tool short of the hand by friction / F·k⁻¹
            aim = target.copy()

            def nudge():
                x, _ = self._tcp()
                aim[:2] += 0.04 * (target[:2] - x[:2])  # ≈ 2 s⁻¹ at 50 Hz: voluntary, below 2 Hz
                return shaky(aim)

            def there(tol):
                return lambda x: float(np.linalg.norm(x[:2] - target[:2])) < tol

            for _ in range(5):  # 5. hold the hand on it (tremor goes on) and look again
                self._hold_until(send, nudge, there(p.see_tol), settle=p.hold_s,
                                 what=f"the judged goal {target.round(5).tolist()}")
                t_still = time.monotonic()
                while time.monotonic() - t_still < p.hold_s:
                    send(shaky(aim))
                    time.sleep(1.0 / SEND_HZ)
                if there(1.5 * p.see_tol)(self._tcp()[0]):
                    break
        r = self.http.post(f"/api/corrections/{cid}/finish")
        ok = r.status_code == 200
        return OperatorReport(exc["id"], cid, truth.tolist(), goal.tolist(), time.monotonic() - t0, ok,
                              "" if ok else _message(r), notices, reaction_s=wait, profile=p.name)

    def _hold_until(self, send, target_fn, done, settle: float = 0.0, what: str = "the target") -> None:
        deadline = time.monotonic() + self.timeout
        since = None
        x = None
        while time.monotonic() < deadline:
            send(target_fn())
            x, _ = self._tcp()
            if done(x):
                since = since or time.monotonic()
                if time.monotonic() - since >= settle:
                    return
            else:
                since = None
            time.sleep(1.0 / SEND_HZ)
        raise TimeoutError(f"the tool did not reach {what} within {self.timeout:.0f} s (it is at "
                           f"{None if x is None else np.round(x, 5).tolist()} m)")

    @staticmethod
    def goal_shift(detail: dict, quat_tcp_wxyz=None) -> np.ndarray:
        """(dx, dy) m, base: how far the tool must truly move across to reach the goal — the moved
        fixture's offset less the target shift the skill already ran with, less the grasped
        part's offset in the gripper (tool x, y; turned into base axes by the TCP's orientation
        ``quat_tcp_wxyz``, if given). Ground truth: :meth:`judge` adds the person's error."""
        faults = detail.get("faults") or {}
        offs = faults.get("fixture_offsets") or {}
        moved = [np.asarray(v, float)[:2] for v in offs.values() if np.any(np.asarray(v, float)[:2] != 0)]
        off = moved[0] if moved else np.zeros(2)
        params = detail.get("params") or {}
        # without the TCP's orientation the part's offset cannot be turned into base axes: left out
        tf = (faults.get("tool_fault") or {}) if quat_tcp_wxyz is not None else {}
        R = np.eye(3)
        if quat_tcp_wxyz is not None:
            w, x, y, z = quat_tcp_wxyz
            R = Rotation.from_quat([x, y, z, w]).as_matrix()
        goal = goal_base(off, (tf.get("dx", 0.0), tf.get("dy", 0.0)), R)
        return goal - np.array([params.get("target_dx", 0.0), params.get("target_dy", 0.0)])

    def serve(self, count: int | None = None, idle_timeout: float | None = None) -> list[OperatorReport]:
        """Correct exceptions as they come; stop after ``count`` or ``idle_timeout`` s without one."""
        out: list[OperatorReport] = []
        while count is None or len(out) < count:
            exc = self.wait_for_exception(idle_timeout if idle_timeout is not None else 3600.0)
            if exc is None:
                break
            rep = self.correct(exc)
            out.append(rep)
            print(json.dumps(asdict(rep)), flush=True)
        return out


def _risen_or_stalled(z0: float, rise: float, stall_s: float = 1.0, min_rise: float = 0.002):
    """done(p) for a retrace: the tool has risen ``rise`` m above ``z0``, or at least ``min_rise``
    and no higher by 0.1 mm for ``stall_s`` s."""
    best = {"z": -np.inf, "t": time.monotonic()}

    def done(p) -> bool:
        now = time.monotonic()
        if p[2] > best["z"] + 1e-4:
            best["z"], best["t"] = p[2], now
        return p[2] - z0 >= rise or (best["z"] - z0 >= min_rise and now - best["t"] >= stall_s)
    return done


def _message(r: httpx.Response) -> str:
    try:
        return f"{r.status_code}: {r.json().get('message', r.text)}"
    except ValueError:
        return f"{r.status_code}: {r.text[:200]}"


def add_parser(sub) -> None:
    o = sub.add_parser("operator", help="a person-like simulated operator that corrects exceptions on a running server",
                       description="Connects like a browser (REST + /ws/guidance), waits for exceptions awaiting an "
                                   "operator, and corrects them as a person would: reaction time, a judged goal "
                                   "(the fault's ground truth + the profile's judgement error), tremor, a "
                                   "person's guidance speed (server/operator.py lists the figures and sources).")
    o.add_argument("--url", required=True, help="the server, e.g. http://127.0.0.1:8000")
    o.add_argument("--token", default=None, help="API token, if the server has one")
    o.add_argument("--profile", choices=sorted(PROFILES), default="expert",
                   help="expert: σ 0.5 mm judgement, 50 µm tremor, 10 mm/s; novice: σ 1 mm, 150 µm, 6 mm/s")
    o.add_argument("--count", type=int, default=None, help="stop after N corrections")
    o.add_argument("--idle-timeout", type=float, default=None, help="stop after S s without an exception")
    o.add_argument("--seed", type=int, default=0)
    o.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    op = SimulatedOperator(args.url, args.token, args.profile, args.seed)
    try:
        op.serve(args.count, args.idle_timeout)
    finally:
        op.close()
    return 0
