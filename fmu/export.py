"""FMU export: a Block or a System of native blocks as a standalone FMI 2.0 / 3.0
co-simulation FMU (generated C + our runtime; the binary needs only libc and libm).

Layout of the archive::

    modelDescription.xml
    sources/            sk_model.c/.h (generated), sk_guid.h, runtime, FMI headers
                        (+ buildDescription.xml for FMI 3.0)
    binaries/<platform>/<modelIdentifier>.so     (.dll for Windows; one folder per platform)
"""
from __future__ import annotations

import datetime
import hashlib
import re
import shutil
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Optional, Sequence, Union

from blocks.block import Block
from blocks.units import BASE_UNITS, parse_unit
from cosim.system import System

from . import build, nesting, stepping
from .codegen import INDEPENDENT, INPUT, OUTPUT, PARAMETER, FusedModel
from .csource import ExportError, c_string

GENERATION_TOOL = "skidsteer-cosim 0.1.0 (fmu.export)"
RUNTIME_FILES = {2: ("sk_runtime.h", "sk_runtime.c", "sk_math.h", "sk_math.c", "fmi2_cs.c"),
                 3: ("sk_runtime.h", "sk_runtime.c", "sk_math.h", "sk_math.c", "fmi3_cs.c")}
HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
           3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
#: the runtime of nested FMUs (with the platform layer it loads their binaries through)
NEST_FILES = (nesting.NEST_SOURCE, "sk_dynlib.h")
LOG_CATEGORIES = (("logStatusError", "errors: wrong call sequence, bad values, NaN/inf"),
                  ("logStatusWarning", "notices of a setting the FMU does not use (a tolerance "
                                       "given to a fixed-step RK4 FMU), status OK, logging on "
                                       "or off"),
                  ("logCalls", "every FMI call (when logging is on)"))


def model_identifier(name: str) -> str:
    """``name`` as a C identifier for the FMU's modelIdentifier (non-word characters to '_', prefix
    'm_' before a digit)."""
    ident = re.sub(r"\W", "_", name)
    return ident if ident and not ident[0].isdigit() else "m_" + ident


