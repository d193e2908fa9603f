"""The choices of the NMPC (Enums) and their one spelling in files.

In files a choice is spelled by :func:`choice_text` (its lower-case value,
e.g. ``qp_solver: partial_condensing_hpipm``); :func:`parse_choice` also
reads the member names of earlier files (``PARTIAL_CONDENSING_HPIPM``).
It is the one parser of a choice: the records' :func:`pnmpc._fields.choice`
fields are read through it, so a file's error lists the spellings a file uses.
Re-exported by :mod:`pnmpc.options`.
"""

from __future__ import annotations

import enum
from typing import Any, TypeVar

from .errors import short_repr

__all__ = [
    "CostModule",
    "FovConstraint",
    "HPIPMMode",
    "InputBounds",
    "InputVariable",
    "Integrator",
    "NLPSolver",
    "QPSolver",
    "QPWarmStart",
    "RTIDriver",
    "RiccatiAlgorithm",
    "StepBinding",
    "WarmStart",
    "choice_text",
    "parse_choice",
]


E = TypeVar("E", bound=enum.Enum)


class NLPSolver(enum.Enum):
    """Outer NLP method."""

    SQP_RTI = "sqp_rti"  # one SQP iteration per control step (real-time iteration)
    SQP = "sqp"  # iterate to convergence: the reference solution


class QPSolver(enum.Enum):
    """QP solver of each SQP iteration."""

    PARTIAL_CONDENSING_HPIPM = "partial_condensing_hpipm"
    FULL_CONDENSING_HPIPM = "full_condensing_hpipm"
    FULL_CONDENSING_QPOASES = "full_condensing_qpoases"  # the paper's MATMPC + qpOASES set-up


class HPIPMMode(enum.Enum):
    """HPIPM's preset of its interior-point settings (speed against robustness)."""

    SPEED_ABS = "speed_abs"  # absolute formulation; exits on the duality measure alone
    SPEED = "speed"
    BALANCE = "balance"
    ROBUST = "robust"


class StepBinding(enum.Enum):
    """How :meth:`pnmpc.NMPC.step` calls the batched C step (no effect on the numbers)."""

    AUTO = "auto"  # EXTENSION, or CTYPES with a warning where it cannot be built
    EXTENSION = "extension"  # the CPython extension csrc/pnmpc_stepper.c; an error where it cannot be built
    CTYPES = "ctypes"  # ctypes (libffi) and numpy copies: the portable binding, slower by tens of us


class RTIDriver(enum.Enum):
    """What runs the RTI phases inside the C step (no effect on the numbers)."""

    AUTO = "auto"  # LEAN where the installed libacados is a checked build, else ACADOS
    # pnmpc's driver (csrc/pnmpc_lean_rti.c): acados's own phases without re-casting the
    # solver workspace at every call, about 12 % faster; bit-identical results; an error
    # where libacados is not a build it was checked against, or with NLPSolver.SQP.
    LEAN = "lean"
    ACADOS = "acados"  # acados's ocp_nlp_sqp_rti() for every call


class QPWarmStart(enum.Enum):
    """What HPIPM starts its iterations from."""

    COLD = 0
    PRIMAL = 1  # the previous QP's primal solution
    # Primal and dual: about one IPM iteration fewer a step, but only with
    # HPIPMMode.SPEED or safer (docs/design.md); refused with SPEED_ABS.
    PRIMAL_DUAL = 2


class RiccatiAlgorithm(enum.Enum):
    """HPIPM's Riccati recursion (also used by the partial condensing)."""

    CLASSICAL = 0
    SQUARE_ROOT = 1  # needs a positive-definite Hessian, which Gauss-Newton gives


