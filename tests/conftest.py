"""Shared fixtures of the test suite."""

from __future__ import annotations

import pytest

import platform_family as _family


@pytest.fixture(scope="session")
def platform_family():
    """The platforms of ``tests/platform_family.py`` (default seed), a list of ``pnmpc.Platform``."""
    return _family.platform_family()
