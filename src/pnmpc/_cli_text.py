"""What ``pnmpc simulate`` and ``pnmpc platform show`` print: a run's summary, its warning, a platform."""

from __future__ import annotations

import math

__all__ = ["TORQUE_WARNING_FRACTION", "describe_platform", "format_number", "summary_text", "torque_command_warning"]


def format_number(v, spec: str = ".3f", unit: str = "") -> str:
    """``v`` formatted by ``spec`` and followed by ``unit``; ``n/a`` for anything but a finite number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "n/a"  # None, NaN, or not a number (a summary.json edited by hand)
    return f"{v:{spec}}{unit}"


_fmt = format_number  # short, for the long f-strings below


def summary_text(summary: dict) -> str:
    """The one-screen text summary of a run."""
    s = summary
    lines = [
        f"run      {s.get('scenario')} on {s.get('platform')}, seed {s.get('seed')}, "
        f"perception {'on' if s.get('perception') else 'OFF'}: {s.get('status')}",
        f"time     {_fmt(s.get('simulated_s'), '.2f', ' s')} simulated in {_fmt(s.get('wall_time_s'), '.1f', ' s')} "
        f"(real-time factor {_fmt(s.get('real_time_factor'), '.2f')})",
    ]
    if "min_c_beta" in s:
        cos_a = s.get("cos_alpha")
        lines.append(
            f"view     min c_beta {_fmt(s.get('min_c_beta'))} (after {s.get('settle_s')} s: "
            f"{_fmt(s.get('min_c_beta_after_settle'))}) vs cos(alpha) {_fmt(cos_a)}; "
            f"out of view {_fmt(s.get('time_out_of_view_s'), '.2f', ' s')}"
        )
        per_cb, per_out = s.get("min_c_beta_per_feature") or [], s.get("time_out_of_view_per_feature_s") or []
        if len(per_cb) > 1:
            lines.append(
                f"features min c_beta {', '.join(_fmt(v) for v in per_cb)}; out of view "
                f"{', '.join(_fmt(v, '.2f') for v in per_out)} s (features 1..{len(per_cb)})"
            )
        lines.append(f"marker   peak speed {_fmt(s.get('marker_peak_speed_mps'), '.2f', ' m/s')}")
    if "frames_rendered" in s:
        err = (s.get("detection_position_error_m") or {}).get("median")
        lines.append(
            f"camera   {s.get('frames_rendered')} frames rendered, detection rate "
            f"{_fmt(s.get('detection_rate'))}, position error median {_fmt(err, '.4f', ' m')}"
        )
    if "tracking_rms_3d_m" in s:
        lines.append(
            f"tracking RMS x {_fmt(s.get('tracking_rms_x_m'), '.3f', ' m')}, y {_fmt(s.get('tracking_rms_y_m'), '.3f', ' m')}, "
            f"z {_fmt(s.get('tracking_rms_z_m'), '.3f', ' m')}, 3-D {_fmt(s.get('tracking_rms_3d_m'), '.3f', ' m')}; "
            f"tilt RMS {_fmt(s.get('tilt_rms_deg'), '.2f', ' deg')} (max {_fmt(s.get('tilt_max_deg'), '.1f', ' deg')})"
        )
    if "thrust_peak_use" in s:
        lines.append(
            f"bounds   thrust use {_fmt(s.get('thrust_low_use'), '.2f')}..{_fmt(s.get('thrust_peak_use'), '.2f')}, "
            f"torque use {_fmt(s.get('torque_low_use'), '.2f')}..{_fmt(s.get('torque_peak_use'), '.2f')} "
            f"of the range; within limits: thrust {s.get('thrust_within_limits')}, torque {s.get('torque_within_limits')}"
        )
    if "torque_command_outside_steps" in s:
        lines.append(
            f"commands torque outside the motor range in {s['torque_command_outside_steps']} of {s.get('steps')} steps "
            f"(worst {_fmt(s.get('torque_command_max_excess_Nm'), '.4f', ' N m')} beyond); "
            f"saturated by the plant in {s.get('torque_saturated_steps')} steps"
        )
    for name, label in (("solve_ms", "solve"), ("feedback_ms", "feedback"), ("step_ms", "step")):
        st = s.get(name)
        if isinstance(st, dict):
            lines.append(
                f"{label:<8} median {_fmt(st.get('median'), '.3f')} ms, p99 {_fmt(st.get('p99'), '.3f')} ms, "
                f"max {_fmt(st.get('max'), '.3f')} ms"
            )
    fb = s.get("fallbacks") or {}
    lines.append("fallback " + (", ".join(f"{k}: {v}" for k, v in fb.items()) if fb else "none"))
    return "\n".join(lines)


# pnmpc simulate warns when more than this fraction of the steps commanded torques outside the motor range.
TORQUE_WARNING_FRACTION = 0.01


def torque_command_warning(summary: dict) -> str | None:
    """The warning of a run whose plans left the motor's torque range in more than 1 % of the steps, or None."""
    fraction = summary.get("torque_command_outside_fraction")
    if fraction is None or fraction <= TORQUE_WARNING_FRACTION:
        return None
    return (
        f"the controller's plan asked torques outside the motor range in {100 * fraction:.1f} % of the steps "
        f"(up to {summary.get('torque_command_max_excess_Nm', float('nan')):.3g} N m beyond; the commands were "
        f"clamped); input_bounds: {summary.get('input_bounds')} - use input_bounds: motor_torque (eq. 9)"
    )


