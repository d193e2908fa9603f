"""The interface of the batched C step, defined once: command bits, statistic slots, return codes, buffer layout.

``csrc/pnmpc_rti.c`` (the step compiled into every generated solver) and
``csrc/pnmpc_stepper.c`` (its CPython binding) include the header that
:func:`c_header` writes from these definitions when they are built
(``pnmpc_step_abi.h``, beside the generated code and in the binding's build
directory; its text is part of both cache keys), and
:class:`pnmpc._solver_handle.StepBuffer` reads the buffer through
:class:`StepLayout`.  No slot number is written anywhere else.

The buffer is one contiguous array of doubles, its segments in the order of
:data:`SEGMENTS`; each segment is ``rows x width`` doubles, where ``rows`` is
1, ``N`` or ``N + 1`` and ``width`` a fixed count or one of the problem's
sizes ``nx``, ``nu``, ``np`` (parameters per node).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["SEGMENTS", "Command", "HeaderSlot", "ReturnCode", "Rows", "Segment", "Stat", "StepLayout", "c_header"]

HEADER_NAME = "pnmpc_step_abi.h"


class Command(enum.IntFlag):
    """Command bits of one call of the C step (``PNMPC_CMD_*``)."""

    PREPARE = 1  # set parameters, shift the iterate, RTI phase 1
    FEEDBACK = 2  # set x0, RTI phase 2, read the solution
    SOLVE = 4  # set parameters and x0, full solve (SQP), read
    LOAD = 8  # start from x0 at every node and the input that holds its forces
    SHIFT = 16  # shift the iterate before a SOLVE
    WEIGHTS = 32  # evaluate the adaptive c_beta weights (eq. 12)
    LEAN_RTI = 64  # RTI phases through pnmpc_lean_rti.c (not with LOAD or SOLVE)


class Stat(enum.IntEnum):
    """Slots of the statistics segment (``PNMPC_STAT_*``), written by the C step."""

    STATUS = 0  # acados status of the last phase run
    QP_ITER = 1  # QP iterations, summed over the SQP iterations
    TIME_TOT = 2  # s, all phases run
    TIME_LIN = 3  # s, linearisation (RTI: the preparation phase)
    TIME_QP = 4  # s
    MAX_SLACK = 5  # largest lower slack of the soft FoV boxes, nodes 1..N
    SQP_ITER = 6
    TIME_FEEDBACK = 7  # s, what the phase that saw x0 took
    TORQUE_EXCESS = 8  # N m, how far the plan's first torque left the motor range


class ReturnCode(enum.IntEnum):
    """What the C step returns (``PNMPC_RC_*``); nonzero: it did not touch the solver."""

    OK = 0
    BUFFER = -1  # the buffer is shorter than the layout
    X0_NOT_FINITE = 1
    X0_OUT_OF_RANGE = 2  # |x0| beyond PNMPC_X_LIMITS
    PARAMS_NOT_FINITE = 3  # reference or features


class HeaderSlot(enum.IntEnum):
    """Slots of the header segment (``PNMPC_HDR_*``), written by the caller."""

    COMMAND = 0  # a bit mask of Command, as a double
    SHIFT = 1  # warm-start shift, in shooting nodes (may be fractional)


class Rows(enum.Enum):
    """How many rows a segment has: one, one per shooting interval, or one per node."""

    ONE = "1"
    N = "N"
    N_PLUS_1 = "N+1"

    def count(self, N: int) -> int:
        """The rows for a horizon of ``N`` intervals."""
        return {Rows.ONE: 1, Rows.N: N, Rows.N_PLUS_1: N + 1}[self]

    def c_expr(self) -> str:
        """The row count as a C expression of the macro parameter ``n``."""
        return {Rows.ONE: "1", Rows.N: "(n)", Rows.N_PLUS_1: "((n) + 1)"}[self]


@dataclass(frozen=True)
class Segment:
    """One segment of the buffer: ``rows`` x ``width`` doubles.

    Attributes
    ----------
    name : str
        Lower-case C-identifier part (``PNMPC_OFF_<NAME>``).
    rows : Rows
    width : int or str
        A count, or ``"nx"``, ``"nu"``, ``"np"``.
    doc : str
    """

    name: str
    rows: Rows
    width: int | str
    doc: str

    def size(self, nx: int, nu: int, n_params: int, N: int) -> int:
        """Doubles in the segment for these problem sizes."""
        rows = self.rows.count(N)
        width = self.width if isinstance(self.width, int) else {"nx": nx, "nu": nu, "np": n_params}[self.width]
        return rows * width

    def c_size(self) -> str:
        """The size as a C expression of the macro parameters ``(nx, nu, np, n)``."""
        rows = self.rows.c_expr()
        width = str(self.width) if isinstance(self.width, int) else f"({self.width})"
        return f"({rows} * {width})"


SEGMENTS: tuple[Segment, ...] = (
    Segment("header", Rows.ONE, len(HeaderSlot), "in: HeaderSlot"),
    Segment("x0", Rows.ONE, "nx", "in/out: x0 (its c_beta is recomputed from the pose)"),
    Segment("params", Rows.N_PLUS_1, "np", "in/out: parameters of every node (the weights are written here)"),
    Segment("xs", Rows.N_PLUS_1, "nx", "in/out: state trajectory"),
    Segment("us", Rows.N, "nu", "in/out: input trajectory, in the decision variable's units"),
    Segment("stats", Rows.ONE, len(Stat), "out: Stat"),
    Segment("gamma_dot", Rows.ONE, "nu", "out: thrust rates the motor torques give, N/s"),
    Segment("gamma_next", Rows.ONE, "nu", "out: forces at the end of the control period, N"),
    Segment("rotor_speed", Rows.ONE, "nu", "out: rotor speeds, rad/s"),
    Segment("motor_torque", Rows.ONE, "nu", "out: motor torques, always inside the motor's range, N m"),
    Segment("weight_law", Rows.ONE, 4, "in: the c_beta weight law, [low, high, c_high, c_low] (pnmpc.model)"),
)


@dataclass(frozen=True)
class StepLayout:
    """Offsets of :data:`SEGMENTS` for one problem's sizes (in doubles)."""

    nx: int
    nu: int
    n_params: int
    N: int

    def size(self, name: str) -> int:
        return _segment(name).size(self.nx, self.nu, self.n_params, self.N)

    def offset(self, name: str) -> int:
        total = 0
        for seg in SEGMENTS:
            if seg.name == name:
                return total
            total += seg.size(self.nx, self.nu, self.n_params, self.N)
        raise KeyError(name)

    def slice(self, name: str) -> slice:
        start = self.offset(name)
        return slice(start, start + self.size(name))

    @property
    def length(self) -> int:
        """Doubles in the whole buffer."""
        return sum(seg.size(self.nx, self.nu, self.n_params, self.N) for seg in SEGMENTS)


