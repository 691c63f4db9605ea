"""The skid-steer platform model of the paper (eqs 1-12), as symbolic building pieces.

Shared by :class:`~blocks.platform.SkidSteerPlatform` (the plant) and
:class:`~blocks.tracker.DynamicFeedbackTracker` (whose computed-torque law, eq 13, contains a
model of the plant): one source for both, so an "exact model" tracker is exact by construction.

Conventions (docs/model.md): world frame (X, Y), heading phi counter-clockwise; body frame x
forward, y left. Wheels 1..4 are front-left, front-right, rear-right, rear-left at
(a, +t), (a, -t), (-b, -t), (-b, +t) with t = W/2. Torque vector tau = (tau_R, tau_L).
"""
from __future__ import annotations

from dataclasses import dataclass

from .symbolic import positive_part, select, smooth_sign
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none

#: Table 1 of the paper, plus the values it leaves out (docs/model.md says why).
PAPER_PLATFORM = dict(m=7.823, I=0.19, a=0.15, b=0.15, W=0.23, r=0.05, d=0.05,
                      mu_x=0.895, mu_y=0.1, g=9.81, v_eps=0.01)

WHEELS = ("front-left", "front-right", "rear-right", "rear-left")


@dataclass
class PlatformParameters:
    """Symbols of the platform parameters (units in docs/model.md)."""

    m: sp.Symbol
    I: sp.Symbol
    a: sp.Symbol
    b: sp.Symbol
    W: sp.Symbol
    r: sp.Symbol
    d: sp.Symbol
    mu_x: sp.Symbol
    mu_y: sp.Symbol
    g: sp.Symbol
    v_eps: sp.Symbol

    @property
    def t(self):
        """Half the track width W / 2 [m]: the wheels' lateral distance from the centre line."""
        return self.W / 2

    def wheel_positions(self):
        """Body-frame (x_i, y_i) of the wheel contact points, in WHEELS order."""
        t = self.t
        return [(self.a, t), (self.a, -t), (-self.b, -t), (-self.b, t)]


def declare_platform_parameters(eq, defaults=PAPER_PLATFORM) -> PlatformParameters:
    """Declare the platform parameters on a block (plant or tracker model) and their checks."""
    P = PlatformParameters(
        m=eq.parameter("m", defaults["m"], "kg", "overall mass", min=0, min_exclusive=True),
        I=eq.parameter("I", defaults["I"], "kg.m2", "yaw inertia about the CM",
                       min=0, min_exclusive=True),
        a=eq.parameter("a", defaults["a"], "m", "CM to front axle", min=0, min_exclusive=True),
        b=eq.parameter("b", defaults["b"], "m", "CM to rear axle", min=0, min_exclusive=True),
        W=eq.parameter("W", defaults["W"], "m", "track width", min=0, min_exclusive=True),
        r=eq.parameter("r", defaults["r"], "m", "wheel radius", min=0, min_exclusive=True),
        d=eq.parameter("d", defaults["d"], "m", "CM to ICR, longitudinal; 0 < d < a",
                       min=0, min_exclusive=True),
        mu_x=eq.parameter("mu_x", defaults["mu_x"], "1", "longitudinal (rolling) resistance "
                          "coefficient", min=0),
        mu_y=eq.parameter("mu_y", defaults["mu_y"], "1", "lateral friction coefficient", min=0),
        g=eq.parameter("g", defaults["g"], "m/s2", "gravity", min=0),
        v_eps=eq.parameter("v_eps", defaults["v_eps"], "m/s",
                           "width of the smooth sign tanh(v/v_eps) in the wheel friction",
                           min=0, min_exclusive=True),
    )
    eq.constraint(lambda p: 0 < p["d"] < p["a"], "d must lie in (0, a) (paper eq 7)", ("d", "a"))
    return P


def kinematic_matrix(P: PlatformParameters, phi):
    """V(q) of q_dot = V p (eq 11, corrected: docs/model.md)."""
    c, s = sp.cos(phi), sp.sin(phi)
    return sp.Matrix([[c, -s], [s, c], [0, -1 / P.d]])


def reduced_terms(P: PlatformParameters, phi, p1, p2):
    """(V'MV, V'E, V'M V_dot p) of the reduced dynamics (eq 12), derived from M, V, E."""
    c, s = sp.cos(phi), sp.sin(phi)
    M = sp.diag(P.m, P.m, P.I)
    E = sp.Matrix([[c, c], [s, s], [P.t, -P.t]]) / P.r
    V = kinematic_matrix(P, phi)
    phi_dot = -p2 / P.d
    V_dot = V.diff(phi) * phi_dot
    p = sp.Matrix([p1, p2])
    return (sp.simplify(V.T * M * V), sp.simplify(V.T * E), sp.simplify(V.T * M * V_dot * p))


@dataclass
class WheelForces:
    """Per-wheel loads and forces, and their sums at the CM (eqs 2-4, 26-29)."""

    normal: list          # N_i [N], never negative
    longitudinal: list    # R_xi [N], positive opposes forward motion
    lateral: list         # F_yi [N], positive opposes +y (friction and brush load)
    Rx: sp.Expr
    Fy: sp.Expr
    Mr: sp.Expr           # [N.m], positive opposes +omega
    lateral_friction: list = None  # the friction part of F_yi [N] (without the brush load)


