"""A warm process (equations and compiled library in the disk cache, blocks.cache) imports no
SymPy and no SciPy: building the System and running the CLI's main job need neither
(blocks.lazy); the figure needs no pyplot (cosim.duct.report) and is drawn by a forked child
(cosim.forked), so on Linux the process imports no matplotlib at all; no FMU is loaded, so neither
fmpy nor lxml (fmu imports its importing side on first use), and no bar is drawn, so no tqdm
(cosim.progress). The CLI forks the figure's process before it imports numpy (the packages
import their modules on first use, cosim.exports). Each check runs in a fresh subprocess
after a warm-up run in the same cache."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from blocks.lazy import LazyModule, lazy

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("sympy", "scipy", "matplotlib", "fmpy", "lxml", "tqdm")

#: prints the heavy modules a code snippet left imported, on its last line
CHECK = """
import sys
{code}
print("imported:", *(m for m in {heavy!r} if m in sys.modules))
"""


def run_python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", CHECK.format(code=code, heavy=HEAVY)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 3), done.stderr  # 3: a 0.2 s run has not reached its speed
    last = done.stdout.strip().splitlines()[-1]
    assert last.startswith("imported:"), done.stdout
    return last[len("imported:"):].strip()


@pytest.mark.needs_cc
def test_a_warm_cli_run_imports_no_sympy_scipy_fmpy_or_tqdm(tmp_path):
    args = ["run", "duct-cleaning", "--stop", "0.2", "--out", str(tmp_path / "out")]
    warm_up = f"from cosim.cli import main; main({args!r})"  # returns the exit code
    run_python(warm_up)  # fills the cache if it is cold (SymPy then, of course)
    # and on Linux no matplotlib: figure8 is drawn by a forked child (cosim.forked)
    assert run_python(warm_up) == ("" if sys.platform.startswith("linux") else "matplotlib")
    assert (tmp_path / "out" / "figure8.png").stat().st_size > 0


@pytest.mark.needs_cc
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="figure8's process forks on Linux only")
def test_the_cli_forks_the_figures_process_before_importing_numpy(tmp_path):
    # matplotlib's import in that process is the longest part of a warm run: it starts first
    args = ["run", "duct-cleaning", "--stop", "0.2", "--out", str(tmp_path / "out")]
    code = ("import sys\n"
            "from cosim import forked\n"
            "seen = []\n"
            "init = forked.ForkedCall.__init__\n"
            "def spy(self, what, *a, **k):\n"
            "    seen.append((what, sorted(m for m in ('numpy', 'blocks', 'cosim.system', "
            "'cosim.duct.scenarios', 'fmu') if m in sys.modules)))\n"
            "    init(self, what, *a, **k)\n"
            "forked.ForkedCall.__init__ = spy\n"
            "from cosim.cli import main\n"
            f"code = main({args!r})\n"
            "print(seen[0])")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode in (0, 3), done.stderr
    assert done.stdout.strip().splitlines()[-1] == "('figure8.png', [])"
    assert (tmp_path / "out" / "figure8.png").stat().st_size > 0


@pytest.mark.needs_cc
def test_a_warm_system_build_and_compiled_engine_import_no_sympy():
    build = ("from cosim.duct.scenarios import duct_cleaning\n"
             "from cosim.engines import make_engine\n"
             "make_engine(duct_cleaning('reproduction'), 'compiled')")
    run_python(build)
    assert run_python(build) == ""


def test_a_python_engine_run_of_cached_blocks_imports_no_sympy():
    run = ("from cosim.duct.scenarios import duct_cleaning\n"
           "duct_cleaning('reproduction').simulate(0.0, 0.01, 1e-3, engine='cosim')")
    run_python(run)
    assert run_python(run) == ""


def test_equations_read_from_the_cache_keep_their_time_and_time_events(tmp_path):
    # a cache of its own: the first process declares the brush, the second reads it back
    # (its symbolic fields on first use; next_event's class default must not answer for it)
    code = ("import sys\n"
            "from blocks import BrushArmLoad\n"
            "b = BrushArmLoad('brush')\n"
            "print(type(b.equations).__name__, 'sympy' in sys.modules)\n"
            "print(repr(b.next_event(0.0)), repr(b.next_event(1.0)), b.equations.time)\n")
    env = dict(os.environ, SKIDSTEER_CACHE=str(tmp_path / "cache"))
    runs = [subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, text=True,
                           capture_output=True, timeout=600, check=True).stdout.splitlines()
            for _ in range(2)]
    assert runs[0][0] == "Equations True" and runs[1][0] == "_CachedEquations False"
    assert runs[0][1] == runs[1][1]
    first, second, time = runs[1][1].split()
    assert 0.0 < float(first) < 1.0 < float(second) < math.inf and time == "time"


def test_a_lazy_module_imports_on_first_attribute_access():
    name = "colorsys"  # a small standard module no test imports
    sys.modules.pop(name, None)
    module = lazy(name)
    assert isinstance(module, LazyModule) and name not in sys.modules
    assert module.rgb_to_hsv(1.0, 0.0, 0.0) == (0.0, 1.0, 1.0)
    assert name in sys.modules and module.rgb_to_hsv is sys.modules[name].rgb_to_hsv
    with pytest.raises(AttributeError):
        module.no_such_name


def test_a_lazy_module_pickles_by_name():
    import pickle

    import cloudpickle
    module = lazy("colorsys")
    module.rgb_to_hsv  # loaded: its names copied onto it, which must not be pickled
    for dumps in (pickle.dumps, cloudpickle.dumps):
        data = dumps(module)
        assert len(data) < 200
        again = pickle.loads(data)
        assert isinstance(again, LazyModule) and again.hsv_to_rgb(0.0, 0.0, 1.0) == (1.0, 1.0, 1.0)


def test_the_printers_are_sympys_printers_made_on_first_use():
    import sympy as sp
    from sympy.printing.c import C99CodePrinter

    from fmu.csource import CPrinter
    x = sp.Symbol("x")
    printer = CPrinter({x: "X[0]"})
    assert isinstance(printer, CPrinter) and isinstance(printer, C99CodePrinter)
    assert printer.doprint(2 * sp.sin(x)) == "2.0*sk_sin(X[0])"


@pytest.mark.parametrize("package", ["cosim", "cosim.duct", "fmu"])
def test_a_packages_names_are_imported_on_first_use_from_their_modules(package):
    import importlib
    module = importlib.import_module(package)
    for name in module.__all__:  # each resolves, to the object of the module defining it
        value = getattr(module, name)
        assert name in dir(module)
        home = getattr(value, "__module__", None)
        if home is not None and home.startswith(package):
            assert getattr(importlib.import_module(home), name) is value
    with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'nothing'"):
        module.nothing
    star: dict = {}
    exec(f"from {package} import *", star)
    assert set(module.__all__) <= set(star)


def test_importing_the_packages_imports_no_numpy():
    assert run_python("import cosim, cosim.duct, cosim.cli\n"
                      "assert 'numpy' not in sys.modules, 'numpy'") == ""