def export(target: Union[Block, System], path, fmi_version: int = 2,
           exposed_inputs: Optional[Sequence[str]] = None,
           exposed_outputs: Optional[Sequence[str]] = None, step: float = 1e-3,
           start_time: float = 0.0, stop_time: float = 1.0, description: Optional[str] = None,
           compiler: Optional[str] = None, binary: bool = True,
           model_exchange: bool = False, qualified_names: bool = True,
           platforms: Optional[Sequence[str]] = None, events: Optional[str] = None,
           solver=None) -> Path:
    """Write ``target`` as a co-simulation FMU at ``path`` (a .fmu file) and return the path.

    fmi_version: 2 or 3. exposed_inputs/exposed_outputs: see :class:`fmu.codegen.FusedModel`
    (defaults: free inputs, all outputs). step [s]: the fixed internal RK4 step (parameter
    ``solver_step``) and the DefaultExperiment step size. binary=False writes a sources-only
    FMU (no compiler needed); otherwise the binary for this platform is built with the system
    C compiler (BuildError if there is none). model_exchange=True adds the model-exchange
    interface: states, der() variables and their dependencies. qualified_names: variables are
    named ``component.element`` (``tracker.error[1]``, ``motor.tau[1]``); False, for a single
    block only, names them ``element`` (``tau[1]``): the FMU is then the component, as in an
    SSP (:func:`fmu.ssp.save_ssp`), and the block's name is not repeated inside it.
    platforms: binaries to build (default: this machine's), by FMI 3.0 tuple or FMI 2.0
    folder name: ``x86_64-linux``/``linux64``, ``x86_64-windows``/``win64``,
    ``aarch64-linux`` (:data:`fmu.build.TARGETS`), cross-compiled with Debian's GCC cross
    compilers (BuildError naming the missing one and its package); nested FMUs must carry
    a binary for each.
    events, solver: how the co-simulation doStep integrates, as the compiled engine's options
    (:mod:`fmu.stepping`): events='land' splits each step at the blocks' declared time events;
    solver='dopri5' or {'method': 'dopri5', 'rtol': ..., 'atol': ...} integrates each
    communication step by Dormand-Prince 5(4) with error control (solver_step then unused).
    The default (None, 'rk4') is fixed-step RK4 at solver_step. The choice is written in the
    modelDescription's description and in sources/sk_options.h; the model-exchange interface
    is not affected (the importer integrates). The relative tolerance an importer passes
    (FMI ``tolerance``) replaces a DOPRI5 FMU's rtol for that instance, atol scaled by the
    same factor, and the exported rtol is its DefaultExperiment tolerance; a fixed-step RK4
    FMU ignores it (and logs so once).
    """
    if fmi_version not in (2, 3):
        raise ExportError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if not stop_time > start_time:
        raise ExportError(f"stop time {stop_time} s must be after start time {start_time} s")
    name = getattr(target, "name", "the target")
    stepping.check_events(name, events)
    solver = stepping.check_solver(name, solver)
    targets = _targets(platforms, binary)
    if not qualified_names and isinstance(target, System) and len(target.components) != 1:
        raise ExportError(f"{target.name}: qualified_names=False needs a single block; this "
                          f"system has {len(target.components)} components, whose variables "
                          f"would share names")
    model = FusedModel(target, exposed_inputs, exposed_outputs, step, model_exchange,
                       qualified_names=qualified_names)
    if model.nested and (events is not None or solver["method"] != "rk4"):
        raise ExportError(f"{model.name}: events={events!r}, solver {solver['method']!r}: these "
                          f"need a model of native blocks only; it nests FMUs "
                          f"({', '.join(model.nested)})")
    ident = model_identifier(model.name)
    generated = model.sources()
    options = stepping.c_header(events, solver)
    token = _guid(model, generated, fmi_version, options)
    path = Path(path)
    if path.suffix != ".fmu":
        raise ExportError(f"FMU path {path} must end in .fmu")
    with tempfile.TemporaryDirectory(prefix="sk_fmu_") as tmp:
        root = Path(tmp)
        src = root / "sources"
        src.mkdir()
        for name, text in generated.items():
            (src / name).write_text(text)
        (src / "sk_guid.h").write_text(f"#define SK_GUID {c_string(token)}\n")
        (src / "sk_options.h").write_text(options)
        for name in RUNTIME_FILES[fmi_version]:
            shutil.copy(build.RUNTIME_DIR / name, src / name)
        for name in HEADERS[fmi_version]:
            shutil.copy(build.INCLUDE_DIR / f"fmi{fmi_version}" / name, src / name)
        c_files = ["sk_model.c", "sk_start_values.c", "sk_runtime.c", "sk_math.c",
                   f"fmi{fmi_version}_cs.c"]
        if model.nested:  # the nested FMUs, extracted, under resources/<instance>/
            for name in NEST_FILES:
                shutil.copy(build.RUNTIME_DIR / name, src / name)
            for version in (2, 3):  # sk_nest.c calls nested FMUs through both APIs' types
                for name in HEADERS[version]:
                    if not (src / name).exists():
                        shutil.copy(build.INCLUDE_DIR / f"fmi{version}" / name, src / name)
            c_files.append(nesting.NEST_SOURCE)
            nesting.extract(model, root / "resources", targets)
        xml = model_description(model, fmi_version, ident, token, c_files, start_time,
                                stop_time, description, events, solver)
        (root / "modelDescription.xml").write_bytes(xml)
        if fmi_version == 3:
            (src / "buildDescription.xml").write_bytes(build_description(ident, c_files))
        if binary and platforms is None:
            out = root / "binaries" / build.fmi_platform(fmi_version) / \
                (ident + build.shared_library_suffix())
            build.compile_shared([src / f for f in c_files], out, [src], compiler)
        for t in targets:
            out = root / "binaries" / t.folder(fmi_version) / (ident + t.suffix)
            build.compile_for([src / f for f in c_files], out, t, [src], compiler)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp_zip = path.with_name(f".{path.name}.tmp")
        with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(root).as_posix())
        tmp_zip.replace(path)
    return path


def _targets(platforms, binary: bool) -> list:
    """The build.Targets of ``platforms``, each compiler checked before any work."""
    if platforms is None:
        return []
    if isinstance(platforms, str):
        platforms = [p for p in platforms.split(",") if p]
    if not binary:
        raise ExportError("platforms= builds binaries: it cannot go with binary=False")
    if not platforms:
        raise ExportError("platforms= is empty: name at least one platform, e.g. linux64")
    targets = []
    for name in platforms:
        try:
            t = build.target(name)
        except build.BuildError as err:
            raise ExportError(str(err)) from None
        if t in targets:
            raise ExportError(f"platform {name!r} is listed twice ({t.name})")
        targets.append(t)
    for t in targets:
        build.target_compiler(t)  # BuildError naming the missing toolchain, before any work
    return targets


