"""The options split by what they change: the formulation record is the cache key, the run-time record is not.

Also: one spelling of every choice in files, with the old one still read, and the cache key's sources
found from the imports (platform.py among them) rather than from a hand-kept list.
"""

from __future__ import annotations

import enum
from dataclasses import fields

import numpy as np
import pytest

import pnmpc
from pnmpc import ControllerArgumentError, Platform
from pnmpc import options as opts
from pnmpc._solver_cache import formulation_sources
from pnmpc.options import (
    CBetaWeightLaw,
    CostWeights,
    FormulationOptions,
    InputBounds,
    NMPCOptions,
    QPSolver,
    RuntimeOptions,
    StepBinding,
    WarmStart,
    choice_text,
    parse_choice,
)

CHOICES = [v for v in vars(opts).values() if isinstance(v, type) and issubclass(v, enum.Enum)]
assert len(CHOICES) >= 13  # every choice of pnmpc.options (defined in pnmpc._choices)


def test_every_field_belongs_to_exactly_one_record():
    form = {f.name for f in fields(FormulationOptions)}
    run = {f.name for f in fields(RuntimeOptions)}
    assert not form & run
    # what the brief calls run time: none of it reaches the generated code
    assert run == {
        "qp_mu0",
        "warm_start",
        "max_consecutive_failures",
        "step_binding",
        "rti_driver",
        "weights",
        "c_beta_weight",
        "slack_l1",
        "slack_l2",
    }


@pytest.mark.parametrize(
    "change",
    [
        {"max_consecutive_failures": 2},
        {"step_binding": StepBinding.CTYPES},
        {"qp_mu0": 10.0},
        {"warm_start": WarmStart.PREVIOUS},
        {"slack_l1": 100.0},
        {"c_beta_weight": CBetaWeightLaw(low=1.0)},
        {"weights": CostWeights(position=(1.0, 2.0, 3.0))},
    ],
)
def test_run_time_fields_leave_the_key_alone(change):
    assert NMPCOptions.build(None, change).code_key() == NMPCOptions().code_key()


@pytest.mark.parametrize(
    "change",
    [
        {"tilt_weight": 1e4},
        {"qp_solver": QPSolver.FULL_CONDENSING_HPIPM},
        {"control_period_s": 0.01},
        {"perception": False},
        {"max_speed_mps": 20.0},
    ],
)
def test_formulation_fields_change_the_key(change):
    assert NMPCOptions.build(None, change).code_key() != NMPCOptions().code_key()


def test_records_keywords_and_their_mix_give_the_same_options():
    form = FormulationOptions(tilt_weight=2e4, input_bounds=InputBounds.CONSTANT)
    run = RuntimeOptions(max_consecutive_failures=3)
    by_kwargs = NMPCOptions.build(
        None, {"tilt_weight": 2e4, "input_bounds": InputBounds.CONSTANT, "max_consecutive_failures": 3}
    )
    assert NMPCOptions.build((form, run)) == by_kwargs
    assert NMPCOptions.build(NMPCOptions(form, run)) == by_kwargs
    assert NMPCOptions.build(form, {"max_consecutive_failures": 3}) == by_kwargs
    assert by_kwargs.tilt_weight == 2e4 and by_kwargs.max_consecutive_failures == 3  # flat reads
    assert by_kwargs.replace(slack_l1=100.0).runtime.slack_l1 == 100.0
    with pytest.raises(ControllerArgumentError, match="unknown NMPC option 'slack'"):
        NMPCOptions.build(None, {"slack": 1.0})
    with pytest.raises(ControllerArgumentError, match="options must be"):
        NMPCOptions.build({"slack_l1": 1.0})
    with pytest.raises(
        ControllerArgumentError,
        match=r"^option 'max_consecutive_failures' must be an integer in \[1, 1000\] steps, got 0$",
    ):
        NMPCOptions.build(run, {"max_consecutive_failures": 0})


def test_scenario_keywords_still_build_the_options():
    from pnmpc.sim import Scenario

    sc = Scenario.load("increasing-speed")
    kw = sc.controller.nmpc_kwargs(sc.control_period_s, Platform.preset("quad_x"))
    kw.pop("horizon_steps"), kw.pop("horizon_s")
    o = NMPCOptions.build(None, kw)
    assert o.control_period_s == sc.control_period_s and o.perception is sc.controller.perception


