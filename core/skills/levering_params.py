"""Parameters of the levering skill (A.3 §III-A, eq. 25–26; SPEC §2)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class LeveringParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    B: float = Field(0.04, ge=0.0, le=0.045, description="amplitude of the sweep along EE y, m (eq. 25)")
    omega: float = Field(0.15, ge=0.01, le=2.0, description="frequency of the sweep, Hz (eq. 25)")
    f_d: float = Field(12.0, ge=0.0, le=40.0, description="desired force along EE z, N (eq. 25)")
    S_t: float = Field(0.5, ge=1e-3, le=100.0, description="stiffness-shaping threshold S_t (eq. 15), J")
    S_min: float = Field(1e-4, ge=0.0, le=10.0, description="lower limit S_min of ρ_c (eq. 24), J")
    delta_c: float = Field(0.7, ge=1e-3, le=100.0, description="margin δ_c of ρ_c (eq. 24), J")
    K_max_trans: float = Field(1500.0, ge=0.0, le=5000.0, description="translational K_max, N/m (A.3 §III-C)")
    K_max_rot: float = Field(200.0, ge=0.0, le=500.0, description="rotational K_max, Nm/rad (A.3 §III-C)")
    open_angle: float = Field(0.35, ge=0.02, le=0.7, description="lid angle that counts as open, rad")
    h_above: float = Field(0.01, ge=0.0, le=0.05, description="Approach ends this far above the push point, m")
    v_approach: float = Field(0.15, ge=0.01, le=0.5, description="mean TCP speed of Approach, m/s")
    v_contact: float = Field(0.01, ge=0.001, le=0.05, description="descent speed of Contact, m/s")
    f_contact: float = Field(2.0, ge=0.2, le=10.0, description="force along the tool axis that ends Contact, N")
    contact_max_depth: float = Field(0.01, ge=0.001, le=0.05, description="descent past the push point without contact that fails, m")
    force_limit: float = Field(40.0, ge=5.0, le=150.0, description="contact force limit, N")
    t_max: float = Field(30.0, ge=1.0, le=120.0, description="timeout, s")
