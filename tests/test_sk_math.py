"""The portable math functions (fmu/runtime/sk_math.c): accuracy in ulps against mpmath over
the model's argument ranges and the whole double range (fmu.mathcheck.RANGES), the special
values of C99 Annex F, and the generated code calling them instead of libm's."""
from __future__ import annotations

import math
import re

import pytest

from cosim.duct.scenarios import duct_cleaning
from fmu import mathcheck
from fmu.codegen import FusedModel

pytestmark = pytest.mark.needs_cc

INF, NAN = math.inf, math.nan


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return mathcheck.compile_harness(tmp_path_factory.mktemp("sk_math"))


@pytest.mark.parametrize("r", mathcheck.RANGES, ids=lambda r: f"{r.function}:{r.label}")
def test_error_within_one_ulp(lib, r):
    m = mathcheck.measure(lib, r, n=3000, seed=7, sample=300)
    assert m.worst_ulps <= 1.0, (m.worst_ulps, m.worst_at)


def _same(got: float, expected: float) -> bool:
    """Equal including the sign of zero; NaN equals NaN."""
    if math.isnan(expected):
        return math.isnan(got)
    return got == expected and math.copysign(1, got) == math.copysign(1, expected)


PI, PIO2, PIO4 = math.pi, math.pi / 2, math.pi / 4
SPECIAL = [
    ("sin", 0.0, 0.0), ("sin", -0.0, -0.0), ("sin", INF, NAN), ("sin", -INF, NAN),
    ("sin", NAN, NAN), ("sin", 5e-324, 5e-324), ("cos", 0.0, 1.0), ("cos", -0.0, 1.0),
    ("cos", INF, NAN), ("cos", NAN, NAN), ("tan", -0.0, -0.0), ("tan", INF, NAN),
    ("exp", 0.0, 1.0), ("exp", -0.0, 1.0), ("exp", INF, INF), ("exp", -INF, 0.0),
    ("exp", NAN, NAN), ("exp", 710.0, INF), ("exp", -746.0, 0.0), ("exp", 1.0, math.e),
    ("log", 1.0, 0.0), ("log", 0.0, -INF), ("log", -0.0, -INF), ("log", -1.0, NAN),
    ("log", INF, INF), ("log", -INF, NAN), ("log", NAN, NAN), ("log", math.e, 1.0),
    ("tanh", 0.0, 0.0), ("tanh", -0.0, -0.0), ("tanh", INF, 1.0), ("tanh", -INF, -1.0),
    ("tanh", NAN, NAN), ("sinh", -0.0, -0.0), ("sinh", INF, INF), ("sinh", -INF, -INF),
    ("sinh", 1000.0, INF), ("cosh", -0.0, 1.0), ("cosh", -INF, INF), ("cosh", 1000.0, INF),
    ("atan", 0.0, 0.0), ("atan", -0.0, -0.0), ("atan", INF, PIO2), ("atan", -INF, -PIO2),
    ("atan", NAN, NAN), ("asin", -0.0, -0.0), ("asin", 1.0, PIO2), ("asin", -1.0, -PIO2),
    ("asin", 1.5, NAN), ("asin", NAN, NAN), ("acos", 1.0, 0.0), ("acos", -1.0, PI),
    ("acos", 0.0, PIO2), ("acos", -1.5, NAN), ("acos", NAN, NAN),
]
SPECIAL2 = [
    ("atan2", 0.0, 1.0, 0.0), ("atan2", -0.0, 1.0, -0.0), ("atan2", 0.0, -1.0, PI),
    ("atan2", -0.0, -1.0, -PI), ("atan2", 0.0, -0.0, PI), ("atan2", -0.0, 0.0, -0.0),
    ("atan2", 1.0, 0.0, PIO2), ("atan2", -1.0, -0.0, -PIO2), ("atan2", INF, INF, PIO4),
    ("atan2", -INF, -INF, -3 * PIO4), ("atan2", 1.0, INF, 0.0), ("atan2", -1.0, -INF, -PI),
    ("atan2", INF, 1.0, PIO2), ("atan2", NAN, 1.0, NAN), ("atan2", 1.0, NAN, NAN),
    ("atan2", 1e300, 1e-300, PIO2), ("atan2", -1e-300, 1e300, -0.0),
    ("pow", NAN, 0.0, 1.0), ("pow", 1.0, NAN, 1.0), ("pow", 2.0, NAN, NAN),
    ("pow", -0.0, -1.0, -INF), ("pow", 0.0, -2.0, INF), ("pow", -0.0, 3.0, -0.0),
    ("pow", -0.0, 2.5, 0.0), ("pow", -2.0, 0.5, NAN), ("pow", -2.0, 3.0, -8.0),
    ("pow", -2.0, -2.0, 0.25), ("pow", INF, -1.0, 0.0), ("pow", -INF, 3.0, -INF),
    ("pow", -INF, -3.0, -0.0), ("pow", -INF, 2.0, INF), ("pow", 0.5, INF, 0.0),
    ("pow", 0.5, -INF, INF), ("pow", 2.0, -INF, 0.0), ("pow", -1.0, INF, 1.0),
    ("pow", 10.0, 400.0, INF), ("pow", 10.0, -400.0, 0.0), ("pow", -10.0, 401.0, -INF),
    ("pow", 2.0, 1023.0, 2.0 ** 1023), ("pow", 2.0, -1074.0, 5e-324), ("pow", 3.0, 2.0, 9.0),
]


