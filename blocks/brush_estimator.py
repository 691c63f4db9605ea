"""BrushLoadEstimator: the brush load's known timing and shape with adapted magnitudes, a
feedforward for the computed-torque tracker that switches with the brush contact
(docs/tracker-adaptive.md)."""
from __future__ import annotations

from .block import Block
from .brush import BrushArmLoad
from .platform_model import declare_platform_parameters, generalized_resistance, wheel_forces
from .symbolic import saturate, select
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none

#: the brush's parameters the estimator takes over as its own beliefs (same names and units);
#: F_s is the unknown it estimates, W is the platform's (declared with the platform's)
BELIEFS = ("mu", "D_X", "D_Y", "dy", "dw", "period", "spin", "wall_reaction")
BACK_RATE = 200.0  # [1/s] pull of a magnitude state beyond its bounds back to them
_NORM_FLOOR = 1e-12  # [N^2] added to |phi|^2 (a regressor is never that small: mu_x N > 0)
RECIPROCAL_GUARD = 1e-300  # [1] see _guard_reciprocals


def _guard_reciprocals(expr):
    """``expr`` with every 1/sin(x), 1/cos(x) made finite at sin(x) = 0 (cos(x) = 0).

    SymPy folds the brush's division by a clipped sine, D_Y / select((sin, sin > s_c), (s_c,
    True)), into a Piecewise whose first branch is D_Y / sin: finite where it is selected, but
    generated code may evaluate it everywhere (common subexpressions are hoisted out of the
    branches), and Python raises at sin = 0 (the arm on the wall at t = 0). Adding RECIPROCAL_GUARD
    leaves every selected value unchanged in double precision (|sin| >= sin(theta_c) there).
    """
    def guarded(power):
        return sp.Pow(power.base + RECIPROCAL_GUARD, -1)
    return expr.replace(lambda e: e.is_Pow and e.exp == -1 and isinstance(e.base, (sp.sin,
                                                                                    sp.cos)),
                        guarded)


def _sensed(raw: dict, eq) -> dict:
    """The brush's output expressions with the contact case and the lateral offset L_x read
    from the inputs ``sensed_case`` and ``sensed_L_x`` instead of derived from the duct."""
    case = eq.input("sensed_case", 1, "1", "sensed contact case: 1 side wall, 2 top",
                    start=1.0)
    L_x = eq.input("sensed_L_x", 1, "m", "sensed lateral offset of the brush contact, left +",
                   start=0.0)
    theta = raw["theta"][0]
    wall_side = raw["wall_side"][0]  # select((1, left), (-1, right), (0, True))
    left, right = wall_side.args[0].cond, wall_side.args[1].cond
    on_wall = case < 1.5
    conditions = {left: on_wall & (theta < sp.pi / 2), right: on_wall & (theta >= sp.pi / 2)}
    offset = {raw["L_x"][0]: L_x}
    found = [e for e in raw["dFz"] + raw["dFy"] if not e.has(raw["L_x"][0])]
    if found or not all(e.has(left) and e.has(right) for e in raw["dFz"]):
        raise AssertionError("BrushLoadEstimator: the brush's loads are no longer written in "
                             "its L_x and case conditions (contact_sensing needs them)")
    return {name: [e.xreplace(offset).xreplace(conditions) for e in exprs]
            for name, exprs in raw.items()}


