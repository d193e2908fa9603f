"""The restructuring of issue #12 changed no result: every step equals its golden record bit for bit.

The record (``tests/data/golden_steps.npz``) was written by ``tests/golden_steps.py`` at commit
the restructuring started from; see that module for what it covers and how to regenerate it when
a change is meant to alter results.
"""

from __future__ import annotations

import numpy as np
import pytest

import golden_steps

pytestmark = pytest.mark.xdist_group("golden")


@pytest.fixture(scope="module")
def golden():
    with np.load(golden_steps.GOLDEN_FILE) as data:
        return {k: data[k] for k in data.files}


def _assert_bit_identical(golden, produced, prefix):
    expected = sorted(k for k in golden if k.startswith(prefix + "/"))
    assert expected, f"no golden arrays for {prefix}"
    assert sorted(k for k in produced if k.startswith(prefix + "/")) == expected
    for key in expected:
        a, b = golden[key], produced[key]
        assert a.shape == b.shape, key
        # Bit for bit: equal values and equal NaN positions, no tolerance.
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), f"{key}: max |diff| {np.nanmax(np.abs(a - b)):.3g}"
        else:
            assert np.array_equal(a, b), f"{key}: {int(np.sum(a != b))} entries differ"


def test_controller_steps_are_bit_identical(golden):
    _assert_bit_identical(golden, golden_steps.controller_sequence(), "controller")


@pytest.mark.parametrize("case", sorted(golden_steps.closed_loop_cases()))
def test_closed_loop_runs_are_bit_identical(golden, case):
    scenario = golden_steps.closed_loop_cases()[case]
    _assert_bit_identical(golden, golden_steps.closed_loop(case, scenario), case)
