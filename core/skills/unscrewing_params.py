"""Parameters of the unscrewing skill (A.3 §III-B, eq. 27–28; SPEC §2), and of its bit-engagement
check and re-seat (not in A.3; core/skills/unscrewing.py)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from core.skills.constrained_params import (ApproachSpeed, ContactForce, ContactSpeed, ForceLimit, ShapingFloor,
                                           ShapingMargin, ShapingThreshold, StiffnessRot, StiffnessTrans, Timeout)


class UnscrewingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    f_d: float = Field(20.0, ge=0.0, le=40.0, description="desired push along EE z, N (eq. 27); the driver starts above 10 N")
    S_t: ShapingThreshold = 3.5
    S_min: ShapingFloor = 1e-4
    delta_c: ShapingMargin = 1.8
    K_max_trans: StiffnessTrans = 1500.0
    K_max_rot: StiffnessRot = 200.0
    rise_goal: float = Field(0.0249, ge=0.001, le=0.025, description="screw rise that counts as out, m (the thread ends at 25 mm; the 20 N push sinks the head 50 µm into the thread servo, so 0.1 mm of tolerance)")
    h_above: float = Field(0.01, ge=0.0, le=0.05, description="Approach ends this far above the screw head, m")
    v_approach: ApproachSpeed = 0.15
    v_contact: ContactSpeed = 0.01
    f_contact: ContactForce = 2.0
    contact_max_depth: float = Field(0.01, ge=0.001, le=0.05, description="descent past the screw head without contact that fails, m")
    force_limit: ForceLimit = 40.0
    t_max: Timeout = 30.0
    # bit engagement (core/skills/unscrewing.py, BitCheck): from F/T and kinematics only
    max_reengagements: int = Field(3, ge=0, le=10, description="re-seats of the bit allowed after it lost the head; one more loss fails with bit_disengaged")
    plunge_max: float = Field(0.001, ge=0.0002, le=0.005, description="TCP advance along the tool axis past where the head last held it that means nothing is under the bit, m (the screw only rises; the thread gives 50 µm at 20 N)")
    lateral_max: float = Field(0.004, ge=0.001, le=0.02, description="TCP offset from the screw axis (the line through the first contact point) past which a lost push means the bit is off the head, m: the bit engaged within ±3 mm of the true axis (the fixture offset), so its centre can leave the Ø13 mm head after 6.5 − 3 = 3.5 mm; alone, without the lost push, it never triggers")
    force_lost_ratio: float = Field(0.3, ge=0.05, le=0.9, description="measured push below this fraction of the commanded ρ_frc·f_d counts as lost")
    engage_settle: float = Field(0.05, ge=0.0, le=1.0, description="time after a (re-)contact before the check runs (the push builds up), s")
