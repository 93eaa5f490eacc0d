"""Parameters of the ring-insertion skill (A.4 §3.3: the copper sliding ring into its pallet).

The paper gives the task (a multiple peg-in-hole: the ring base into its seat, both lugs into their
holes) and the controller (a passivity-based impedance controller, A.4 §3.1) but no parameters;
the stiffnesses and the 10 N stop are those of the peg-in-hole (A.1 Table I's K_xyz, K_r; A.4
§3.2's 10 N), the push and the seat test are this skill's own (core/skills/ring_insertion.py).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from models.parts import RING


class RingInsertionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    K_xyz: float = Field(523.907, ge=10.0, le=5000.0, description="translational stiffness while seating, N/m (A.1 Table I)")
    K_r: float = Field(24.984, ge=1.0, le=300.0, description="rotational stiffness while seating, Nm/rad (A.1 Table I)")
    a_z: float = Field(3.0, ge=0.0, le=30.0, description="constant push along EE z (into the seat) while seating, N")
    K_approach: float = Field(1500.0, ge=100.0, le=5000.0, description="translational stiffness of Approach/Contact, N/m")
    K_r_approach: float = Field(100.0, ge=5.0, le=300.0, description="rotational stiffness of Approach/Contact, Nm/rad")
    v_approach: float = Field(0.15, ge=0.01, le=0.5, description="mean TCP speed of Approach, m/s")
    h_above: float = Field(0.015, ge=0.008, le=0.1, description="Approach ends this far above the seat entry, m")
    i_rate_approach: float = Field(10.0, ge=0.0, le=100.0, description="integral action on the lateral and rotational pose error after the Approach path and during Contact, 1/s (as insertion's); 0: off")
    v_contact: float = Field(0.01, ge=0.001, le=0.05, description="descent speed of Contact, m/s")
    f_contact: float = Field(2.0, ge=0.2, le=10.0, description="axial force that ends Contact, N")
    v_push: float = Field(0.01, ge=0.001, le=0.1, description="rate of the target's descent while seating, m/s")
    e_push_max: float = Field(0.015, ge=0.0, le=0.05, description="largest lead of the target below the TCP, m")
    f_search_stop: float = Field(10.0, ge=1.0, le=100.0, description="axial push that stops the skill while the ring is not seated, N (A.4 §3.2's 10 N)")
    f_seat: float = Field(5.0, ge=0.5, le=30.0, description="axial contact force that, with the depth, says the ring sits on its seat floor, N")
    seat_tol: float = Field(0.0005, ge=0.0001, le=0.003, description="the ring counts as seated within this of the seat depth, m")
    t_seat: float = Field(0.05, ge=0.0, le=1.0, description="how long depth and force must hold together, s")
    target_dx: float = Field(0.0, ge=-0.02, le=0.02, description="error of the robot's target along base x, m: the skill aims there and believes it is the seat (A.4 §3.3's induced failures)")
    target_dy: float = Field(0.0, ge=-0.02, le=0.02, description="error of the robot's target along base y, m")
    force_limit: float = Field(RING.force_limit, ge=1.0, le=200.0, description="contact force limit, N")
    t_max: float = Field(15.0, ge=0.5, le=120.0, description="timeout, s")
