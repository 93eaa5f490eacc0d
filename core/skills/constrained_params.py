"""Parameter types the A.3 skills on the constrained UFIC (core/skills/constrained.py) share:
meaning, unit and admissible range of each in one place. Each skill's model declares its own
fields, in its own order, with the defaults A.3 gives for that task (levering eq. 25–26,
unscrewing eq. 27–28)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

ShapingThreshold = Annotated[float, Field(ge=1e-3, le=100.0, description="stiffness-shaping threshold S_t (eq. 15), J")]
ShapingFloor = Annotated[float, Field(ge=0.0, le=10.0, description="lower limit S_min of ρ_c (eq. 24), J")]
ShapingMargin = Annotated[float, Field(ge=1e-3, le=100.0, description="margin δ_c of ρ_c (eq. 24), J")]
StiffnessTrans = Annotated[float, Field(ge=0.0, le=5000.0, description="translational K_max, N/m (A.3 §III-C)")]
StiffnessRot = Annotated[float, Field(ge=0.0, le=500.0, description="rotational K_max, Nm/rad (A.3 §III-C)")]
ApproachSpeed = Annotated[float, Field(ge=0.01, le=0.5, description="mean TCP speed of Approach, m/s")]
ContactSpeed = Annotated[float, Field(ge=0.001, le=0.05, description="descent speed of Contact, m/s")]
ContactForce = Annotated[float, Field(ge=0.2, le=10.0, description="force along the tool axis that ends Contact, N")]
ForceLimit = Annotated[float, Field(ge=5.0, le=150.0, description="contact force limit, N")]
Timeout = Annotated[float, Field(ge=1.0, le=120.0, description="timeout, s")]
