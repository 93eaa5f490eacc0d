"""Hold a joint configuration: the cell's idle and safe-stop behaviour."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.observation import Observation


@dataclass(frozen=True)
class JointHoldParams:
    #: joint stiffness, Nm/rad, and damping, Nms/rad (the gains of Franka's joint impedance example)
    stiffness: tuple[float, ...] = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
    damping: tuple[float, ...] = (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0)


@dataclass
class JointHold:
    """τ = g(q) + K (q_hold − q) − D q̇. Never finishes; ``q_hold`` defaults to q at start."""

    q_hold: np.ndarray | None = None
    params: JointHoldParams = field(default_factory=JointHoldParams)
    name: str = "hold"

    def __post_init__(self):
        self._K = np.array(self.params.stiffness)
        self._D = np.array(self.params.damping)

    def start(self, obs: Observation) -> None:
        if self.q_hold is None:
            self.q_hold = obs.q.copy()

    def tick(self, obs: Observation) -> np.ndarray:
        return obs.dyn.g + self._K * (self.q_hold - obs.q) - self._D * obs.dq

    def status(self) -> str:
        return "running"

    def info(self) -> dict[str, float | str]:
        return {}

    def result(self) -> dict:
        return {}

    def on_input(self, payload: dict) -> None:
        pass
