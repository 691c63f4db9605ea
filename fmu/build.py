"""Compiler invocation: generated model + runtime C into a shared library needing only libc/libm."""
from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Optional, Sequence

try:
    import fcntl
except ImportError:  # not POSIX: concurrent builds of one library each compile (still safe)
    fcntl = None

log = logging.getLogger(__name__)

PACKAGE_DIR = Path(__file__).resolve().parent
RUNTIME_DIR = PACKAGE_DIR / "runtime"
INCLUDE_DIR = PACKAGE_DIR / "include"

#: warnings are errors: generated code must compile cleanly with any strict host compiler.
#: -ffp-contract=off: no fused multiply-add, so results match the Python engines to rounding.
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off",
          "-fvisibility=hidden")
#: the host's own shared libraries (ELF) are position independent
HOST_FLAGS = ("-fPIC",)


class BuildError(RuntimeError):
    """The C compiler is missing or failed; the message carries its output."""


def find_compiler() -> Optional[str]:
    """The C compiler to use: $CC, else cc, gcc or clang on PATH; None if there is none.
    Searched once per value of $CC and $PATH (a search costs more than a short compiled run
    of ``System.simulate``)."""
    return _find_compiler(os.environ.get("CC") or "", os.environ.get("PATH"))


@lru_cache(maxsize=8)
def _find_compiler(cc: str, search_path: Optional[str]) -> Optional[str]:
    for name in [cc] if cc else ["cc", "gcc", "clang"]:
        path = shutil.which(name.split()[0], path=search_path)
        if path:
            return path
    return None


@lru_cache(maxsize=8)
def compiler_identity(compiler: str) -> str:
    """First line of ``compiler --version`` (part of the cache key of compiled engines)."""
    try:
        out = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30)
        return (out.stdout.splitlines() or [""])[0]
    except (OSError, subprocess.SubprocessError):
        return compiler


def shared_library_suffix() -> str:
    """The shared library suffix of this platform: .so, .dylib or .dll."""
    return {"darwin": ".dylib", "win32": ".dll"}.get(sys.platform, ".so")


def fmi_platform(fmi_version: int) -> str:
    """Name of the binaries/ subfolder for this platform (FMI 2.0: linux64, 3.0: x86_64-linux)."""
    machine = platform.machine().lower()
    arch3 = {"amd64": "x86_64", "x86_64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64",
             "i686": "x86", "i386": "x86"}.get(machine, machine)
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    if fmi_version == 2:
        system = {"linux": "linux", "darwin": "darwin", "win32": "win"}.get(sys.platform, sys.platform)
        return system + bits
    system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{arch3}-{system}"


@dataclass(frozen=True)
class Target:
    """A platform an exported FMU carries a binary for."""
    name: str            #: FMI 3.0 platform tuple, e.g. x86_64-windows
    folder2: str         #: FMI 2.0 binaries/ folder (no ARM name in FMI 2.0: the tuple)
    compiler: str        #: Debian's cross compiler for it (found on PATH)
    package: str         #: the Debian package providing it
    suffix: str          #: shared library suffix
    flags: tuple = ()    #: instead of -fPIC (PE code is position independent anyway)

    def folder(self, fmi_version: int) -> str:
        """The binaries/ subfolder of this platform in an FMU of ``fmi_version`` (2 or 3)."""
        return self.folder2 if fmi_version == 2 else self.name


#: the platforms :func:`fmu.export.export` builds for (``platforms=[...]``); the MinGW-w64 DLL
#: links libgcc statically, so it imports only KERNEL32.dll and msvcrt.dll
TARGETS = {t.name: t for t in (
    Target("x86_64-linux", "linux64", "x86_64-linux-gnu-gcc", "gcc-x86-64-linux-gnu", ".so",
           ("-fPIC",)),
    Target("x86_64-windows", "win64", "x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64", ".dll",
           ("-static-libgcc",)),
    Target("aarch64-linux", "aarch64-linux", "aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu",
           ".so", ("-fPIC",)),
)}
#: FMI 2.0 folder names accepted for the targets
TARGET_ALIASES = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}


def target(name: str) -> Target:
    """The Target named by an FMI 3.0 tuple or an FMI 2.0 folder name (linux64, win64)."""
    key = TARGET_ALIASES.get(name, name)
    if key not in TARGETS:
        raise BuildError(f"unknown platform {name!r}; known: "
                         f"{', '.join(sorted(set(TARGETS) | set(TARGET_ALIASES)))}")
    return TARGETS[key]


def host_target() -> Optional[Target]:
    """The Target this machine is (None if it is none of them)."""
    return TARGETS.get(fmi_platform(3))


def target_compiler(t: Target) -> str:
    """The C compiler for ``t``: this machine's own (find_compiler) for its own platform,
    else the cross compiler on PATH; BuildError naming the package when it is missing."""
    if t == host_target():
        native = find_compiler()
        if native:
            return native
    path = shutil.which(t.compiler)
    if path is None:
        raise BuildError(f"no C compiler for {t.name} ({t.folder2}): {t.compiler} is not on "
                         f"PATH; it is in Debian's package {t.package} "
                         f"(apt-get install {t.package})")
    return path


