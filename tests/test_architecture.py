"""The import structure (docs/master.md, "Architecture"): no import cycle among the project's
modules, no module using another module's underscore names, and the layers importing one
way. Every import counts, at module level and inside functions (parsed with ast, nothing is
imported)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from cosim.schedule import strongly_connected

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("blocks", "cosim", "fmu", "benchmarks", "examples")

#: the layers, lowest first: a module may import its own layer and the layers below
LAYERS = {
    "blocks": 0,  # symbolic blocks
    "master": 1,  # the co-simulation master (cosim core)
    "fmu": 2,     # FMI import and export, SSP, C generation, the compiled engine
    "application": 3,  # the duct-cleaning application and the command line
    "tools": 4,   # benchmarks and examples
}
MASTER = {"cosim", "cosim.clock", "cosim.component", "cosim.engines", "cosim.exports", "cosim.fused",
          "cosim.inline",
          "cosim.linearize", "cosim.plan", "cosim.progress", "cosim.results", "cosim.schedule", "cosim.signals",
          "cosim.sweeps", "cosim.system"}
#: attributes of other libraries' objects whose names start with '_' and are public there
PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_field_defaults", "_exit"}


def layer_of(module: str) -> str:
    top = module.split(".")[0]
    if top in ("blocks", "fmu"):
        return top
    if top in ("benchmarks", "examples"):
        return "tools"
    return "master" if module in MASTER else "application"


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


MODULES = _modules()
TREES = {name: ast.parse(path.read_text(), str(path)) for name, path in MODULES.items()}


def _is_package(module: str) -> bool:
    return MODULES[module].name == "__init__.py"


def _imports(module: str):
    """(line, imported module, imported name or None) of every import in ``module``."""
    package = module if _is_package(module) else module.rpartition(".")[0]
    for node in ast.walk(TREES[module]):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                yield node.lineno, source, alias.name


def _targets(module: str, source: str, name) -> set[str]:
    """The project modules an import executes: the module (or ``source.name`` if that is a
    module), and the packages above it that do not contain ``module`` (their __init__ runs)."""
    found = set()
    target = f"{source}.{name}" if name and f"{source}.{name}" in MODULES else source
    parts = target.split(".")
    for k in range(1, len(parts) + 1):
        candidate = ".".join(parts[:k])
        if candidate in MODULES and candidate != module and \
                (k == len(parts) or not (module + ".").startswith(candidate + ".")):
            found.add(candidate)
    return found


GRAPH = {m: {t for _, s, n in _imports(m) for t in _targets(m, s, n)} for m in MODULES}


def _cycles(graph) -> list[list[str]]:
    """The import cycles: strongly connected components of more than one module."""
    return sorted(sorted(scc) for scc in strongly_connected(list(graph), {
        m: sorted(targets) for m, targets in graph.items()}) if len(scc) > 1)


def test_no_import_cycle():
    assert _cycles(GRAPH) == []


def test_cycle_finder_finds_a_cycle():
    """The check itself: a function-level import back is a cycle."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_underscore_import_from_another_module():
    bad = [f"{m}:{line}: from {source} import {name}" for m in MODULES
           for line, source, name in _imports(m)
           if name and name.startswith("_") and not name.startswith("__")
           and source.split(".")[0] in PACKAGES and source != m]
    assert bad == []


