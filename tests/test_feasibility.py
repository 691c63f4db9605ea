"""The platform's feasibility monitors and the wall-load limits against hand-computed cases."""
import math

import numpy as np
import pytest

from blocks.brush import BrushArmLoad
from blocks.platform import SkidSteerPlatform
from cosim.duct.limits import steady_torque_demand, wall_load_limits

PLANT = SkidSteerPlatform("platform")
M, G, R, MU_X, MU_Y = (PLANT[k] for k in ("m", "g", "r", "mu_x", "mu_y"))
I, D = PLANT["I"], PLANT["d"]
N0 = M * G / 4  # static load per wheel
# the monitors divide by N + 1e-6 m g and mu + 1e-9: relative effects below 1e-5
REL = 1e-5


def monitors(x=None, **inputs):
    """(traction use, required load, tip margin) at state x (default: at rest at the origin)."""
    x = np.zeros(5) if x is None else np.asarray(x, float)
    y = PLANT.outputs_of(0.0, x, PLANT.input_vector(inputs))
    sl = PLANT.output_slices
    return y[sl["traction_use"]], y[sl["N_required"]], float(y[sl["tip_margin"]][0])


def test_at_rest_with_no_torque_nothing_is_used():
    use, load, tip = monitors()
    assert np.allclose(use, 0.0, atol=1e-12)
    assert np.allclose(load, N0) and tip == pytest.approx(1.0)


@pytest.mark.parametrize("torque", [1.0, 2.0])
def test_equal_torques_at_rest_use_longitudinal_friction(torque):
    """At rest the friction terms vanish (tanh(0)); equal side torques need no lateral force, so
    each wheel's use is its traction tau/(2 r) over mu_x N: above 1 the wheel spins."""
    use, _, _ = monitors(tau=[torque, torque])
    expected = torque / (2 * R) / (MU_X * N0)
    assert use == pytest.approx([expected] * 4, rel=REL)
    assert (expected > 1) == (torque > 2 * R * MU_X * N0)  # 2.0 N.m slips, 1.0 N.m does not


def test_lateral_load_at_rest_is_carried_by_the_icr_constraint():
    """A lateral load F on every wheel (total 4F, no yaw moment since a = b): the platform
    accelerates sideways with p2_dot = -4F/(m + I/d^2), and the constraint force
    lambda = m p2_dot + 4F is shared equally by the four equally loaded wheels."""
    F = 1.5
    use, _, _ = monitors(dFy=[F] * 4)
    p2_dot = -4 * F / (M + I / D ** 2)
    lam = M * p2_dot + 4 * F
    assert use == pytest.approx([abs(lam / 4) / (MU_Y * N0)] * 4, rel=REL)


def test_a_lifted_wheel_is_reported():
    """25 N pulled off the front-left wheel: its required load is m g/4 - 25 < 0, its normal
    load is clipped to 0, a driven lifted wheel reads a huge use, and the tip margin is the
    left side's load over the mean side load."""
    use, load, tip = monitors(tau=[1.0, 1.0], dFz=[-25.0, 0, 0, 0])
    assert load[0] == pytest.approx(N0 - 25.0) and load[0] < 0
    assert use[0] > 1e4
    left, right = (N0 - 25.0) + N0, 2 * N0
    assert tip == pytest.approx(left / ((left + right) / 2))


def test_tip_margin_is_zero_when_a_side_carries_nothing():
    _, _, tip = monitors(dFz=[-N0, 0.0, 0.0, -N0])
    assert tip == pytest.approx(0.0, abs=1e-12)


def test_wall_load_limits_match_the_closed_form():
    """Left wall (CASE I) with the wall reaction applied: V = mu F (down at y_c = D_X/2), the
    push H = -F at height h. Left side load m g/2 + (V + (y_c V + h H)/t)/2 vanishes at
    F = m g / ((h - y_c mu)/t - mu); the push exceeds mu_y (m g + V) at F = mu_y m g/(1 - mu_y mu)."""
    brush = BrushArmLoad("brush")
    mu, h, y_c, t = brush["mu"], brush["D_Y"], brush["D_X"] / 2, brush["W"] / 2
    limits = wall_load_limits(PLANT, brush)
    assert limits.tip_force == pytest.approx(M * G / ((h - y_c * mu) / t - mu), rel=1e-10)
    assert limits.slide_force == pytest.approx(MU_Y * M * G / (1 - MU_Y * mu), rel=1e-10)


def test_wall_reaction_option_adds_the_push_and_its_roll_moment():
    """wall_reaction = 1 changes CASE I only: each wheel takes F_s/4 of the push (opposing +y
    positive: the left wall pushes toward -y) and the side loads shift by h F_s / (2 t)."""
    off, on = BrushArmLoad("b"), BrushArmLoad("b", wall_reaction=1.0)
    F, h, t = off["F_s"], off["D_Y"], off["W"] / 2
    for time, wall in ((0.0, 1), (0.5, -1)):  # left wall at t = 0, right wall at half period
        y0, y1 = off.outputs_of(time, [], []), on.outputs_of(time, [], [])
        dz = y1[off.output_slices["dFz"]] - y0[off.output_slices["dFz"]]
        left = dz[0] + dz[3]
        assert left == pytest.approx(-wall * h * F / (2 * t), rel=1e-12)
        assert y1[off.output_slices["lateral_reaction"]][0] == pytest.approx(-wall * F)
    top = 0.25  # CASE II: unchanged
    assert np.array_equal(off.outputs_of(top, [], []), on.outputs_of(top, [], []))


def test_steady_torque_demand_is_the_rolling_resistance():
    assert steady_torque_demand(PLANT, 50.0) == pytest.approx(R * MU_X * (M * G + 50.0) / 2)
    assert steady_torque_demand(PLANT, 0.0) == pytest.approx(1.718, abs=1e-3)  # docs/presets.md


def test_monitors_are_differentiable_where_the_contact_force_vanishes():
    """At rest with no torque every contact force is zero: the monitors' Jacobians must stay
    finite there (a plain sqrt has a 0/0 derivative), so linearizations and FMU directional
    derivatives of a loop with the platform never see a NaN."""
    A, B, C, D = PLANT.jacobians(0.0, np.zeros(5), PLANT.input_vector({}))
    assert all(np.isfinite(m).all() for m in (A, B, C, D))
