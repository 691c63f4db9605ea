"""The disk cache of what is derived from a block's equations, so a warm process does no SymPy
work to build a System or to find its compiled library.

Entries are keyed by a *fingerprint* of the code that produced them: the source files of the
block class and of every project module it reaches (its base classes, the helpers its
modules import, :mod:`blocks.block` itself), the block's ``structure()``, the Python and
SymPy versions and :data:`FORMAT`. Editing any of those files changes the fingerprint, so a
stale entry is never read; nothing is ever invalidated in place. A class whose source cannot
be read (defined in ``python -c``, or inside a function, where it may close over values the
source does not show) is never cached. The files are read when a structure is first built in a
process: a block file edited between its import and that first build would be keyed by the
new text with the old equations (restart the process after editing a block).

The folder is ``$SKIDSTEER_CACHE`` (default ``~/.cache/skidsteer-cosim``): ``blocks/<key>/``
per block structure (fmu.compiled keeps its libraries under ``compiled/`` and its index from
structures to libraries under ``index/``). Files are written under a temporary name and
renamed into place; a folder that cannot be written is skipped (logged at DEBUG), and a
damaged entry is made again with a :class:`CacheWarning`: the cache is never an error.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import logging
import os
import platform
import re
import sys
import sysconfig
import tempfile
import types
from functools import lru_cache
from pathlib import Path
from typing import Optional

log = logging.getLogger(__name__)

#: the layout of the cached entries: bump it when what is stored changes meaning
FORMAT = 3


class CacheWarning(UserWarning):
    """A disk cache entry could not be used (damaged, or written by another version): what it
    held is made again."""


class CacheError(RuntimeError):
    """A disk cache entry became unreadable while in use."""


def cache_root() -> Path:
    """``$SKIDSTEER_CACHE``, default ``~/.cache/skidsteer-cosim`` (the one home of the rule)."""
    return Path(os.environ.get("SKIDSTEER_CACHE") or Path.home() / ".cache" / "skidsteer-cosim")


@lru_cache(maxsize=1)
def _outside_paths() -> tuple[str, ...]:
    """Folders of code that is not the project's (the standard library, installed packages):
    its version is in the key instead of its files."""
    paths = {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    paths.update(p for p in sys.path if "site-packages" in p or "dist-packages" in p)
    return tuple(sorted(os.path.realpath(p) + os.sep for p in paths if p))


def _source_file(module: types.ModuleType) -> Optional[str]:
    path = getattr(module, "__file__", None)
    return os.path.realpath(path) if path and path.endswith(".py") else None


def _referenced_modules(module: types.ModuleType):
    """The modules whose objects ``module``'s globals hold (imported modules, functions and
    classes imported from elsewhere)."""
    for value in list(vars(module).values()):
        if isinstance(value, types.ModuleType):
            yield value
        elif isinstance(value, (type, types.FunctionType)):
            found = sys.modules.get(getattr(value, "__module__", None) or "")
            if found is not None:
                yield found


def source_files(obj) -> Optional[list[str]]:
    """The source files ``obj`` (a class or a module) depends on: its module (for a class,
    the modules of its bases too) and, transitively, every module they reference that is of
    the same top-level packages or not installed code (the standard library and installed
    packages count by their versions, :func:`versions`); None if one of the modules of
    ``obj`` itself has no readable source file."""
    if isinstance(obj, type):
        if "<locals>" in obj.__qualname__:
            return None  # may close over values its source does not show
        roots = [sys.modules.get(c.__module__) for c in obj.__mro__ if c is not object]
    else:
        roots = [obj]
    if any(m is None or _source_file(m) is None for m in roots):
        return None
    tops = {m.__name__.split(".")[0] for m in roots}
    outside = _outside_paths()
    files, seen, todo = set(), set(), list(roots)
    while todo:
        module = todo.pop()
        if module.__name__ in seen:
            continue
        seen.add(module.__name__)
        path = _source_file(module)
        if path is None or (module.__name__.split(".")[0] not in tops
                            and path.startswith(outside)):
            continue
        files.add(path)
        todo.extend(_referenced_modules(module))
    return sorted(files)


def _file_digest(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


@lru_cache(maxsize=256)
def _source_digest_of(obj) -> Optional[str]:
    files = source_files(obj)
    if files is None:
        return None
    h = hashlib.sha256()
    try:
        for path in files:
            h.update(path.encode() + b"\0" + _file_digest(path).encode() + b"\0")
    except OSError:
        return None
    return h.hexdigest()


def source_digest(obj) -> Optional[str]:
    """SHA-256 over the project source files ``obj`` (a class or a module) depends on
    (:func:`source_files`); None if they cannot all be read. Computed once per object and
    process: a module edited and reloaded is a new object."""
    try:
        return _source_digest_of(obj)
    except TypeError:  # an unhashable object
        return None


@lru_cache(maxsize=1)
def versions() -> str:
    """What else cached text and pickles depend on: Python, SymPy, the platform, FORMAT."""
    return (f"format {FORMAT}; python {sys.version_info[:2]}; sympy {sympy_version()}; "
            f"{platform.machine()}")


def sympy_version() -> str:
    """SymPy's version without importing it (0.3 s, which a warm process never needs):
    ``__version__`` of its ``release.py``, else the installed distribution's metadata."""
    spec = importlib.util.find_spec("sympy")
    if spec is not None and spec.origin:
        try:
            text = (Path(spec.origin).parent / "release.py").read_text()
            found = re.search(r"""^__version__\s*=\s*["']([^"']+)["']""", text, re.M)
            if found:
                return found.group(1)
        except OSError:
            pass
    from importlib.metadata import version
    return version("sympy")


def block_fingerprint(cls: type, structure) -> Optional[str]:
    """The cache key of the equations of block class ``cls`` with ``structure``; None if they
    cannot be cached (unreadable source, or a structure whose text is not its value)."""
    digest = source_digest(cls)
    text = repr(structure)
    if digest is None or " at 0x" in text:
        return None
    h = hashlib.sha256(f"{versions()}\0{cls.__module__}.{cls.__qualname__}\0{digest}\0"
                       f"{text}".encode())
    return h.hexdigest()[:32]


class Entry:
    """One cache folder (``cache_root()/<kind>/<key>``): named byte blobs, read and written
    whole; a missing or unreadable blob is None, a failed write is skipped."""

    def __init__(self, kind: str, key: str):
        self.folder = cache_root() / kind / key

    def read(self, name: str) -> Optional[bytes]:
        """The bytes of the entry's file ``name``; None if it is absent or unreadable."""
        try:
            return (self.folder / name).read_bytes()
        except OSError:
            return None

    def write(self, name: str, data: bytes) -> None:
        """Write the entry's file ``name`` through a temporary file renamed into place (a
        reader never sees half a file); a failure to write leaves the cache as it was."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", dir=self.folder)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                os.replace(tmp, self.folder / name)
            except BaseException:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise
        except OSError as err:
            log.debug("disk cache %s: cannot write %s (%s)", self.folder, name, err)


__all__ = ["CacheWarning", "CacheError", "cache_root", "source_files", "source_digest", "block_fingerprint", "versions",
           "Entry", "FORMAT"]
