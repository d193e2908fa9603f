"""``pnmpc bench``: timing of ``NMPC.step()`` against a naive acados_template loop.

The benchmark runs the controller in closed loop on its own model (quad_x by
default, N = 20, P = 1): the vehicle follows a marker that moves back and
forth under it.  It records every (state, reference, features) triple, then
replays the same sequence through a *naive* loop on the same generated
solver: one ``AcadosOcpSolver.set()`` per node for the parameters, Python
``get``/``set`` for the warm-start shift and for reading the plan, and the
``c_beta`` re-initialisation in Python.  Both loops solve the same problems
from the same warm starts, so their commands agree to round-off (checked),
and the ratio of their times is the cost of the interface alone.

Speed is measured here and written down; it is never asserted in a unit test.
"""

from __future__ import annotations

import argparse
import json
import platform as host
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._bounds import MAX_FEATURES
from .controller import NMPC, Failure, InputBounds, InputVariable, RTIDriver, StepBinding
from .errors import PnmpcError
from .model import FEATURE_DIM, _numeric_functions
from .ocp import guess_input_function, hover_state
from .platform import Platform

__all__ = ["BenchResult", "main", "run_benchmark"]


def _percentiles(ms: np.ndarray) -> dict:
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(np.max(ms)),
    }


# Targets for quad_x, N = 20, P = 1 on the project's 2-core machine (issue #3): >= 5x the paper's 400 Hz.
TARGET_MEDIAN_MS, TARGET_P99_MS, TARGET_RATIO = 0.5, 1.0, 0.6
#: Steps left out of the timing (the start-up transient), and the fewest and most the command runs
#: (it keeps each step's state and plan for the naive replay: about 3 kB a step).
WARM_UP_STEPS, MIN_STEPS, MAX_STEPS = 50, 100, 100_000


@dataclass
class BenchResult:
    """Timings in ms (median, p99, max) and the ratio to the naive loop."""

    platform: str
    horizon_steps: int
    n_features: int
    steps: int
    step: dict
    feedback: dict
    solve: dict
    naive_step: dict
    outside_solver: dict  # step() minus acados's own time: the C helper and the Python side
    ratio_median: float
    qp_iterations_median: float
    max_command_difference: float
    fallback_steps: int  # steps whose plan was not sent (Failure other than NONE), timed steps and warm-up alike
    machine: str
    step_binding: str  # how step() called the C step (StepBinding)
    rti_driver: str  # what ran the RTI phases (RTIDriver)

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def report(self) -> str:
        s, f, v, n, o = self.step, self.feedback, self.solve, self.naive_step, self.outside_solver
        return "\n".join(
            [
                f"pnmpc bench: {self.platform}, N = {self.horizon_steps}, P = {self.n_features}, "
                f"{self.steps} closed-loop steps, {self.step_binding} binding, {self.rti_driver} RTI driver "
                f"({self.machine})",
                f"  NMPC.step()         median {s['median_ms']:.3f} ms  p99 {s['p99_ms']:.3f} ms  max {s['max_ms']:.3f} ms",
                f"  acados solve        median {v['median_ms']:.3f} ms  p99 {v['p99_ms']:.3f} ms  max {v['max_ms']:.3f} ms",
                f"  feedback phase      median {f['median_ms']:.3f} ms  p99 {f['p99_ms']:.3f} ms  max {f['max_ms']:.3f} ms",
                f"  outside acados      median {o['median_ms']:.3f} ms  p99 {o['p99_ms']:.3f} ms"
                "  (C helper and Python side of step())",
                f"  naive template loop median {n['median_ms']:.3f} ms  p99 {n['p99_ms']:.3f} ms  max {n['max_ms']:.3f} ms",
                f"  step / naive (medians) = {self.ratio_median:.2f};  QP iterations median {self.qp_iterations_median:.0f};"
                f"  max |u - u_naive| = {self.max_command_difference:.2e} (N m or N/s: the decision variable)",
                f"  rate: {1e3 / s['median_ms']:.0f} Hz at the median step;  fallback steps {self.fallback_steps}",
                "  targets (2-core VM): "
                + ", ".join(f"{name} {'met' if ok else 'MISSED'}" for name, ok in self.targets().items()),
            ]
        )

    def targets(self) -> dict:
        """The project's real-time targets for this benchmark and whether this run met them."""
        return {
            f"step median <= {TARGET_MEDIAN_MS} ms": self.step["median_ms"] <= TARGET_MEDIAN_MS,
            f"step p99 <= {TARGET_P99_MS} ms": self.step["p99_ms"] <= TARGET_P99_MS,
            f"step / naive <= {TARGET_RATIO}": self.ratio_median <= TARGET_RATIO,
        }