def _guid(model: FusedModel, generated: dict, fmi_version: int, options: str) -> str:
    h = hashlib.sha256(f"fmi{fmi_version}".encode())
    h.update(options.encode())
    for name in sorted(generated):
        h.update(generated[name].encode())
    for name in RUNTIME_FILES[fmi_version] + (NEST_FILES if model.nested else ()):
        h.update((build.RUNTIME_DIR / name).read_bytes())
    for v in model.variables:
        h.update(repr((v.name, v.causality, v.variability, v.unit, v.description, v.start,
                       v.declared_bounds())).encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def _num(value: float) -> str:
    return repr(float(value))


def _units(model: FusedModel) -> list[str]:
    return sorted({v.unit for v in model.variables if v.unit})


def _unit_element(parent, text: str):
    unit = parse_unit(text)
    el = ET.SubElement(parent, "Unit", name=text)
    attrs = {b: str(e) for b, e in zip(BASE_UNITS, unit.exponents) if e}
    if unit.factor != 1.0:
        attrs["factor"] = _num(unit.factor)
    ET.SubElement(el, "BaseUnit", attrs)


def model_description(model: FusedModel, fmi_version: int, ident: str, token: str,
                      c_files: Sequence[str], start_time: float, stop_time: float,
                      description: Optional[str] = None, events: Optional[str] = None,
                      solver: Optional[dict] = None) -> bytes:
    """modelDescription.xml of ``model`` for FMI 2.0 or 3.0 co-simulation; ``events`` and
    ``solver`` (:mod:`fmu.stepping`) say how its doStep integrates."""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    solver = stepping.check_solver(model.name, solver)
    fixed_rk4 = events is None and solver["method"] == "rk4"
    how = "fixed-step RK4" if fixed_rk4 else \
        "co-simulation steps by " + stepping.describe(events, solver, model.step)
    if solver["method"] == "dopri5":  # sk_stepping_tolerance (fmu/runtime/sk_runtime.c)
        how += "; an importer's tolerance replaces rtol, atol scaled by the same factor"
    text = description or (f"{model.name}: {', '.join(f'{n} ({type(l.block).__name__})' for n, l in model.layouts.items())}; "
                           f"generated C from the blocks' symbolic equations, {how}")
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0" if fmi_version == 2 else "3.0", "modelName": model.name,
        ("guid" if fmi_version == 2 else "instantiationToken"): token,
        "description": text, "generationTool": GENERATION_TOOL,
        "generationDateAndTime": now, "variableNamingConvention": "structured"})
    if fmi_version == 2:
        # the event indicators are those of the model-exchange interface
        root.set("numberOfEventIndicators", str(model.NG if model.model_exchange else 0))
        if model.model_exchange:
            me = ET.SubElement(root, "ModelExchange", {
                "modelIdentifier": ident, "needsExecutionTool": "false",
                "completedIntegratorStepNotNeeded": "true",
                "canBeInstantiatedOnlyOncePerProcess": "false",
                "canNotUseMemoryManagementFunctions": "false", "canGetAndSetFMUstate": "true",
                "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
            files = ET.SubElement(me, "SourceFiles")
            for f in c_files:
                ET.SubElement(files, "File", name=f)
        # a model nesting FMUs keeps no snapshots of them and has no Jacobians through them
        able = "false" if getattr(model, "nested", None) else "true"
        cs = ET.SubElement(root, "CoSimulation", {
            "modelIdentifier": ident, "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false", "canGetAndSetFMUstate": able,
            "canSerializeFMUstate": able, "providesDirectionalDerivative": able})
        files = ET.SubElement(cs, "SourceFiles")
        for f in c_files:
            ET.SubElement(files, "File", name=f)
    else:
        if model.model_exchange:
            ET.SubElement(root, "ModelExchange", {
                "modelIdentifier": ident, "needsExecutionTool": "false",
                "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
                "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
                "needsCompletedIntegratorStep": "false"})
        able = "false" if getattr(model, "nested", None) else "true"  # as for FMI 2.0
        ET.SubElement(root, "CoSimulation", {
            "modelIdentifier": ident, "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": able,
            "canSerializeFMUState": able, "providesDirectionalDerivatives": able,
            "canHandleVariableCommunicationStepSize": "true", "hasEventMode": "false",
            "providesIntermediateUpdate": "false", "canReturnEarlyAfterIntermediateUpdate": "false",
            # steps landing on events or chosen by error control are not of a fixed size
            **({"fixedInternalStepSize": _num(model.step)} if fixed_rk4 else {})})
    units = _units(model)
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            _unit_element(ud, u)
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=name, description=desc)
    # a DOPRI5 FMU's exported rtol is the tolerance an importer passes by default (fmpy does);
    # an RK4 FMU has none to offer (it would ignore it)
    tolerance = {"tolerance": _num(solver["rtol"])} if solver["method"] == "dopri5" else {}
    ET.SubElement(root, "DefaultExperiment", startTime=_num(start_time), stopTime=_num(stop_time),
                  **tolerance, stepSize=_num(model.step))
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(model.variables):
        if fmi_version == 2 and v.causality == INDEPENDENT:
            continue  # optional in FMI 2.0, and FMI Library (libcosim, OMSimulator) rejects it
        attrs = {"name": v.name, "valueReference": str(vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        real = {}
        if v.unit:
            real["unit"] = v.unit
        lo, hi = v.declared_bounds()  # inclusive, as FMI reads them
        if lo is not None:
            real["min"] = _num(lo)
        if hi is not None:
            real["max"] = _num(hi)
        if v.causality in (PARAMETER, INPUT):
            real["start"] = _num(v.start)
        if v.derivative_of is not None:
            # FMI 2.0: index of the state (= its vr, 'time' is not listed); 3.0: its vr
            real["derivative"] = str(v.derivative_of)
        if fmi_version == 2:
            sv = ET.SubElement(mv, "ScalarVariable", attrs)
            ET.SubElement(sv, "Real", real)
        else:
            ET.SubElement(mv, "Float64", {**attrs, **real})
    # ModelStructure: an absent dependencies attribute means "depends on every known" (FMI
    # 2.0.4, 2.2.8: "If not present, it must be assumed that the Unknown depends on all
    # Knowns. If present as empty list, the Unknown depends on none of the Knowns"; FMI 3.0,
    # 2.4.8 alike), so every Unknown lists its true ones. The knowns of an output at a
    # communication point are the inputs (model exchange: also the states); those of an
    # InitialUnknown in Initialization Mode are the inputs and the variables with
    # initial="exact": here the parameters, including the states' *_start parameters
    # (fmu.codegen.FusedModel.initial_dependencies). An importer then sees no algebraic loop
    # through start values that is not there (OMSimulator reported one over the loop's FMUs).
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [(vr, v) for vr, v in enumerate(model.variables) if v.causality == OUTPUT]
    if fmi_version == 2:
        # 1-based positions in ModelVariables; 'time' (vr 0) is not listed, so index = vr
        assert model.variables[0].causality == INDEPENDENT
        me = model.model_exchange

        derivatives = [(vr, v) for vr, v in enumerate(model.variables) if v.array == "DX"]
        if outputs:
            el = ET.SubElement(ms, "Outputs")
            for vr, v in outputs:
                ET.SubElement(el, "Unknown", index=str(vr), dependencies=_dependencies(v, me))
        if derivatives:
            el = ET.SubElement(ms, "Derivatives")
            for vr, v in derivatives:
                ET.SubElement(el, "Unknown", index=str(vr), dependencies=_dependencies(v, me))
        initial = model.initial_dependencies()
        if initial:
            el = ET.SubElement(ms, "InitialUnknowns")
            for vr, known in initial.items():
                ET.SubElement(el, "Unknown", index=str(vr),
                              dependencies=" ".join(map(str, known)))
    else:
        me = model.model_exchange

        for vr, v in outputs:
            ET.SubElement(ms, "Output", valueReference=str(vr), dependencies=_dependencies(v, me))
        for vr, v in enumerate(model.variables):
            if v.array == "DX":
                ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(vr),
                              dependencies=_dependencies(v, me))
        for vr, known in model.initial_dependencies().items():
            ET.SubElement(ms, "InitialUnknown", valueReference=str(vr),
                          dependencies=" ".join(map(str, known)))
        for vr, v in enumerate(model.variables):
            if v.array == "G":  # no dependencies attribute: on every known (2.4.8; after the
                # InitialUnknowns, as the schema orders them)
                ET.SubElement(ms, "EventIndicator", valueReference=str(vr))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _dependencies(v, model_exchange: bool) -> str:
    """The dependencies attribute: value references of the knowns (FMI 2.0 indices are the
    same numbers): the inputs, and for model exchange also the states."""
    known = v.dependencies + (v.state_dependencies if model_exchange else [])
    return " ".join(str(d) for d in sorted(known))


def build_description(ident: str, c_files: Sequence[str]) -> bytes:
    """sources/buildDescription.xml (FMI 3.0): how to rebuild the binary from sources/."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    cfg = ET.SubElement(root, "BuildConfiguration", modelIdentifier=ident)
    files = ET.SubElement(cfg, "SourceFileSet", language="C99")
    for f in c_files:
        ET.SubElement(files, "SourceFile", name=f)
    ET.SubElement(files, "IncludeDirectory", name=".")
    ET.SubElement(cfg, "Library", name="m")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


__all__ = ["export", "model_description", "build_description", "model_identifier",
           "ExportError"]
