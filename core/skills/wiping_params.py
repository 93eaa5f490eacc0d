"""Parameters of the wiping / visuo-tactile exploration skill (A.2 §IV; SPEC §2). The controller
gains are A.2 Table I (core.control.ufic.UFICParams defaults); the policy is A.2's."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class WipingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    f_d: float = Field(15.0, ge=0.0, le=40.0, description="desired contact force along EE z, N")
    amplitude: float = Field(0.04, ge=0.0, le=0.08, description="B of x_d = [B sin ωt, B(cos ωt − 1) − v t], m")
    omega: float = Field(2.0, ge=0.1, le=6.0, description="ω of the wiping circle, rad/s")
    drift: float = Field(0.005, ge=0.0, le=0.02, description="v, drift along EE −y, m/s")
    duration: float = Field(20.0, ge=0.5, le=60.0, description="length of the wiping policy, s")
    use_camera: bool = Field(True, description="re-align to the surface normal seen by the flange camera (Alg. 1)")
    camera_rate_hz: float = Field(3.0, ge=0.5, le=30.0, description="rate at which depth frames are processed, Hz (A.2: 3 FPS)")
    region_growing: bool = Field(True, description="segment the depth image by region growing from the contact point before the PCA (A.2 §III-B); off: a fixed patch around the optical axis")
    region_radius: float = Field(0.02, ge=0.005, le=0.1, description="the grown segment's points lie within this of the contact point, m")
    patch_radius: float = Field(0.03, ge=0.005, le=0.1, description="radius of the fixed patch around the optical axis (without region growing), m")
    C_m: float = Field(0.9, ge=0.01, le=100.0, description="contact alignment margin C_m (eq. 18), J")
    xi: float = Field(0.08, ge=0.0, le=10.0, description="ξ, weight of the orientation error θ (eq. 17), J/rad")
    gamma: float = Field(10.0, ge=0.0, le=100.0, description="γ, weight of the curvature l_s (eq. 17), J")
    rho_anchor: float = Field(0.1, ge=0.0, le=1.0, description="below this ρ_align the policy restarts from the actual pose (A.2 §III-B)")
    K_p: float = Field(0.6, ge=0.0, le=0.95, description="proportional gain of the force PI (eq. 11), -")
    K_i: float = Field(0.3, ge=0.0, le=100.0, description="integral gain of the force PI (eq. 11), 1/s")
    h_above: float = Field(0.01, ge=0.0, le=0.1, description="Approach ends this far above the start point, m")
    v_approach: float = Field(0.15, ge=0.01, le=0.5, description="mean TCP speed of Approach, m/s")
    v_contact: float = Field(0.01, ge=0.001, le=0.05, description="descent speed of Contact, m/s")
    f_contact: float = Field(3.0, ge=0.5, le=30.0, description="force along the tool axis that ends Contact, N")
    contact_loss_max: float = Field(0.1, ge=0.0, le=1.0, description="largest fraction of the wiping time below 1 N of contact force")
    force_limit: float = Field(60.0, ge=5.0, le=150.0, description="contact force limit, N")
