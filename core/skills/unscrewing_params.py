"""Parameters of the unscrewing skill (A.3 §III-B, eq. 27–28; SPEC §2)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class UnscrewingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    f_d: float = Field(20.0, ge=0.0, le=40.0, description="desired push along EE z, N (eq. 27); the driver starts above 10 N")
    S_t: float = Field(3.5, ge=1e-3, le=100.0, description="stiffness-shaping threshold S_t (eq. 15), J")
    S_min: float = Field(1e-4, ge=0.0, le=10.0, description="lower limit S_min of ρ_c (eq. 24), J")
    delta_c: float = Field(1.8, ge=1e-3, le=100.0, description="margin δ_c of ρ_c (eq. 24), J")
    K_max_trans: float = Field(1500.0, ge=0.0, le=5000.0, description="translational K_max, N/m (A.3 §III-C)")
    K_max_rot: float = Field(200.0, ge=0.0, le=500.0, description="rotational K_max, Nm/rad (A.3 §III-C)")
    rise_goal: float = Field(0.0249, ge=0.001, le=0.025, description="screw rise that counts as out, m (the thread ends at 25 mm; the 20 N push sinks the head 50 µm into the thread servo, so 0.1 mm of tolerance)")
    h_above: float = Field(0.01, ge=0.0, le=0.05, description="Approach ends this far above the screw head, m")
    v_approach: float = Field(0.15, ge=0.01, le=0.5, description="mean TCP speed of Approach, m/s")
    v_contact: float = Field(0.01, ge=0.001, le=0.05, description="descent speed of Contact, m/s")
    f_contact: float = Field(2.0, ge=0.2, le=10.0, description="force along the tool axis that ends Contact, N")
    contact_max_depth: float = Field(0.01, ge=0.001, le=0.05, description="descent past the screw head without contact that fails, m")
    force_limit: float = Field(40.0, ge=5.0, le=150.0, description="contact force limit, N")
    t_max: float = Field(30.0, ge=1.0, le=120.0, description="timeout, s")