@pytest.mark.parametrize("kind", CHOICES, ids=lambda k: k.__name__)
def test_one_spelling_in_files_and_the_old_one_still_read(kind):
    for member in kind:
        text = choice_text(member)
        assert text == text.lower() and text == (member.value if isinstance(member.value, str) else member.name.lower())
        assert parse_choice(kind, text) is member
        assert parse_choice(kind, member.name) is member  # the spelling of earlier files
        assert parse_choice(kind, member) is member
    with pytest.raises(ValueError, match="must be one of"):
        parse_choice(kind, "no_such_choice")
    with pytest.raises(ValueError, match="must be one of"):
        parse_choice(kind, 3.5)


def test_cache_key_sources_are_found_from_the_imports():
    sources = formulation_sources()
    for name in (
        "platform.py",
        "model.py",
        "motor_model.py",
        "ocp.py",
        "options.py",
        "weights.py",
        "_step_abi.py",
        "_solver_cache.py",
        "csrc/pnmpc_rti.c",
        "csrc/pnmpc_rti.h",
        "csrc/pnmpc_lean_rti.c",
    ):
        assert name in sources
    # the step and the closed loop do not shape the generated code
    assert "controller.py" not in sources and not any(s.startswith("sim/") for s in sources)


def test_a_run_time_change_loads_the_same_solver():
    quad = Platform.preset("quad_x")
    a = pnmpc.NMPC(quad, n_features=1, control_period_s=0.01)
    b = pnmpc.NMPC(
        quad,
        n_features=1,
        control_period_s=0.01,
        options=RuntimeOptions(max_consecutive_failures=2),
        warm_start=WarmStart.PREVIOUS,
    )
    assert b.cache_entry.directory == a.cache_entry.directory and not b.cache_entry.built_now
    assert b.options.max_consecutive_failures == 2 and b._shift_nodes == 0.0


def test_a_weight_sweep_builds_one_solver_and_the_weights_act():
    """Cost weights, the c_beta law's levels and the slack weights are run-time parameters (issue #14 item 5)."""
    import numpy as np

    from pnmpc.model import c_beta_from_pose

    quad = Platform.preset("quad_x")
    base = pnmpc.NMPC(quad, n_features=1, control_period_s=0.01)
    stiff = pnmpc.NMPC(
        quad,
        n_features=1,
        control_period_s=0.01,
        weights=CostWeights(position=(6e3, 6e3, 8e3)),
        slack_l1=50.0,
        slack_l2=1.0,
        c_beta_weight=CBetaWeightLaw(low=50.0, high=50.0),
    )
    assert stiff.cache_entry.directory == base.cache_entry.directory and not stiff.cache_entry.built_now
    # the weights each node's cost reads: 100 x the position weight, the terminal scaled
    w = stiff.node_cost_weights()
    assert np.array_equal(w[0, :3], [6e3, 6e3, 8e3]) and np.array_equal(w[-1, :3], 2.0 * np.array([6e3, 6e3, 8e3]))
    assert np.array_equal(stiff._buf.params[:, stiff.params.cost_weights], w)

    x = np.zeros(17)
    x[12:16] = quad.hover_thrusts()
    x[0] = 0.5  # 0.5 m off the reference
    x[16:] = c_beta_from_pose(quad, x, np.zeros(6))
    ref = base.hover_reference((0.0, 0.0, 0.0))
    feats = np.zeros((base.N + 1, 1, 6))
    for _ in range(3):
        rb, rs = base.step(x, ref, feats), stiff.step(x, ref, feats)
    assert rb.ok and rs.ok
    # the law with equal levels writes sqrt(50) at every node, whatever c_beta is
    assert np.allclose(stiff._buf.params[:, stiff.params.sqrt_weight], np.sqrt(50.0), rtol=0, atol=1e-15)
    # 100 x the position weight: the plan closes more of the 0.5 m offset by mid-horizon
    mid = base.N // 2
    assert abs(rs.predicted_x[mid, 0]) < 0.8 * abs(rb.predicted_x[mid, 0])


OPTION_RECORDS = (opts.FormulationOptions, opts.RuntimeOptions, opts.CostWeights, opts.CBetaWeightLaw)