def _defined_underscore_names(tree) -> set[str]:
    """Underscore names a module defines: functions, classes, methods, assigned attributes
    and names (``self._x = ...``, ``_x = ...``), keyword-only fields of its dataclasses."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, (ast.Store, ast.Del)):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                node.value.isidentifier():
            names.add(node.value)  # __slots__ entries, getattr(obj, "_name")
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def test_no_underscore_attribute_of_another_module():
    """``obj._name`` where the module does not define ``_name`` itself: another module's
    private attribute, reached through (``self._x``, ``cls._x`` and ``super()._x`` are the
    object's own)."""
    bad = []
    for m, tree in TREES.items():
        own = _defined_underscore_names(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            attr = node.attr
            if not attr.startswith("_") or attr.startswith("__") or attr in own \
                    or attr in PUBLIC_UNDERSCORE:
                continue
            value = node.value
            if isinstance(value, ast.Name) and value.id in ("self", "cls"):
                continue
            if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) \
                    and value.func.id == "super":
                continue
            bad.append(f"{m}:{node.lineno}: .{attr}")
    assert bad == []


def test_layers_import_one_way():
    bad = []
    for m in MODULES:
        mine = LAYERS[layer_of(m)]
        for t in GRAPH[m]:
            if LAYERS[layer_of(t)] > mine:
                bad.append(f"{m} ({layer_of(m)}) imports {t} ({layer_of(t)})")
    assert bad == []


def test_master_core_does_not_import_fmu():
    """The master (system, plan, schedule, clock, component, engines, results, linearize...)
    finds the compiled engine through the engine registry, never by importing fmu."""
    bad = [f"{m} imports {t}" for m in MODULES if layer_of(m) == "master"
           for t in GRAPH[m] if t.split(".")[0] == "fmu"]
    assert bad == []
    for m in MASTER:
        assert m in MODULES, f"{m} is listed as a master module but does not exist"


@pytest.mark.parametrize("module", ["blocks", "blocks.library"])
def test_blocks_know_nothing_of_cosim_or_fmu(module):
    assert all(t.split(".")[0] == "blocks" for m in MODULES if m.split(".")[0] == "blocks"
               for t in GRAPH[m])
    assert module in MODULES


# -- the engine registry -------------------------------------------------------------------------
def _dist_info(folder: Path, name: str, entry_points: str) -> None:
    """A minimal installed distribution declaring ``entry_points`` (entry_points.txt text)."""
    info = folder / f"{name}-0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0\n")
    (info / "entry_points.txt").write_text(entry_points)


@pytest.mark.needs_cc  # the compiled engine
def test_the_declared_entry_point_finds_the_compiled_engine_without_importing_fmu(tmp_path):
    """The project's own declaration (pyproject.toml) installed as metadata: a fresh process
    that imports only the master runs engine='compiled', and fmu is imported by the lookup."""
    import os
    import subprocess
    import sys
    tomllib = pytest.importorskip("tomllib")
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    engines = declared["skidsteer_cosim.engines"]
    assert engines == {"compiled": "fmu.compiled:make_compiled_engine"}
    _dist_info(tmp_path, "skidsteer_cosim_declared", "[skidsteer_cosim.engines]\n" + "".join(
        f"{k} = {v}\n" for k, v in engines.items()))
    script = (
        "import sys\n"
        "from blocks.library import Integrator\n"
        "from cosim import System\n"
        "s = System('one'); s.add(Integrator('i', k=2.0)); s.set_input('i.u', 1.0)\n"
        "assert not any(m == 'fmu' or m.startswith('fmu.') for m in sys.modules)\n"
        "r = s.simulate(0, 1, 0.1, engine='compiled')\n"
        "assert 'fmu.compiled' in sys.modules\n"
        "print(r['i.y'][-1])\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(tmp_path)]))
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, text=True,
                          capture_output=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.split()[-1]) == pytest.approx(2.0, rel=1e-12)


def test_unknown_and_broken_engines_are_errors_naming_them(tmp_path, monkeypatch):
    from blocks.library import Integrator
    from cosim import System
    s = System("one")
    s.add(Integrator("i"))
    s.set_input("i.u", 1.0)
    with pytest.raises(ValueError, match=r"unknown engine 'warp': use 'cosim', 'monolithic'"):
        s.simulate(0, 1, 0.1, engine="warp")
    _dist_info(tmp_path, "skidsteer_cosim_broken",
               "[skidsteer_cosim.engines]\nbroken = no_such_module_here:factory\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"engine 'broken': its plugin "
                                         r"no_such_module_here:factory .* cannot be loaded"):
        s.simulate(0, 1, 0.1, engine="broken")
