"""The lean RTI driver's guard: the libacados code mapped in this process, not a file, decides."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import math
import subprocess
import sys
import warnings
from importlib.machinery import SourceFileLoader
from pathlib import Path

import numpy as np
import pytest

import pnmpc
from pnmpc import Platform, _acados
from pnmpc.ocp import hover_state
from pnmpc.options import RTIDriver

ROOT = Path(__file__).resolve().parent.parent
PINNED = _acados._LEAN_RTI_BUILDS[0]
CONTROL_PERIOD = 0.01  # s


def _installed_is_pinned() -> bool:
    lib = _acados.acados_root() / "lib" / "libacados.so"
    try:
        data = lib.read_bytes()
    except OSError:
        return False
    return hashlib.sha256(data).hexdigest() == "b5496cea328d9a239b1c1cb69b1327753e54eeebe331ef29ca91b97a85544228"


pinned_only = pytest.mark.skipif(
    not _installed_is_pinned(), reason="the installed libacados is not comma-deps-acados 0.2.2.post92 (linux x86_64)"
)


def _derive_tool():
    loader = SourceFileLoader("derive_rti_offset", str(ROOT / "tools" / "derive-rti-offset"))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


@pytest.fixture
def fresh_check():
    """lean_rti_feedback_call() re-run by the test, and its cached answer restored after."""
    _acados.lean_rti_feedback_call.cache_clear()
    yield _acados.lean_rti_feedback_call
    _acados.lean_rti_feedback_call.cache_clear()


@pinned_only
def test_the_check_passes_on_the_pinned_acados_and_reads_the_mapped_code(fresh_check):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no LeanRTIWarning
        assert fresh_check() == 0x159
    entry, fname = _acados._mapped_rti_entry()
    assert Path(fname).samefile(_acados.acados_root() / "lib" / "libacados.so")
    # The mapped bytes are the file's (no text relocation): the record describes both.
    mapped = _acados._read_mapped(entry, PINNED.rti_size)
    assert hashlib.sha256(mapped).hexdigest() == PINNED.rti_sha256
    assert mapped[0x159] == 0xE8  # call rel32
    assert _acados._read_mapped(entry, 1 << 40) is None  # past the mapping: refused, not read


@pinned_only
def test_one_flipped_byte_of_either_function_fails_the_match():
    _acados.preload_libraries()  # this test may be the first of its process to need them
    entry, _ = _acados._mapped_rti_entry()
    assert _acados.match_lean_rti_build(entry) == PINNED
    target = entry + 0x159 + 5 + int.from_bytes(_acados._read_mapped(entry + 0x15A, 4), "little", signed=True)
    for address, size in ((entry, PINNED.rti_size), (target, PINNED.feedback_size)):
        for k in (0, size // 2, size - 1):

            def flipped(a, n, address=address, k=k):
                code = bytearray(_acados._read_mapped(a, n))
                if a == address:
                    code[k] ^= 0x01
                return bytes(code)

            assert _acados.match_lean_rti_build(entry, read=flipped) is None, (hex(address - entry), k)
    assert _acados.match_lean_rti_build(entry, read=lambda a, n: None) is None  # unreadable


@pinned_only
def test_a_wrong_expected_hash_disables_the_lean_driver_with_a_warning_and_gives_the_same_steps(
    fresh_check, monkeypatch
):
    quad = Platform.preset("quad_x")
    lean = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, rti_driver=RTIDriver.LEAN)
    wrong = dataclasses.replace(
        PINNED, rti_sha256=PINNED.rti_sha256[:-1] + ("0" if PINNED.rti_sha256[-1] != "0" else "1")
    )
    monkeypatch.setattr(_acados, "_LEAN_RTI_BUILDS", (wrong,))
    _acados.lean_rti_feedback_call.cache_clear()
    with pytest.warns(_acados.LeanRTIWarning, match=r"machine code of ocp_nlp_sqp_rti mapped from .* is not a build"):
        fallback = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)  # RTIDriver.AUTO
    assert (lean.rti_driver, fallback.rti_driver) == (RTIDriver.LEAN, RTIDriver.ACADOS)
    with pytest.raises(pnmpc.SolverBuildError, match=r"is not one: use RTIDriver\.AUTO"):
        pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, rti_driver=RTIDriver.LEAN)
    # The same numbers: 40 steps towards a moving reference, with the marker in view.
    for c in (lean, fallback):
        c.reset()
    x_l = x_f = hover_state(quad, 1)
    feats = np.zeros((lean.N + 1, 1, 6))
    feats[:, 0, 0:3] = [0.4, 0.2, 0.0]
    for k in range(40):
        ref = lean.hover_reference((0.3 * math.sin(0.1 * k), 0.0, 1.2))
        a, b = lean.step(x_l, ref, feats), fallback.step(x_f, ref, feats)
        assert (a.status, a.qp_iterations) == (b.status, b.qp_iterations), k
        for name in ("u", "predicted_x", "predicted_input"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at step {k}")
        x_l, x_f = a.predicted_x[1].copy(), b.predicted_x[1].copy()
    assert np.abs(x_l[0:3] - [0.0, 0.0, 1.0]).max() > 0.05  # it moved: the steps were not trivial


def test_a_library_mapped_from_another_file_disables_the_lean_driver(fresh_check, monkeypatch, tmp_path):
    _acados.preload_libraries()
    monkeypatch.setattr(_acados, "acados_root", lambda: tmp_path)  # headers of another acados
    with pytest.warns(_acados.LeanRTIWarning, match=rf"mapped from .*, not from {tmp_path}"):
        assert fresh_check() == 0


@pinned_only
def test_derive_rti_offset_re_derives_the_pinned_record():
    tool = _derive_tool()
    lib = _acados.acados_root() / "lib" / "libacados.so"
    fields = ("rti_size", "rti_sha256", "feedback_call", "feedback_size", "feedback_sha256")
    expected = {f: getattr(PINNED, f) for f in fields}
    for use_objdump in (True, False):
        derived = tool.derive(lib, use_objdump=use_objdump)
        assert {f: derived[f] for f in fields} == expected, use_objdump
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "derive-rti-offset"), str(lib)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "feedback_call=0x159," in out and f'rti_sha256="{PINNED.rti_sha256}",' in out


def test_derive_rti_offset_refuses_what_the_driver_cannot_use(tmp_path):
    tool = _derive_tool()
    (tmp_path / "x.so").write_bytes(b"not an ELF file")
    with pytest.raises(tool.NotApplicable, match="not a 64-bit"):
        tool.derive(tmp_path / "x.so")
    # Two calls to the feedback step (at 1 and 6, both to byte 10) are found as two: derive() then refuses.
    rel = lambda at: (10 - (at + 5)).to_bytes(4, "little", signed=True)  # noqa: E731
    code = b"\x90\xe8" + rel(1) + b"\xe8" + rel(6) + b"\xe8\x00\x00\x00\x00"
    assert tool.calls_by_decoding(code, rti=0, feedback=10) == [1, 6]


FOREIGN_FIRST = """
import ctypes, shutil, sys, warnings
from pathlib import Path
from pnmpc import _acados
lib = _acados.acados_root() / "lib"
for name in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so"):
    ctypes.CDLL(str(lib / name), mode=ctypes.RTLD_GLOBAL)
foreign = Path(sys.argv[1]) / "libacados.so"
shutil.copyfile(lib / "libacados.so", foreign)  # the same code, another file: mapped first
ctypes.CDLL(str(foreign), mode=ctypes.RTLD_GLOBAL)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    call = _acados.lean_rti_feedback_call()
print(call, _acados._mapped_rti_entry()[1])
print(*[str(w.message) for w in caught if issubclass(w.category, _acados.LeanRTIWarning)], sep="\\n")
"""


@pinned_only
def test_a_libacados_mapped_before_pnmpcs_is_detected_in_a_fresh_process(tmp_path):
    # The case the file hash missed: another libacados.so is in the global scope before pnmpc loads its own.
    out = subprocess.run(
        [sys.executable, "-c", FOREIGN_FIRST, str(tmp_path)], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    call, mapped = out[0].split(" ", 1)
    assert (int(call), mapped) == (0, str(tmp_path / "libacados.so"))
    assert f"ocp_nlp_sqp_rti is mapped from {tmp_path / 'libacados.so'}, not from" in out[1]
