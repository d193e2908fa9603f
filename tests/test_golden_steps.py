"""No refactoring changes a result: every step equals its golden record.

The record (``tests/data/golden_steps.npz``) is written by ``tests/golden_steps.py``; see that
module for what it covers and how to regenerate it when a change is meant to alter results.
On the numeric platform it was recorded on (same CPU extensions, NumPy dispatch and OpenBLAS
kernels, :func:`golden_steps.numeric_platform`) the ``bit_for_bit`` tests check every bit; elsewhere
they are skipped, saying why, and only the ``within_tolerance`` tests (which run everywhere) check:
the same code gives numbers that differ in the last bits there, and drift apart in closed loops.
"""

from __future__ import annotations

import numpy as np
import pytest

import golden_steps

pytestmark = pytest.mark.xdist_group("golden")

# Across numeric platforms, the same code (measured: the record of 16 December, made on an AVX2
# machine with OpenBLAS's Haswell/Zen kernels, against this record, made on an AVX-512 machine with
# its SkylakeX kernels; and on the latter with NumPy's AVX-512 paths disabled and OpenBLAS forced to
# Haswell): the largest difference in a column, relative to that column's largest magnitude, was
# 3.6e-7 for the controllers alone (quad_x and hex_tilted), 2e-7 in the quadrotor closed loops, and
# 6.2e-2 in the tilted hexarotor's closed loop, which amplifies a one-ulp difference most (its QP
# iteration counts differ by up to 8; its open-loop controller is held to the tight bound).  The
# bounds keep a margin of about 30x, and 2x for that loop.
_RELATIVE_TOLERANCE = {"hex_tilted": 0.12}
_DEFAULT_RELATIVE_TOLERANCE = 1e-5
# Solver internals compared only bit for bit: iteration counts and slack values near zero.
_PATH_DEPENDENT = ("qp_iter", "slack", "qp_iterations")

_CONTROLLERS = {("controller" if p == "quad_x" else f"controller_{p}"): p for p in golden_steps.CONTROLLER_PLATFORMS}
_CASES = sorted(golden_steps.closed_loop_cases())


@pytest.fixture(scope="module")
def golden():
    with np.load(golden_steps.GOLDEN_FILE) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def produced():
    """Every case's numbers on this machine, computed once for both kinds of check."""
    cache: dict[str, dict[str, np.ndarray]] = {}

    def get(prefix: str) -> dict[str, np.ndarray]:
        if prefix not in cache:
            if prefix in _CONTROLLERS:
                cache[prefix] = golden_steps.controller_sequence(_CONTROLLERS[prefix])
            else:
                cache[prefix] = golden_steps.closed_loop(prefix, golden_steps.closed_loop_cases()[prefix])
        return cache[prefix]

    return get


def _keys(golden, produced, prefix):
    expected = sorted(k for k in golden if k.startswith(prefix + "/"))
    assert expected, f"no golden arrays for {prefix}"
    assert sorted(k for k in produced if k.startswith(prefix + "/")) == expected
    return expected


def column_scale(a: np.ndarray) -> np.ndarray | float:
    """Largest magnitude of each column (the last axis of a 2-D or higher array; a 1-D array is one column)."""
    if a.ndim < 2:
        return float(np.nanmax(np.abs(a), initial=0.0))
    return np.nanmax(np.abs(a), axis=tuple(range(a.ndim - 1)), initial=0.0)


def assert_within_tolerance(golden, produced, prefix):
    rel = _RELATIVE_TOLERANCE.get(prefix, _DEFAULT_RELATIVE_TOLERANCE)
    for key in _keys(golden, produced, prefix):
        a, b = golden[key], produced[key]
        assert a.shape == b.shape, key
        if a.dtype.kind != "f":
            assert np.array_equal(a, b), f"{key}: {int(np.sum(a != b))} entries differ"
        elif not key.endswith(_PATH_DEPENDENT):
            assert np.array_equal(np.isnan(a), np.isnan(b)), f"{key}: NaN positions differ"
            atol = rel * np.maximum(column_scale(a), 1e-12)
            excess = np.abs(b - a) - atol
            assert not np.any(excess > 0), f"{key}: a difference exceeds {rel:g} of its column's magnitude"


@pytest.fixture(scope="module")
def same_platform(golden) -> None:
    recorded, here = str(golden[golden_steps.PLATFORM_KEY]), golden_steps.numeric_platform()
    if recorded != here:
        pytest.skip(f"bit for bit only on the record's numeric platform ({recorded}); here: {here}")


def test_the_record_names_its_numeric_platform(golden):
    assert str(golden[golden_steps.PLATFORM_KEY]).startswith(("x86_64", "aarch64", "arm64"))


def test_column_scale_is_per_column():
    a = np.array([[100.0, 0.05], [-3.0, -0.1]])
    np.testing.assert_array_equal(column_scale(a), [100.0, 0.1])
    assert column_scale(np.array([1.0, -4.0, np.nan])) == 4.0


@pytest.mark.parametrize("prefix", [*_CONTROLLERS, *_CASES])
def test_steps_are_reproduced_bit_for_bit(golden, produced, same_platform, prefix):
    out = produced(prefix)
    for key in _keys(golden, out, prefix):
        a, b = golden[key], out[key]
        assert a.shape == b.shape, key
        # Equal values and equal NaN positions, no tolerance.
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), f"{key}: max |diff| {np.nanmax(np.abs(a - b)):.3g}"
        else:
            assert np.array_equal(a, b), f"{key}: {int(np.sum(a != b))} entries differ"


@pytest.mark.parametrize("prefix", [*_CONTROLLERS, *_CASES])
def test_steps_are_reproduced_within_tolerance(golden, produced, prefix):
    assert_within_tolerance(golden, produced(prefix), prefix)


def test_the_tolerance_check_sees_a_small_error_in_a_small_column(golden):
    """A 1e-4 relative error in one attitude component must fail, however large the other columns are."""
    key = "controller/predicted_x"
    wrong = {k: v.copy() for k, v in golden.items() if k.startswith("controller/")}
    wrong[key][..., 6] += 1e-4 * column_scale(golden[key])[6]
    with pytest.raises(AssertionError, match="predicted_x"):
        assert_within_tolerance(golden, wrong, "controller")
