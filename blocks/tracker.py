"""DynamicFeedbackTracker: computed torque, dynamic extension and input-output linearization
(paper eqs 13-19)."""
from __future__ import annotations

from .block import Block
from .platform_model import (declare_platform_parameters, generalized_resistance,
                             kinematic_matrix, reduced_terms, tracked_point, wheel_forces)
from .symbolic import select
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


def hurwitz3(ka: float, kv: float, kp: float) -> bool:
    """Routh-Hurwitz for s^3 + ka s^2 + kv s + kp."""
    return ka > 0 and kv > 0 and kp > 0 and ka * kv > kp


class DynamicFeedbackTracker(Block):
    """Trajectory tracker of the tracked point z (eq 14) along z_d(t).

    Law: v = alpha^-1 (R - beta) (eq 17) with R from eq 19; the dynamic extension u1 = kappa,
    kappa_dot = v1, u2 = v2 (eq 15); computed torque tau = (V'E)^-1 (V'MV u + V'M V_dot p +
    V'c_hat) (eq 13). alpha and beta (eq 16) are derived here by differentiating z along the
    ideal closed loop p_dot = u, not typed in, and the test suite checks them against the
    corrected printed form. The tracker's plant model has its own copy of the platform
    parameters (set them equal to the plant's for an exact model). ``load_model`` = 1 puts the
    brush loads dFz, dFy into c_hat (the paper's scheme); 0 makes a tracker that ignores them.

    ``load_estimate=True`` (structural, default off) adds the input ``load_estimate`` = (r1, r2)
    [N], an estimate of the generalized resistance the model lacks (e.g. from
    :class:`~blocks.observer.LoadObserver`), added to V'c_hat. Off, the block is the paper's
    tracker, equations and ports unchanged.

    Guard: alpha is singular at p1 = 0. The law uses p1 clipped away from zero to
    +-``p1_min`` (sign of p1; +p1_min at exactly 0), so the command stays finite and bounded by
    1/p1_min; the output ``guard_active`` reports when the guard acts.
    """

    def __init__(self, name=None, *, load_estimate: bool = False, **parameters):
        self.load_estimate = bool(load_estimate)
        super().__init__(name, **parameters)

    def structure(self):
        return (self.load_estimate,)

    def declare(self, eq):
        P = declare_platform_parameters(eq)
        ka = eq.parameter("ka", 4.0, "1/s", "acceleration-error gain (eq 19)")
        kv = eq.parameter("kv", 28.0, "1/s2", "velocity-error gain (eq 19)")
        kp = eq.parameter("kp", 75.0, "1/s3", "position-error gain (eq 19)")
        load_model = eq.parameter("load_model", 1.0, "1", "1: c_hat includes the brush loads "
                                  "(paper), 0: the tracker ignores them", min=0, max=1)
        p1_min = eq.parameter("p1_min", 1e-3, "m/s", "singularity guard on p1", min=0,
                              min_exclusive=True)
        eq.constraint(lambda p: hurwitz3(p["ka"], p["kv"], p["kp"]),
                      "gains must make s^3 + ka s^2 + kv s + kp Hurwitz (ka, kv, kp > 0, "
                      "ka kv > kp)", ("ka", "kv", "kp"))

        X, Y = eq.input("position", 2, "m", "measured CM position (X, Y)")
        phi = eq.input("heading", 1, "rad", "measured heading phi")
        p1, p2 = eq.input("v_body", 2, "m/s", "measured body velocity (p1, p2)", start=(0.01, 0.0))
        zd = eq.input("zd", 2, "m", "reference z_d")
        zd1 = eq.input("zd_dot", 2, "m/s", "reference velocity")
        zd2 = eq.input("zd_ddot", 2, "m/s2", "reference acceleration")
        zd3 = eq.input("zd_dddot", 2, "m/s3", "reference jerk")
        dFz = eq.input("dFz", 4, "N", "brush: extra normal load per wheel", start=0.0)
        dFy = eq.input("dFy", 4, "N", "brush: extra lateral force per wheel", start=0.0)
        if self.load_estimate:
            estimate = sp.Matrix(eq.input("load_estimate", 2, "N", "estimated generalized "
                                          "resistance missing from the model (along p1, p2)",
                                          start=0.0))
        kappa = eq.state("kappa", unit="m/s2", description="dynamic extension state (= p1_dot)")

        # Derivatives of z along the ideal loop: q_dot = V p, p_dot = (kappa, v2), kappa_dot = v1.
        v1, v2 = sp.symbols("v1 v2", real=True)
        coords = sp.Matrix([X, Y, phi, p1, p2, kappa])
        rates = sp.Matrix([*(kinematic_matrix(P, phi) * sp.Matrix([p1, p2])), kappa, v2, v1])

        def d_dt(expr):
            return (sp.Matrix(expr).jacobian(coords) * rates).applyfunc(sp.expand)

        z = sp.Matrix(tracked_point(P, X, Y, phi))
        z1 = d_dt(z)
        z2 = d_dt(z1)
        z3 = d_dt(z2)
        alpha = z3.jacobian(sp.Matrix([v1, v2]))
        beta = z3.subs({v1: 0, v2: 0})

        R = [zd3[i] + ka * (zd2[i] - z2[i]) + kv * (zd1[i] - z1[i]) + kp * (zd[i] - z[i])
             for i in range(2)]
        # Invert with a plain symbol, then put the guard in: 1/p1 must only ever be computed
        # from the guarded value (generated code hoists subexpressions out of Piecewise).
        p1_g = sp.Symbol("p1_guarded", real=True)
        alpha_inv = sp.simplify(alpha.subs(p1, p1_g).inv())
        p1_guarded = select((p1, sp.Abs(p1) >= p1_min), (p1_min, p1 >= 0), (-p1_min, True))
        v = (alpha_inv * (sp.Matrix(R) - beta)).subs(p1_g, p1_guarded)

        VtMV, VtE, VtMVdp = reduced_terms(P, phi, p1, p2)
        loads = wheel_forces(P, p1, p2, [load_model * f for f in dFz],
                             [load_model * f for f in dFy])
        u = sp.Matrix([kappa, v[1]])
        c_hat = generalized_resistance(P, loads)
        if self.load_estimate:
            c_hat = c_hat + estimate
        tau = sp.simplify(VtE.inv()) * (VtMV * u + VtMVdp + c_hat)

        eq.der(kappa, v[0])
        eq.output("tau_cmd", list(tau), "N.m", "wheel torque command (right, left)")
        eq.output("error", [zd[i] - z[i] for i in range(2)], "m", "tracking error z_d - z")
        eq.output("z", list(z), "m", "tracked point computed from the measurements")
        eq.output("guard_active", select((1, sp.Abs(p1) < p1_min), (0, True)), "1",
                  "1 while the p1 singularity guard acts", variability="discrete")
