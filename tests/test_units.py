import math

import pytest

from blocks.units import UnitError, conversion_factor, parse_unit


def test_newton_metre_equals_base_units():
    assert parse_unit("N.m").same_dimension(parse_unit("kg.m2/s2"))
    assert conversion_factor("N.m", "kg.m2/s2") == 1.0


def test_prefixes_and_exponents():
    assert conversion_factor("mm", "m") == pytest.approx(1e-3)
    assert conversion_factor("km/h", "m/s") == pytest.approx(1 / 3.6)
    assert conversion_factor("m/s2", "m.s-2") == 1.0
    assert conversion_factor("g", "kg") == pytest.approx(1e-3)
    assert conversion_factor("deg", "rad") == pytest.approx(math.pi / 180)
    assert conversion_factor("rpm" if False else "rev/min", "rad/s") == pytest.approx(2 * math.pi / 60)


def test_exact_symbols_win_over_prefix_readings():
    assert parse_unit("min").factor == 60.0          # minute, not milli-inch
    assert parse_unit("Pa").same_dimension(parse_unit("N/m2"))
    assert parse_unit("cd").exponents != parse_unit("d").exponents


def test_dimensionless_forms():
    assert parse_unit("").same_dimension(parse_unit("1"))
    assert parse_unit("m/m").same_dimension(parse_unit("1"))


def test_radian_is_a_base_unit():
    assert not parse_unit("rad/s").same_dimension(parse_unit("1/s"))


def test_mismatch_names_both_units():
    with pytest.raises(UnitError, match=r"'N'.*not compatible.*'m'"):
        conversion_factor("N", "m")


@pytest.mark.parametrize("bad", ["Nm2x3", "m//s", "foo", "m/s/s", "m^2", "1.5m"])
def test_unparseable_units_raise(bad):
    with pytest.raises(UnitError, match="unit"):
        parse_unit(bad)
