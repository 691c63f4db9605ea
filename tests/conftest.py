"""Shared pytest fixtures."""
from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

import fmu  # noqa: F401  registers engine='compiled' (an installed package finds it by its entry point)

TESTS = Path(__file__).resolve().parent


#: fixtures that compile FMUs (the test FMUs; SSP files of exported blocks): their tests need_cc
BUILDING_FIXTURES = {"test_fmus", "duct_ssp", "motor_ssp"}


def pytest_collection_modifyitems(config, items):
    """The markers needs_cc and needs_valgrind (pyproject.toml): a test using a fixture of
    :data:`BUILDING_FIXTURES` needs a C compiler too; a marked test is skipped, with the
    reason, where its
    tool is absent."""
    from fmu.build import find_compiler
    missing = {"needs_cc": None if find_compiler() else "no C compiler (cc, gcc, clang or $CC)",
               "needs_valgrind": None if shutil.which("valgrind") else "valgrind not installed"}
    for item in items:
        if BUILDING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.needs_cc)
        for marker, reason in missing.items():
            if reason and item.get_closest_marker(marker) is not None:
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory):
    """The test FMUs of tests/fmus, compiled once per session: name -> path.

    Names: gain, integrator, ball, msd, msdhold, stair, stairstop, each with suffix 2 or 3
    (FMI version), vector3 (FMI 3.0 arrays), the fault-injection FMUs fault2/3 (no fault),
    fault_<fault>, fault_init_<fault> and fault_inst_<fault> (FAULT_FMUS in tests/fmus/build.py),
    and the malformed bad_xml, no_binary, no_model_description and fmi1 (see tests/fmus/build.py).
    """
    spec = importlib.util.spec_from_file_location("test_fmu_build", TESTS / "fmus" / "build.py")
    fmu_build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fmu_build)
    if not fmu_build.compiler_available():  # marked needs_cc: skipped before (conftest hook)
        pytest.skip("no C compiler (gcc or $CC) to build the test FMUs")
    return fmu_build.build_all(tmp_path_factory.mktemp("test_fmus"))


@pytest.fixture(scope="module")
def fresh_engine_cache(tmp_path_factory):
    """The module's compiled engines go to a fresh cache folder ($SKIDSTEER_CACHE); used as
    ``pytest.mark.usefixtures("fresh_engine_cache")`` in a module's ``pytestmark``."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SKIDSTEER_CACHE", str(tmp_path_factory.mktemp("engine_cache")))
        yield