def wheel_forces(P: PlatformParameters, p1, p2, dFz=(0, 0, 0, 0), dFy=(0, 0, 0, 0)):
    """Resistances with extra normal loads dFz and lateral forces dFy (from the brush).

    N_i = max(m g / 4 + dFz_i, 0): a wheel whose load would go negative is lifted and carries
    no force at all (paper, section 2.2: "zero traction force"), so its dFy_i is dropped too.
    """
    omega = -p2 / P.d
    forces = WheelForces([], [], [], 0, 0, 0, [])
    for (x_i, y_i), dz, dy in zip(P.wheel_positions(), dFz, dFy):
        load = P.m * P.g / 4 + dz
        n_i = positive_part(load)
        v_x = p1 - omega * y_i
        v_y = p2 + omega * x_i
        r_x = P.mu_x * n_i * smooth_sign(v_x, P.v_eps)
        friction = P.mu_y * n_i * smooth_sign(v_y, P.v_eps)
        f_y = friction + select((dy, load > 0), (0, True))
        forces.lateral_friction.append(friction)
        forces.normal.append(n_i)
        forces.longitudinal.append(r_x)
        forces.lateral.append(f_y)
        forces.Rx += r_x
        forces.Fy += f_y
        forces.Mr += x_i * f_y - y_i * r_x
    return forces


def generalized_resistance(P: PlatformParameters, forces: WheelForces):
    """V'c: the resistances projected on the pseudo-velocities (eq 12)."""
    return sp.Matrix([forces.Rx, forces.Fy - forces.Mr / P.d])


def tracked_point(P: PlatformParameters, X, Y, phi):
    """z = (X + d cos phi, Y + d sin phi), eq 14."""
    return [X + P.d * sp.cos(phi), Y + P.d * sp.sin(phi)]


@dataclass
class FeasibilityMonitors:
    """Where the platform model leaves its own assumptions (docs/model.md, "Feasibility")."""

    traction_use: list    # per wheel [1]: contact force / friction limit; > 1: slip
    required_load: list   # per wheel [N]: m g / 4 + dFz_i; <= 0: the wheel lifts off
    tip_margin: sp.Expr   # [1]: lower side load / mean side load; <= 0: tips over a side


#: floors added to divisors (no Piecewise: sympy folds nested ones into huge expressions):
#: a lifted wheel (N_i = 0) that is still driven reads a use of order 1e5, zero friction 1e9
LOAD_FLOOR = 1e-6   # [1], times m g: 7.7e-5 N for the paper's platform
_MU_FLOOR = 1e-9
_NORM_DELTA = 1e-12  # [N]: smoothing of the contact force's norm at zero force


def feasibility_monitors(P: PlatformParameters, p1, p2, p_dot, tau, dFz,
                         forces: WheelForces) -> FeasibilityMonitors:
    """Contact forces the model requires, against what the contacts can carry.

    Per wheel i (body frame, forces on the platform): the longitudinal contact force
    Fx_i = tau_side / (2 r) - R_xi (the side's torque is shared by its two wheels, eq 5; R_xi
    the wheel's resistance, eq 2) and the wheel's share, by normal load, of the net lateral
    force the ground must supply, Fy_i = G N_i / sum(N) with G = m (p2_dot + omega p1) +
    sum(dFy_i): what accelerates the platform sideways plus what holds it against the brush's
    lateral load (equally: the ICR constraint force of eq 7 minus the wheels' lateral friction).
    The friction ellipse of the paper's two coefficients bounds them: traction use =
    sqrt((Fx_i/mu_x)^2 + (Fy_i/mu_y)^2) / N_i (divisor N_i + LOAD_FLOOR m g: a lifted wheel
    that is still driven reads a huge, finite use). The yaw moment the ground supplies is not
    checked (its split over the wheels is not determined by the model).
    The required load is m g / 4 + dFz_i (before the zero-traction rule); the tip margin is
    the lower side's required load over the mean of the two sides.
    """
    omega = -p2 / P.d
    brush_lateral = forces.Fy - sum(forces.lateral_friction)  # sum of dFy_i on loaded wheels
    lateral = P.m * (p_dot[1] + omega * p1) + brush_lateral
    floor = LOAD_FLOOR * P.m * P.g
    total_safe = sum(forces.normal) + floor
    mu_x, mu_y = P.mu_x + _MU_FLOOR, P.mu_y + _MU_FLOOR
    tau_R, tau_L = tau
    side_torque = [tau_L, tau_R, tau_R, tau_L]  # wheels FL, FR, RR, RL
    use, required = [], []
    for n_i, r_x, tq, dz in zip(forces.normal, forces.longitudinal, side_torque, dFz):
        fx = tq / (2 * P.r) - r_x
        fy = lateral * n_i / total_safe
        # |F| as sqrt(q + delta^2) - delta: the same to 1e-12 N, and differentiable at F = 0
        # (sqrt itself has a 0/0 derivative there: NaN in Jacobians and linearizations)
        norm = sp.sqrt((fx / mu_x) ** 2 + (fy / mu_y) ** 2 + _NORM_DELTA ** 2) - _NORM_DELTA
        use.append(norm / (n_i + floor))
        required.append(P.m * P.g / 4 + dz)  # n_i before the zero-traction rule
    left, right = required[0] + required[3], required[1] + required[2]
    mean = (left + right) / 2
    lower = select((left, left < right), (right, True))
    margin = select((lower / mean, mean > 0), (0, True))
    return FeasibilityMonitors(use, required, margin)
