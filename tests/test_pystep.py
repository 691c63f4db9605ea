"""The generated RK4 step of a block (blocks.pystep) against the generic RK4 on the block's
derivative function: the same arithmetic, up to the order of terms, so equal to rounding."""
import math

import numpy as np
import pytest

from blocks import Block
from blocks.pystep import rk4_source
from cosim.component import rk4_step
from cosim.duct.scenarios import duct_cleaning


def _paper_blocks():
    system = duct_cleaning("reproduction")
    system.simulate(0.0, 0.2, 1e-3, record=["platform.position"])  # a state off the start
    return [system[n] for n in system.components if system[n].block.n_states]


@pytest.mark.parametrize("index", [0, 1])
def test_generated_step_equals_generic_rk4_to_rounding(index):
    comp = _paper_blocks()[index]
    block = comp.block
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = [v + 0.01 * rng.standard_normal() for v in comp.x]
        u = [v + 0.01 * rng.standard_normal() for v in comp.u]
        t, h = float(rng.uniform(0, 10)), float(rng.choice([1e-3, 1e-2, 0.1]))
        generic = rk4_step(block.compiled.f, t, x, h, (u, block.parameter_args))
        step = block.compiled.rk4(t, x, u, block.parameter_args, h)
        np.testing.assert_allclose(step, generic, rtol=1e-14, atol=1e-15)


def test_held_subexpressions_are_computed_once_per_step():
    class Held(Block):
        """x' = sin(u) * x: sin(u) does not change between the stages."""

        def declare(self, eq):
            x = eq.state("x", start=1.0)
            u = eq.input("u")
            import sympy as sp
            eq.der(x, sp.sin(u) * x + sp.sin(u) ** 2)

    source = rk4_source(Held("h").equations)
    assert source.count("sin(") == 1
    step = Held("h").compiled.rk4
    x1 = step(0.0, [1.0], [0.3], Held("h").parameter_args, 0.01)[0]
    a, b = math.sin(0.3), math.sin(0.3) ** 2  # x' = a x + b, exact solution
    exact = (1.0 + b / a) * math.exp(a * 0.01) - b / a
    assert abs(x1 - exact) < 1e-11


def test_held_terms_and_factors_are_computed_once_per_step():
    import sympy as sp

    class Mixed(Block):
        """x' = -(a b u) x / c + (u + a + 1): a b u, u + a + 1 held; the divisor c stays one."""

        def declare(self, eq):
            a = eq.parameter("a", 2.0)
            b = eq.parameter("b", 3.0)
            c = eq.parameter("c", 4.0)
            x = eq.state("x", start=1.0)
            u = eq.input("u")
            eq.der(x, -a * b * u * x / c + sp.sqrt(u + a + 1))

    source = rk4_source(Mixed("m").equations)
    stages = source.split("h2 = h / 2")[1]
    assert "sqrt(" not in stages and "sqrt(" in source  # computed before the stages
    assert stages.count("/p2") == 4  # divided by c in each stage, not multiplied by 1/c
    block = Mixed("m")
    x1 = block.compiled.rk4(0.0, [1.0], [0.5], block.parameter_args, 0.01)[0]
    k, q = 2.0 * 3.0 * 0.5 / 4.0, math.sqrt(3.5)  # x' = -k x + q, exact solution
    exact = q / k + (1.0 - q / k) * math.exp(-k * 0.01)
    assert abs(x1 - exact) < 1e-11
