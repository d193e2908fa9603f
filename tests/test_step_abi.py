"""The C step's interface has one source: the header generated from ``pnmpc._step_abi`` says what Python says.

A small C program includes the generated header and prints every constant and, for a few problem
sizes, every segment offset; the numbers must equal the Python definitions exactly.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from importlib import resources

import numpy as np
import pytest

from pnmpc import _step_abi
from pnmpc._step_abi import SEGMENTS, Command, HeaderSlot, ReturnCode, Stat, StepLayout

SIZES = [(17, 4, 25, 20), (12, 6, 18, 2), (30, 8, 130, 500)]  # (nx, nu, np, N)


def _c_program() -> str:
    lines = ["#include <stdio.h>", f'#include "{_step_abi.HEADER_NAME}"', "int main(void) {"]
    for prefix, kind in (("CMD", Command), ("STAT", Stat), ("RC", ReturnCode), ("HDR", HeaderSlot)):
        for m in kind:
            lines.append(f'    printf("{prefix}_{m.name} %d\\n", (int)PNMPC_{prefix}_{m.name});')
    lines.append('    printf("N_STATS %d\\n", (int)PNMPC_N_STATS);')
    for i, (nx, nu, n_params, N) in enumerate(SIZES):
        for seg in SEGMENTS:
            name = seg.name.upper()
            for what in ("OFF", "SIZE"):
                lines.append(
                    f'    printf("{i}_{what}_{name} %ld\\n", (long)(PNMPC_{what}_{name}({nx}, {nu}, {n_params}, {N})));'
                )
        lines.append(f'    printf("{i}_LEN %ld\\n", (long)(PNMPC_BUFFER_LEN({nx}, {nu}, {n_params}, {N})));')
    lines += ["    return 0;", "}"]
    return "\n".join(lines) + "\n"


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_generated_header_matches_the_python_definitions(tmp_path):
    (tmp_path / _step_abi.HEADER_NAME).write_text(_step_abi.c_header())
    (tmp_path / "abi.c").write_text(_c_program())
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "abi.c", "-o", "abi"], cwd=tmp_path, check=True)
    out = subprocess.run([str(tmp_path / "abi")], capture_output=True, text=True, check=True).stdout
    got = dict(line.split() for line in out.splitlines())
    want = {}
    for prefix, kind in (("CMD", Command), ("STAT", Stat), ("RC", ReturnCode), ("HDR", HeaderSlot)):
        want.update({f"{prefix}_{m.name}": int(m.value) for m in kind})
    want["N_STATS"] = len(Stat)
    for i, (nx, nu, n_params, N) in enumerate(SIZES):
        layout = StepLayout(nx, nu, n_params, N)
        for seg in SEGMENTS:
            want[f"{i}_OFF_{seg.name.upper()}"] = layout.offset(seg.name)
            want[f"{i}_SIZE_{seg.name.upper()}"] = layout.size(seg.name)
        want[f"{i}_LEN"] = layout.length
    assert {k: int(v) for k, v in got.items()} == want


def test_layout_tiles_the_buffer_without_gaps():
    nx, nu, n_params, N = SIZES[0]
    layout = StepLayout(nx, nu, n_params, N)
    covered = np.zeros(layout.length, int)
    for seg in SEGMENTS:
        covered[layout.slice(seg.name)] += 1
    assert (covered == 1).all()
    # the four command segments are contiguous and in this order: the C step writes them as one block
    names = [s.name for s in SEGMENTS]
    start = names.index("gamma_dot")
    assert names[start : start + 4] == ["gamma_dot", "gamma_next", "rotor_speed", "motor_torque"]
    assert layout.size("stats") == len(Stat) and layout.size("header") == len(HeaderSlot)
    # the bits are distinct powers of two
    assert sorted(int(c) for c in Command) == [1 << i for i in range(len(Command))]


@pytest.mark.parametrize("name", ["pnmpc_rti.c", "pnmpc_stepper.c", "pnmpc_lean_rti.c"])
def test_c_sources_index_the_buffer_by_name_only(name):
    """No literal slot number or size of the interface is left in the C sources."""
    text = (resources.files("pnmpc") / "csrc" / name).read_text()
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.DOTALL)
    assert not re.search(r"\b(stats|data|d|header)\s*\[\s*\d", code), "a statistic or buffer slot by number"
    assert not re.search(r"\bPNMPC_CMD_\w+\s*=", code), "a command bit defined outside pnmpc._step_abi"
    assert not re.search(r"\bPNMPC_RC_\w+\s*=", code), "a return code defined outside pnmpc._step_abi"
    assert "N_STATS 9" not in code and "+ 9" not in code


def test_segment_rows_are_an_enum_of_the_three_counts():
    from pnmpc._step_abi import Rows

    assert {seg.rows for seg in SEGMENTS} == set(Rows)
    assert [Rows.ONE.count(20), Rows.N.count(20), Rows.N_PLUS_1.count(20)] == [1, 20, 21]
    layout = StepLayout(nx=17, nu=4, n_params=30, N=20)
    assert layout.size("xs") == 21 * 17 and layout.size("us") == 20 * 4 and layout.size("stats") == len(Stat)