def _segment(name: str) -> Segment:
    for seg in SEGMENTS:
        if seg.name == name:
            return seg
    raise KeyError(name)


def c_header() -> str:
    """The C header of this interface (``pnmpc_step_abi.h``), included by both C files."""
    lines = [
        "/* Generated by pnmpc._step_abi: the interface of the batched step. Do not edit. */",
        "#ifndef PNMPC_STEP_ABI_H_",
        "#define PNMPC_STEP_ABI_H_",
        "",
    ]

    def enum_block(title: str, prefix: str, kind: type[enum.Enum]) -> None:
        lines.append(f"/* {title} */")
        lines.append("enum {")
        for member in kind:
            lines.append(f"    {prefix}{member.name} = {int(member.value)},")
        lines.append("};")
        lines.append("")

    enum_block("Command bits (pnmpc._step_abi.Command)", "PNMPC_CMD_", Command)
    enum_block("Statistic slots (pnmpc._step_abi.Stat)", "PNMPC_STAT_", Stat)
    lines += [f"#define PNMPC_N_STATS {len(Stat)}", ""]
    enum_block("Return codes (pnmpc._step_abi.ReturnCode)", "PNMPC_RC_", ReturnCode)
    enum_block("Header slots (pnmpc._step_abi.HeaderSlot)", "PNMPC_HDR_", HeaderSlot)
    lines.append("/* Buffer segments in order, offsets in doubles, of (nx, nu, np, n = N):")
    for seg in SEGMENTS:
        lines.append(f" *   {seg.name:<13} {seg.rows.value:>3} x {seg.width!s:<3} {seg.doc}")
    lines.append(" */")
    previous = "0"
    for seg in SEGMENTS:
        lines.append(f"#define PNMPC_OFF_{seg.name.upper()}(nx, nu, np, n) ({previous})")
        lines.append(f"#define PNMPC_SIZE_{seg.name.upper()}(nx, nu, np, n) {seg.c_size()}")
        previous = f"PNMPC_OFF_{seg.name.upper()}(nx, nu, np, n) + PNMPC_SIZE_{seg.name.upper()}(nx, nu, np, n)"
    lines.append(f"#define PNMPC_BUFFER_LEN(nx, nu, np, n) ({previous})")
    lines += ["", "#endif", ""]
    return "\n".join(lines)
