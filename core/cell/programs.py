"""Small programs the cell itself runs (open-loop torque); skills and controllers live elsewhere."""

from __future__ import annotations

import numpy as np

from core.observation import Observation


class OpenLoopTorque:
    """τ = g(q) + τ_offset for ``duration`` s, then succeeded."""

    def __init__(self, tau: np.ndarray, duration: float):
        self.name = "joint_torque"
        self._tau = np.asarray(tau, float)
        self._duration = duration
        self._t0 = None
        self._status = "running"

    def start(self, obs: Observation) -> None:
        self._t0 = obs.t

    def tick(self, obs: Observation) -> np.ndarray:
        if obs.t - self._t0 >= self._duration:
            self._status = "succeeded"
        return obs.dyn.g + self._tau

    def status(self) -> str:
        return self._status

    def info(self) -> dict:
        return {}

    def result(self) -> dict:
        return {"outcome": self._status, "duration": self._duration}

    def on_input(self, payload: dict) -> None:
        pass
