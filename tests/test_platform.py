"""Platform physics against mathematics: constraint, energy, signs, mirror symmetry, eps limit."""
import math

import numpy as np
import pytest

from blocks import BrushArmLoad, SkidSteerPlatform
from cosim import System


def _open_loop(plant, tau, dFz=(0, 0, 0, 0), dFy=(0, 0, 0, 0), stop=2.0, step=1e-3, substeps=1):
    system = System("open_loop")
    system.add(plant, substeps=substeps)
    system.set_input(f"{plant.name}.tau", tau)
    system.set_input(f"{plant.name}.dFz", dFz)
    system.set_input(f"{plant.name}.dFy", dFy)
    record = [f"{plant.name}.{s}" for s in plant.states] + [f"{plant.name}.F_lateral"]
    return system.simulate(0.0, stop, step, record=record, engine="monolithic")


def _states(result, name="platform"):
    return np.column_stack([result[f"{name}.{s}"] for s in ("X", "Y", "phi", "p1", "p2")])


def test_constraint_holds_to_round_off_along_a_trajectory():
    plant = SkidSteerPlatform("platform")
    result = _open_loop(plant, [2.6, 1.9], dFz=[2, -1, 0.5, 3], dFy=[0.3, -0.2, 0.1, 0.0])
    d = plant["d"]
    worst = 0.0
    for x in _states(result)[::50]:
        Xd, Yd, phid = plant.derivatives(0.0, x, plant.input_vector({"tau": [2.6, 1.9]}))[:3]
        v_lateral = -math.sin(x[2]) * Xd + math.cos(x[2]) * Yd
        worst = max(worst, abs(v_lateral + d * phid))
    assert worst < 1e-15
    assert np.ptp(result["platform.phi"]) > 0.1  # the trajectory does turn


def _kinetic_energy(plant, x):
    m, I, d = plant["m"], plant["I"], plant["d"]
    return 0.5 * m * x[:, 3] ** 2 + 0.5 * (m + I / d ** 2) * x[:, 4] ** 2


def test_energy_is_conserved_without_friction_or_torque():
    errors = []
    for step in (2e-2, 1e-2):
        plant = SkidSteerPlatform("platform", mu_x=0.0, mu_y=0.0, p1_start=0.5, p2_start=-0.1)
        x = _states(_open_loop(plant, [0.0, 0.0], stop=3.0, step=step))
        energy = _kinetic_energy(plant, x)
        errors.append(np.max(np.abs(energy / energy[0] - 1)))
        assert np.ptp(x[:, 2]) > 0.5  # it spins: p1, p2 exchange energy through the constraint
    assert errors[0] < 1e-6
    assert errors[1] < errors[0] / 12  # RK4: halving the step cuts the drift ~16x


def test_friction_never_increases_energy():
    plant = SkidSteerPlatform("platform", p1_start=0.3, p2_start=-0.01)
    energy = _kinetic_energy(plant, _states(_open_loop(plant, [0.0, 0.0], stop=1.0)))
    assert np.all(np.diff(energy) <= 1e-15)
    assert energy[-1] < 0.05 * energy[0]


def test_more_right_torque_turns_left():
    plant = SkidSteerPlatform("platform", phi_start=0.0, p1_start=0.05, p2_start=0.0)
    result = _open_loop(plant, [2.5, 1.5], stop=1.0)
    assert result["platform.phi"][-1] > 0.01
    assert result["platform.Y"][-1] > 0.0
    result = _open_loop(SkidSteerPlatform("platform", phi_start=0.0, p1_start=0.05, p2_start=0.0),
                        [1.5, 2.5], stop=1.0)
    assert result["platform.phi"][-1] < -0.01


def _mirror_wheels(v):
    """Left/right mirror of a per-wheel vector (FL, FR, RR, RL) -> (FR, FL, RL, RR)."""
    return np.asarray(v)[[1, 0, 3, 2]]


@pytest.mark.parametrize("t", [0.02, 0.1, 0.2, 0.3, 0.45])
def test_brush_loads_are_mirror_symmetric(t):
    """theta(t + T/2) = pi - theta(t): the brush on the other wall, the spin reversed."""
    arm, mirrored = BrushArmLoad(spin=1.0), BrushArmLoad(spin=-1.0)
    y, ym = arm.outputs_of(t, [], []), mirrored.outputs_of(t + 0.5, [], [])
    s = arm.output_slices
    assert ym[s["theta"]][0] == pytest.approx(math.pi - y[s["theta"]][0])
    np.testing.assert_allclose(ym[s["dFz"]], _mirror_wheels(y[s["dFz"]]), atol=1e-12)
    np.testing.assert_allclose(ym[s["dFy"]], -_mirror_wheels(y[s["dFy"]]), atol=1e-12)


def test_mirrored_loads_give_mirrored_responses():
    arm = BrushArmLoad()
    y = arm.outputs_of(0.05, [], [])
    dFz, dFy = y[arm.output_slices["dFz"]], y[arm.output_slices["dFy"]]
    start = dict(phi_start=0.0, p1_start=0.05, p2_start=0.0)
    a = _states(_open_loop(SkidSteerPlatform("platform", **start), [2.0, 2.0], dFz, dFy))
    b = _states(_open_loop(SkidSteerPlatform("platform", **start), [2.0, 2.0],
                           _mirror_wheels(dFz), -_mirror_wheels(dFy)))
    assert np.max(np.abs(a[:, 2])) > 1e-3  # the load does turn the platform
    np.testing.assert_allclose(b[:, [0, 3]], a[:, [0, 3]], atol=1e-12)
    np.testing.assert_allclose(b[:, [1, 2, 4]], -a[:, [1, 2, 4]], atol=1e-12)


def test_lifted_wheel_carries_no_force():
    plant = SkidSteerPlatform("platform")
    static = plant["m"] * plant["g"] / 4
    u = plant.input_vector({"dFz": [-2 * static, 0, 0, 0], "dFy": [5.0, 0, 0, 0]})
    y = plant.outputs_of(0.0, plant.initial_state(), u)
    assert y[plant.output_slices["N"]][0] == 0.0
    assert y[plant.output_slices["F_lateral"]][0] == 0.0


def test_results_converge_as_the_smooth_sign_narrows():
    """Differences between successive widths shrink: the regularized model has a limit."""
    finals = []
    for eps in (0.02, 0.01, 0.005, 0.0025):
        plant = SkidSteerPlatform("platform", v_eps=eps, phi_start=0.0, p1_start=0.05,
                                  p2_start=0.0)
        x = _states(_open_loop(plant, [1.9, 1.6], stop=1.0, step=2e-4))
        finals.append(x[-1])
    gaps = [np.linalg.norm(finals[k + 1] - finals[k]) for k in range(3)]
    assert gaps[1] < 0.75 * gaps[0] and gaps[2] < 0.75 * gaps[1]
