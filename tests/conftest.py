"""Shared fixtures of the test suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The tests never write to the user's solver cache (~/.cache/pnmpc or their own $PNMPC_CACHE_DIR): they
# share one scratch cache per checkout, kept between runs so that a warm `make test-fast` stays quick.
# Set here, at import, so that every test module, xdist worker and CLI subprocess inherits it.
# PNMPC_TEST_CACHE_DIR chooses another place (CI may point it at a fresh directory).
TEST_SOLVER_CACHE = Path(
    os.environ.get("PNMPC_TEST_CACHE_DIR") or Path(__file__).resolve().parent.parent / ".pytest_cache" / "pnmpc-solvers"
)
os.environ["PNMPC_CACHE_DIR"] = str(TEST_SOLVER_CACHE)
# The generated functions at -O0 (pnmpc.options.COMPILE_FLAGS_ENV): the same numbers as the users' -O2,
# compiled about 4x faster, and compiling solvers is most of a fresh checkout's test time.
# tests/test_controller.py checks the equality.  A user's own PNMPC_COMPILE_FLAGS does not reach the
# tests; PNMPC_TEST_COMPILE_FLAGS=-O2 make test runs them as users build.
os.environ["PNMPC_COMPILE_FLAGS"] = os.environ.get("PNMPC_TEST_COMPILE_FLAGS") or "-O0"

# Modules whose tests build several solvers or fly closed loops (Dask clusters, MuJoCo, rendering):
# marked `slow`, so that `make test-fast` (-m "not family and not slow") is the quick subset.
SLOW_MODULES = frozenset(
    {
        "test_cache_robustness",
        "test_campaign",
        "test_cli",
        "test_closed_loop",
        "test_controller",
        "test_golden_steps",
        "test_mujoco_plant",
        "test_multi_feature",
        "test_rendered_camera",
        "test_sim_parts",
        "test_loop_speed",
        "test_options",
    }
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module is not None and item.module.__name__ in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


import platform_family as _family


@pytest.fixture(scope="session")
def quad():
    """The ``quad_x`` preset (collinear quadrotor, rank(G) = 4)."""
    from pnmpc import Platform

    return Platform.preset("quad_x")


@pytest.fixture(scope="session")
def hexa():
    """The ``hex_tilted`` preset (tilted-propeller hexarotor, rank(G) = 6)."""
    from pnmpc import Platform

    return Platform.preset("hex_tilted")


@pytest.fixture(scope="session")
def platform_family():
    """The platforms of ``tests/platform_family.py`` (default seed), a list of ``pnmpc.Platform``."""
    return _family.platform_family()