def compile_for(sources: Sequence[Path], output: Path, t: Target,
                include_dirs: Sequence[Path] = (), compiler: Optional[str] = None) -> Path:
    """:func:`compile_shared` for the platform ``t`` (warnings as errors, as for the host);
    ``compiler`` replaces this machine's own for its own platform only."""
    own = compiler if compiler and t == host_target() else None
    return compile_shared(sources, output, include_dirs, own or target_compiler(t),
                          platform_flags=t.flags)


def compile_shared(sources: Sequence[Path], output: Path, include_dirs: Sequence[Path] = (),
                   compiler: Optional[str] = None, extra_flags: Sequence[str] = (),
                   platform_flags: Sequence[str] = HOST_FLAGS) -> Path:
    """Compile and link ``sources`` into the shared library ``output`` (libc and libm only).

    The library is written next to ``output`` under a temporary name and renamed into place,
    so concurrent builds of the same library never see a half-written file.
    """
    compiler = compiler or find_compiler()
    if compiler is None:
        raise BuildError("no C compiler found (set CC, or install cc/gcc/clang)")
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.{os.getpid()}.tmp")
    cmd = [compiler, *CFLAGS, *platform_flags, *extra_flags, "-shared",
           *[f"-I{d}" for d in include_dirs], *[str(s) for s in sources], "-o", str(tmp), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as err:
        raise BuildError(f"could not run {compiler}: {err}") from None
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise BuildError(f"{Path(compiler).name} failed (exit {proc.returncode}) building "
                         f"{output.name}:\n{' '.join(cmd)}\n{proc.stderr.strip()}")
    os.replace(tmp, output)
    return output


def cached_build(folder: Path, name: str, build: Callable[[Path], None]) -> tuple[Path, bool]:
    """The library ``folder/name``, built by ``build(work)`` when it is missing or its bytes
    do not match the SHA-256 recorded beside it (``name.sha256``): a truncated or replaced
    file is rebuilt, never loaded. ``build`` writes ``work/name`` and any other files to
    keep into the private folder ``work``, which then moves into place file by file (atomic
    renames: readers never see half-written files). A lock file serializes the builders of
    one folder across processes (the second finds the first's library); build folders a
    killed build left (``.build-*``) are removed. Returns (path, whether it was built).
    Raises OSError when ``folder`` cannot be written (the caller may choose another)."""
    library = folder / name
    if _check(library) is None:
        if any(folder.glob(".build-*")):
            with contextlib.suppress(OSError), _locked(folder, wait=False) as held:
                if held:  # the builder that left them is gone
                    _remove_stale_builds(folder)
        return library, False
    folder.mkdir(parents=True, exist_ok=True)
    with _locked(folder, wait=True):
        problem = _check(library)
        if problem is None:  # built by another process while we waited
            return library, False
        if library.exists():
            log.warning("%s %s: rebuilding it", library, problem)
        _remove_stale_builds(folder)  # we hold the lock: nobody else builds here
        work = Path(tempfile.mkdtemp(prefix=".build-", dir=folder))
        try:
            build(work)
            digest = _sha256(work / name)
            for item in work.iterdir():
                if item.name != name:
                    os.replace(item, folder / item.name)
            (work / (name + ".sha256")).write_text(digest + "\n")
            os.replace(work / (name + ".sha256"), folder / (name + ".sha256"))
            os.replace(work / name, library)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return library, True


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def library_problem(library: Path) -> Optional[str]:
    """None if a cached library is intact (its bytes match the SHA-256 recorded beside it),
    else what is wrong with it."""
    return _check(library)


def _check(library: Path) -> Optional[str]:
    """None if the library's bytes have the SHA-256 recorded beside it, else what is wrong."""
    try:
        recorded = library.with_name(library.name + ".sha256").read_text().strip()
    except OSError:
        return "has no recorded SHA-256 (missing, or cached by an older version)"
    try:
        return None if _sha256(library) == recorded else \
            "does not match its recorded SHA-256 (truncated or replaced)"
    except OSError as err:
        return f"cannot be read ({err})"


@contextlib.contextmanager
def _locked(folder: Path, wait: bool):
    """An exclusive lock on ``folder/.lock`` (fcntl.flock; none without fcntl). Yields
    whether it is held (without ``wait``: False if another process holds it)."""
    if fcntl is None:
        yield True
        return
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)  # releases the lock


def _remove_stale_builds(folder: Path) -> None:
    for stale in folder.glob(".build-*"):
        log.info("removing %s, left by an interrupted build", stale)
        shutil.rmtree(stale, ignore_errors=True)


def needed_libraries(library: Path) -> list[str]:
    """The shared libraries a binary links against (ELF NEEDED entries, via readelf)."""
    readelf = shutil.which("readelf")
    if readelf is None:
        raise BuildError("readelf not found: cannot list the libraries of " + str(library))
    out = subprocess.run([readelf, "-d", str(library)], capture_output=True, text=True, check=True)
    libs = []
    for line in out.stdout.splitlines():
        if "(NEEDED)" in line and "[" in line:
            libs.append(line.split("[", 1)[1].split("]", 1)[0])
    return libs
