"""BrushArmLoad: the rotating brush arm and the loads it puts on the wheels (eqs 20-25, 30)."""
from __future__ import annotations

from .block import Block
from .symbolic import select
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class BrushArmLoad(Block):
    """Arm sweep, contact case and extra wheel loads of the duct-cleaning brush.

    The arm angle theta is measured in the body's y-z plane from the left (+y) horizontal
    over the top: theta = 0 points at the left wall, pi/2 at the top, pi at the right wall.
    It sweeps 0 -> pi -> 0 once per ``period`` with the smooth profile
    theta(t) = (pi/2)(1 - cos(2 pi t / period)) (the paper gives no profile).

    With theta_c = atan(D_Y / (D_X/2)) the brush is on the left wall for theta <= theta_c,
    on the right wall for theta >= pi - theta_c (CASE I), on the top otherwise (CASE II);
    eq 30 gives the link length L and the lateral contact offset L_x. The contact point is at
    y_c = L_x - dw (dw: platform offset from the duct centre line, left positive) and height
    h = D_Y - dy. The brush puts on the platform a vertical load V and, in CASE II, a roll
    moment from the lateral brush friction: CASE I V = mu F_s (friction of the wall, eq 20),
    CASE II V = F_s (the top presses down), H = spin mu F_s. Side loads from vertical and roll
    equilibrium (eqs 20-22, 24 re-derived, docs/model.md)::

        Fz_left + Fz_right = V,   t (Fz_left - Fz_right) = y_c V + h H,

    half of each on each wheel of that side. Lateral wheel forces as eq 23/25:
    dFy_i = dFz_i / (2 tan alpha_i) with tan alpha_i = h / (y_c - y_i).

    The side wall's horizontal reaction F_s (CASE I) is left out by the paper's eq 22 (taken
    about the wall contact, it assumes the reaction is carried by the duct, not the wheels).
    ``wall_reaction`` = 1 applies it: the lateral push F_s, shared equally by the wheels, and
    its roll moment h F_s (H = -F_s on the left wall, +F_s on the right), which unloads the
    wheels nearest the wall. The contact changes are declared as time events
    (``eq.next_event``). Output ``lateral_reaction`` is that push (+y positive) whether or
    not it is applied, so a run can report what the model leaves out.
    """

    def declare(self, eq):
        t_ = eq.time
        F_s = eq.parameter("F_s", 50.0, "N", "brush reaction force on the duct surface", min=0)
        mu = eq.parameter("mu", 0.1, "1", "brush-surface friction coefficient (T = mu F_s)", min=0)
        D_X = eq.parameter("D_X", 0.40, "m", "duct width", min=0, min_exclusive=True)
        D_Y = eq.parameter("D_Y", 0.30, "m", "duct top above the arm pivot", min=0,
                           min_exclusive=True)
        W = eq.parameter("W", 0.23, "m", "platform track width", min=0, min_exclusive=True)
        dy = eq.parameter("dy", 0.0, "m", "vertical change of the brush position")
        dw = eq.parameter("dw", 0.0, "m", "platform lateral offset from the duct centre, left +")
        period = eq.parameter("period", 1.0, "s", "arm sweep period (0 -> pi -> 0)", min=0,
                              min_exclusive=True)
        spin = eq.parameter("spin", 1.0, "1", "direction of the brush friction on the top "
                            "(+1 pushes the platform to +y)", min=-1, max=1)
        wall_reaction = eq.parameter("wall_reaction", 0.0, "1", "1: the side wall's reaction "
                                     "F_s and its roll moment act on the platform; 0: left out, "
                                     "as eq 22 (paper)", min=0, max=1)
        eq.constraint(lambda p: p["W"] < p["D_X"], "the platform must fit the duct: W < D_X",
                      ("W", "D_X"))
        eq.constraint(lambda p: p["dy"] < p["D_Y"], "dy must be below the duct top: dy < D_Y",
                      ("dy", "D_Y"))

        theta = sp.pi / 2 * (1 - sp.cos(2 * sp.pi * t_ / period))
        theta_c = sp.atan2(D_Y, D_X / 2)
        # The contact switches where theta = theta_c or pi - theta_c: cos(2 pi t / period) =
        # +-c, at a < b < period - b < period - a in each period (0 < a < period / 4 < b).
        c = 1 - 2 * theta_c / sp.pi
        a, b = (period / (2 * sp.pi) * sp.acos(v) for v in (c, -c))
        # compared with t itself, so never t again; instant k period + a is computed the same
        # way whether t is in period k - 1 or k (rounding then cannot repeat it)
        k = sp.floor(t_ / period)
        candidates = [k * period + s for s in (a, b, period - b, period - a)]
        candidates.append((k + 1) * period + a)
        eq.next_event(select(*((e, e > t_) for e in candidates[:-1]), (candidates[-1], True)))
        left, right = theta <= theta_c, theta >= sp.pi - theta_c
        # Generated code evaluates every branch (common subexpressions are hoisted), so each
        # branch must stay finite everywhere: sin(theta) is clipped at its CASE II minimum.
        sin_top = select((sp.sin(theta), sp.sin(theta) > sp.sin(theta_c)), (sp.sin(theta_c), True))
        cos_wall = select((sp.cos(theta), sp.Abs(sp.cos(theta)) > sp.cos(theta_c)),
                          (sp.cos(theta_c), True))
        L = select((D_X / 2 / cos_wall, left), (-D_X / 2 / cos_wall, right), (D_Y / sin_top, True))
        L_x = select((D_X / 2, left), (-D_X / 2, right), (D_Y * sp.cos(theta) / sin_top, True))
        case = select((1, left | right), (2, True))
        wall = select((1, left), (-1, right), (0, True))
        V = select((mu * F_s, left | right), (F_s, True))
        push = -wall * F_s  # the side wall's reaction on the platform, +y positive
        H = select((wall_reaction * push, left | right), (spin * mu * F_s, True))

        t = W / 2
        h = D_Y - dy
        y_c = L_x - dw
        imbalance = (y_c * V + h * H) / t
        fz_left, fz_right = (V + imbalance) / 2, (V - imbalance) / 2
        dFz = [fz_left / 2, fz_right / 2, fz_right / 2, fz_left / 2]
        y_wheel = [t, -t, -t, t]
        # dFy opposes +y: the applied wall push enters with the opposite sign
        dFy = [fz * (y_c - y_i) / (2 * h) - wall_reaction * push / 4
               for fz, y_i in zip(dFz, y_wheel)]

        eq.output("theta", theta, "rad", "arm angle from the left horizontal")
        eq.output("contact_case", case, "1", "1: side wall (CASE I), 2: top (CASE II)",
                  variability="discrete")
        eq.output("wall_side", wall, "1", "+1 left wall, -1 right wall, 0 top",
                  variability="discrete")
        eq.output("L", L, "m", "link length (eq 30)")
        eq.output("L_x", L_x, "m", "lateral offset of the brush contact (eq 30), left +")
        eq.output("dFz", dFz, "N", "extra normal load per wheel (FL, FR, RR, RL)")
        eq.output("dFy", dFy, "N", "extra lateral force per wheel (FL, FR, RR, RL), opposing +y")
        eq.output("lateral_reaction", push, "N", "side wall's reaction on the platform, +y "
                  "positive (applied only with wall_reaction = 1)")
