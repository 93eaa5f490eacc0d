"""Hold a joint configuration: the cell's idle and safe-stop behaviour."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.jit import kernel
from core.observation import Observation


@dataclass(frozen=True)
class JointHoldParams:
    #: joint stiffness, Nm/rad, and damping, Nms/rad (the gains of Franka's joint impedance example)
    stiffness: tuple[float, ...] = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
    damping: tuple[float, ...] = (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0)


#: the hold a skill's failure or an abort stops in (issue 10: "exception → robot holding safely
#: < 50 ms"): twice the damping, the same stiffness. Pressing on the board when the skill stopped,
#: the arm springs back as the skill's force vanishes. `reconcell bench hold` (four board offsets,
#: true TCP speed: the encoders' noise is no measure of stopping) with the default joint friction:
#: below 1 mm/s from 25–31 ms on (the idle hold's gains: 40–43 ms), 0.06–0.09 mm of travel in the
#: first 50 ms (0.10–0.13), ≤ 3.7 Nm above gravity; without friction 38–40 ms against 176–187 ms.
#: The armature (0.1 kg m² per joint) keeps 30 Nms/rad on the wrist well inside the 1 kHz step's
#: stability.
STOP_HOLD = JointHoldParams(damping=(100.0, 100.0, 100.0, 100.0, 60.0, 50.0, 30.0))


@dataclass
class JointHold:
    """τ = g(q) + K (q_hold − q) − D q̇. Never finishes; ``q_hold`` defaults to q at start."""

    q_hold: np.ndarray | None = None
    params: JointHoldParams = field(default_factory=JointHoldParams)
    name: str = "hold"

    def __post_init__(self):
        self._K = np.array(self.params.stiffness, dtype=float)
        self._D = np.array(self.params.damping, dtype=float)

    def start(self, obs: Observation) -> None:
        # a float array of its own: the compiled law takes no list, and a caller's array may change
        self.q_hold = obs.q.copy() if self.q_hold is None else np.array(self.q_hold, dtype=float)

    def tick(self, obs: Observation) -> np.ndarray:
        tau = np.empty(7)
        _hold_law(obs.dyn.g, self._K, self._D, self.q_hold, obs.q, obs.dq, tau)
        return tau

    def status(self) -> str:
        return "running"

    def info(self) -> dict[str, float | str]:
        return {}

    def result(self) -> dict:
        return {}

    def on_input(self, payload: dict) -> None:
        pass


@kernel
def _hold_law(g, K, D, q_hold, q, dq, tau):
    """``tau`` ← g + K (q_hold − q) − D q̇, Nm: the numpy expression's operations in its order."""
    for j in range(7):
        tau[j] = g[j] + K[j] * (q_hold[j] - q[j]) - D[j] * dq[j]