def _marker(t: np.ndarray) -> np.ndarray:
    """Back and forth along x, 0.8 m amplitude, 2.5 s period: [M, M_dot] per time."""
    w = 2 * np.pi / 2.5
    out = np.zeros((len(t), FEATURE_DIM))
    out[:, 0] = 0.8 * np.sin(w * t)
    out[:, 3] = 0.8 * w * np.cos(w * t)
    return out


def _features(t: np.ndarray, n_features: int) -> np.ndarray:
    """(len(t), P, 6): the marker, and for P > 1 points 0.15 m around it (a tag's corners)."""
    base = _marker(t)
    out = np.repeat(base[:, None, :], n_features, axis=1)
    if n_features > 1:
        angles = 2 * np.pi * np.arange(n_features) / n_features
        out[:, :, 0] += 0.15 * np.cos(angles)
        out[:, :, 1] += 0.15 * np.sin(angles)
    return out


def run_benchmark(
    platform_name: str = "quad_x",
    steps: int = 2000,
    control_rate_hz: float = 200.0,
    options: dict | None = None,
    horizon_steps: int = 20,
    n_features: int = 1,
) -> BenchResult:
    """Run both loops and return the timings.

    ``options`` are extra :class:`pnmpc.NMPCOptions` fields (e.g. another QP
    solver).  The horizon is 1 s whatever ``horizon_steps``.
    """
    platform = Platform.from_spec(platform_name)
    period = 1.0 / control_rate_hz
    P = n_features
    ctrl = NMPC(
        platform, n_features=P, horizon_steps=horizon_steps, horizon_s=1.0, control_period_s=period, **(options or {})
    )
    # The nominal plant holds the decision variable (torque or thrust rate) over the period.
    f, _, cb_fun = _numeric_functions(platform, P, ctrl.input_variable)
    x = hover_state(platform, P)
    x[2] = 1.5
    offset = np.array([0.0, 0.0, 1.5])
    records, step_ms, fb_ms, solve_ms, qp_it, commands = [], [], [], [], [], []
    fallbacks = 0
    sub = 5
    h = period / sub
    for k in range(steps):
        t = k * period
        feats = _features(t + ctrl.dt * np.arange(ctrl.N + 1), P)
        ref = ctrl.hover_reference()
        centroid = feats.mean(axis=1)
        ref[:, 0:3] = centroid[:, 0:3] + offset
        ref[:, 3:6] = centroid[:, 3:6]
        records.append((x.copy(), ref, feats))
        res = ctrl.step(x, ref, feats)
        step_ms.append(res.step_time_ms)
        fb_ms.append(res.feedback_time_ms)
        solve_ms.append(res.solve_time_ms)
        qp_it.append(res.qp_iterations)
        fallbacks += res.failure is not Failure.NONE
        applied = res.motor_torque if ctrl.input_variable is InputVariable.MOTOR_TORQUE else res.u
        commands.append(np.clip(res.predicted_input[0], *ctrl.u_bounds))
        fe = feats[0].ravel()
        for _ in range(sub):  # RK4 on the nominal model
            k1 = np.asarray(f(x, applied, fe)).ravel()
            k2 = np.asarray(f(x + 0.5 * h * k1, applied, fe)).ravel()
            k3 = np.asarray(f(x + 0.5 * h * k2, applied, fe)).ravel()
            k4 = np.asarray(f(x + h * k3, applied, fe)).ravel()
            x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)

    naive = _NaiveLoop(ctrl, cb_fun)
    naive_ms, diffs = [], []
    for (xk, ref, feats), u in zip(records, commands):
        t0 = time.perf_counter()
        u_naive = naive.step(xk, ref, feats)
        naive_ms.append(1e3 * (time.perf_counter() - t0))
        diffs.append(np.abs(u_naive - u).max())

    warm = slice(min(WARM_UP_STEPS, steps // 10), None)  # leave out the start-up transient
    step_arr = np.asarray(step_ms)[warm]
    solve_arr = np.asarray(solve_ms)[warm]
    naive_arr = np.asarray(naive_ms)[warm]
    return BenchResult(
        platform=platform.name,
        horizon_steps=ctrl.N,
        n_features=P,
        steps=int(step_arr.size),
        step=_percentiles(step_arr),
        feedback=_percentiles(np.asarray(fb_ms)[warm]),
        solve=_percentiles(solve_arr),
        naive_step=_percentiles(naive_arr),
        outside_solver=_percentiles(step_arr - solve_arr),
        ratio_median=float(np.median(step_arr) / np.median(naive_arr)),
        qp_iterations_median=float(np.median(qp_it)),
        max_command_difference=float(np.max(diffs)),
        fallback_steps=int(fallbacks),
        machine=", ".join(part for part in (host.machine(), host.processor(), _cpu_model()) if part),
        step_binding=ctrl.step_binding.name,
        rti_driver=ctrl.rti_driver.name,
    )


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown cpu"


class _NaiveLoop:
    """The textbook acados_template loop on the same solver (for comparison only).

    A second ``AcadosOcpSolver`` on the cached library keeps its own memory,
    so both loops start from the same state.
    """

    def __init__(self, ctrl: NMPC, cb_fun):
        from . import _solver_cache

        self.s = _solver_cache.load_solver(ctrl.cache_entry)
        ctrl.apply_runtime_options(self.s)
        self.ctrl = ctrl
        self.cb_fun = cb_fun
        self.N = ctrl.N
        self.first = True
        self.shift = ctrl._shift_nodes

    def step(self, x, ref, feats):
        s, N, ctrl = self.s, self.N, self.ctrl
        P = ctrl.params
        x0 = x.copy()
        x0[ctrl.layout.c_beta] = np.asarray(self.cb_fun(x0, np.zeros(ctrl.layout.nu), feats[0].ravel())).ravel()
        if self.first:
            guess = [x0] * (N + 1)
            for k in range(N + 1):
                s.set(k, "x", x0)
            # the C step's first guess, from the same function
            guess_u = guess_input_function(ctrl.platform, ctrl.input_variable, ctrl.input_scale)
            hold = np.asarray(guess_u(x0[ctrl.layout.gamma])).ravel()
            for k in range(N):
                s.set(k, "u", hold)
            self.first = False
        else:  # shift by a fraction of a node, as the batched step does
            xs = [s.get(k, "x") for k in range(N + 1)]
            us = [s.get(k, "u") for k in range(N)]
            guess = []
            for k in range(N + 1):
                i = min(int(np.floor(k + self.shift)), N)
                fr = (k + self.shift - i) if i < N else 0.0
                guess.append((1 - fr) * xs[i] + fr * xs[min(i + 1, N)])
                s.set(k, "x", guess[-1])
            for k in range(N):
                i = min(int(np.floor(k + self.shift)), N - 1)
                fr = (k + self.shift - i) if i < N - 1 else 0.0
                s.set(k, "u", (1 - fr) * us[i] + fr * us[min(i + 1, N - 1)])
        # eq. 12 at the shifted previous prediction
        cb = np.array([g[ctrl.layout.c_beta] for g in guess])
        q = ctrl.options.c_beta_weight(cb, ctrl.platform.sensor.cos_fov)
        weights = ctrl.node_cost_weights()
        for k in range(N + 1):
            p = np.zeros(P.n_params)
            p[P.reference] = ref[k]
            p[P.features] = feats[k].ravel()
            p[P.sqrt_weight] = np.sqrt(q[k])
            p[P.cost_weights] = weights[k]
            s.set(k, "p", p)
        s.constraints_set(0, "lbx", x0)
        s.constraints_set(0, "ubx", x0)
        s.options_set("rti_phase", 0)
        s.solve()
        u = np.clip(s.get(0, "u") / ctrl.input_scale, *ctrl.u_bounds)
        self.plan = np.array([s.get(k, "x") for k in range(N + 1)])  # read the plan, as step() does
        return u


def _whole_number_in(lo: int, hi: int):
    """An argparse type: an integer in [lo, hi] (argparse's one-line usage error otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text[:40]!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {value}")
        return value

    return parse


def main(argv=None) -> int:
    """Entry point of ``pnmpc bench``."""
    from .cli import _Parser, _UsageError  # the CLI's one-line usage errors ("bench: ..."); cli imports bench lazily

    parser = _Parser(prog="pnmpc bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument("--platform", default="quad_x", help="preset name or platform file (default quad_x)")
    parser.add_argument(
        "--steps",
        type=_whole_number_in(MIN_STEPS, MAX_STEPS),
        default=2000,
        help=f"closed-loop steps, at least {MIN_STEPS} (the first {WARM_UP_STEPS}, or a tenth, are not timed; default 2000)",
    )
    parser.add_argument(
        "--step-binding",
        choices=[b.name.lower() for b in StepBinding],
        default=StepBinding.AUTO.name.lower(),
        help="how step() calls the C step (default auto: the CPython extension where it builds)",
    )
    parser.add_argument(
        "--rti-driver",
        choices=[d.name.lower() for d in RTIDriver],
        default=RTIDriver.AUTO.name.lower(),
        help="what runs the RTI phases (default auto: pnmpc's lean driver where libacados is a checked build)",
    )
    parser.add_argument("--horizon-steps", type=int, default=20, help="shooting intervals N over 1 s (default 20)")
    parser.add_argument(
        "--features",
        type=_whole_number_in(1, MAX_FEATURES),
        default=1,
        help="features P, at least 1: the reference follows them (default 1)",
    )
    parser.add_argument(
        "--input-bounds",
        choices=[b.value for b in InputBounds],
        default=InputBounds.MOTOR_TORQUE.value,
        help="bounds on the thrust rates (default motor_torque: eq. 9)",
    )
    parser.add_argument(
        "--input-variable",
        choices=[v.value for v in InputVariable],
        help="the decision variable (default: motor_torque with motor-torque bounds, thrust_rate with constant ones)",
    )
    try:
        args = parser.parse_args(argv)
    except _UsageError as exc:
        print(f"pnmpc: error: {exc}", file=sys.stderr)
        return 2
    options = {
        "step_binding": StepBinding[args.step_binding.upper()],
        "rti_driver": RTIDriver[args.rti_driver.upper()],
        "input_bounds": InputBounds(args.input_bounds),
        "input_variable": InputVariable(args.input_variable) if args.input_variable else None,
    }
    try:
        result = run_benchmark(
            args.platform, steps=args.steps, options=options, horizon_steps=args.horizon_steps, n_features=args.features
        )
    except PnmpcError as exc:  # a bad platform file, horizon or option pair: one line, as the other commands
        print(f"pnmpc: error: bench: {' '.join(str(exc).split())[:500]}", file=sys.stderr)
        return 2
    print(result.report())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result.to_dict(), indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
