"""Reference trajectories: derivatives are consistent with the path (central differences)."""
import numpy as np
import pytest

from blocks import Circle, FigureEight, StraightLine


@pytest.mark.parametrize("ref", [StraightLine(), Circle(radius=0.5, speed=0.1), FigureEight()],
                         ids=lambda r: type(r).__name__)
def test_derivatives_are_those_of_the_path(ref):
    names = ["zd", "zd_dot", "zd_ddot", "zd_dddot"]
    sl = ref.output_slices
    h = 1e-4
    for t in (0.0, 3.3, 17.0):
        y = ref.outputs_of(t, [], [])
        yp, ym = ref.outputs_of(t + h, [], []), ref.outputs_of(t - h, [], [])
        for lower, upper in zip(names, names[1:]):
            numeric = (yp[sl[lower]] - ym[sl[lower]]) / (2 * h)
            np.testing.assert_allclose(y[sl[upper]], numeric, rtol=1e-6, atol=1e-9)


def test_paper_line():
    y = StraightLine().outputs_of(10.0, [], [])
    np.testing.assert_allclose(y[:4], [0.5, 0.5, 0.05, 0.05])


def test_circle_radius_and_speed():
    ref = Circle(radius=2.0, speed=0.3, cx=1.0, cy=-1.0)
    for t in (0.0, 5.0, 11.0):
        y = ref.outputs_of(t, [], [])
        assert np.hypot(y[0] - 1.0, y[1] + 1.0) == pytest.approx(2.0)
        assert np.hypot(y[2], y[3]) == pytest.approx(0.3)
