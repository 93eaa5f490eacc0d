"""Instability guard: decides when the loop must stop the robot, and says why."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.jit import kernel
from models.panda import TORQUE_LIMITS, VELOCITY_LIMITS

UNSTABLE = ("simulator instability: MuJoCo met a non-finite or huge qpos/qvel/qacc and reset the "
            "state")


@dataclass(frozen=True)
class GuardConfig:
    velocity_factor: float = 1.5  # stop above this × the Panda's joint velocity limits
    saturation_time: float = 0.5  # s of continuous torque saturation on any joint
    max_tcp_speed: float = 2.0  # m/s


class InstabilityGuard:
    def __init__(self, cfg: GuardConfig = GuardConfig()):
        self.cfg = cfg
        self._vmax = VELOCITY_LIMITS * cfg.velocity_factor
        self._inv_vmax = 1.0 / self._vmax
        self._sat_ticks = 0
        self._inv_tau_sat = 1.0 / (TORQUE_LIMITS - 1e-9)
        self._max_speed_sq = cfg.max_tcp_speed ** 2

    def reset(self):
        self._sat_ticks = 0

    def check_tick(self, qpos: np.ndarray, qvel: np.ndarray, qvel_arm: np.ndarray, warnings: np.ndarray,
                   tau: np.ndarray, dt: float, v_tcp: np.ndarray, command: bool = True) -> str | None:
        """The loop's checks after a step, in one: :meth:`check_state`, MuJoCo's own warnings
        (``warnings``: its bad qpos/qvel/qacc counters), and with ``command`` :meth:`check_command`
        on the applied ``tau`` (Nm) and the TCP twist ``v_tcp``. Reason to stop, else None.

        One compiled call decides that all is well, the usual case; otherwise the checks are
        made one by one, as each alone would."""
        if _all_well(qvel_arm, self._inv_vmax, warnings, tau, self._inv_tau_sat, v_tcp, self._max_speed_sq):
            if command:
                self._sat_ticks = 0
            return None
        reason = self.check_state(qpos, qvel, qvel_arm)
        if reason is None and any(warnings.tolist()):
            reason = UNSTABLE
        if reason is None and command:
            reason = self.check_command(tau, dt, v_tcp)
        return reason

    def check_state(self, qpos: np.ndarray, qvel: np.ndarray, qvel_arm: np.ndarray | None = None) -> str | None:
        """Reason to stop for a non-finite or exploding state, else None. ``qvel_arm``: ``qvel[:7]``
        when the caller holds that view already (the loop does: one slice less a tick).

        The fast path is two numpy calls: Σ (v_i / v_max,i)² ≤ 1 bounds every |v_i| / v_max,i by
        1, and is False for a non-finite velocity; only above it (close to a limit, or NaN) is
        each joint checked (a bad qpos shows up in MuJoCo's own warnings, which the simulator
        checks)."""
        scaled = (qvel[:7] if qvel_arm is None else qvel_arm) * self._inv_vmax
        if scaled.dot(scaled) <= 1.0:
            return None
        if math.isfinite(scaled.dot(scaled)) and max(map(abs, scaled.tolist())) <= 1.0:
            return None
        if not (np.isfinite(qpos).all() and np.isfinite(qvel).all()):
            return "non-finite simulator state (NaN/inf in qpos or qvel)"
        v = qvel[:7]
        j = int(np.argmax(np.abs(v) > self._vmax))
        return (f"joint {j + 1} velocity {v[j]:.2f} rad/s exceeds "
                f"{self._vmax[j]:.2f} rad/s ({self.cfg.velocity_factor}× the limit)")

    def check_command(self, tau: np.ndarray, dt: float, v_tcp: np.ndarray) -> str | None:
        scaled = tau * self._inv_tau_sat
        # Σ scaled² < 1 rules saturation out in one numpy call (tau is finite: apply_limits)
        if scaled.dot(scaled) >= 1.0 and max(map(abs, scaled.tolist())) >= 1.0:
            self._sat_ticks += 1
            if self._sat_ticks * dt >= self.cfg.saturation_time:
                return f"joint torques saturated for {self.cfg.saturation_time:.2f} s"
        else:
            self._sat_ticks = 0
        vx, vy, vz = v_tcp.tolist()[:3]  # Python floats: 2.9k instructions less than a slice and its dot
        sp = vx * vx + vy * vy + vz * vz
        if sp > self._max_speed_sq:
            return f"TCP speed {sp ** 0.5:.2f} m/s exceeds {self.cfg.max_tcp_speed:.2f} m/s"
        return None


@kernel
def _all_well(qvel_arm, inv_vmax, warnings, tau, inv_tau_sat, v_tcp, max_speed_sq):
    """True when no check can fire: Σ (q̇_i / q̇_max,i)² ≤ 1 (False for NaN), no MuJoCo warning,
    Σ (τ_i / τ_sat,i)² < 1 (no joint can be at its limit) and the TCP speed within bounds. The
    fast paths of check_state and check_command, so False only says "look closer"."""
    acc = 0.0
    for j in range(7):
        a = qvel_arm[j] * inv_vmax[j]
        acc += a * a
    if not acc <= 1.0:
        return False
    for j in range(warnings.shape[0]):
        if warnings[j] != 0:
            return False
    acc = 0.0
    for j in range(7):
        a = tau[j] * inv_tau_sat[j]
        acc += a * a
    if acc >= 1.0:
        return False
    return v_tcp[0] * v_tcp[0] + v_tcp[1] * v_tcp[1] + v_tcp[2] * v_tcp[2] <= max_speed_sq
