"""LoadObserver: a generalized-momentum disturbance observer of the brush load (De Luca style)
for the computed-torque tracker (docs/tracker-observer.md)."""
from __future__ import annotations

from .block import Block
from .platform_model import (declare_platform_parameters, generalized_resistance, reduced_terms,
                             wheel_forces)
from .symbolic import saturate
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class LoadObserver(Block):
    """Estimate r of the generalized resistance delta = V'c - V'c_model that the model lacks.

    The reduced dynamics (eq 12) with the model's resistance c_model and the unknown rest delta:

        V'MV p_dot = V'E tau - V'M V_dot p - V'c_model(p) - delta.

    V'MV is constant, so the generalized momentum is V'MV p. The observer integrates its own
    copy of that momentum balance, driven by the estimate instead of delta,

        V'MV p_hat_dot = V'E tau - V'M V_dot p - V'c_model(p) - r,   r = K V'MV (p_hat - p),

    K = diag(K, yaw_factor K) [1/s], whence dr/dt = K (delta - r): r follows delta through a
    first-order lag per axis, with no model of how delta varies and without differentiating a
    measurement.
    The state p_hat [m/s] is the momentum state z of the textbook form divided by V'MV; its
    start values must equal the plant's initial velocities so that r(0) = 0. r depends on the
    state and the measured v_body only, never directly on ``tau``: the loop tracker -> motor ->
    observer has no algebraic loop.

    c_model is the wheel-force model shared with plant and tracker (its own parameter copy),
    with the brush loads times ``load_model``: set it as the tracker's, so that r estimates what
    the tracker does not know. ``tau`` is the wheel torque the observer is told: the applied
    (saturated, lagged) torque from a drive that measures it, or the tracker's command; either
    is clipped to +-``tau_max`` (the wheel-side limit), so a saturated command does not wind the
    estimate up.
    """

    def declare(self, eq):
        P = declare_platform_parameters(eq)
        K = eq.parameter("K", 300.0, "1/s", "observer bandwidth along p1: dr1/dt = K (delta1 - "
                         "r1)", min=0, min_exclusive=True)
        yaw = eq.parameter("yaw_factor", 1.0, "1", "bandwidth along p2 (lateral and yaw) as a "
                           "multiple of K", min=0, min_exclusive=True)
        tau_max = eq.parameter("tau_max", 1e6, "N.m", "wheel torque limit of the drive: the "
                               "torque read is clipped to it", min=0, min_exclusive=True)
        load_model = eq.parameter("load_model", 1.0, "1", "1: the model includes the brush "
                                  "loads (as the tracker's), 0: it ignores them", min=0, max=1)
        p1, p2 = eq.input("v_body", 2, "m/s", "measured body velocity (p1, p2)",
                          start=(0.01, 0.0))
        tau = eq.input("tau", 2, "N.m", "wheel torques (right, left), applied or commanded",
                       start=0.0)
        dFz = eq.input("dFz", 4, "N", "brush: extra normal load per wheel", start=0.0)
        dFy = eq.input("dFy", 4, "N", "brush: extra lateral force per wheel", start=0.0)
        p_hat = eq.state("p_hat", 2, "m/s", "observer's velocity, V'MV p_hat = momentum state",
                         start=(0.01, -0.05 * 0.02))

        # The terms of eq 12 do not depend on the heading: a free symbol stands for it.
        phi = sp.Symbol("phi", real=True)
        VtMV, VtE, VtMVdp = reduced_terms(P, phi, p1, p2)
        if any(term.has(phi) for term in (VtMV, VtE, VtMVdp)):
            raise AssertionError("LoadObserver: eq 12's terms depend on the heading")
        loads = wheel_forces(P, p1, p2, [load_model * f for f in dFz],
                             [load_model * f for f in dFy])
        r = sp.diag(K, yaw * K) * VtMV * (sp.Matrix(p_hat) - sp.Matrix([p1, p2]))
        tau = [saturate(side, -tau_max, tau_max) for side in tau]
        rhs = VtE * sp.Matrix(tau) - VtMVdp - generalized_resistance(P, loads) - r
        eq.der(p_hat, [rhs[0] / VtMV[0, 0], rhs[1] / VtMV[1, 1]])  # V'MV is diagonal
        eq.output("load_estimate", list(r), "N", "estimate r of the missing generalized "
                  "resistance (along p1, p2)")
