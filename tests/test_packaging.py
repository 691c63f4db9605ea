"""The wheel ships every file the C code generator and the exporter read at run time.

An installed (not editable) package finds the runtime C sources and the FMI headers beside
``fmu/``; a file missing from ``pyproject.toml``'s package data would make export fail only after
installation. This checks the declaration against the tree in the form setuptools accepts without
its warning about data in undeclared packages: every folder holding data is a declared package,
and its globs are relative to that folder.
"""
from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _setuptools_config():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _shipped(path: Path, packages, package_data) -> bool:
    rel = path.relative_to(ROOT)
    package = ".".join(rel.parent.parts)
    if path.suffix == ".py":
        return package in packages
    return package in packages and any(fnmatch.fnmatch(path.name, pattern)
                                       for pattern in package_data.get(package, ()))


def test_every_runtime_source_and_header_is_declared():
    config = _setuptools_config()
    packages, package_data = set(config["packages"]), config["package-data"]
    needed = [p for folder in ("fmu/runtime", "fmu/include") for p in (ROOT / folder).rglob("*")
              if p.is_file()]
    assert any(p.suffix == ".c" for p in needed) and any(p.suffix == ".h" for p in needed)
    missing = [str(p.relative_to(ROOT)) for p in needed if not _shipped(p, packages, package_data)]
    assert not missing, f"not shipped by pyproject.toml's packages/package-data: {missing}"


def test_every_python_package_is_declared():
    packages = set(_setuptools_config()["packages"])
    for top in ("blocks", "cosim", "fmu"):
        for init in (ROOT / top).rglob("__init__.py"):
            name = ".".join(init.parent.relative_to(ROOT).parts)
            assert name in packages, f"{name} is not in pyproject.toml's packages"