def _matrix(a, indent: str = "  ") -> str:
    import numpy as np

    return "\n".join(indent + " ".join(f"{v:9.4f}" for v in row) for row in np.atleast_2d(a))


def _vector(a) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in a) + "]"


def describe_platform(platform) -> str:
    """The text of ``pnmpc platform show``: G, its rank, hover forces, thrust-to-weight, every bound, agility.

    Parameters
    ----------
    platform : pnmpc.Platform

    Returns
    -------
    str
        Several lines, SI units stated on each.
    """
    from .agility import Agility
    from .motor_model import constant_thrust_rate_bounds

    G = platform.allocation_matrix()
    hover = platform.hover_thrusts()
    g_lo, g_hi = platform.thrust_bounds
    u_lo, u_hi = constant_thrust_rate_bounds(platform)
    w_lo, w_hi = platform.speed_bounds
    t_lo, t_hi = platform.torque_bounds
    s = platform.sensor
    lines = [
        f"platform {platform.name}  ({platform.source})",
        f"  rotors n = {platform.n_rotors}, mass = {platform.mass:.4g} kg, g = {platform.gravity:.4g} m/s^2",
        "  inertia [kg m^2]:",
        _matrix(platform.inertia, "    "),
        f"allocation matrix G (6 x {platform.n_rotors}); rows Fx Fy Fz [N/N], Mx My Mz [N m/N]:",
        _matrix(G),
        f"rank(G) = {platform.allocation_rank()}"
        + ("  (fully actuated)" if platform.allocation_rank() == 6 else "  (underactuated)"),
        f"hover forces gamma_hover [N]: {_vector(hover)}",
        f"hover rotor speeds [rad/s]:   {_vector(platform.speed_from_thrust(hover))}",
        f"thrust-to-weight ratio: {platform.thrust_to_weight():.3f}",
        f"rotor speed bounds [rad/s]:   [{_vector(w_lo)}, {_vector(w_hi)}]",
        f"motor torque bounds [N m]:    [{_vector(t_lo)}, {_vector(t_hi)}]",
        f"gamma bounds (eq. 8) [N]:     [{_vector(g_lo)}, {_vector(g_hi)}]",
        f"gamma_dot bounds at hover (eq. 9 / 14f) [N/s]: [{_vector(u_lo)}, {_vector(u_hi)}]",
        f"sensor: position {_vector(s.position)} m, optical axis (B) {_vector(s.optical_axis)}, "
        f"FoV half-angle {math.degrees(s.fov_half_angle):.4g} deg (cos = {s.cos_fov:.4f})",
        *Agility.from_platform(platform).lines(),
    ]
    return "\n".join(lines)


def campaign_plan_text(spec, out) -> str:
    """What ``pnmpc campaign FILE --dry-run`` prints: the runs the file makes, per axis, and those done in ``out``."""
    from .campaign.table import is_finished

    seeds = sorted({run.seed for run in spec.runs})
    values = {key: len({repr(run.axes.get(key)) for run in spec.runs}) for key in spec.axis_keys}
    axes = ", ".join(f"{key} ({n} values)" for key, n in values.items()) or "no axes"
    done = sum(is_finished(out, run.run_id) for run in spec.runs) if out.is_dir() else 0
    return (
        f"campaign {spec.name}: {len(spec.runs)} runs: {axes}; {len(seeds)} seed(s); "
        f"{done} of them finished in {out} (--resume skips those)"
    )
