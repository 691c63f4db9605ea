"""Units of imported FMU variables, mapped to unit strings that :func:`blocks.units.parse_unit`
understands, so that the master's unit checks and conversions apply to FMU ports.

A variable's unit is a name declared in the FMU's UnitDefinitions with a BaseUnit (SI
exponents, factor, offset: value_SI = factor * value + offset). The mapping, in order:

1. the name itself, when it parses to the same exponents and factor and the offset is 0;
2. otherwise the coherent SI unit of the exponents (``kg.m2/s2``) and the port carries a
   value scale and offset: port value = factor * FMU value + offset (e.g. ``inch`` -> ``m``
   with factor 0.0254, ``degC`` -> ``K`` with offset 273.15);
3. a name without BaseUnit is used if it parses; if it does not, the port is dimensionless
   and a warning says so (such a port connects only to dimensionless ports).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from blocks.units import BASE_UNITS, UnitError, parse_unit

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UnitMap:
    """How an FMU variable's values appear on our port: ``port = scale * fmu + offset``."""

    text: str
    scale: float = 1.0
    offset: float = 0.0
    fmu_unit: str = ""
    display_units: dict = field(default_factory=dict)  # name -> (factor, offset) from fmu unit


def coherent_si(exponents) -> str:
    """The SI unit string of base-unit exponents, e.g. (1, 2, -2, 0, ...) -> 'kg.m2/s2'."""
    num = [f"{b}{e if e != 1 else ''}" for b, e in zip(BASE_UNITS, exponents) if e > 0]
    den = [f"{b}{-e if e != -1 else ''}" for b, e in zip(BASE_UNITS, exponents) if e < 0]
    text = ".".join(num) or "1"
    return f"{text}/{'.'.join(den)}" if den else ("" if text == "1" else text)


def map_unit(unit_name, definitions: dict, owner: str) -> UnitMap:
    """Map the FMU unit ``unit_name`` using ``definitions`` (name -> fmpy Unit)."""
    if not unit_name:
        return UnitMap("")
    definition = definitions.get(unit_name)
    displays = {}
    if definition is not None:
        displays = {d.name: (float(d.factor), float(d.offset)) for d in definition.displayUnits}
    base = definition.baseUnit if definition is not None else None
    if base is None:
        try:
            parse_unit(unit_name)
            return UnitMap(unit_name, fmu_unit=unit_name, display_units=displays)
        except UnitError:
            log.warning("%s: unit %r has no BaseUnit definition and is not a Modelica unit "
                        "string; its ports are treated as dimensionless", owner, unit_name)
            return UnitMap("", fmu_unit=unit_name, display_units=displays)
    exponents = tuple(int(getattr(base, b)) for b in BASE_UNITS)
    factor, offset = float(base.factor), float(base.offset)
    try:
        parsed = parse_unit(unit_name)
        if (parsed.exponents == exponents and offset == 0.0
                and math.isclose(parsed.factor, factor, rel_tol=1e-12)):
            return UnitMap(unit_name, fmu_unit=unit_name, display_units=displays)
        if parsed.exponents != exponents:
            log.warning("%s: unit name %r reads as %s but its BaseUnit says %s; the BaseUnit "
                        "is used", owner, unit_name, parsed.dimension_text(),
                        coherent_si(exponents) or "1")
    except UnitError:
        pass
    return UnitMap(coherent_si(exponents), factor, offset, unit_name, displays)