@pytest.mark.parametrize("name,x,expected", SPECIAL, ids=lambda v: repr(v))
def test_special_values(lib, name, x, expected):
    got = float(mathcheck.evaluate(lib, name, [x])[0][0])
    assert _same(got, expected), (name, x, got)


@pytest.mark.parametrize("name,x,y,expected", SPECIAL2, ids=lambda v: repr(v))
def test_special_values_of_two_arguments(lib, name, x, y, expected):
    got = float(mathcheck.evaluate(lib, name, [x], [y])[0][0])
    assert _same(got, expected), (name, x, y, got)


@pytest.mark.parametrize("name,x", [
    ("sin", 1e300), ("sin", 1.7976931348623157e308), ("cos", 2.0 ** 1023), ("cos", 1e22),
    ("sin", 6381956970095103.0 * 2.0 ** 797),  # among the doubles nearest a multiple of pi/2
    ("tan", 1.5707963267948966), ("tan", -1e16), ("cos", 1.5707963267948966),
    ("exp", -745.1), ("exp", 709.78), ("exp", -708.5), ("log", 5e-324),
    ("log", 1.0000000000000002), ("log", 0.9999999999999999), ("tanh", 0.39999999),
    ("tanh", 0.40000001), ("tanh", 19.0), ("sinh", 0.99999999), ("atan", 1e-300),
    ("atan", 1.0625), ("asin", 0.9999999999999999), ("acos", -0.9999999999999999),
    ("acos", 1e-17),
])
def test_hard_arguments(lib, name, x):
    got = float(mathcheck.evaluate(lib, name, [x])[0][0])
    assert mathcheck.ulps(name, got, x) <= 1.0, (name, x, got)


def test_generated_code_calls_no_libm_transcendental():
    # exact in IEEE 754 and left to libm: sqrt, fabs, floor, ceil (fmu/csource.py)
    sources = FusedModel(duct_cleaning("reproduction")).sources()
    calls = set()
    for text in sources.values():
        calls |= set(re.findall(r"(?<![\w.])([a-z_][a-z0-9_]*)\s*\(", text))
    libm = {"sin", "cos", "tan", "exp", "log", "pow", "sinh", "cosh", "tanh", "atan", "atan2",
            "asin", "acos", "cbrt", "expm1", "log1p", "hypot"}
    assert not calls & libm, calls & libm
    assert {"sk_sin", "sk_cos", "sk_tanh", "sk_pow", "sk_atan2", "sk_acos"} <= calls