class Integrator(enum.Enum):
    """Discretisation of the dynamics over one shooting interval."""

    # Explicit RK4 written in CasADi and handed to acados as DISCRETE dynamics:
    # the compiled Jacobian of the RK4 step is cheaper than ERK's forward
    # sensitivities, the features move at constant velocity inside the step,
    # and c_beta is integrated exactly (see pnmpc.model.discrete_step).
    DISCRETE_RK4 = "discrete_rk4"
    # acados ERK, 4 stages, 1 step: the same scheme; the features are held at
    # their node position within the interval (acados gives no stage time).
    ERK = "erk"


class WarmStart(enum.Enum):
    """Initial guess of each step."""

    SHIFT = "shift"  # the previous solution moved forward by one control period
    PREVIOUS = "previous"  # the previous solution as it is (repeated steps on a fixed problem)


class CostModule(enum.Enum):
    """How the least-squares cost (14a) reaches acados."""

    # acados NONLINEAR_LS: acados forms J^T W J with dense BLASFEO products.
    NONLINEAR_LS = "nonlinear_ls"
    # The same cost 0.5 r^T W r as acados EXTERNAL with the Gauss-Newton
    # Hessian J^T W J written out by CasADi, which exploits J's sparsity.
    EXTERNAL_GAUSS_NEWTON = "external_gauss_newton"


class InputVariable(enum.Enum):
    """The OCP's decision variable ``u`` (one per rotor)."""

    # The motor torque tau_m itself, N m: gamma_dot = 2 c_f w (tau - c_tau w^2) / J_r
    # enters the dynamics, and the motor's torque range (eq. 9) is a plain box on u.
    MOTOR_TORQUE = "motor_torque"
    # The paper's u = gamma_dot (eq. 4), N/s; eq. 9 is then a nonlinear constraint.
    THRUST_RATE = "thrust_rate"


class InputBounds(enum.Enum):
    """What bounds the thrust rates ``gamma_dot``."""

    # Eq. 9: the motor's torque range at the current rotor speed.  With
    # InputVariable.MOTOR_TORQUE (the default) a box on u; with THRUST_RATE a
    # nonlinear constraint on tau_m(u, gamma).
    MOTOR_TORQUE = "motor_torque"
    # Eq. 14f: constant gamma_dot bounds, eq. 9 frozen at hover (needs THRUST_RATE).
    # Wrong away from hover in both directions: commands can leave the torque range.
    CONSTANT = "constant"


class FovConstraint(enum.Enum):
    """How the conic field-of-view constraint (eq. 11 / 14g) enters the OCP."""

    # Exact L1 penalty (slack_l1 above the constraint's multiplier) plus an L2
    # term: the constraint holds whenever it can, and a QP stays feasible when
    # the marker cannot be kept in view.
    SOFT = "soft"
    # Eq. 14g as written: an infeasible QP is a QP failure (status and fallback).
    HARD = "hard"


def choice_text(member: enum.Enum) -> str:
    """How ``member`` is spelled in files: its value when that is text (all lower case), else its lower-case name.

    Parameters
    ----------
    member : Enum
        A member of one of pnmpc's choices (:mod:`pnmpc._choices`).
    """
    return member.value if isinstance(member.value, str) else member.name.lower()


def parse_choice(kind: type[E], text: Any) -> E:
    """The member of the Enum ``kind`` that ``text`` names, in any letter case.

    Reads the spelling of :func:`choice_text` (``constant``,
    ``partial_condensing_hpipm``) and the member names that earlier files
    used (``PARTIAL_CONDENSING_HPIPM``); a member passes through.

    Parameters
    ----------
    kind : type of Enum
        The choice, e.g. ``QPSolver``.
    text : str or Enum
        Its spelling in a file (any letter case), or a member of ``kind``.

    Raises
    ------
    ValueError
        ``text`` names no member; the message lists the spellings allowed.
    """
    if isinstance(text, kind):
        return text
    if isinstance(text, str):
        wanted = text.strip().lower()
        for member in kind:
            if wanted in (choice_text(member), member.name.lower()):
                return member
    allowed = ", ".join(choice_text(m) for m in kind)
    raise ValueError(f"must be one of {allowed}, got {short_repr(text)}")
