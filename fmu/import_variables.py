"""From an FMU's modelDescription (read by fmpy) to our ports, parameters and feedthrough.

Scalar inputs/outputs named ``base[1]``..``base[n]`` (FMI structured naming) become one vector
port ``base`` of shape n; other names that are not identifiers are sanitized (``a.b`` ->
``a_b``). Parameters keep the FMU's variable names.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass

from blocks.ports import BOOLEAN, INPUT, INTEGER, OUTPUT, REAL, Parameter, Port

from .import_errors import FMULoadError
from .import_units import UnitMap, map_unit

log = logging.getLogger(__name__)

REAL_TYPES = {"Real", "Float64", "Float32"}
INTEGER_TYPES = {"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                 "Int64", "UInt64"}
KINDS = {**{t: REAL for t in REAL_TYPES}, **{t: INTEGER for t in INTEGER_TYPES},
         "Boolean": BOOLEAN}
_ELEMENT = re.compile(r"^(?P<base>[A-Za-z_][\w.]*)\[(?P<index>\d+)\]$")


@dataclass
class Signal:
    """One scalar FMU variable behind an element of a port."""

    variable: object  # fmpy ModelVariable
    port: str
    index: int        # position in the flat u / y buffer
    kind: str         # REAL, INTEGER or BOOLEAN
    unit: UnitMap

    @property
    def vr(self) -> int:
        return self.variable.valueReference

    @property
    def fmi_type(self) -> str:
        return self.variable.type


def _unit_name(var):
    if var.unit:
        return var.unit
    return var.declaredType.unit if var.declaredType is not None else None


def _number(text):
    if text is None:
        return None
    if isinstance(text, str) and text.lower() in ("true", "false"):
        return 1.0 if text.lower() == "true" else 0.0
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _sanitize(name: str) -> str:
    clean = re.sub(r"\W", "_", name)
    return clean if clean[:1].isalpha() or clean[:1] == "_" else f"_{clean}"


def _usable(var, owner: str) -> bool:
    if var.type not in KINDS:
        log.warning("%s: %s variable %r (type %s) is not supported as a port and is left out",
                    owner, var.causality, var.name, var.type)
        return False
    if var.dimensions:
        raise FMULoadError(f"{owner}: array variable {var.name!r} ({var.type} with dimensions) "
                           f"is not supported; only scalar variables are")
    return True


def build_ports(variables, causality: str, units: dict, owner: str, strip_prefix: str = ""):
    """Ports of the given causality: (ports, signals, slices). ``strip_prefix`` is removed
    from variable names first (e.g. 'motor.' of an FMU exported from a block 'motor')."""
    chosen = [v for v in variables if v.causality == causality and _usable(v, owner)]

    def local(var):
        return var.name[len(strip_prefix):] if strip_prefix and var.name.startswith(strip_prefix) \
            else var.name

    groups: dict[str, list] = {}
    for var in chosen:
        m = _ELEMENT.match(local(var))
        groups.setdefault(_sanitize(m.group("base")) if m else local(var), []).append(var)
    ports, signals, slices, offset = {}, [], {}, 0
    used = set()
    for base, members in groups.items():
        indices = [int(_ELEMENT.match(local(v)).group("index")) if _ELEMENT.match(local(v))
                   else None for v in members]
        vector = (all(i is not None for i in indices) and sorted(indices) == list(range(1, len(members) + 1))
                  and len({(KINDS[v.type], _unit_name(v)) for v in members}) == 1)
        if vector:
            members = [v for _, v in sorted(zip(indices, members), key=lambda p: p[0])]
            parts = [(base, members)]
        else:
            parts = [(_sanitize(local(v)), [v]) for v in members]
        for pname, vars_ in parts:
            if pname in used:
                raise FMULoadError(f"{owner}: {causality} {vars_[0].name!r} maps to port name "
                                   f"{pname!r}, which another variable already uses")
            used.add(pname)
            first = vars_[0]
            umap = map_unit(_unit_name(first), units, owner)
            start = None
            if causality == "input":
                values = [_number(v.start) for v in vars_]
                start = tuple(0.0 if s is None else umap.scale * s + umap.offset for s in values)
            ports[pname] = Port(pname, INPUT if causality == "input" else OUTPUT, KINDS[first.type],
                                len(vars_), umap.text, first.description or "",
                                start=start)
            slices[pname] = slice(offset, offset + len(vars_))
            for k, var in enumerate(vars_):
                signals.append(Signal(var, pname, offset + k, KINDS[first.type], umap))
            offset += len(vars_)
    return ports, signals, slices


def settable(var) -> bool:
    """Variables whose value set_parameters may give before initialization."""
    if var.type not in KINDS or var.dimensions or var.variability == "constant":
        return False
    if var.causality == "parameter":
        return True
    return var.causality in ("output", "local") and var.initial in ("exact", "approx")


def build_parameters(variables, owner: str) -> dict:
    params = {}
    for var in variables:
        if not settable(var):
            continue
        start = _number(var.start)
        lo = _number(var.min if var.min is not None else
                     (var.declaredType.min if var.declaredType is not None else None))
        hi = _number(var.max if var.max is not None else
                     (var.declaredType.max if var.declaredType is not None else None))
        params[var.name] = Parameter(var.name, 0.0 if start is None else start,
                                     _unit_name(var) or "", var.description or "", min=lo, max=hi)
    return params


def build_feedthrough(md, outputs: dict, out_signals, in_signals, owner: str) -> dict:
    """Output port -> input ports it depends on, from ModelStructure; full dependence (and a
    warning) where an output's dependencies are not declared."""
    port_of_input = {s.vr: s.port for s in in_signals}
    declared = {u.variable.valueReference: u for u in md.outputs}
    all_inputs = set(port_of_input.values())
    result = {p: set() for p in outputs}
    assumed = []
    for sig in out_signals:
        unknown = declared.get(sig.vr)
        if unknown is None or unknown.dependencies is None:
            result[sig.port] |= all_inputs
            assumed.append(sig.variable.name)
            continue
        for dep in unknown.dependencies:
            if dep.valueReference in port_of_input:
                result[sig.port].add(port_of_input[dep.valueReference])
    if assumed and all_inputs:
        log.warning("%s: ModelStructure declares no dependencies for output(s) %s; assuming "
                    "they depend directly on every input (%s)", owner, ", ".join(assumed),
                    ", ".join(sorted(all_inputs)))
    return result