@pytest.mark.parametrize("kind", OPTION_RECORDS, ids=lambda k: k.__name__)
def test_every_option_field_is_declared_with_a_check(kind):
    # a number, a flag or a vector is declared with its range (a new one cannot go
    # unchecked); an Enum default is checked by NMPCOptions.validate; the rest are named here
    from pnmpc._fields import field_specs

    specs = field_specs(kind)
    for f in fields(kind):
        others = {"input_variable", "compile_flags", "weights", "c_beta_weight"}
        if isinstance(f.default, enum.Enum) or f.name in others:
            continue
        assert f.name in specs and (specs[f.name].bound is not None or specs[f.name].boolean), f.name


def _outside(b):
    """A value just outside the bound ``b`` (its upper end, or past it)."""
    if b.integer:
        return int(b.hi) + 1
    return b.hi if b.hi_open else b.hi * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("kind", OPTION_RECORDS, ids=lambda k: k.__name__)
def test_each_option_range_refuses_with_field_range_unit_and_value(kind):
    from pnmpc._fields import field_specs
    from pnmpc.errors import short_repr

    for name, spec in field_specs(kind).items():
        if spec.bound is None:
            continue
        bad = _outside(spec.bound)
        value = (bad,) * spec.length if spec.length else bad
        with pytest.raises(ControllerArgumentError) as info:
            kind(**{name: value})
        text = str(info.value)
        interval = spec.bound.text().removeprefix("an integer in ")
        where = f"{name}[0]" if spec.length else name
        as_option = getattr(kind, "as_option", False)
        label = f"option {where!r} must be " if as_option else f"{kind.__name__}.{where}: must be "
        assert text.startswith(label) and interval in text, text
        assert text.endswith(f"got {short_repr(bad)}"), text
        assert info.value.field == where
        # and the upper end itself (or just inside it) is accepted
        if not spec.bound.hi_open and kind is not opts.CBetaWeightLaw:
            inside = int(spec.bound.hi) if spec.bound.integer else spec.bound.hi
            kind(**{name: (inside,) * spec.length if spec.length else inside})


def test_keywords_give_the_records_errors():
    with pytest.raises(ControllerArgumentError, match=r"^option 'qp_tol' must be a number in \(0, 1\], got 0\.0$"):
        NMPCOptions.from_kwargs({"qp_tol": 0.0})
    with pytest.raises(
        ControllerArgumentError, match=r"^option 'control_period_s' must be a number in \(0\.0001, 1\] s, got inf$"
    ):
        NMPCOptions.from_kwargs({"control_period_s": float("inf")})
    with pytest.raises(ControllerArgumentError, match=r"^option 'tilt_limit_rad' must be < max_abs_attitude_rad"):
        NMPCOptions.from_kwargs({"tilt_limit_rad": 1.3, "max_abs_attitude_rad": 1.2})
    with pytest.raises(ControllerArgumentError, match=r"CBetaWeightLaw\.low: must be <= high \(1\), got 2"):
        opts.CBetaWeightLaw(low=2.0, high=1.0)
    with pytest.raises(ControllerArgumentError, match=r"CBetaWeightLaw\.high_until_fraction: need 0 <= high_until"):
        opts.CBetaWeightLaw(high_until_fraction=0.9, low_from_fraction=0.5)
    assert NMPCOptions.from_kwargs({"qp_solver_cond_n": np.int64(4)}).qp_solver_cond_n == 4


def test_reference_diagonal_is_the_vector_fields_in_order():
    w = opts.CostWeights(
        position=(1, 2, 3),
        velocity=(4, 5, 6),
        attitude=(7, 8, 9),
        angular_rate=(10, 11, 12),
        acceleration=(13, 14, 15),
        angular_acceleration=(16, 17, 18),
    )
    assert w.reference_diagonal().tolist() == [float(i) for i in range(1, 19)]


def test_a_choice_given_as_its_file_spelling_names_the_member_and_a_long_value_is_cut():
    from pnmpc.errors import ControllerArgumentError
    from pnmpc.options import InputBounds, NMPCOptions

    with pytest.raises(
        ControllerArgumentError, match=r"got 'constant' \(the files' 'constant' is InputBounds.CONSTANT\)"
    ):
        NMPCOptions.from_kwargs({"input_bounds": "constant"})
    with pytest.raises(ControllerArgumentError) as info:
        NMPCOptions.from_kwargs({"input_bounds": "x" * 5000})
    assert len(str(info.value)) < 300 and "files'" not in str(info.value)
    assert NMPCOptions.from_kwargs({"input_bounds": InputBounds.CONSTANT, "input_variable": None}).formulation
