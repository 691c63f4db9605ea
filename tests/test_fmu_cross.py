"""Cross-compiled FMU binaries (fmu.export(platforms=...)): Windows (MinGW-w64 GCC) and 64-bit
ARM Linux (aarch64-linux-gnu GCC) beside the native Linux binary, each run by the project's C
host (tests/c_host/host.c) cross-compiled for its platform: under Wine and under QEMU user
mode. References: the native binary driven by the native host over the same 60 s. Each test
skips, with the reason, where its toolchain or emulator is absent (Debian packages
gcc-mingw-w64-x86-64, gcc-aarch64-linux-gnu, wine64, qemu-user; .ci/run installs them).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

import fmpy

from cosim.duct.scenarios import duct_cleaning
from fmu import build
from fmu.codegen import ExportError
from fmu.export import export

pytestmark = pytest.mark.needs_cc

TESTS = Path(__file__).resolve().parent
HOST_INCLUDES = [f"-I{build.INCLUDE_DIR / 'fmi2'}", f"-I{build.INCLUDE_DIR / 'fmi3'}",
                 f"-I{build.RUNTIME_DIR}"]
STOP, STEP = 60.0, 1e-3
CROSS = ("win64", "aarch64-linux")
AARCH64_ROOT = Path("/usr/aarch64-linux-gnu")  # Debian's libc for the ARM cross compiler


def _wine():
    for name in ("wine64", "wine"):
        if shutil.which(name):
            return shutil.which(name)
    return "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None


def _available(platform: str) -> bool:
    try:
        build.target_compiler(build.target(platform))
        return True
    except build.BuildError:
        return False


def _need(platform: str) -> str:
    """The cross compiler for ``platform``, or skip naming the package that provides it."""
    try:
        return build.target_compiler(build.target(platform))
    except build.BuildError as err:
        pytest.skip(str(err))


@pytest.fixture(scope="session")
def crossdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cross")


_EXPORTED: dict = {}


def _exported(crossdir, version):
    """The loop exported once per FMI version with the native binary and every cross binary
    that can be built here: (unpacked folder, platforms built)."""
    if version not in _EXPORTED:
        platforms = ["linux64"] + [p for p in CROSS if _available(p)]
        path = export(duct_cleaning("reproduction"), crossdir / f"loop{version}.fmu",
                      fmi_version=version, step=STEP, stop_time=STOP, platforms=platforms)
        folder = crossdir / f"loop{version}"
        with zipfile.ZipFile(path) as zf:
            zf.extractall(folder)
        _EXPORTED[version] = folder, platforms
    return _EXPORTED[version]


@pytest.fixture(scope="session", params=[2, 3], ids=["fmi2", "fmi3"])
def cross_loop(request, crossdir):
    return (request.param, *_exported(crossdir, request.param))


def _library(folder, version, platform):
    t = build.target(platform)
    return folder / "binaries" / t.folder(version) / ("duct_cleaning" + t.suffix)


def test_each_platform_gets_its_binary_beside_the_sources(cross_loop):
    version, folder, platforms = cross_loop
    expected = {build.target(p).folder(version) for p in platforms}
    assert {p.name for p in (folder / "binaries").iterdir()} == expected
    sources = {p.name for p in (folder / "sources").iterdir()}
    assert {"sk_model.c", "sk_runtime.c", "sk_math.c", f"fmi{version}_cs.c"} <= sources
    assert ("buildDescription.xml" in sources) == (version == 3)
    assert set(build.needed_libraries(_library(folder, version, "linux64"))) <= \
        {"libc.so.6", "libm.so.6"}


def test_windows_dll_imports_only_kernel32_and_msvcrt(cross_loop):
    version, folder, platforms = cross_loop
    if "win64" not in platforms:
        _need("win64")
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    assert objdump, "binutils-mingw-w64-x86-64 comes with the compiler"
    out = subprocess.run([objdump, "-p", str(_library(folder, version, "win64"))],
                         capture_output=True, text=True, check=True).stdout
    assert "file format pei-x86-64" in out
    dlls = {line.split(":", 1)[1].strip() for line in out.splitlines() if "DLL Name:" in line}
    assert dlls == {"KERNEL32.dll", "msvcrt.dll"}
    exported = out.split("[Ordinal/Name Pointer] Table", 1)[1]
    for name in (f"fmi{version}Instantiate" if version == 2 else "fmi3InstantiateCoSimulation",
                 f"fmi{version}DoStep", f"fmi{version}FreeInstance"):
        assert name in exported, name


def test_arm_library_is_aarch64_needing_only_libc_and_libm(cross_loop):
    version, folder, platforms = cross_loop
    if "aarch64-linux" not in platforms:
        _need("aarch64-linux")
    lib = _library(folder, version, "aarch64-linux")
    header = subprocess.run(["readelf", "-h", str(lib)], capture_output=True, text=True,
                            check=True).stdout
    assert "AArch64" in header
    assert set(build.needed_libraries(lib)) <= {"libc.so.6", "libm.so.6"}


def test_a_missing_toolchain_is_named_with_its_package(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler on PATH at all
    out = tmp_path / "w.fmu"
    with pytest.raises(build.BuildError, match=r"no C compiler for x86_64-windows \(win64\): "
                                               r"x86_64-w64-mingw32-gcc is not on PATH; it is "
                                               r"in Debian's package gcc-mingw-w64-x86-64"):
        export(duct_cleaning("reproduction"), out, platforms=["win64"])
    with pytest.raises(build.BuildError, match=r"aarch64-linux-gnu-gcc .* gcc-aarch64-linux-gnu"):
        export(duct_cleaning("reproduction"), out, platforms=["aarch64-linux"])
    assert not out.exists()


def test_bad_platform_lists_are_refused_before_any_work(tmp_path):
    loop = duct_cleaning("reproduction")
    with pytest.raises(ExportError, match=r"unknown platform 'win32'; known: aarch64-linux, "
                                          r"linux64, win64, x86_64-linux, x86_64-windows"):
        export(loop, tmp_path / "a.fmu", platforms=["linux64", "win32"])
    with pytest.raises(ExportError, match=r"platform 'x86_64-linux' is listed twice"):
        export(loop, tmp_path / "a.fmu", platforms=["linux64", "x86_64-linux"])
    with pytest.raises(ExportError, match="cannot go with binary=False"):
        export(loop, tmp_path / "a.fmu", platforms=["linux64"], binary=False)
    assert not (tmp_path / "a.fmu").exists()


def test_a_nested_fmu_without_the_platforms_binary_is_refused(test_fmus, tmp_path):
    _need("win64")
    from test_fmu_nesting import loop
    with pytest.raises(ExportError, match=r"cannot nest FMU integ \(integrator2\.fmu\) for the "
                                          r"platform x86_64-windows: it has no binary "
                                          r"binaries/win64/integrator\.dll; its binaries: "
                                          r"linux64"):
        export(loop(test_fmus), tmp_path / "n.fmu", platforms=["linux64", "win64"])


def test_cli_export_platforms(tmp_path, capsys, monkeypatch):
    from cosim.cli import main
    _need("win64")
    out = tmp_path / "motor.fmu"
    assert main(["export", "motor", "--platform", "linux64,win64", "--out", str(out)]) == 0
    assert "sources and binary for linux64,win64" in capsys.readouterr().out
    with zipfile.ZipFile(out) as zf:
        assert sorted(n for n in zf.namelist() if n.startswith("binaries/")) == [
            "binaries/linux64/motor.so", "binaries/win64/motor.dll"]
    assert main(["export", "motor", "--platform", "win32", "--out", str(out)]) == 2
    assert "unknown platform 'win32'" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["export", "motor", "--platform", "win64", "--out", str(out)]) == 2
    assert "apt-get install gcc-mingw-w64-x86-64" in capsys.readouterr().err


# -- the foreign binaries, run --------------------------------------------------------------------
def _host(crossdir, platform: str) -> Path:
    """tests/c_host/host.c built for ``platform`` (warnings as errors)."""
    t = build.target(platform)
    exe = crossdir / f"host_{t.name}{'.exe' if t.suffix == '.dll' else ''}"
    if not exe.exists():
        cc = build.target_compiler(t)
        libs = ["-ldl"] if t.suffix == ".so" else []
        subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *HOST_INCLUDES,
                        str(TESTS / "c_host" / "host.c"), "-o", str(exe), *libs], check=True,
                       capture_output=True, text=True)
    return exe


def _run(host, folder, version, platform, env=None, stop=STOP, step=STEP) -> np.ndarray:
    """Every output of the FMU at every step, as the host (a command: the program, after
    its emulator) prints them."""
    md = fmpy.read_model_description(str(folder / "modelDescription.xml"))
    token = md.instantiationToken if version == 3 else md.guid
    vrs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output"]
    t = build.target(platform)
    lib = Path("binaries") / t.folder(version) / (md.coSimulation.modelIdentifier + t.suffix)
    out = subprocess.run([*host, "run3" if version == 3 else "run", str(lib), token, repr(stop),
                          repr(step), *vrs],
                         cwd=folder, capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]  # the library path is relative for Wine
    rows = np.array([[float(x) for x in line.split(",")] for line in out.stdout.splitlines()])
    assert rows.shape == (round(stop / step) + 1, len(vrs) + 1)
    return rows


_NATIVE: dict = {}


@pytest.fixture(scope="session", params=[2, 3], ids=["fmi2", "fmi3"])
def loop_run(request, crossdir):
    """(FMI version, unpacked loop, the native binary's rows under the native host)."""
    version = request.param
    folder = _exported(crossdir, version)[0]
    if version not in _NATIVE:
        _NATIVE[version] = _run([str(_host(crossdir, "linux64"))], folder, version, "linux64")
    return version, folder, _NATIVE[version]


def _relative(rows, reference) -> np.ndarray:
    """Per output: the largest difference over the run, relative to the output's largest
    magnitude."""
    scale = np.maximum(np.max(np.abs(reference), axis=0), 1e-300)
    return np.max(np.abs(rows - reference), axis=0) / scale


@pytest.mark.slow
def test_arm_binary_under_qemu_equals_native(crossdir, loop_run):
    version, folder, native_rows = loop_run
    _need("aarch64-linux")
    qemu = shutil.which("qemu-aarch64")
    if qemu is None:
        pytest.skip("qemu-aarch64 not found (Debian's package qemu-user)")
    if not (AARCH64_ROOT / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip(f"no aarch64 C library under {AARCH64_ROOT} (libc6-arm64-cross)")
    rows = _run([qemu, "-L", str(AARCH64_ROOT), str(_host(crossdir, "aarch64-linux"))],
                folder, version, "aarch64-linux")
    # the same IEEE arithmetic (no fused multiply-add: -ffp-contract=off) and sk_math
    assert np.max(_relative(rows, native_rows)) <= 1e-12
    assert np.array_equal(rows, native_rows), _first_difference(rows, native_rows)


@pytest.mark.slow
def test_windows_binary_under_wine_equals_native(crossdir, loop_run, tmp_path):
    version, folder, native_rows = loop_run
    _need("win64")
    wine = _wine()
    if wine is None:
        pytest.skip("wine64 not found (Debian's package wine64)")
    env = {**os.environ, "WINEPREFIX": str(tmp_path / "wine"), "WINEDEBUG": "-all"}
    rows = _run([wine, str(_host(crossdir, "win64"))], folder, version, "win64", env)
    # the generated code's math is sk_math (fmu/runtime/sk_math.c), not msvcrt's or
    # MinGW-w64's libm, and -ffp-contract=off: the same IEEE operations, the same bits (with
    # the platforms' own libm the outputs differed by 1.7e-11 after 60 s)
    assert np.max(_relative(rows, native_rows)) <= 1e-12
    assert np.array_equal(rows, native_rows), _first_difference(rows, native_rows)


def _first_difference(rows, reference) -> str:
    """Where two runs first differ: the time and the output column."""
    bad = np.argwhere(rows != reference)
    i, j = bad[0]
    return f"first difference at t = {reference[i, 0]} s, column {j}: {rows[i, j]!r} != " \
        f"{reference[i, j]!r} ({len(bad)} values differ)"


@pytest.mark.slow
def test_nested_fmus_in_the_windows_binary_under_wine(test_fmus, crossdir, tmp_path):
    # the test FMUs built for Windows too, nested in the exported loop: the Windows binary
    # loads their DLLs (LoadLibrary) from a file:///Z:/... resource location, as Wine maps /
    import importlib.util
    from test_fmu_nesting import loop
    cc = _need("win64")
    wine = _wine()
    if wine is None:
        pytest.skip("wine64 not found (Debian's package wine64)")
    spec = importlib.util.spec_from_file_location("fmu_build", TESTS / "fmus" / "build.py")
    fmus = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fmus)
    both = {}
    for model in ("integrator", "gain"):
        (tmp_path / model).mkdir()
        dll = fmus.compile_model(model, 2, tmp_path / model, cc=cc)  # named .so: a PE DLL
        with zipfile.ZipFile(test_fmus[f"{model}2"]) as zf:
            xml = zf.read("modelDescription.xml").decode()
            linux = next(n for n in zf.namelist() if n.startswith("binaries/"))
            zf.extract(linux, tmp_path / model)
        both[f"{model}2"] = fmus.package(tmp_path / f"{model}2.fmu", xml, {
            linux: tmp_path / model / linux, f"binaries/win64/{model}.dll": dll})
    path = export(loop(both), tmp_path / "nested.fmu", fmi_version=2, step=0.01,
                  stop_time=2.0, platforms=["linux64", "win64"])
    folder = tmp_path / "nested"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    resources = (folder / "resources").as_posix()
    native = _run([str(_host(crossdir, "linux64"))], folder, 2, "linux64",
                  {**os.environ, "HOST_RESOURCES": f"file://{resources}"}, stop=2.0, step=0.01)
    env = {**os.environ, "WINEPREFIX": str(tmp_path / "wine"), "WINEDEBUG": "-all",
           "HOST_RESOURCES": f"file:///Z:{resources}"}
    rows = _run([wine, str(_host(crossdir, "win64"))], folder, 2, "win64", env,
                stop=2.0, step=0.01)
    assert np.ptp(native[:, 1:], axis=0).max() > 0.1  # the loop moves
    # arithmetic only (a lag, gains, an integrator): the same numbers on both platforms
    assert np.max(_relative(rows, native)) <= 1e-12
