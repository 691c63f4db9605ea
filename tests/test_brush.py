"""Brush arm: sweep profile, contact cases and link geometry (eq 30), load balance."""
import math

import numpy as np
import pytest

from blocks import BrushArmLoad


def _sample(arm, times):
    return {name: np.array([arm.outputs_of(t, [], [])[sl] for t in times]).squeeze()
            for name, sl in arm.output_slices.items()}


def test_sweep_covers_zero_to_pi_and_back_once_per_period():
    arm = BrushArmLoad(period=1.0)
    y = _sample(arm, np.linspace(0, 1, 201))
    assert y["theta"][0] == pytest.approx(0.0)
    assert y["theta"].max() == pytest.approx(math.pi)
    assert y["theta"][100] == pytest.approx(math.pi)
    assert y["theta"][-1] == pytest.approx(0.0, abs=1e-12)


def test_contact_cases_follow_eq_30():
    D_X, D_Y = 0.4, 0.3
    arm = BrushArmLoad(D_X=D_X, D_Y=D_Y)
    y = _sample(arm, np.linspace(0, 0.5, 400))
    theta_c = math.atan(D_Y / (D_X / 2))
    side = (y["theta"] <= theta_c) | (y["theta"] >= math.pi - theta_c)
    assert side.any() and (~side).any()
    np.testing.assert_array_equal(y["contact_case"], np.where(side, 1, 2))
    top = ~side
    np.testing.assert_allclose(y["L"][top], D_Y / np.sin(y["theta"][top]))
    np.testing.assert_allclose(y["L_x"][top], y["L"][top] * np.cos(y["theta"][top]))
    np.testing.assert_allclose(y["L"][side], D_X / 2 / np.abs(np.cos(y["theta"][side])))
    left = y["theta"] <= theta_c
    np.testing.assert_allclose(y["L_x"][left], D_X / 2)
    np.testing.assert_allclose(y["wall_side"][left], 1.0)


def test_link_length_is_continuous_at_the_corner():
    D_X, D_Y = 0.4, 0.3
    theta_c = math.atan(D_Y / (D_X / 2))
    assert (D_X / 2) / math.cos(theta_c) == pytest.approx(D_Y / math.sin(theta_c))


@pytest.mark.parametrize("t", [0.03, 0.25, 0.31, 0.47])
def test_wheel_loads_satisfy_vertical_and_roll_balance(t):
    """Sum of extra normal loads = V; roll moment t (Fz_L - Fz_R) = y_c V + h H (docs/model.md)."""
    F_s, mu, W, D_Y, spin = 50.0, 0.1, 0.23, 0.3, 1.0
    arm = BrushArmLoad(F_s=F_s, mu=mu, W=W, D_Y=D_Y, spin=spin)
    y = arm.outputs_of(t, [], [])
    s = arm.output_slices
    dFz = y[s["dFz"]]
    on_wall = y[s["contact_case"]][0] == 1
    V = mu * F_s if on_wall else F_s
    H = 0.0 if on_wall else spin * mu * F_s
    assert dFz.sum() == pytest.approx(V)
    left, right = dFz[0] + dFz[3], dFz[1] + dFz[2]
    assert (W / 2) * (left - right) == pytest.approx(y[s["L_x"]][0] * V + D_Y * H)


def test_case_one_matches_eqs_20_to_22():
    """Eq 22 solved with eq 20: dFz1 = mu F_s (D_X + W) / (4 W) per wheel on the wall side."""
    F_s, mu, W, D_X = 50.0, 0.1, 0.23, 0.4
    y = BrushArmLoad(F_s=F_s, mu=mu, W=W, D_X=D_X).outputs_of(0.0, [], [])
    dFz = y[BrushArmLoad().output_slices["dFz"]]
    assert dFz[0] == pytest.approx(mu * F_s * (D_X + W) / (4 * W))
    assert dFz[1] == pytest.approx(-mu * F_s * (D_X - W) / (4 * W))
    # eq 22: moments about the wall contact line vanish
    assert 2 * dFz[0] * (D_X - W) / 2 + 2 * dFz[1] * (D_X + W) / 2 == pytest.approx(0.0, abs=1e-12)


def test_outputs_are_finite_everywhere_in_the_cycle():
    y = _sample(BrushArmLoad(), np.linspace(0, 2, 2001))
    for name, values in y.items():
        assert np.isfinite(values).all(), name


def test_zero_force_means_zero_load():
    y = _sample(BrushArmLoad(F_s=0.0), np.linspace(0, 1, 50))
    assert np.all(y["dFz"] == 0) and np.all(y["dFy"] == 0)
