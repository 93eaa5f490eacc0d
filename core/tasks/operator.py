"""A person-like operator for task steps the cell hands over (a stand-in, see core/tasks/README.md).

It sees what a person at the cell sees — which step failed and the skill's own words for it, the
device in the vise (its misplacement judged by eye, with a person's error), the lid that did not
open, the battery that stayed — and answers with a correction of the step skill's parameters,
after a reaction time and a demonstration that take time. Figures (stated assumptions, no
source measured them for this cell):

* reaction time: lognormal, median ``reaction_s`` (expert 3 s, novice 6 s): noticing the hand-over
  on the dashboard and walking up;
* judging a device's offset in the vise by eye: σ ``eye_sigma`` m per axis (expert 0.8 mm,
  novice 1.5 mm), plus hand tremor σ ``tremor`` m (0.2 mm) when guiding the tool there;
* how much harder a person pushes or how long they hold: uniform in the profile's range, on the
  push that failed, but never above ``PUSH_CAP`` N for the step: a person guiding a lever onto a
  plastic lid feels it flex and stops short of breaking it (the cap is set from the lid's
  measured peak load against its 50 N damage force, see ``PUSH_CAP``);
* demonstration time: uniform in ``demo_s`` (guiding the tool by hand, 15–30 s).

Ground truth enters only as what a person would see (the device's true offset, blurred by the eye).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OperatorProfile:
    name: str
    reaction_s: float  # median, s
    eye_sigma: float  # m
    tremor: float  # m
    demo_s: tuple[float, float]  # s
    push_scale: tuple[float, float]  # × the step's force
    hold_s: tuple[float, float]  # s a stuck battery is held in pull


#: N, the most a person pushes with the step's tool (see the module docstring). Measured on a
#: variant-B lid still locked by its pin (the worst case: nothing gives), headless, 2026-12-24:
#: lever f_d 26 N → lid peak 35 N, 30 N → 42 N, 38 N → 62 N; an unlocked lid (latch ×2.6) opens
#: at a 22–23 N peak whatever the push. So 30 N stays under the lid's 50 N damage force; the pin
#: (80 N) keeps the skill's own 38 N.
PUSH_CAP = {"lever": 30.0, "pin": 38.0}

PROFILES = {
    "expert": OperatorProfile("expert", 3.0, 0.0008, 0.0002, (15.0, 25.0), (1.7, 2.1), (5.0, 8.0)),
    "novice": OperatorProfile("novice", 6.0, 0.0015, 0.0004, (20.0, 40.0), (1.4, 2.4), (3.0, 9.0)),
}


@dataclass(frozen=True)
class Answer:
    params: dict  # the step skill's parameters the operator changed
    time_s: float  # operator time: reaction + demonstration, s
    what: str
    operator: str = ""  # who answered (empty: the operator object's name)


class PersonOperator:
    def __init__(self, profile: str = "expert", seed: int = 0):
        if profile not in PROFILES:
            raise ValueError(f"unknown operator profile {profile!r}; known: {', '.join(PROFILES)}")
        self.p = PROFILES[profile]
        self.name = f"simulated {profile}"
        self.rng = np.random.default_rng(seed)

    def answer(self, step: str, reason: str, params: dict, seen_offset: tuple[float, float]) -> Answer:
        """The correction for ``step`` that failed with ``reason`` (the skill's words) while it ran
        with ``params``; ``seen_offset`` (m, base): where the device truly sits off its nominal
        place, which the person judges by eye."""
        p, r = self.p, self.rng
        t = float(r.lognormal(np.log(p.reaction_s), 0.4) + r.uniform(*p.demo_s))
        if step in ("gap", "pin", "lever", "battery") and reason in ("gap_missed", "pin_missed", "no_contact",
                                                                      "pin_slipped", "slipped_off", "battery_dropped"):
            ex, ey = r.normal(0.0, p.eye_sigma, 2) + r.normal(0.0, p.tremor, 2)
            return Answer({"aim_dx": float(np.clip(seen_offset[0] + ex, -0.015, 0.015)),
                           "aim_dy": float(np.clip(seen_offset[1] + ey, -0.015, 0.015))}, t, "re-aimed by hand")
        if reason in ("pin_stuck", "latch_stuck", "force_limit", "timeout"):
            f = float(params.get("f_d", 10.0) * r.uniform(*p.push_scale))
            return Answer({"f_d": min(f, PUSH_CAP.get(step, 38.0))}, t, "pushed harder")
        if reason == "battery_stuck":
            return Answer({"t_hold": float(r.uniform(*p.hold_s))}, t, "held the pull longer")
        return Answer({}, t, "tried again")
