"""Golden step records: the controller's commands and the closed loop, bit for bit.

Issue #12 restructures the code without changing any result.  This module runs a few fixed
problems (controller alone, and short closed loops on two platforms, with and without the
perception terms, with three markers) and returns every number they produce but the timings.
``tests/data/golden_steps.npz`` holds these numbers as recorded before the restructuring;
``test_golden_steps.py`` checks that they are reproduced exactly.

A change that is *meant* to change results (a new formulation, a new default) regenerates the
record on purpose, and says so in its commit::

    .venv/bin/python tests/golden_steps.py        # rewrites tests/data/golden_steps.npz

The last bits depend on the machine, not only on the code: NumPy dispatches its ufuncs to the
CPU's SIMD extensions (AVX2 or AVX-512), OpenBLAS picks its kernels by CPU (Haswell, SkylakeX,
Zen), and the closed loops amplify a difference of one ulp.  The record therefore stores
:func:`numeric_platform`; bit-identity is checked only where it matches, and elsewhere the numbers
must agree within the tolerances of ``test_golden_steps.py`` (measured across two CPU types).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

GOLDEN_FILE = Path(__file__).resolve().parent / "data" / "golden_steps.npz"
PLATFORM_KEY = "meta/numeric_platform"

# The CPU extensions that change floating-point results (kernel choice, FMA contraction).
_SIMD_FLAGS = ("sse4_2", "avx", "fma", "avx2", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512_vnni")


def numeric_platform() -> str:
    """What, besides the code, decides the last bits here: CPU, NumPy's SIMD dispatch, OpenBLAS's kernels.

    A part that cannot be read (no ``/proc/cpuinfo``, a NumPy without
    ``show_config(mode="dicts")``, an OpenBLAS outside the wheel's
    ``numpy.libs``) reads ``unknown``: the string then differs from a record
    made where it could be read, and the test checks within tolerances
    instead of bit for bit (never the other way round).
    """
    import ctypes
    import glob
    import os
    import platform

    flags: set[str] = set()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            flags = next((set(line.split(":", 1)[1].split()) for line in cpuinfo if line.startswith("flags")), flags)
    except OSError:
        pass
    simd = ",".join(f for f in _SIMD_FLAGS if f in flags) or "unknown"
    try:
        dispatch = ",".join(np.show_config(mode="dicts")["SIMD Extensions"]["found"])
    except (TypeError, KeyError):
        dispatch = "unknown"
    corename = "unknown"
    for lib in glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas*")):
        get = getattr(ctypes.CDLL(lib), "scipy_openblas_get_corename64_", None)
        if get is not None:
            get.restype = ctypes.c_char_p
            corename = get().decode()
    return f"{platform.machine()} simd={simd} numpy={np.__version__}[{dispatch}] openblas={corename}"


def controller_sequence(platform: str = "quad_x", steps: int = 120) -> dict[str, np.ndarray]:
    """``NMPC.step`` on ``platform`` (defaults, P = 1), fed its own one-step prediction plus a fixed kick.

    Keys ``controller/...`` for quad_x, ``controller_<platform>/...`` otherwise.
    """
    from pnmpc import NMPC, Platform, c_beta_from_pose

    vehicle = Platform.preset(platform)
    ctrl = NMPC(vehicle, n_features=1, horizon_steps=20, horizon_s=1.0, control_period_s=0.005)
    N, n = ctrl.N, vehicle.n_rotors
    x = np.zeros(12 + n + 1)
    x[0:3] = [0.3, -0.2, 1.2]
    x[12 : 12 + n] = vehicle.hover_thrusts()
    x[-1:] = c_beta_from_pose(vehicle, x, np.zeros(6))
    ref = ctrl.hover_reference((0.0, 0.0, 1.5))
    out: dict[str, list[np.ndarray]] = {
        k: []
        for k in ("u", "motor_torque", "predicted_x", "predicted_input", "status", "qp_iterations", "torque_excess")
    }
    for k in range(steps):
        feat = np.zeros((N + 1, 1, 6))
        feat[:, 0, 0] = 0.5 * np.sin(0.05 * k)
        feat[:, 0, 3] = 0.5 * 0.05 * np.cos(0.05 * k) * 200.0
        r = ctrl.step(x, ref, feat)
        out["u"].append(np.asarray(r.u, float))
        out["motor_torque"].append(np.asarray(r.motor_torque, float))
        out["predicted_x"].append(np.asarray(r.predicted_x, float))
        out["predicted_input"].append(np.asarray(r.predicted_input, float))
        out["status"].append(np.asarray([r.status.value]))
        out["qp_iterations"].append(np.asarray([r.qp_iterations], float))
        out["torque_excess"].append(np.asarray([r.torque_excess], float))
        x = np.array(r.predicted_x[1], float)
        x[3] += 0.02 * np.sin(0.3 * k)  # a deterministic kick, so that the RTI keeps working
    prefix = "controller" if platform == "quad_x" else f"controller_{platform}"
    return {f"{prefix}/{k}": np.stack(v) for k, v in out.items()}


#: The platforms of :func:`controller_sequence` in the record.
CONTROLLER_PLATFORMS = ("quad_x", "hex_tilted")


def closed_loop_cases() -> dict[str, object]:
    """The short closed-loop scenarios: name -> Scenario."""
    from pnmpc.sim import BackAndForthMotion, Scenario

    base = Scenario.load("increasing-speed")
    motion = BackAndForthMotion((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 1.5, 2.5, 4.0)
    short = dataclasses.replace(base, duration_s=1.5, features=(motion,))
    return {
        "quad_x": short,
        "quad_x_ablation": short.with_overrides(perception=False),
        "hex_tilted": short.with_overrides(platform="hex_tilted"),
        "three_markers": dataclasses.replace(Scenario.load("three-markers"), duration_s=1.0),
    }


def closed_loop(name: str, scenario) -> dict[str, np.ndarray]:
    from pnmpc.sim import simulate

    run = simulate(scenario, progress=False, plots=False, seed=7)
    cols = {}
    for key, values in run.log.items():
        if key.endswith("_ms"):  # wall-clock timings
            continue
        arr = np.asarray(values)
        cols[f"{name}/{key}"] = arr.astype(float) if arr.dtype.kind in "fiub" else arr.astype(str)
    return cols


def record() -> dict[str, np.ndarray]:
    out = {PLATFORM_KEY: np.array(numeric_platform())}
    for platform in CONTROLLER_PLATFORMS:
        out.update(controller_sequence(platform))
    for name, sc in closed_loop_cases().items():
        out.update(closed_loop(name, sc))
    return out


if __name__ == "__main__":
    data = record()
    GOLDEN_FILE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(GOLDEN_FILE, **data)
    print(f"wrote {len(data)} arrays to {GOLDEN_FILE} ({data[PLATFORM_KEY]})", file=sys.stderr)