class BrushLoadEstimator(Block):
    """Estimate the brush loads per wheel from what the robot knows and adapt what it does not.

    Known to the controller: the arm's motion theta(t) (its own command), the duct it is in
    (D_X, D_Y, dy, dw), the brush's friction mu as a model value, the platform model. Unknown:
    the contact force F_s (and how far mu is off). The brush loads dFz, dFy of
    :class:`~blocks.brush.BrushArmLoad` are proportional to F_s within each contact case, so
    with S(t) the brush's loads at F_s = 1 N (its own equations, this block's beliefs):

        dFz_hat = a_c(t) S_z(t),   dFy_hat = a_c(t) S_y(t),   a_c = a_I (CASE I), a_II (CASE II)

    switches with the contact at the instant the arm's angle says, with the magnitudes
    a = (a_I, a_II) [N] (brush-force equivalents: F_s if the model's mu is right) as states.
    Through the wheel model the loads enter the generalized resistance linearly:
    delta(p) = a_c phi(p, t) with the regressor phi = V'c(p, S) - V'c(p, 0) [N per N].

    Adaptation (normalized gradient with projection): ``residual`` is the generalized load the
    model including this estimate still lacks, e.g. the estimate r of a
    :class:`~blocks.observer.LoadObserver` fed dFz_hat, dFy_hat (load_model = 1), which
    follows a_c* phi - a_c phi through a first-order lag. The active case's magnitude moves by
    the least-squares fit on its regressor of the residual less a bias b [N] (state, output
    ``bias_estimate``), the residual's part that is not the brush's (a plant off its model
    adds a nearly constant generalized load the fit would otherwise put into a):

        da_c/dt = lambda (phi . (r - b)) / (phi . phi),    db/dt = nu (r - b),

    ``rate`` = lambda, ``bias_rate`` = nu [1/s] (nu = 0: no bias estimate); the other magnitude
    holds. With phi's direction fixed a and b trade along it (a zero pole); the regressor's
    direction changing between the contact cases makes both converge (the page's analysis).
    Until the arm first reaches the top (t < period/2 on the left wall) a_II moves with a_I:
    the top's load is predicted from the wall's through the model's mu.
    Projection keeps each magnitude within [0, ``a_max``] (F_s >= 0).

    The outputs depend on the states and time only (no direct feedthrough).

    ``contact_sensing=True`` (structural, default off): the arm tells where the brush touches,
    inputs ``sensed_case`` (1 wall, 2 top) and ``sensed_L_x`` [m] (the contact's lateral offset,
    L cos theta from the arm's link length), in place of the case and offset the believed duct
    gives; the duct's width then no longer enters, its height only as the contact height
    D_Y - dy. The outputs then depend on these inputs directly.
    """

    def __init__(self, name=None, *, contact_sensing: bool = False, **parameters):
        self.contact_sensing = bool(contact_sensing)
        super().__init__(name, **parameters)

    def structure(self):
        return (self.contact_sensing,)

    def declare(self, eq):
        P = declare_platform_parameters(eq)
        brush = BrushArmLoad()
        defaults = brush.parameter_values()
        beliefs = {}
        for name in BELIEFS:
            par = brush.parameters[name]
            beliefs[name] = eq.parameter(name, defaults[name], par.unit,
                                         "believed: " + par.description, min=par.min,
                                         max=par.max, min_exclusive=par.min_exclusive,
                                         max_exclusive=par.max_exclusive)
        for c in brush.equations.constraints:
            eq.constraint(c.check, c.message, c.parameters)
        lam = eq.parameter("rate", 20.0, "1/s", "adaptation rate lambda of the active case's "
                           "magnitude", min=0)
        nu = eq.parameter("bias_rate", 1.0, "1/s", "adaptation rate nu of the bias b, the "
                          "residual's constant part that is not the brush's (0: no bias "
                          "estimate)", min=0)
        a_max = eq.parameter("a_max", 1000.0, "N", "upper bound of the magnitudes "
                             "(projection)", min=0, min_exclusive=True)
        p1, p2 = eq.input("v_body", 2, "m/s", "measured body velocity (p1, p2)",
                          start=(0.01, 0.0))
        residual = sp.Matrix(eq.input("residual", 2, "N", "generalized load still missing "
                                      "from the model with this estimate (along p1, p2)",
                                      start=0.0))
        x_I, x_II = eq.state("F_s_hat", 2, "N", "brush-force magnitudes (CASE I wall, CASE II "
                             "top)", start=0.0)
        bias = sp.Matrix(eq.state("bias", 2, "N", "the residual's constant part that is not "
                                  "the brush's (along p1, p2)", start=0.0))

        # the brush's own equations at F_s = 1 N, with this block's beliefs for its geometry
        own = {s.name: s for s in brush.equations.parameter_symbols}
        subs = {own["F_s"]: 1, own["W"]: P.W, **{own[n]: beliefs[n] for n in BELIEFS}}
        raw = {port.name: brush.equations.output_exprs[brush.output_slices[port.name]]
               for port in brush.equations.outputs}
        if self.contact_sensing:
            raw = _sensed(raw, eq)
        out = {name: [_guard_reciprocals(e.subs(subs)) for e in exprs]
               for name, exprs in raw.items()}
        S_z, S_y = out["dFz"], out["dFy"]
        case = out["contact_case"][0]  # 1 or 2

        phi = (generalized_resistance(P, wheel_forces(P, p1, p2, S_z, S_y))
               - generalized_resistance(P, wheel_forces(P, p1, p2)))
        # the magnitudes fit what the bias does not explain; the bias follows what the fit
        # leaves (docs/tracker-adaptive.md: with the regressor's direction changing between
        # the contact cases both converge)
        unexplained = residual - bias
        step = lam * (phi.T * unexplained)[0] / ((phi.T * phi)[0] + _NORM_FLOOR)
        # which magnitude adapts, as 0/1 factors (conditions on small expressions only:
        # sympy canonicalizes a Piecewise's conditions, which on the regressor takes minutes)
        on_wall = 2 - case
        first_half = select((1, eq.time < beliefs["period"] / 2), (0, True))
        # projection onto [0, a_max] by back-calculation: a state beyond a bound is pulled
        # back at BACK_RATE, the estimate used is the state clipped to the bounds
        a_I, a_II = (saturate(x, 0, a_max) for x in (x_I, x_II))
        back = [BACK_RATE * (a - x) for a, x in ((a_I, x_I), (a_II, x_II))]
        eq.der([x_I, x_II], [on_wall * step + back[0],
                             (first_half * on_wall + (case - 1)) * step + back[1]])
        eq.der(list(bias), list(nu * unexplained))
        a_c = on_wall * a_I + (case - 1) * a_II
        eq.output("dFz", [a_c * s for s in S_z], "N", "estimated extra normal load per wheel "
                  "(FL, FR, RR, RL)")
        eq.output("dFy", [a_c * s for s in S_y], "N", "estimated extra lateral force per "
                  "wheel (FL, FR, RR, RL), opposing +y")
        eq.output("F_s_estimate", [a_I, a_II], "N", "the magnitudes a (wall, top)")
        eq.output("bias_estimate", list(bias), "N", "the bias b (along p1, p2)")
        eq.output("contact_case", case, "1", "the contact case the estimate uses: 1 side "
                  "wall, 2 top", variability="discrete")
