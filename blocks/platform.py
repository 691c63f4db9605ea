"""SkidSteerPlatform: the plant, paper eqs 1-12 with the brush load terms of eqs 26-29."""
from __future__ import annotations

from .block import Block
from .platform_model import (declare_platform_parameters, feasibility_monitors,
                             generalized_resistance, kinematic_matrix, reduced_terms,
                             tracked_point, wheel_forces)
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class SkidSteerPlatform(Block):
    """Skid-steered platform on a plane under the ICR constraint v_y = -d omega (eq 7).

    States: X, Y [m], phi [rad] (pose of the CM), p1, p2 [m/s] (body-frame velocities of the
    CM, the pseudo-velocities of eq 10). Defaults: Table 1, the paper's initial wheel speed
    0.01 m/s and yaw rate 0.02 rad/s (p2 = -d * omega).

    Inputs: ``tau`` = (tau_R, tau_L) wheel torques per side [N.m]; ``dFz``, ``dFy`` extra
    normal loads and lateral forces per wheel [N] (from :class:`~blocks.brush.BrushArmLoad`).

    Feasibility monitors (outputs; the model's own assumptions, docs/model.md): per wheel the
    friction use ``traction_use`` (> 1: the contact force exceeds friction, the wheel would
    slip) and the normal load the wheel would need, ``N_required`` (not positive: it lifts
    off), and the roll ``tip_margin`` (0: the platform tips over a side).
    """

    def declare(self, eq):
        P = declare_platform_parameters(eq)
        X = eq.state("X", unit="m", description="CM position, world x")
        Y = eq.state("Y", unit="m", description="CM position, world y")
        phi = eq.state("phi", unit="rad", description="heading, counter-clockwise")
        p1 = eq.state("p1", unit="m/s", description="forward velocity of the CM", start=0.01)
        p2 = eq.state("p2", unit="m/s", description="lateral velocity of the CM (= -d omega)",
                      start=-0.05 * 0.02)
        tau = eq.input("tau", 2, "N.m", "wheel torques (right side, left side)", start=0.0)
        dFz = eq.input("dFz", 4, "N", "extra normal load per wheel (FL, FR, RR, RL)", start=0.0)
        dFy = eq.input("dFy", 4, "N", "extra lateral force per wheel, opposing +y", start=0.0)

        VtMV, VtE, VtMVdp = reduced_terms(P, phi, p1, p2)
        forces = wheel_forces(P, p1, p2, dFz, dFy)
        rhs = VtE * sp.Matrix(tau) - VtMVdp - generalized_resistance(P, forces)
        p_dot = sp.Matrix([rhs[0] / VtMV[0, 0], rhs[1] / VtMV[1, 1]])  # V'MV is diagonal
        q_dot = kinematic_matrix(P, phi) * sp.Matrix([p1, p2])
        eq.der([X, Y, phi], list(q_dot))
        eq.der([p1, p2], list(p_dot))

        unloaded = wheel_forces(P, p1, p2)
        eq.output("position", [X, Y], "m", "CM position (X, Y)")
        eq.output("heading", phi, "rad", "heading phi")
        eq.output("v_body", [p1, p2], "m/s", "body-frame CM velocity (p1, p2)")
        eq.output("omega", -p2 / P.d, "rad/s", "yaw rate")
        eq.output("z", tracked_point(P, X, Y, phi), "m", "tracked point (eq 14)")
        eq.output("N", forces.normal, "N", "normal load per wheel (FL, FR, RR, RL)")
        eq.output("F_lateral", forces.lateral, "N", "lateral force per wheel, opposing +y")
        eq.output("R_x_bar", forces.Rx - unloaded.Rx, "N", "extra longitudinal resistance (eq 27)")
        eq.output("F_y_bar", forces.Fy - unloaded.Fy, "N", "extra lateral resistance (eq 28)")
        eq.output("M_r_bar", forces.Mr - unloaded.Mr, "N.m", "extra resistive moment (eq 29)")

        monitors = feasibility_monitors(P, p1, p2, p_dot, tau, dFz, forces)
        eq.output("traction_use", monitors.traction_use, "1",
                  "friction use per wheel, sqrt((Fx/mu_x)^2 + (Fy/mu_y)^2)/N; > 1: slip")
        eq.output("N_required", monitors.required_load, "N",
                  "normal load per wheel before the zero-traction rule; <= 0: lifted")
        eq.output("tip_margin", monitors.tip_margin, "1",
                  "roll margin, lower side load / mean side load; <= 0: tips over")
