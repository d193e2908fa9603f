"""No refactoring changes a result: every step equals its golden record.

The record (``tests/data/golden_steps.npz``) is written by ``tests/golden_steps.py``; see that
module for what it covers and how to regenerate it when a change is meant to alter results.
On the numeric platform it was recorded on (same CPU extensions, NumPy dispatch and OpenBLAS
kernels, :func:`golden_steps.numeric_platform`) the check is bit for bit.  Elsewhere the same code
gives numbers that differ in the last bits and drift apart in the closed loops, so the check is
within stated tolerances instead.
"""

from __future__ import annotations

import numpy as np
import pytest

import golden_steps

pytestmark = pytest.mark.xdist_group("golden")

# Across numeric platforms (measured between an AVX2 machine with OpenBLAS's Haswell/Zen kernels
# and an AVX-512 one with its SkylakeX kernels, the same code): the largest difference of a column,
# relative to the column's largest magnitude, was 6e-8 for the controller alone, 3e-7 in the
# closed loops, and 1e-2 (states) to 6e-2 (inputs) for the tilted hexarotor, whose closed loop
# amplifies a one-ulp difference most (its QP iteration counts differ by up to 8).  The bounds
# keep a margin of 30x and about 2x.
_RELATIVE_TOLERANCE = {"hex_tilted": 0.1}
_DEFAULT_RELATIVE_TOLERANCE = 1e-5
# Solver internals compared only bit for bit: iteration counts and slack values near zero.
_PATH_DEPENDENT = ("qp_iter", "slack", "counts")


@pytest.fixture(scope="module")
def golden():
    with np.load(golden_steps.GOLDEN_FILE) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def same_platform(golden) -> bool:
    recorded = golden.get(golden_steps.PLATFORM_KEY)
    return recorded is not None and str(recorded) == golden_steps.numeric_platform()


def _assert_reproduced(golden, produced, prefix, bit_for_bit: bool):
    expected = sorted(k for k in golden if k.startswith(prefix + "/"))
    assert expected, f"no golden arrays for {prefix}"
    assert sorted(k for k in produced if k.startswith(prefix + "/")) == expected
    rel = _RELATIVE_TOLERANCE.get(prefix, _DEFAULT_RELATIVE_TOLERANCE)
    for key in expected:
        a, b = golden[key], produced[key]
        assert a.shape == b.shape, key
        if a.dtype.kind != "f":
            assert np.array_equal(a, b), f"{key}: {int(np.sum(a != b))} entries differ"
        elif bit_for_bit:
            # Equal values and equal NaN positions, no tolerance.
            assert np.array_equal(a, b, equal_nan=True), f"{key}: max |diff| {np.nanmax(np.abs(a - b)):.3g}"
        elif not key.endswith(_PATH_DEPENDENT):
            assert np.array_equal(np.isnan(a), np.isnan(b)), f"{key}: NaN positions differ"
            scale = float(np.nanmax(np.abs(a), initial=0.0))
            np.testing.assert_allclose(b, a, rtol=0.0, atol=rel * max(scale, 1e-12), equal_nan=True, err_msg=key)


def test_the_record_names_its_numeric_platform(golden):
    assert str(golden[golden_steps.PLATFORM_KEY]).startswith(("x86_64", "aarch64", "arm64"))


def test_controller_steps_are_reproduced(golden, same_platform):
    _assert_reproduced(golden, golden_steps.controller_sequence(), "controller", same_platform)


@pytest.mark.parametrize("case", sorted(golden_steps.closed_loop_cases()))
def test_closed_loop_runs_are_reproduced(golden, same_platform, case):
    scenario = golden_steps.closed_loop_cases()[case]
    _assert_reproduced(golden, golden_steps.closed_loop(case, scenario), case, same_platform)
